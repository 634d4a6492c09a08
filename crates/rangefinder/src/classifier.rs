//! The table a trained histogram becomes: one bit per colour cell saying *free*, so
//! classifying a pixel is one lookup (and, for YUYV frames, the same decisions per (Y, U, V):
//! [`YuvTable`]).

use crate::rgb_decisions::RgbDecisions;
use crate::yuv_table::YuvTable;
use std::sync::{Arc, OnceLock};

/// A precomputed eq. 5 decision per bin: one table lookup per pixel.
#[derive(Debug, Clone)]
pub struct FreeSpaceClassifier {
    /// One bit per table cell.
    rgb: RgbDecisions,
    /// The same decisions over (Y, U, V), for YUYV frames: made when one first needs it and
    /// shared by clones.
    yuv: OnceLock<Arc<YuvTable>>,
}

/// Equal when they decide every colour alike (whether the YUV table is made yet does not count).
impl PartialEq for FreeSpaceClassifier {
    fn eq(&self, other: &Self) -> bool {
        self.rgb == other.rgb
    }
}

impl FreeSpaceClassifier {
    /// The decisions over (Y, U, V) for YUYV frames, exactly those on the RGB BT.601 gives
    /// ([`YuvTable`]). Made empty on the first call; later calls, and the clones of this
    /// classifier, share it and the rows it has made.
    pub fn yuv_table(&self) -> &YuvTable {
        self.yuv.get_or_init(|| Arc::new(YuvTable::of(self.rgb.clone())))
    }

    /// A copy with no YUV table made yet.
    #[cfg(test)]
    pub(crate) fn without_yuv_table(&self) -> Self {
        Self {
            rgb: self.rgb.clone(),
            yuv: OnceLock::new(),
        }
    }

    /// True if the colour is classified as free space.
    #[inline(always)]
    pub fn is_free(&self, r: u8, g: u8, b: u8) -> bool {
        self.rgb.is_free(r, g, b)
    }

    /// Number of table cells classified free.
    pub fn free_bins(&self) -> usize {
        self.rgb.free_cells()
    }

    /// A classifier that calls every colour free.
    pub fn all_free() -> Self {
        Self::new(1, std::iter::repeat_n(true, 8))
    }

    pub(crate) fn new(bits: u32, cells: impl Iterator<Item = bool>) -> Self {
        Self {
            rgb: RgbDecisions::new(bits, cells),
            yuv: OnceLock::new(),
        }
    }
}
