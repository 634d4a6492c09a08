//! The paper's experiments run on the simulator: the rangefinder accuracy test (§4.2) with the
//! paper's tables and figures. Pure: returns reports and in-memory images; the CLI writes files.

pub mod accuracy;
pub mod auto_select;
mod experiment_error;
pub mod figures;
pub mod fleet_run;
pub mod ghosts;
pub mod map_building;
pub mod plot;
#[cfg(test)]
mod plot_tests;
pub mod report;
pub mod sightings;
pub mod stats;

pub use accuracy::{AccuracyError, AccuracyReport, run_accuracy};

#[cfg(test)]
mod selection_tests;
#[cfg(test)]
mod tests;
