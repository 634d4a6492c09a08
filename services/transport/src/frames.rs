//! Camera frames over iceoryx2: `[u8]` payload (RGB8 pixels) with a `FrameHeader` user header.

use crate::Operation as Op;
use crate::frame_ready::{FrameListener, FrameNotifier, Woken};
use crate::{TransportError, iox};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeCreateError, PublishSubscribeOpenError};
use proto::FrameHeader;

/// An iceoryx2 node with its own file prefix, so that several runs (and tests) on one machine
/// never see each other's services.
#[derive(Debug)]
pub struct FrameBus {
    node: Node<ipc::Service>,
    prefix: String,
}

impl FrameBus {
    /// A node whose shared-memory files all start with `prefix` (letters, digits, `_`).
    pub fn new(prefix: &str) -> Result<Self, TransportError> {
        Self::with_config(Config::default(), prefix)
    }

    /// A node with `prefix`, on top of an iceoryx2 configuration file if one is given (see
    /// [`FrameBus::from_config_file`]).
    pub fn open(prefix: &str, config_file: Option<&std::path::Path>) -> Result<Self, TransportError> {
        match config_file {
            Some(path) => Self::from_config_file(path, prefix),
            None => Self::new(prefix),
        }
    }

    /// As [`FrameBus::new`], starting from an iceoryx2 TOML configuration file (see
    /// `deploy/iceoryx2/`); `prefix` overrides the file's `global.prefix`.
    pub fn from_config_file(path: &std::path::Path, prefix: &str) -> Result<Self, TransportError> {
        let text = path.display().to_string();
        let file = FilePath::new(text.as_bytes()).map_err(|e| iox(Op::Configure, format!("path '{text}'"), e))?;
        let config = Config::from_file(&file).map_err(|e| iox(Op::Configure, format!("file '{text}'"), e))?;
        Self::with_config(config, prefix)
    }

    fn with_config(mut config: Config, prefix: &str) -> Result<Self, TransportError> {
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| iox(Op::Configure, format!("prefix '{prefix}'"), e))?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| iox(Op::Open, "the node", e))?;
        // Remove what crashed processes of this prefix left behind (a restarted ranger rejoins).
        let cleanup = node.try_cleanup_dead_nodes();
        tracing::debug!(?cleanup, prefix, "iceoryx2 dead-node cleanup");
        Ok(Self {
            node,
            prefix: prefix.to_owned(),
        })
    }

    /// The file prefix of this node's services.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Removes what every node of `prefix` left behind, once none of them runs any more (the end
    /// of `omnirange run`): the resources of dead nodes (iceoryx2's own cleanup, through a node
    /// of that prefix), then the prefix's remaining files in `/dev/shm`. Returns the files removed.
    pub fn remove_prefix(prefix: &str) -> Result<usize, TransportError> {
        drop(Self::new(prefix)?); // cleans the dead nodes' resources
        let Ok(entries) = std::fs::read_dir("/dev/shm") else {
            return Ok(0);
        };
        let mut removed = 0;
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if of_prefix(&name, prefix) && std::fs::remove_file(entry.path()).is_ok() {
                removed += 1;
            }
        }
        Ok(removed)
    }

    pub(crate) fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    fn service(
        &self,
        name: &str,
        buffer: usize,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], FrameHeader>,
        TransportError,
    > {
        let service_name: ServiceName = name
            .try_into()
            .map_err(|e| iox(Op::Configure, format!("service name '{name}'"), e))?;
        let builder = || {
            self.node
                .service_builder(&service_name)
                .publish_subscribe::<[u8]>()
                .user_header::<FrameHeader>()
        };
        crate::lenient::open_or_create(
            name,
            || builder().open(),
            || {
                builder()
                    .subscriber_max_buffer_size(buffer)
                    .history_size(0)
                    .max_publishers(1)
                    .create()
            },
            |e| *e == PublishSubscribeOpenError::DoesNotExist,
            |e| *e == PublishSubscribeCreateError::AlreadyExists,
        )
    }
}

/// The frame event, or `None` with a warning: frames still flow without it (polled).
fn optional_event<T>(frame_service: &str, opened: Result<T, TransportError>) -> Option<T> {
    opened
        .inspect_err(|e| tracing::warn!(service = frame_service, error = %e, "no frame event: frames are polled"))
        .ok()
}

/// Whether an iceoryx2 file name belongs to `prefix`: the prefix, then iceoryx2's 40-hex-digit
/// hash (so that prefix `omnirange_` does not match `omnirange_test_…`).
fn of_prefix(name: &str, prefix: &str) -> bool {
    name.strip_prefix(prefix).is_some_and(|rest| {
        rest.len() > 40 && rest.as_bytes()[..40].iter().all(u8::is_ascii_hexdigit) && rest.as_bytes()[40] == b'_'
    })
}

/// Publishes one robot's frames.
#[derive(Debug)]
pub struct FramePublisher {
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], FrameHeader>,
    publisher: Publisher<ipc::Service, [u8], FrameHeader>,
    frame_bytes: usize,
    /// Says "a frame is in shared memory" after each one (`None`: the event could not be
    /// opened; consumers then find the frames by polling).
    ready: Option<FrameNotifier>,
}

/// Frames a subscriber may hold before the oldest is dropped.
pub const FRAME_BUFFER: usize = 4;

