//! One omnirange run on one host (`omnirange run`): the [`supervisor`] starts the fleet's
//! services (the `fleet` crate) as child processes and watches them ([`supervisor_child`]),
//! [`summary`] gathers their reports into the run's summary, [`join`] lets processes that are
//! not ours take part, [`chaos`] kills and restarts services on a schedule, [`progress`] shows
//! the run on a terminal, [`replay`] plays a recorded run back, and [`certs`] makes the fleet's
//! certificates. Nothing here runs on a robot: a robot runs one `fleet` service under systemd.

pub mod certs;
pub mod chaos;
pub mod error;
pub mod join;
pub mod progress;
pub mod replay;
pub mod summary;
pub mod supervisor;
pub mod supervisor_child;
#[cfg(test)]
mod tls_tests;
