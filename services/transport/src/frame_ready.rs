//! "A frame is in shared memory": an iceoryx2 event beside each frame service, so that a
//! consumer sleeps until the frame comes instead of polling for it (issue 30: polling cost a
//! ranger at 10 frames/s ~28 wake-ups between two frames).
//!
//! Optional on both ends: a driver that does not notify (a foreign camera written against the
//! frame service alone) is still polled, and a consumer that cannot open the event polls. A
//! consumer waits on the event only while some notifier is connected to it.

use crate::Operation as Op;
use crate::{TransportError, iox};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// The event service's name for a frame service's name.
pub fn event_name(frame_service: &str) -> String {
    format!("{frame_service}/ready")
}

fn open_event(bus: &crate::FrameBus, frame_service: &str) -> Result<PortFactory<ipc::Service>, TransportError> {
    let name = event_name(frame_service);
    let service_name: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| iox(Op::Configure, format!("service name '{name}'"), e))?;
    let builder = || bus.node().service_builder(&service_name).event();
    crate::lenient::open_or_create(
        &name,
        || builder().open(),
        || builder().create(),
        |e| *e == EventOpenError::DoesNotExist,
        |e| *e == EventCreateError::AlreadyExists,
    )
}

/// The driver's end: one notification per frame sent.
#[derive(Debug)]
pub struct FrameNotifier {
    _service: PortFactory<ipc::Service>,
    notifier: Notifier<ipc::Service>,
    failures: AtomicU64,
}

impl FrameNotifier {
    /// Opens (or creates) the event of `frame_service`.
    pub fn open(bus: &crate::FrameBus, frame_service: &str) -> Result<Self, TransportError> {
        let service = open_event(bus, frame_service)?;
        let notifier = service
            .notifier_builder()
            .create()
            .map_err(|e| iox(Op::Declare, format!("notifier of '{frame_service}'"), e))?;
        Ok(Self {
            _service: service,
            notifier,
            failures: AtomicU64::new(0),
        })
    }

    /// Says a frame was sent (a failure is counted: the consumer then finds the frame by its
    /// next poll).
    pub fn notify(&self) {
        if self.notifier.notify().is_err() {
            self.failures.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Notifications that failed so far (the frames themselves went out).
    pub fn failures(&self) -> u64 {
        self.failures.load(Ordering::Relaxed)
    }
}

/// The consumer's end.
#[derive(Debug)]
pub struct FrameListener {
    service: PortFactory<ipc::Service>,
    listener: Listener<ipc::Service>,
}

/// What one wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// A notification came (a frame is probably waiting).
    Notified,
    /// The timeout passed.
    TimedOut,
    /// No notifier is connected: nothing was waited for (poll instead).
    NoNotifier,
}

impl FrameListener {
    /// Opens (or creates) the event of `frame_service`.
    pub fn open(bus: &crate::FrameBus, frame_service: &str) -> Result<Self, TransportError> {
        let service = open_event(bus, frame_service)?;
        let listener = service
            .listener_builder()
            .create()
            .map_err(|e| iox(Op::Declare, format!("listener of '{frame_service}'"), e))?;
        Ok(Self { service, listener })
    }

    /// Whether some driver notifies this event.
    pub fn has_notifier(&self) -> bool {
        self.service.dynamic_config().number_of_notifiers() > 0
    }

    /// Blocks until a notification or `timeout` (at once if one is pending); returns at once
    /// with [`Woken::NoNotifier`] when no notifier is connected.
    pub fn wait(&self, timeout: Duration) -> Result<Woken, TransportError> {
        if !self.has_notifier() {
            return Ok(Woken::NoNotifier);
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(0) => Ok(Woken::TimedOut),
            Ok(_) => Ok(Woken::Notified),
            // A signal (the SIGTERM that stops the service) ends the wait early: the caller
            // polls and sees its stop request.
            Err(ListenerWaitError::InterruptSignal) => Ok(Woken::TimedOut),
            Err(e) => Err(iox(Op::Receive, "a frame (waiting)", e)),
        }
    }
}
