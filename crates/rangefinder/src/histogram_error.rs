//! Why a histogram operation failed (a file of its own: the histogram and the cell bins it
//! builds its tables with both return it).

use crate::colour::ColourLayout;

/// Why a histogram operation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HistogramError {
    /// Bins per channel must be a power of two from 2 to 256 (to 64 outside RGB).
    #[error("{0} bins per channel: need a power of two from 2 to 256 (to 64 outside RGB)")]
    BinCount(u32),
    /// The probability threshold is outside [0, 1] (or NaN).
    #[error("probability threshold {0} is outside [0, 1]")]
    Threshold(f64),
    /// Classifying needs at least one training pixel.
    #[error("the histogram has no training pixels (total count 0)")]
    Empty,
    /// Two histograms (or an update) with different bin layouts.
    #[error(
        "bin layout mismatch: {} with {} bins per channel here, {} with {} in the other histogram",
        ours.space.name(), ours.bins_per_channel, theirs.space.name(), theirs.bins_per_channel
    )]
    Layout {
        /// Our layout.
        ours: ColourLayout,
        /// The other's.
        theirs: ColourLayout,
    },
    /// A sparse entry names a bin that does not exist.
    #[error("bin index {index} out of range (the layout has {bins} bins)")]
    BinIndex {
        /// The index given.
        index: u32,
        /// Bins in the layout.
        bins: u32,
    },
    /// A sparse histogram's total disagrees with the sum of its counts.
    #[error("total {total} disagrees with the sum of the counts {sum}")]
    Total {
        /// The total given.
        total: u64,
        /// The sum of the entries.
        sum: u64,
    },
    /// Counts overflowed.
    #[error("count overflow in bin {0}")]
    Overflow(u32),
}
