//! The table a trained histogram becomes: one bit per colour cell saying *free*, so
//! classifying a pixel is one lookup (and, for YUYV frames, the same decisions per (Y, U, V):
//! [`YuvTable`]).

use crate::yuv_table::YuvTable;
use std::sync::{Arc, OnceLock};

/// A precomputed eq. 5 decision per bin: one table lookup per pixel.
#[derive(Debug, Clone)]
pub struct FreeSpaceClassifier {
    bits: u32,
    shift: u32,
    /// One bit per table cell (a 2^18-cell table is 32 KiB: it stays in the L1 cache).
    free: Vec<u64>,
    /// The same decisions over (Y, U, V), for YUYV frames: made when one first needs it and
    /// shared by clones.
    yuv: OnceLock<Arc<YuvTable>>,
}

/// Equal when they decide every colour alike (whether the YUV table is made yet does not count).
impl PartialEq for FreeSpaceClassifier {
    fn eq(&self, other: &Self) -> bool {
        (self.bits, self.shift, &self.free) == (other.bits, other.shift, &other.free)
    }
}

impl FreeSpaceClassifier {
    /// The decisions over (Y, U, V) for YUYV frames, exactly those on the RGB BT.601 gives
    /// ([`YuvTable`]). Made empty on the first call; later calls, and the clones of this
    /// classifier, share it and the rows it has made.
    pub fn yuv_table(&self) -> &YuvTable {
        self.yuv.get_or_init(|| Arc::new(YuvTable::of(self)))
    }

    /// A copy with no YUV table (a [`YuvTable`]'s own copy of the RGB decisions).
    pub(crate) fn without_yuv_table(&self) -> Self {
        Self {
            bits: self.bits,
            shift: self.shift,
            free: self.free.clone(),
            yuv: OnceLock::new(),
        }
    }

    /// True if the colour is classified as free space.
    #[inline(always)]
    pub fn is_free(&self, r: u8, g: u8, b: u8) -> bool {
        let index = ((u32::from(r) >> self.shift) << (2 * self.bits))
            | ((u32::from(g) >> self.shift) << self.bits)
            | (u32::from(b) >> self.shift);
        (self.free[(index >> 6) as usize] >> (index & 63)) & 1 == 1
    }

    /// Number of table cells classified free.
    pub fn free_bins(&self) -> usize {
        self.free.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// A classifier that calls every colour free.
    pub fn all_free() -> Self {
        Self::new(1, std::iter::repeat_n(true, 8))
    }

    pub(crate) fn new(bits: u32, cells: impl Iterator<Item = bool>) -> Self {
        let mut free = vec![0u64; (1usize << (3 * bits)).div_ceil(64)];
        for (i, f) in cells.enumerate() {
            if f {
                free[i >> 6] |= 1 << (i & 63);
            }
        }
        Self {
            bits,
            shift: 8 - bits,
            free,
            yuv: OnceLock::new(),
        }
    }
}
