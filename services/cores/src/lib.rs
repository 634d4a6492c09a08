//! The services' logic, free of middleware (no zenoh, iceoryx2 or tokio, not even in tests) so
//! that it runs on frames in shared memory, in a test or in a replay alike. Each core takes
//! `proto` messages and plain buffers in and gives `proto` messages out; the services in
//! `fleet` only move them between the middleware and these cores.
//!
//! | core | in | out |
//! |---|---|---|
//! | [`RangerCore`] | histogram updates, calibrations, camera frames | `RangeScan` per frame |
//! | [`TrainerCore`] | camera frames with laser sweeps | histogram updates, calibrations |
//! | [`AggregatorState`] | every robot's `RangeScan`s | localised poses, merged and per-robot maps, map tiles |
//! | [`MergePipeline`] | the same, robots matched on merging threads in parallel | the same |

pub mod admission;
pub mod aggregator;
pub mod background;
pub mod change_objects;
pub mod convert;
pub mod durations;
pub mod fuzz;
pub mod learning_clock;
pub mod localise_step;
pub mod map_changes;
pub mod merge_pipeline;
pub mod plausibility;
pub mod pose_correction;
pub mod process_stats;
pub mod ranger;
pub mod redraw;
pub mod trainer;
mod trainer_selection;
pub mod version_gate;

pub use aggregator::{AggregatorState, Localise, Localised, MergeError, TILE_CELLS, Track};
pub use merge_pipeline::{MergePipeline, Outcome};
pub use plausibility::{Implausible, Plausibility};
pub use process_stats::{process_rss_bytes, return_freed_memory};
pub use rangefinder::intrinsic_range_model;
pub use ranger::{ExpectedModels, RangerCore, RangerError, Waiting};
pub use trainer::{TrainerCore, TrainerError, TrainerOutput, TrainerSettings, TrainerState};

#[cfg(test)]
mod aggregator_movers_tests;
#[cfg(test)]
mod aggregator_tests;
#[cfg(test)]
mod calibration_tests;
#[cfg(test)]
mod map_teaching_tests;
#[cfg(test)]
mod merge_pipeline_tests;
#[cfg(test)]
mod snapshot_tests;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod trainer_tests;
