//! zenoh sessions and typed messages.

use crate::TransportError;
use proto::Message;
use std::sync::atomic::{AtomicU64, Ordering};
use zenoh::Session;
use zenoh::qos::CongestionControl;

/// How a service joins the zenoh network.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohConfig {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
}

fn zerr(what: impl Into<String>, e: impl std::fmt::Display) -> TransportError {
    TransportError::Zenoh {
        what: what.into(),
        reason: e.to_string(),
    }
}

fn json_list(items: &[String]) -> String {
    format!(
        "[{}]",
        items.iter().map(|s| format!("\"{s}\"")).collect::<Vec<_>>().join(",")
    )
}

/// Opens a session with multicast scouting off and only the given endpoints (so that two runs
/// on one machine never find each other).
pub async fn open_session(c: &ZenohConfig) -> Result<Session, TransportError> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| zerr(format!("config {key} = {value}"), e))
    };
    set(&mut config, "mode", format!("\"{}\"", c.mode))?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(&mut config, "listen/endpoints", json_list(&c.listen))?;
    set(&mut config, "connect/endpoints", json_list(&c.connect))?;
    zenoh::open(config).await.map_err(|e| zerr("open", e))
}

/// Encodes and puts a message on `key` (congestion control: block, never drop fragments).
pub async fn publish<M: Message>(session: &Session, key: &str, message: &M) -> Result<(), TransportError> {
    let bytes = proto::encode(message)?;
    session
        .put(key, bytes)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| zerr(format!("put {key}"), e))
}

/// A subscriber with zenoh's default FIFO handler.
pub type SampleSubscriber = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// Counts of what a subscriber threw away.
#[derive(Debug, Default)]
pub struct DecodeStats {
    /// Payloads that failed to decode.
    pub rejected: AtomicU64,
}

impl DecodeStats {
    /// Rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }
}

/// Waits for the next sample on `subscriber` that decodes as `M`. Samples that do not decode
/// are logged with their key and the reason, counted in `stats`, and skipped.
pub async fn receive<M: Message>(
    subscriber: &SampleSubscriber,
    stats: &DecodeStats,
) -> Result<(String, M), TransportError> {
    loop {
        let sample = subscriber.recv_async().await.map_err(|e| zerr("receive", e))?;
        let key = sample.key_expr().as_str().to_owned();
        match proto::decode::<M>(&sample.payload().to_bytes()) {
            Ok(message) => return Ok((key, message)),
            Err(err) => {
                stats.rejected.fetch_add(1, Ordering::Relaxed);
                tracing::error!(key = %key, error = %err, "rejected a message");
            }
        }
    }
}

/// A free TCP port on loopback (bound, read and released; for unique test and run endpoints).
pub fn free_loopback_port() -> Result<u16, TransportError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| zerr("bind a free port", e))?;
    Ok(listener.local_addr().map_err(|e| zerr("read the free port", e))?.port())
}

/// Two peer sessions on a fresh loopback endpoint: the first listens, the second connects.
pub async fn loopback_pair() -> Result<(Session, Session), TransportError> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port()?);
    let listener = open_session(&ZenohConfig {
        mode: "peer".into(),
        listen: vec![endpoint.clone()],
        connect: vec![],
    })
    .await?;
    let connector = open_session(&ZenohConfig {
        mode: "peer".into(),
        listen: vec![],
        connect: vec![endpoint],
    })
    .await?;
    Ok((listener, connector))
}
