//! zenoh sessions and typed messages.

use crate::log_limit::LogLimiter;
use crate::{Operation as Op, TransportError, zerr};
use proto::Message;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use zenoh::qos::CongestionControl;

pub use crate::session::{Sample, Session, Subscriber};

/// How a service joins the zenoh network.
#[derive(Debug, Clone, PartialEq)]
pub struct ZenohConfig {
    /// `peer`, `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// TLS with mutual authentication and access control (`--secure`); `None`: plain TCP.
    pub security: Option<Security>,
}

/// A service's TLS identity and the fleet's access control (issue 13).
#[derive(Debug, Clone, PartialEq)]
pub struct Security {
    /// The fleet CA (PEM): a peer's certificate must be signed by it.
    pub ca_pem: std::path::PathBuf,
    /// This service's certificate (PEM); its common name is its name in the access rules.
    pub cert_pem: std::path::PathBuf,
    /// Its private key (PEM).
    pub key_pem: std::path::PathBuf,
    /// zenoh's `access_control` section (JSON), if any: default deny, rules per service.
    pub access_control_json: Option<String>,
}

fn json_list(items: &[String]) -> String {
    format!(
        "[{}]",
        items.iter().map(|s| format!("\"{s}\"")).collect::<Vec<_>>().join(",")
    )
}

/// Opens a session with multicast scouting off and only the given endpoints (so that two runs
/// on one machine never find each other). A `tcp/<ip>:0` listen endpoint gets a free port (see
/// [`open_session_listening`]).
pub async fn open_session(c: &ZenohConfig) -> Result<Session, TransportError> {
    Ok(open_session_listening(c).await?.0)
}

/// How many fresh ports [`open_session_listening`] tries before it gives up.
const PORT_ATTEMPTS: usize = 8;

/// Opens a session like [`open_session`] and returns the endpoints it listens on. A listen
/// endpoint with port 0 (`tcp/127.0.0.1:0`) is given a port that was free a moment ago; if
/// another process takes it first ("address already in use"), it tries again with a new one.
/// Explicit ports are used as given (a port in use is an error).
pub async fn open_session_listening(c: &ZenohConfig) -> Result<(Session, Vec<String>), TransportError> {
    open_listening_with(c, &mut free_port).await
}

/// [`open_session_listening`] with the port picker given (tests hand it a taken port first).
pub(crate) async fn open_listening_with(
    c: &ZenohConfig,
    pick_port: &mut (dyn FnMut(&str) -> Result<u16, TransportError> + Send),
) -> Result<(Session, Vec<String>), TransportError> {
    let auto = c.listen.iter().any(|e| auto_port_host(e).is_some());
    let mut attempt = 0;
    loop {
        attempt += 1;
        let listen = c
            .listen
            .iter()
            .map(|e| match auto_port_host(e) {
                Some((proto, host)) => Ok(format!("{proto}/{host}:{}", pick_port(host)?)),
                None => Ok(e.clone()),
            })
            .collect::<Result<Vec<_>, TransportError>>()?;
        match zenoh::open(peer_config(c, &listen)?).await {
            Ok(session) => return Ok((session.into(), listen)),
            Err(e) if auto && attempt < PORT_ATTEMPTS && address_in_use(&e.to_string()) => {
                tracing::info!(attempt, error = %e, "listen port taken meanwhile: trying another");
            }
            Err(e) => return Err(zerr(Op::Open, "a session", e)),
        }
    }
}

fn peer_config(c: &ZenohConfig, listen: &[String]) -> Result<zenoh::Config, TransportError> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| zerr(Op::Configure, format!("{key} = {value}"), e))
    };
    set(&mut config, "mode", format!("\"{}\"", c.mode))?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(&mut config, "listen/endpoints", json_list(listen))?;
    set(&mut config, "connect/endpoints", json_list(&c.connect))?;
    // A service whose router or peers are unreachable at start keeps trying (zenoh's default
    // for a client is one attempt, then failure): a client's open returns once linked, a
    // peer's at once while zenoh retries in the background; `open_listening` waits for the
    // link either way before the service says it is ready.
    set(&mut config, "connect/timeout_ms", "-1".into())?;
    set(&mut config, "connect/exit_on_failure", "false".into())?;
    limit_message_size(&mut config)?;
    if let Some(sec) = &c.security {
        let tls = serde_json::json!({
            "root_ca_certificate": sec.ca_pem,
            "listen_certificate": sec.cert_pem,
            "listen_private_key": sec.key_pem,
            "connect_certificate": sec.cert_pem,
            "connect_private_key": sec.key_pem,
            "enable_mtls": true,
        });
        set(&mut config, "transport/link/tls", tls.to_string())?;
        if let Some(acl) = &sec.access_control_json {
            set(&mut config, "access_control", acl.clone())?;
        }
    }
    Ok(config)
}

