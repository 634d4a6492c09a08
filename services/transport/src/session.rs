//! The zenoh handles a service holds, owned by this crate so that no service names `zenoh::`
//! (CI checks that only `transport` depends on zenoh): the session, what a subscriber hands out
//! (a [`Sample`]: key, payload, timing), presence events (a service joined or left), queries
//! and their replies, and the liveliness token.

use crate::TransportError;
use crate::timing::Timing;
use crate::{Operation as Op, zerr};
use std::borrow::Cow;
use zenoh::handlers::FifoChannelHandler;

/// An open zenoh session (see [`crate::ZenohSetup::open`]). Closing it is explicit
/// ([`Session::close`]); dropping it closes it too.
#[derive(Debug, Clone)]
pub struct Session {
    pub(crate) inner: zenoh::Session,
}

impl From<zenoh::Session> for Session {
    fn from(inner: zenoh::Session) -> Self {
        Self { inner }
    }
}

impl Session {
    /// This session's zenoh id (logs).
    pub fn id(&self) -> String {
        self.inner.zid().to_string()
    }

    /// How many routers it is linked to now.
    pub async fn routers(&self) -> usize {
        self.inner.info().routers_zid().await.count()
    }

    /// How many peers it is linked to now.
    pub async fn peers(&self) -> usize {
        self.inner.info().peers_zid().await.count()
    }

    /// How many routers and peers it is linked to now.
    pub async fn links(&self) -> usize {
        self.routers().await + self.peers().await
    }

    /// Closes the session (its subscribers, queryables and tokens end with it).
    pub async fn close(&self) -> Result<(), TransportError> {
        self.inner.close().await.map_err(|e| zerr(Op::Close, "the session", e))
    }
}

/// One message as it arrived: its key, its payload (not yet decoded) and our timing
/// attachment if it carries one.
#[derive(Debug)]
pub struct Sample {
    inner: zenoh::sample::Sample,
}

impl Sample {
    pub(crate) fn new(inner: zenoh::sample::Sample) -> Self {
        Self { inner }
    }

    /// The key it was put on.
    pub fn key(&self) -> &str {
        self.inner.key_expr().as_str()
    }

    /// The payload's length in bytes (read before any copy).
    pub fn payload_len(&self) -> usize {
        self.inner.payload().len()
    }

    /// The payload (borrowed when zenoh holds it in one piece, copied when fragmented).
    pub fn payload(&self) -> Cow<'_, [u8]> {
        self.inner.payload().to_bytes()
    }

    /// Our [`Timing`] attachment, if it carries one (a foreign publisher sends none).
    pub fn timing(&self) -> Option<Timing> {
        Timing::of_attachment(self.inner.attachment())
    }

    /// Whether it says its key is gone (a liveliness token withdrawn) rather than put.
    fn is_delete(&self) -> bool {
        self.inner.kind() == zenoh::sample::SampleKind::Delete
    }
}

enum Handler {
    Plain(zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>),
    Recovering(zenoh_ext::AdvancedSubscriber<FifoChannelHandler<zenoh::sample::Sample>>),
}

/// A subscriber: the samples on its key expression in arrival order, queued in zenoh's FIFO
/// until taken. Ends (an error on receive) when its session closes.
pub struct Subscriber {
    handler: Handler,
    key: String,
}

impl std::fmt::Debug for Subscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriber").field("key", &self.key).finish()
    }
}

impl Subscriber {
    pub(crate) fn plain(
        inner: zenoh::pubsub::Subscriber<FifoChannelHandler<zenoh::sample::Sample>>,
        key: &str,
    ) -> Self {
        Self {
            handler: Handler::Plain(inner),
            key: key.to_owned(),
        }
    }

    pub(crate) fn recovering(
        inner: zenoh_ext::AdvancedSubscriber<FifoChannelHandler<zenoh::sample::Sample>>,
        key: &str,
    ) -> Self {
        Self {
            handler: Handler::Recovering(inner),
            key: key.to_owned(),
        }
    }

    fn fifo(&self) -> &FifoChannelHandler<zenoh::sample::Sample> {
        match &self.handler {
            Handler::Plain(s) => s,
            Handler::Recovering(s) => s,
        }
    }

    /// The key expression it subscribes to.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether no sample waits to be taken.
    pub fn is_empty(&self) -> bool {
        self.fifo().is_empty()
    }

    /// Waits for the next sample.
    pub async fn recv(&self) -> Result<Sample, TransportError> {
        let sample = self
            .fifo()
            .recv_async()
            .await
            .map_err(|e| zerr(Op::Receive, &self.key, e))?;
        Ok(Sample::new(sample))
    }

    /// The next sample already received, without waiting.
    pub fn try_recv(&self) -> Result<Option<Sample>, TransportError> {
        let sample = self.fifo().try_recv().map_err(|e| zerr(Op::Receive, &self.key, e))?;
        Ok(sample.map(Sample::new))
    }
}

/// A service appeared or went away (its liveliness token; see [`crate::declare_alive`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Presence {
    /// The token's key, `omnirange/<fleet>/alive/<id>`.
    pub key: String,
    /// Joined (`true`) or left (`false`: the token was dropped, or its session died).
    pub joined: bool,
}

impl Presence {
    /// The service's id, the key's last segment.
    pub fn id(&self) -> &str {
        self.key.rsplit('/').next().unwrap_or("")
    }
}

/// Presence events on a key expression, the services already alive included at the start.
#[derive(Debug)]
pub struct PresenceSubscriber {
    pub(crate) samples: Subscriber,
}

impl PresenceSubscriber {
    fn presence(sample: &Sample) -> Presence {
        Presence {
            key: sample.key().to_owned(),
            joined: !sample.is_delete(),
        }
    }

    /// Waits for the next event.
    pub async fn recv(&self) -> Result<Presence, TransportError> {
        Ok(Self::presence(&self.samples.recv().await?))
    }

    /// The next event already received, without waiting.
    pub fn try_recv(&self) -> Result<Option<Presence>, TransportError> {
        Ok(self.samples.try_recv()?.as_ref().map(Self::presence))
    }
}

/// One query waiting for its reply (a late joiner asking for the latest state). Dropped
/// without a reply, it ends with none.
#[derive(Debug)]
pub struct Query {
    pub(crate) inner: zenoh::query::Query,
}

impl Query {
    /// The key expression it asks.
    pub fn key(&self) -> &str {
        self.inner.key_expr().as_str()
    }
}

/// The queries asked on one key (see [`crate::declare_queryable`]).
pub struct Queryable {
    pub(crate) inner: zenoh::query::Queryable<FifoChannelHandler<zenoh::query::Query>>,
    pub(crate) key: String,
}

impl std::fmt::Debug for Queryable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Queryable").field("key", &self.key).finish()
    }
}

impl Queryable {
    /// Waits for the next query.
    pub async fn recv(&self) -> Result<Query, TransportError> {
        let inner = self
            .inner
            .recv_async()
            .await
            .map_err(|e| zerr(Op::Receive, format!("queries on {}", self.key), e))?;
        Ok(Query { inner })
    }

    /// The next query already waiting, without waiting.
    pub fn try_recv(&self) -> Option<Query> {
        self.inner.try_recv().ok().flatten().map(|inner| Query { inner })
    }
}

/// A liveliness token: the service is alive while it is held.
#[derive(Debug)]
pub struct AliveToken {
    pub(crate) _inner: zenoh::liveliness::LivelinessToken,
}
