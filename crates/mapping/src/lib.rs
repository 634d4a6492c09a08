//! Map building (§4.3): a growing log-odds occupancy grid with a "cleared" layer, scan insertion,
//! a weighted scan matcher seeded by INS/odometry, map metrics against a ground-truth raster, and
//! ROS map_server export. Pure: no I/O (PGM/YAML are produced and parsed as bytes/text).

pub mod export;
pub mod ghosts;
pub mod graph_localise;
pub mod grid;
pub mod localise;
pub mod matcher;
pub mod metrics;
mod moments;
pub mod pose_filter;
pub mod pose_graph;
pub mod raster;
pub mod scan;
pub mod shared_reference;
pub mod structure;
pub mod trajectory;

pub use export::{ExportError, MapFiles, ReadMap, from_pgm_yaml, map_file_set, to_pgm_yaml};
pub use graph_localise::{
    ClosureCounts, ClosureJob, ClosureResult, GraphConfig, GraphLocaliser, LastScan, OwnScans, REFERENCE_SCAN_RATE_HZ,
};
pub use grid::{Beam, BeamKind, CellMap, CellState, GridConfig, GridParts, GridPartsError, OccupancyGrid};
pub use localise::{MatchCounts, ResumePoint, ScanLocaliser};
pub use matcher::{MatchOutcome, MatcherConfig, ScanMatcher};
pub use metrics::{MapMetrics, TrajectoryMetrics, map_metrics, trajectory_metrics};
pub use pose_filter::{OdometryNoise, PoseFilter};
pub use scan::{LASER_SIGMA_M, RangeSensor, ScanData, omnicam_sigma_m};
pub use shared_reference::{BuiltReference, ReferenceSnapshot, SharedReference};
pub use trajectory::{TrajectoryError, TrajectoryRow, parse_trajectory_csv, trajectory_csv, trajectory_csv_rows};
