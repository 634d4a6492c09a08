//! Laser sweeps (`[f32]` + `LaserHeader`) and frame acknowledgements (`FrameAck`) over iceoryx2.

use crate::Operation as Op;
use crate::{FrameBus, TransportError, iox};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeCreateError, PublishSubscribeOpenError};
use proto::{FrameAck, LaserHeader};

/// Sweeps a subscriber may hold before the oldest is dropped.
pub const LASER_BUFFER: usize = 8;

/// An iceoryx2 service name, or an error naming it.
pub(crate) fn service_name(name: &str) -> Result<ServiceName, TransportError> {
    name.try_into()
        .map_err(|e| iox(Op::Configure, format!("service name '{name}'"), e))
}

/// Publishes one robot's laser sweeps.
#[derive(Debug)]
pub struct LaserPublisher {
    publisher: Publisher<ipc::Service, [f32], LaserHeader>,
}

/// Receives one robot's laser sweeps, checking every header against its payload.
#[derive(Debug)]
pub struct LaserSubscriber {
    subscriber: Subscriber<ipc::Service, [f32], LaserHeader>,
    /// Sweeps rejected so far.
    pub rejected: u64,
    /// Beams of accepted sweeps that were no measurement (NaN, negative, -inf): read as 0.
    pub invalid_beams: u64,
}

fn laser_service(
    bus: &FrameBus,
    fleet: &str,
    robot_id: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], LaserHeader>,
    TransportError,
> {
    let name = proto::keys::laser_service(fleet, robot_id);
    let service_name = service_name(&name)?;
    let builder = || {
        bus.node()
            .service_builder(&service_name)
            .publish_subscribe::<[f32]>()
            .user_header::<LaserHeader>()
    };
    crate::lenient::open_or_create(
        &name,
        || builder().open(),
        || {
            builder()
                .subscriber_max_buffer_size(LASER_BUFFER)
                .history_size(0)
                .max_publishers(1)
                .create()
        },
        |e| *e == PublishSubscribeOpenError::DoesNotExist,
        |e| *e == PublishSubscribeCreateError::AlreadyExists,
    )
}

impl LaserPublisher {
    /// Opens the laser service of `robot_id` for sweeps of up to `max_beams` beams.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str, max_beams: usize) -> Result<Self, TransportError> {
        let publisher = laser_service(bus, fleet, robot_id)?
            .publisher_builder()
            .initial_max_slice_len(max_beams)
            .allocation_strategy(AllocationStrategy::Static)
            .create()
            .map_err(|e| iox(Op::Declare, "laser publisher", e))?;
        Ok(Self { publisher })
    }

    /// Sends one sweep (`header.beams` is set from `ranges_m`).
    pub fn publish(&self, mut header: LaserHeader, ranges_m: &[f64]) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| iox(Op::Publish, "a laser sweep (update connections)", e))?;
        let mut sample = self
            .publisher
            .loan_slice(ranges_m.len())
            .map_err(|e| iox(Op::Publish, "a laser sweep (loan)", e))?;
        for (out, &r) in sample.payload_mut().iter_mut().zip(ranges_m) {
            *out = r as f32;
        }
        header.beams = ranges_m.len() as u32;
        *sample.user_header_mut() = header;
        sample.send().map_err(|e| iox(Op::Publish, "a laser sweep (send)", e))?;
        Ok(())
    }
}

impl LaserSubscriber {
    /// Opens (or creates) the laser service of `robot_id`.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str) -> Result<Self, TransportError> {
        let service = laser_service(bus, fleet, robot_id)?;
        let buffer = LASER_BUFFER.min(service.static_config().subscriber_max_buffer_size());
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| iox(Op::Subscribe, "laser sweeps", e))?;
        Ok(Self {
            subscriber,
            rejected: 0,
            invalid_beams: 0,
        })
    }

    /// The next valid sweep as (header, ranges in metres), if any; invalid ones are counted and
    /// reported as errors naming the reason. Ranges at the maximum are exactly `max_range_m`.
    pub fn try_receive(&mut self) -> Result<Option<(LaserHeader, Vec<f64>)>, TransportError> {
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| iox(Op::Receive, "a laser sweep", e))?
        else {
            return Ok(None);
        };
        let header = *sample.user_header();
        if let Err(e) = header.check(sample.payload().len()) {
            self.rejected += 1;
            return Err(TransportError::Laser {
                robot: proto::id_of(&header.robot_id),
                seq: header.seq,
                reason: e.to_string(),
            });
        }
        // f32 on the wire: a range at the maximum comes back as exactly the maximum (no return),
        // and so does anything beyond it (+inf: REP 117's "no return"). A NaN, a negative range
        // or -inf is no measurement: 0, which trains nothing and is published as rejected
        // (`service_cores::convert::laser_scan_message`), counted in `invalid_beams`.
        let max_f32 = header.max_range_m as f32;
        let mut invalid = 0u64;
        let ranges = sample
            .payload()
            .iter()
            .map(|&r| {
                if r >= max_f32 {
                    header.max_range_m
                } else if r > 0.0 {
                    f64::from(r)
                } else {
                    invalid += u64::from(r.is_nan() || r < 0.0);
                    0.0
                }
            })
            .collect();
        self.invalid_beams += invalid;
        Ok(Some((header, ranges)))
    }
}

fn ack_service(
    bus: &FrameBus,
    fleet: &str,
    robot_id: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, FrameAck, ()>, TransportError>
{
    let name = proto::keys::ack_service(fleet, robot_id);
    bus.node()
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<FrameAck>()
        .subscriber_max_buffer_size(16)
        .history_size(0)
        .max_publishers(4)
        .open_or_create()
        .map_err(|e| iox(Op::Open, format!("service '{name}'"), e))
}

/// A frame consumer's acknowledgements to its simulator.
#[derive(Debug)]
pub struct AckPublisher {
    publisher: Publisher<ipc::Service, FrameAck, ()>,
}

impl AckPublisher {
    /// Opens the acknowledgement service of `robot_id`.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str) -> Result<Self, TransportError> {
        let publisher = ack_service(bus, fleet, robot_id)?
            .publisher_builder()
            .create()
            .map_err(|e| iox(Op::Declare, "ack publisher", e))?;
        Ok(Self { publisher })
    }

    /// Sends one acknowledgement.
    pub fn send(&self, ack: FrameAck) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| iox(Op::Publish, "an ack (update connections)", e))?;
        self.publisher
            .send_copy(ack)
            .map_err(|e| iox(Op::Publish, "an ack", e))?;
        Ok(())
    }
}

/// The simulator's end of the acknowledgements.
#[derive(Debug)]
pub struct AckSubscriber {
    subscriber: Subscriber<ipc::Service, FrameAck, ()>,
}

impl AckSubscriber {
    /// Opens (or creates) the acknowledgement service of `robot_id`.
    pub fn open(bus: &FrameBus, fleet: &str, robot_id: &str) -> Result<Self, TransportError> {
        let subscriber = ack_service(bus, fleet, robot_id)?
            .subscriber_builder()
            .create()
            .map_err(|e| iox(Op::Subscribe, "acks", e))?;
        Ok(Self { subscriber })
    }

    /// The next acknowledgement, if any.
    pub fn try_receive(&self) -> Result<Option<FrameAck>, TransportError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(|e| iox(Op::Receive, "an ack", e))?
            .map(|s| *s.payload()))
    }
}
