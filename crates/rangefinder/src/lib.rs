//! The colour-based omnicam rangefinder of Nguyen & Visser: a colour histogram trained from the
//! laser's free space (§3.1), a polar scanner with false-positive and false-negative filters
//! (§3.2.1), the distance model (§3.2.2, eq. 6, or a calibrated lookup table) and outlier
//! rejection (§3.2.3). Pure: frames are `&[u8]` RGB8 buffers, no I/O, no middleware.

pub mod calibration;
pub mod calibration_bins;
pub mod cell_bins;
pub mod classifier;
pub mod colour;
pub mod consistency;
pub mod filters;
pub mod footprint;
pub mod histogram;
mod histogram_error;
pub mod map_teaching;
pub mod model;
pub mod response_estimate;
mod rgb_decisions;
pub mod scan;
pub mod scanner;
pub mod selection;
pub mod self_supervision;
pub mod training;
pub mod yuv_table;

pub use calibration::{
    CalibrationError, CalibrationSample, EquiangularFit, LookupTable, RangeModel, fit_alpha, intrinsic_range_model,
    intrinsic_tail, pair_calibration_samples, scanline_of,
};
pub use calibration_bins::{BinSettings, CalibrationBins, RefitReason};
pub use cell_bins::CellBins;
pub use colour::{ColourLayout, ColourSpace};
pub use filters::{first_hit, first_hit_probed};
pub use histogram::{ChannelTransfer, ColourHistogram, FreeSpaceClassifier, HistogramError, SparseHistogram};
pub use model::{ColourModel, FreeSpaceRule, TWO_CLASS_MIN_FREE_SHARE, channel_transfer, decay_per_frame};
pub use scan::{BeamFlag, RangeScan, reject_outliers};
pub use scanner::{PolarScanner, ScanError, ScannerParams};
pub use training::{LaserScanView, TrainingError, TrainingPixels};
pub use yuv_table::YuvTable;

#[cfg(test)]
mod tests;
