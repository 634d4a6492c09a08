//! Map building (§4.3): a growing log-odds occupancy grid with a "cleared" layer, scan insertion,
//! a weighted scan matcher seeded by INS/odometry, map metrics against a ground-truth raster, and
//! ROS map_server export. Pure: no I/O (PGM/YAML are produced and parsed as bytes/text).

pub mod export;
pub mod grid;
pub mod matcher;
pub mod metrics;
pub mod pose;
pub mod raster;

pub use export::{ExportError, MapFiles, from_pgm_yaml, to_pgm_yaml};
pub use grid::{Beam, BeamKind, CellState, GridConfig, OccupancyGrid};
pub use matcher::{MatchOutcome, MatcherConfig, ScanMatcher};
pub use metrics::{MapMetrics, TrajectoryMetrics, map_metrics, trajectory_metrics};
pub use pose::Pose;
