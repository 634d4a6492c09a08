//! Middleware glue for the omnirange services, kept thin: camera frames over iceoryx2 shared
//! memory (zero-copy: the producer writes into the loaned sample), and typed messages over
//! zenoh with every decode failure logged (key + reason) and counted, never fatal.

pub mod declare;
pub mod frame_ready;
pub mod frames;
mod lenient;
pub mod log_limit;
pub mod reliable;
pub mod sensors;
pub mod session;
mod shm_bytes;
pub mod sim_clock;
mod timing;
pub mod zenoh_bus;

pub use declare::{
    ZenohSetup, answer_waiting, close, declare_alive, declare_queryable, reply, subscribe, subscribe_presence,
    wait_connected,
};
pub use frame_ready::Woken;
pub use frames::{FrameBus, FramePublisher, FrameSubscriber};
pub use sensors::{AckPublisher, AckSubscriber, LaserPublisher, LaserSubscriber};
pub use session::{AliveToken, Presence, PresenceSubscriber, Query, Queryable, Sample, Session, Subscriber};
pub use sim_clock::SimClock;
pub use zenoh_bus::{
    DecodeStats, Security, ZenohConfig, decode_sample, loopback_pair, open_session, open_session_from_file,
    open_session_listening, publish, publish_bytes, query, receive, try_receive,
};

/// Wall-clock time, nanoseconds since the UNIX epoch (frame stamps; latencies across processes).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Why a transport operation failed.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A session configured to connect reached none of its endpoints in time.
    #[error("zenoh: connected to none of {endpoints} within {waited_s} s (is the router or peer up and reachable?)")]
    NotConnected {
        /// The endpoints tried.
        endpoints: String,
        /// How long it waited.
        waited_s: u64,
    },
    /// iceoryx2 refused (creating a node or service, loaning, sending, receiving).
    #[error("iceoryx2: cannot {op} {subject}: {source}")]
    Iceoryx {
        /// The operation.
        op: Operation,
        /// What it was done to (a service, a frame, a sweep).
        subject: String,
        /// iceoryx2's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// zenoh refused.
    #[error("zenoh: cannot {op} {subject}: {source}")]
    Zenoh {
        /// The operation.
        op: Operation,
        /// What it was done to (a key, the session, a setting).
        subject: String,
        /// zenoh's error.
        source: zenoh::Error,
    },
    /// A frame was rejected (header disagrees with payload or camera).
    #[error("frame from '{robot}' seq {seq} rejected: {source}")]
    Frame {
        /// Robot id in the header.
        robot: String,
        /// Sequence in the header.
        seq: u64,
        /// Why.
        source: proto::FrameError,
    },
    /// A laser sweep was rejected (header disagrees with payload).
    #[error("laser sweep from '{robot}' seq {seq} rejected: {reason}")]
    Laser {
        /// Robot id in the header.
        robot: String,
        /// Sequence in the header.
        seq: u64,
        /// Why.
        reason: String,
    },
    /// Encoding a message failed.
    #[error(transparent)]
    Encode(#[from] proto::EncodeError),
    /// The producer's fill function failed.
    #[error("filling a frame: {0}")]
    Fill(String),
}

/// What the middleware was asked to do when it refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operation {
    /// Open a session, a node, a service or a port.
    Open,
    /// Apply a setting or read a configuration file.
    Configure,
    /// Declare a publisher, queryable, liveliness token, notifier or listener.
    Declare,
    /// Put a message (loan and send, for shared memory).
    Publish,
    /// Subscribe.
    Subscribe,
    /// Take what arrived.
    Receive,
    /// Ask queryables.
    Query,
    /// Answer a query.
    Reply,
    /// Close a session.
    Close,
}

impl std::fmt::Display for Operation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Operation::Open => "open",
            Operation::Configure => "configure",
            Operation::Declare => "declare",
            Operation::Publish => "publish",
            Operation::Subscribe => "subscribe to",
            Operation::Receive => "receive",
            Operation::Query => "query",
            Operation::Reply => "reply to",
            Operation::Close => "close",
        })
    }
}

pub(crate) fn iox(
    op: Operation,
    subject: impl Into<String>,
    e: impl std::error::Error + Send + Sync + 'static,
) -> TransportError {
    TransportError::Iceoryx {
        op,
        subject: subject.into(),
        source: Box::new(e),
    }
}

pub(crate) fn zerr(op: Operation, subject: impl Into<String>, e: impl Into<zenoh::Error>) -> TransportError {
    TransportError::Zenoh {
        op,
        subject: subject.into(),
        source: e.into(),
    }
}

#[cfg(test)]
mod tests;
