//! The free-space decision per RGB table cell, one bit each: what a
//! [`crate::FreeSpaceClassifier`] looks up per pixel and what its
//! [`crate::YuvTable`] derives its rows from (a file of its own so that neither of the two
//! needs the other's type).

/// One bit per cell of a 2^(3·bits) RGB table (a 2^18-cell table is 32 KiB: it stays in the
/// L1 cache).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct RgbDecisions {
    bits: u32,
    shift: u32,
    free: Vec<u64>,
}

impl RgbDecisions {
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
        }
    }

    /// True if the colour's cell is free space.
    #[inline(always)]
    pub(crate) fn is_free(&self, r: u8, g: u8, b: u8) -> bool {
        let index = ((u32::from(r) >> self.shift) << (2 * self.bits))
            | ((u32::from(g) >> self.shift) << self.bits)
            | (u32::from(b) >> self.shift);
        (self.free[(index >> 6) as usize] >> (index & 63)) & 1 == 1
    }

    /// Cells decided free.
    pub(crate) fn free_cells(&self) -> usize {
        self.free.iter().map(|w| w.count_ones() as usize).sum()
    }
}
