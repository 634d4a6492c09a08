//! The fleet's simulated clock over iceoryx2: every simulator driver of a run publishes where it
//! is ([`SimProgress`]) and reads where the others are (lock step's fleet-wide barrier).

use crate::Operation as Op;
use crate::{FrameBus, TransportError, iox};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::SimProgress;

/// Drivers one fleet's clock can carry (publishers and subscribers each).
pub const SIM_CLOCK_MAX_DRIVERS: usize = 64;

/// Progress samples a driver may hold from the others before the oldest is dropped (only the
/// latest of each driver matters).
const SIM_CLOCK_BUFFER: usize = 16;

/// One driver's end of the fleet's simulated clock: it publishes its own progress and reads
/// the others'.
#[derive(Debug)]
pub struct SimClock {
    publisher: Publisher<ipc::Service, SimProgress, ()>,
    subscriber: Subscriber<ipc::Service, SimProgress, ()>,
}

impl SimClock {
    /// Opens (or creates) the clock of `fleet`.
    pub fn open(bus: &FrameBus, fleet: &str) -> Result<Self, TransportError> {
        let name = proto::keys::sim_clock_service(fleet);
        let service_name = crate::sensors::service_name(&name)?;
        let service = bus
            .node()
            .service_builder(&service_name)
            .publish_subscribe::<SimProgress>()
            .subscriber_max_buffer_size(SIM_CLOCK_BUFFER)
            .history_size(1)
            .max_publishers(SIM_CLOCK_MAX_DRIVERS)
            .max_subscribers(SIM_CLOCK_MAX_DRIVERS)
            .open_or_create()
            .map_err(|e| iox(Op::Open, format!("service '{name}'"), e))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| iox(Op::Declare, "sim clock publisher", e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| iox(Op::Subscribe, "sim clock", e))?;
        Ok(Self { publisher, subscriber })
    }

    /// Tells the other drivers where this one is.
    pub fn publish(&self, progress: SimProgress) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| iox(Op::Publish, "sim progress (update connections)", e))?;
        self.publisher
            .send_copy(progress)
            .map_err(|e| iox(Op::Publish, "sim progress", e))?;
        Ok(())
    }

    /// Hands this driver's latest progress to drivers that opened the clock since (call it
    /// while waiting to start).
    pub fn update_connections(&self) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| iox(Op::Publish, "sim progress (update connections)", e))
    }

    /// The next progress sample of any driver (this one's own among them), if any.
    pub fn try_receive(&self) -> Result<Option<SimProgress>, TransportError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(|e| iox(Op::Receive, "sim progress", e))?
            .map(|s| *s.payload()))
    }
}
