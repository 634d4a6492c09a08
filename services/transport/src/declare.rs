//! Every zenoh declaration a service makes, so that no service names zenoh's builders: how a
//! session is opened (explicit endpoints or a configuration file), subscribers, queryables and
//! their replies, liveliness tokens and the liveliness subscriber.

use crate::TransportError;
use crate::session::{AliveToken, PresenceSubscriber, Query, Queryable, Session, Subscriber};
use crate::zenoh_bus::{ZenohConfig, open_session_from_file, open_session_listening};
use crate::{Operation as Op, zerr};
use proto::Message;
use std::path::PathBuf;

/// How to open a service's zenoh session.
#[derive(Debug, Clone, PartialEq)]
pub enum ZenohSetup {
    /// Explicit mode and endpoints (multicast scouting off).
    Endpoints(ZenohConfig),
    /// A zenoh JSON5 configuration file.
    File(PathBuf),
}

impl ZenohSetup {
    /// Opens the session.
    pub async fn open(&self) -> Result<Session, TransportError> {
        Ok(self.open_listening().await?.0)
    }

    /// Opens the session; also returns the endpoints it listens on (a `tcp/<ip>:0` endpoint
    /// resolved to the port it got; none are known for a configuration file).
    ///
    /// A session configured to connect somewhere returns only once it is connected to at least
    /// one router or peer: a service's ready mark means it can be heard. It waits as long as it
    /// takes (a robot that boots out of its network's reach, or restarts during a link cut,
    /// comes up when the link does; zenoh retries in the background), warning every
    /// [`CONNECT_TIMEOUT`] with the endpoints it tries.
    pub async fn open_listening(&self) -> Result<(Session, Vec<String>), TransportError> {
        let (session, listen, connect) = match self {
            ZenohSetup::Endpoints(c) => {
                let (session, listen) = open_session_listening(c).await?;
                (session, listen, c.connect.clone())
            }
            ZenohSetup::File(path) => {
                let connect = crate::zenoh_bus::connect_endpoints_of_file(path)?;
                (open_session_from_file(path).await?, Vec::new(), connect)
            }
        };
        let started = std::time::Instant::now();
        while !connect.is_empty() {
            match wait_connected(&session, &connect, CONNECT_TIMEOUT).await {
                Ok(()) => break,
                Err(e) => tracing::warn!(
                    error = %e,
                    waited_s = started.elapsed().as_secs(),
                    "not connected yet: still trying (ready once linked)"
                ),
            }
        }
        Ok((session, listen))
    }
}

/// How long one wait for a link lasts (a warning follows each; see `open_listening`).
pub const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

/// Waits until `session` is linked to at least one router or peer; an error naming `connect`
/// after `timeout`.
pub async fn wait_connected(
    session: &Session,
    connect: &[String],
    timeout: std::time::Duration,
) -> Result<(), TransportError> {
    let started = std::time::Instant::now();
    loop {
        if session.links().await > 0 {
            return Ok(());
        }
        if started.elapsed() > timeout {
            return Err(TransportError::NotConnected {
                endpoints: connect.join(", "),
                waited_s: timeout.as_secs(),
            });
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

/// Subscribes to `key` (a key expression; wildcards allowed).
pub async fn subscribe(session: &Session, key: &str) -> Result<Subscriber, TransportError> {
    let inner = session
        .inner
        .declare_subscriber(key)
        .await
        .map_err(|e| zerr(Op::Subscribe, key, e))?;
    Ok(Subscriber::plain(inner, key))
}

/// Declares a queryable on `key` (late joiners ask it for the latest state).
pub async fn declare_queryable(session: &Session, key: &str) -> Result<Queryable, TransportError> {
    let inner = session
        .inner
        .declare_queryable(key)
        .await
        .map_err(|e| zerr(Op::Declare, format!("queryable {key}"), e))?;
    Ok(Queryable {
        inner,
        key: key.to_owned(),
    })
}

/// Replies to one query with `message`.
pub async fn reply<M: Message>(query: &Query, message: &M) -> Result<(), TransportError> {
    reply_bytes(query, proto::encode(message)?).await
}

async fn reply_bytes(query: &Query, bytes: Vec<u8>) -> Result<(), TransportError> {
    query
        .inner
        .reply(query.inner.key_expr().clone(), bytes)
        .await
        .map_err(|e| zerr(Op::Reply, query.key(), e))
}

/// Answers the queries waiting on `queryable` with the message `latest` builds (built only when
/// a query waits, and only if there is one yet: without one the queries end with no reply).
/// Returns how many it answered.
pub async fn answer_waiting<M: Message>(
    queryable: &Queryable,
    latest: impl FnOnce() -> Option<M>,
) -> Result<u64, TransportError> {
    let Some(first) = queryable.try_recv() else {
        return Ok(0);
    };
    let Some(message) = latest() else {
        return Ok(0); // dropping the queries ends them with no reply
    };
    let bytes = proto::encode(&message)?;
    let mut answered = 0;
    let mut next = Some(first);
    while let Some(query) = next {
        reply_bytes(&query, bytes.clone()).await?;
        answered += 1;
        next = queryable.try_recv();
    }
    Ok(answered)
}

/// Declares this service's liveliness token `omnirange/<fleet>/alive/<id>` (it disappears when
/// the token is dropped or the process dies).
pub async fn declare_alive(session: &Session, fleet: &str, id: &str) -> Result<AliveToken, TransportError> {
    let key = proto::keys::alive(fleet, id);
    let inner = session
        .inner
        .liveliness()
        .declare_token(&key)
        .await
        .map_err(|e| zerr(Op::Declare, format!("liveliness token {key}"), e))?;
    Ok(AliveToken { _inner: inner })
}

/// Subscribes to the liveliness tokens matching `key` (who joins and leaves), the ones
/// already alive included.
pub async fn subscribe_presence(session: &Session, key: &str) -> Result<PresenceSubscriber, TransportError> {
    let inner = session
        .inner
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .await
        .map_err(|e| zerr(Op::Subscribe, format!("liveliness of {key}"), e))?;
    Ok(PresenceSubscriber {
        samples: Subscriber::plain(inner, key),
    })
}

/// Closes a session.
pub async fn close(session: &Session) -> Result<(), TransportError> {
    session.close().await
}