impl FramePublisher {
    /// Opens the frame service of `robot_id` for `width` x `height` RGB8 frames.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str, width: u32, height: u32) -> Result<Self, TransportError> {
        let name = proto::keys::frame_service(fleet, robot_id);
        let frame_bytes = width as usize * height as usize * omnicam::RGB_BYTES_PER_PIXEL;
        let service = bus.service(&name, FRAME_BUFFER)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| iox(Op::Declare, format!("publisher '{name}'"), e))?;
        let ready = optional_event(&name, FrameNotifier::open(bus, &name));
        Ok(Self {
            service,
            publisher,
            frame_bytes,
            ready,
        })
    }

    /// Subscribers currently connected to the frame service.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Loans a frame in shared memory, lets `fill` write the pixels straight into it (tightly
    /// packed rows), and sends it with `header`: no copy and no zero-fill. `fill` must write
    /// every byte of the frame; what it leaves holds an older frame's bytes (`shm_bytes`, the
    /// one `unsafe` of omnirange, says why that is stale data and not undefined behaviour).
    pub fn publish<E: std::fmt::Display>(
        &self,
        header: FrameHeader,
        fill: impl FnOnce(&mut [u8]) -> Result<(), E>,
    ) -> Result<(), TransportError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.frame_bytes)
            .map_err(|e| iox(Op::Publish, "a frame (loan)", e))?;
        *sample.user_header_mut() = header;
        let sample = crate::shm_bytes::write_in_place(sample, fill).map_err(|e| TransportError::Fill(e.to_string()))?;
        sample.send().map_err(|e| iox(Op::Publish, "a frame (send)", e))?;
        self.notify();
        Ok(())
    }

    /// Sends a frame that is already in memory (a driver with its own buffer): copied once
    /// into the loan by iceoryx2's safe initialising write. `pixels` must be the frame's size.
    pub fn publish_copy(&self, header: FrameHeader, pixels: &[u8]) -> Result<(), TransportError> {
        if pixels.len() != self.frame_bytes {
            return Err(TransportError::Fill(format!(
                "{} bytes given for a frame of {} bytes",
                pixels.len(),
                self.frame_bytes
            )));
        }
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.frame_bytes)
            .map_err(|e| iox(Op::Publish, "a frame (loan)", e))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(pixels)
            .send()
            .map_err(|e| iox(Op::Publish, "a frame (send)", e))?;
        self.notify();
        Ok(())
    }

    fn notify(&self) {
        if let Some(ready) = &self.ready {
            ready.notify();
        }
    }

    /// Frame notifications that failed so far (the frames went out; consumers polled).
    pub fn notify_failures(&self) -> u64 {
        self.ready.as_ref().map_or(0, FrameNotifier::failures)
    }

    /// Connects subscribers that appeared since the last call (call on long-lived publishers).
    pub fn update_connections(&self) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| iox(Op::Publish, "a frame (update connections)", e))
    }
}

/// Receives one robot's frames and checks every header against its payload and the camera.
#[derive(Debug)]
pub struct FrameSubscriber {
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], FrameHeader>,
    subscriber: Subscriber<ipc::Service, [u8], FrameHeader>,
    name: String,
    width: u32,
    height: u32,
    /// Woken by the driver's notification (`None`: the event could not be opened; polled).
    ready: Option<FrameListener>,
    /// Frames rejected so far.
    pub rejected: u64,
}

impl FrameSubscriber {
    /// Opens (or creates) the frame service of `robot_id`, expecting `width` x `height`.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str, width: u32, height: u32) -> Result<Self, TransportError> {
        let name = proto::keys::frame_service(fleet, robot_id);
        let service = bus.service(&name, FRAME_BUFFER)?;
        // A service a camera driver created with a smaller buffer is used with its buffer.
        let buffer = FRAME_BUFFER.min(service.static_config().subscriber_max_buffer_size());
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| iox(Op::Subscribe, format!("'{name}'"), e))?;
        let ready = optional_event(&name, FrameListener::open(bus, &name));
        Ok(Self {
            service,
            subscriber,
            name,
            width,
            height,
            ready,
            rejected: 0,
        })
    }

    /// The service's name.
    pub fn service_name(&self) -> &str {
        &self.name
    }

    /// Publishers currently connected to the frame service (a camera driver, the simulator).
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// Blocks until the driver says a frame was sent or `timeout` passes; returns at once
    /// with [`Woken::NoNotifier`] when no driver notifies (a foreign camera: poll instead).
    pub fn wait(&self, timeout: std::time::Duration) -> Result<Woken, TransportError> {
        match &self.ready {
            Some(ready) => ready.wait(timeout),
            None => Ok(Woken::NoNotifier),
        }
    }

    /// Takes the next frame, if any, and runs `use_frame` on the header and the pixels in shared
    /// memory (no copy). A frame whose header disagrees with its payload or the camera is counted,
    /// released and reported as `TransportError::Frame`.
    pub fn try_receive<R>(
        &mut self,
        use_frame: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, TransportError> {
        let Some(sample) = self.subscriber.receive().map_err(|e| iox(Op::Receive, "a frame", e))? else {
            return Ok(None);
        };
        let header = *sample.user_header();
        if let Err(source) = header.check(sample.payload().len(), self.width, self.height) {
            self.rejected += 1;
            return Err(TransportError::Frame {
                robot: header.robot_id(),
                seq: header.seq,
                source,
            });
        }
        Ok(Some(use_frame(&header, sample.payload())))
    }
}
