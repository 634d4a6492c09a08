//! Scans that survive an aggregator restart and a link cut (issue 13): every scan publisher is a
//! zenoh-ext `AdvancedPublisher` that keeps its last [`SCAN_CACHE`] scans, numbers them and
//! sends a heartbeat; the aggregator's `AdvancedSubscriber` asks every publisher for its cache
//! when it starts (a restarted aggregator gets what was sent while it was down) and for any
//! number it missed later (a link cut longer than the lease), and delivers each publisher's
//! scans in order. What arrives twice is refused by the aggregator's admission (same frame and
//! stamp). A publisher that restarts loses its cache (it is in memory).

use crate::TransportError;
use crate::zenoh_bus::zerr;
use proto::Message;
use std::time::Duration;
use zenoh::Session;
use zenoh::handlers::FifoChannelHandler;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh_ext::{
    AdvancedPublisherBuilderExt, AdvancedSubscriberBuilderExt, CacheConfig, HistoryConfig, MissDetectionConfig,
    RecoveryConfig,
};

/// Scans each publisher keeps for late or restarted subscribers: at 10 Hz almost 7 minutes.
pub const SCAN_CACHE: usize = 4096;

/// How often a publisher says which scan it sent last (lets a subscriber see a lost last scan).
pub const HEARTBEAT: Duration = Duration::from_millis(500);

/// A scan publisher with a cache (see the module doc).
pub type CachedPublisher = zenoh_ext::AdvancedPublisher<'static>;

/// A subscriber that recovers what its publishers cached (see the module doc).
pub type RecoveringSubscriber = zenoh_ext::AdvancedSubscriber<FifoChannelHandler<Sample>>;

/// Declares the cached publisher of `key`.
pub async fn declare_cached_publisher(session: &Session, key: &str) -> Result<CachedPublisher, TransportError> {
    session
        .declare_publisher(key.to_owned())
        .congestion_control(CongestionControl::Block)
        .cache(CacheConfig::default().max_samples(SCAN_CACHE))
        .sample_miss_detection(MissDetectionConfig::default().heartbeat(HEARTBEAT))
        .publisher_detection()
        .await
        .map_err(|e| zerr(format!("declare cached publisher {key}"), e))
}

/// Encodes and puts `message` through a cached publisher.
pub async fn publish_cached<M: Message>(publisher: &CachedPublisher, message: &M) -> Result<usize, TransportError> {
    let bytes = proto::encode(message)?;
    let len = bytes.len();
    publisher
        .put(bytes)
        .await
        .map_err(|e| zerr(format!("put {}", publisher.key_expr()), e))?;
    Ok(len)
}

/// Subscribes to `key` (wildcards allowed), recovering every publisher's cache at the start and
/// what it misses later.
pub async fn subscribe_recovering(session: &Session, key: &str) -> Result<RecoveringSubscriber, TransportError> {
    session
        .declare_subscriber(key.to_owned())
        .history(
            HistoryConfig::default()
                .detect_late_publishers()
                .max_samples(SCAN_CACHE),
        )
        .recovery(RecoveryConfig::default().heartbeat())
        .subscriber_detection()
        .await
        .map_err(|e| zerr(format!("subscribe (recovering) to {key}"), e))
}