/// zenoh reassembles a fragmented message of up to this many bytes (its default is 1 GiB): the
/// codec's limit plus room for an attachment and zenoh's own headers. A larger message is
/// dropped by zenoh before anything is allocated for it.
pub const MAX_ZENOH_MESSAGE_BYTES: usize = proto::MAX_MESSAGE_BYTES + 64 * 1024;

/// Sets zenoh's receive limit ([`MAX_ZENOH_MESSAGE_BYTES`]) on a configuration, or keeps a
/// configuration file's own if that is smaller.
fn limit_message_size(config: &mut zenoh::Config) -> Result<(), TransportError> {
    let key = "transport/link/rx/max_message_size";
    let current = config.get_json(key).ok().and_then(|v| v.parse::<usize>().ok());
    let limit = current.map_or(MAX_ZENOH_MESSAGE_BYTES, |c| c.min(MAX_ZENOH_MESSAGE_BYTES));
    config
        .insert_json5(key, &limit.to_string())
        .map_err(|e| zerr(Op::Configure, format!("{key} = {limit}"), e))
}

/// The host of a `tcp/<host>:0` endpoint.
fn auto_port_host(endpoint: &str) -> Option<(&str, &str)> {
    let (proto, rest) = endpoint.split_once('/')?;
    matches!(proto, "tcp" | "tls").then_some((proto, rest.strip_suffix(":0")?))
}

/// zenoh reports a taken port in the OS's words (Linux: "Address already in use (os error 98)").
fn address_in_use(reason: &str) -> bool {
    reason.contains("Address already in use") || reason.contains("os error 98")
}

/// A TCP port on `host` that was free when asked (bound, read and released).
fn free_port(host: &str) -> Result<u16, TransportError> {
    let listener =
        std::net::TcpListener::bind((host, 0)).map_err(|e| zerr(Op::Open, format!("a free port on {host}"), e))?;
    Ok(listener
        .local_addr()
        .map_err(|e| zerr(Op::Open, "a free port (reading it)", e))?
        .port())
}

/// Encodes and puts a message on `key` (congestion control: block, never drop fragments).
pub async fn publish<M: Message>(session: &Session, key: &str, message: &M) -> Result<usize, TransportError> {
    let bytes = proto::encode(message)?;
    let len = bytes.len();
    publish_bytes(session, key, bytes).await?;
    Ok(len)
}

/// Puts bytes as they are on `key` (a recording replayed, a test's garbage), congestion
/// control as in [`publish`].
pub async fn publish_bytes(session: &Session, key: &str, bytes: Vec<u8>) -> Result<(), TransportError> {
    session
        .inner
        .put(key, bytes)
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| zerr(Op::Publish, key, e))
}

/// Counts of what a subscriber threw away, and the limit on logging it.
#[derive(Debug)]
pub struct DecodeStats {
    /// Payloads that failed to decode.
    pub rejected: AtomicU64,
    log: Mutex<LogLimiter>,
}

impl Default for DecodeStats {
    fn default() -> Self {
        Self {
            rejected: AtomicU64::new(0),
            log: Mutex::new(LogLimiter::new(std::time::Duration::from_secs(1))),
        }
    }
}

impl DecodeStats {
    /// Rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }
}

