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

/// When one of our scans was received and sent, carried as the sample's zenoh attachment
/// (the `RangeScan` wire format stays as it is; a foreign publisher simply sends none):
/// `OTM1`, then the frame's receipt and the put, each `u64` little-endian nanoseconds since
/// the UNIX epoch on the robot's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// The ranger (or trainer) took the frame out of shared memory.
    pub received_ns: u64,
    /// It put the scan.
    pub published_ns: u64,
}

const TIMING_TAG: &[u8; 4] = b"OTM1";

impl Timing {
    /// The attachment bytes.
    pub fn to_bytes(self) -> [u8; 20] {
        let mut out = [0u8; 20];
        out[..4].copy_from_slice(TIMING_TAG);
        out[4..12].copy_from_slice(&self.received_ns.to_le_bytes());
        out[12..].copy_from_slice(&self.published_ns.to_le_bytes());
        out
    }

    /// Reads an attachment; `None` for anything else (no attachment, a foreign one).
    pub fn of_attachment(attachment: Option<&zenoh::bytes::ZBytes>) -> Option<Self> {
        let attachment = attachment?;
        if attachment.len() != 20 {
            return None; // checked before the copy: a foreign attachment may be of any size
        }
        let bytes = attachment.to_bytes();
        if &bytes[..4] != TIMING_TAG {
            return None;
        }
        let u64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            u64::from_le_bytes(b)
        };
        Some(Self {
            received_ns: u64_at(4),
            published_ns: u64_at(12),
        })
    }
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
        .put(bytes)
        .attachment(timing.to_bytes().to_vec())
        .await
        .map_err(|e| zerr(format!("put {}", publisher.key_expr()), e))?;
    Ok(timing)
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
