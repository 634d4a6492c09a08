//! Scans that survive an aggregator restart and a link cut (issue 13): every scan publisher is a
//! zenoh-ext `AdvancedPublisher` that keeps its last [`SCAN_CACHE`] scans, numbers them and
//! sends a heartbeat; the aggregator's `AdvancedSubscriber` asks every publisher for its cache
//! when it starts (a restarted aggregator gets what was sent while it was down) and for any
//! number it missed later (a link cut longer than the lease), and delivers each publisher's
//! scans in order. What arrives twice is refused by the aggregator's admission (same frame and
//! stamp). A publisher that restarts loses its cache (it is in memory).

use crate::session::{Session, Subscriber};
pub use crate::timing::Timing;
use crate::{Operation as Op, TransportError, zerr};
use proto::Message;
use std::time::Duration;
use zenoh::qos::CongestionControl;
use zenoh_ext::{
    AdvancedPublisherBuilderExt, AdvancedSubscriberBuilderExt, CacheConfig, HistoryConfig, MissDetectionConfig,
    RecoveryConfig,
};

/// Scans each publisher keeps for late or restarted subscribers: at 10 Hz almost 7 minutes.
pub const SCAN_CACHE: usize = 4096;

/// How often a publisher says which scan it sent last (lets a subscriber see a lost last scan).
pub const HEARTBEAT: Duration = Duration::from_millis(500);

/// A scan publisher with a cache (see the module doc).
pub struct CachedPublisher {
    inner: zenoh_ext::AdvancedPublisher<'static>,
}

impl std::fmt::Debug for CachedPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CachedPublisher").field("key", &self.key()).finish()
    }
}

impl CachedPublisher {
    /// The key it puts on.
    pub fn key(&self) -> &str {
        self.inner.key_expr().as_str()
    }
}

/// Declares the cached publisher of `key`.
pub async fn declare_cached_publisher(session: &Session, key: &str) -> Result<CachedPublisher, TransportError> {
    let inner = session
        .inner
        .declare_publisher(key.to_owned())
        .congestion_control(CongestionControl::Block)
        .cache(CacheConfig::default().max_samples(SCAN_CACHE))
        .sample_miss_detection(MissDetectionConfig::default().heartbeat(HEARTBEAT))
        .publisher_detection()
        .await
        .map_err(|e| zerr(Op::Declare, format!("cached publisher {key}"), e))?;
    Ok(CachedPublisher { inner })
}

/// Encodes and puts `message` through a cached publisher.
pub async fn publish_cached<M: Message>(publisher: &CachedPublisher, message: &M) -> Result<usize, TransportError> {
    let bytes = proto::encode(message)?;
    let len = bytes.len();
    publisher
        .inner
        .put(bytes)
        .await
        .map_err(|e| zerr(Op::Publish, publisher.key(), e))?;
    Ok(len)
}

/// Encodes and puts `message` through a cached publisher with its [`Timing`] attachment
/// (`received_ns`: when its input left shared memory); the put's time is taken here.
pub async fn publish_cached_timed<M: Message>(
    publisher: &CachedPublisher,
    message: &M,
    received_ns: u64,
) -> Result<Timing, TransportError> {
    let bytes = proto::encode(message)?;
    let timing = Timing {
        received_ns,
        published_ns: crate::now_ns(),
    };
    publisher
        .inner
        .put(bytes)
        .attachment(timing.to_bytes().to_vec())
        .await
        .map_err(|e| zerr(Op::Publish, publisher.key(), e))?;
    Ok(timing)
}

/// Subscribes to `key` (wildcards allowed), recovering every publisher's cache at the start and
/// what it misses later.
pub async fn subscribe_recovering(session: &Session, key: &str) -> Result<Subscriber, TransportError> {
    let inner = session
        .inner
        .declare_subscriber(key.to_owned())
        .history(
            HistoryConfig::default()
                .detect_late_publishers()
                .max_samples(SCAN_CACHE),
        )
        .recovery(RecoveryConfig::default().heartbeat())
        .subscriber_detection()
        .await
        .map_err(|e| zerr(Op::Subscribe, format!("{key} (recovering)"), e))?;
    Ok(Subscriber::recovering(inner, key))
}
