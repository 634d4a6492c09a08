//! Opening a shared-memory service that a foreign process may have created first.
//!
//! omnirange's settings for a sensor service (`subscriber_max_buffer_size`, `max_publishers`,
//! `history_size`) are what it *creates* the service with. When the service already exists it
//! is opened with no requirement on them (iceoryx2 checks only the settings a builder names),
//! so a camera driver that created it with a larger or smaller buffer, more publishers or a
//! history is accepted; the subscriber then asks for at most the buffer the service has.

use crate::Operation as Op;
use crate::TransportError;
use std::fmt::Debug;

/// Opens the service if it exists, creates it otherwise; retries when another process created
/// it between the two (at most 3 rounds).
pub(crate) fn open_or_create<F, O, C>(
    name: &str,
    open: impl Fn() -> Result<F, O>,
    create: impl Fn() -> Result<F, C>,
    does_not_exist: impl Fn(&O) -> bool,
    already_exists: impl Fn(&C) -> bool,
) -> Result<F, TransportError>
where
    O: std::error::Error + Send + Sync + 'static + Debug,
    C: std::error::Error + Send + Sync + 'static + Debug,
{
    let mut last_race = None;
    for _ in 0..3 {
        match open() {
            Ok(service) => return Ok(service),
            Err(e) if does_not_exist(&e) => {}
            Err(e) => return Err(crate::iox(Op::Open, format!("service '{name}' (it exists)"), e)),
        }
        match create() {
            Ok(service) => return Ok(service),
            Err(e) if already_exists(&e) => last_race = Some(e),
            Err(e) => return Err(crate::iox(Op::Open, format!("service '{name}' (creating it)"), e)),
        }
    }
    Err(crate::iox(
        Op::Open,
        format!("service '{name}' (created and removed by others while opening)"),
        last_race.map_or_else(
            || std::io::Error::other("race"),
            |e| std::io::Error::other(format!("{e:?}")),
        ),
    ))
}