/// Decodes a sample as `M`; a sample that does not decode is counted in `stats` and dropped
/// (`None`), and logged with its key and the reason at most once per key per second (with the
/// count held back since the last line).
pub fn decode_sample<M: Message>(sample: &Sample, stats: &DecodeStats) -> Option<(String, M)> {
    let key = sample.key().to_owned();
    // The length first: a payload over the codec's limit is refused before it is copied.
    let len = sample.payload_len();
    let decoded = if len > proto::MAX_MESSAGE_BYTES {
        Err(proto::DecodeError::TooLarge {
            len,
            max: proto::MAX_MESSAGE_BYTES,
        })
    } else {
        proto::decode::<M>(&sample.payload())
    };
    match decoded {
        Ok(message) => Some((key, message)),
        Err(err) => {
            stats.rejected.fetch_add(1, Ordering::Relaxed);
            let allowed = stats
                .log
                .lock()
                .map_or(Some(0), |mut log| log.allow(&key, std::time::Instant::now()));
            if let Some(held_back) = allowed {
                tracing::error!(key = %key, error = %err, more_rejected_since_last_line = held_back, "rejected a message");
            }
            None
        }
    }
}

/// Waits for the next sample on `subscriber` that decodes as `M` (see [`decode_sample`]).
pub async fn receive<M: Message>(subscriber: &Subscriber, stats: &DecodeStats) -> Result<(String, M), TransportError> {
    loop {
        let sample = subscriber.recv().await?;
        if let Some(decoded) = decode_sample(&sample, stats) {
            return Ok(decoded);
        }
    }
}

/// The next sample already received that decodes as `M`, without waiting.
pub fn try_receive<M: Message>(
    subscriber: &Subscriber,
    stats: &DecodeStats,
) -> Result<Option<(String, M)>, TransportError> {
    while let Some(sample) = subscriber.try_recv()? {
        if let Some(decoded) = decode_sample(&sample, stats) {
            return Ok(Some(decoded));
        }
    }
    Ok(None)
}

/// Asks the queryables on `key` and returns the first reply that decodes as `M` within
/// `timeout` (late joiners: the latest histogram, calibration or map).
pub async fn query<M: Message>(
    session: &Session,
    key: &str,
    timeout: std::time::Duration,
    stats: &DecodeStats,
) -> Result<Option<M>, TransportError> {
    let replies = session
        .inner
        .get(key)
        .timeout(timeout)
        .await
        .map_err(|e| zerr(Op::Query, key, e))?;
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => {
                if let Some((_, message)) = decode_sample(&Sample::new(sample.clone()), stats) {
                    return Ok(Some(message));
                }
            }
            Err(err) => {
                tracing::warn!(key, error = %err.payload().try_to_string().unwrap_or_default(), "query error reply")
            }
        }
    }
    Ok(None)
}

/// The endpoints a zenoh configuration file connects to (`connect/endpoints`: a list, or one
/// list per mode; all of them).
pub(crate) fn connect_endpoints_of_file(path: &std::path::Path) -> Result<Vec<String>, TransportError> {
    let config =
        zenoh::Config::from_file(path).map_err(|e| zerr(Op::Configure, format!("file {}", path.display()), e))?;
    let json = config.get_json("connect/endpoints").unwrap_or_default();
    let value: serde_json::Value = serde_json::from_str(&json).unwrap_or_default();
    let mut out = Vec::new();
    let mut push = |v: &serde_json::Value| {
        if let Some(list) = v.as_array() {
            out.extend(list.iter().filter_map(|e| e.as_str().map(str::to_owned)));
        }
    };
    match &value {
        serde_json::Value::Object(per_mode) => per_mode.values().for_each(&mut push),
        other => push(other),
    }
    Ok(out)
}

/// Opens a session from a zenoh JSON5 configuration file (see `deploy/zenoh/`).
pub async fn open_session_from_file(path: &std::path::Path) -> Result<Session, TransportError> {
    let mut config =
        zenoh::Config::from_file(path).map_err(|e| zerr(Op::Configure, format!("file {}", path.display()), e))?;
    limit_message_size(&mut config)?;
    Ok(zenoh::open(config)
        .await
        .map_err(|e| zerr(Op::Open, "a session", e))?
        .into())
}

/// Two peer sessions on a fresh loopback endpoint: the first listens, the second connects.
pub async fn loopback_pair() -> Result<(Session, Session), TransportError> {
    let (listener, endpoints) = open_session_listening(&ZenohConfig {
        mode: "peer".into(),
        listen: vec!["tcp/127.0.0.1:0".into()],
        connect: vec![],
        security: None,
    })
    .await?;
    let connector = open_session(&ZenohConfig {
        mode: "peer".into(),
        listen: vec![],
        connect: endpoints,
        security: None,
    })
    .await?;
    Ok((listener, connector))
}
