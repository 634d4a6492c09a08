//! Which histogram bin each cell of a classifier's lookup table falls in, made once per layout
//! and colour transfer (issue 30: a ranger rebuilt its whole table from colours for every
//! histogram increment, ~3 ms of colour conversions each time; with the bins known, a rebuild
//! is one gather over the table).

use crate::classifier::FreeSpaceClassifier;
use crate::colour::{ChannelTransfer, ColourLayout, ColourSpace};
use crate::histogram_error::HistogramError;

/// Bits per channel of the RGB lookup table a classifier of a non-RGB space (or through a
/// colour transfer) is built on: 64 levels per channel, 2¹⁸ cells.
pub const LUT_BITS: u32 = 6;

/// The bin of every lookup-table cell for one layout and transfer.
#[derive(Debug, Clone, PartialEq)]
pub struct CellBins {
    layout: ColourLayout,
    transfer: Option<Box<ChannelTransfer>>,
    /// Per table cell, its bin; empty when the table is the bins themselves (RGB, no transfer).
    bins: Vec<u32>,
}

impl CellBins {
    /// The cells of `layout` seen through `transfer` (this camera's colour → the colour the
    /// histogram's camera records): each cell is judged by the bin its centre's transferred
    /// colour falls in.
    pub fn new(layout: ColourLayout, transfer: Option<&ChannelTransfer>) -> Self {
        if layout.space == ColourSpace::Rgb && transfer.is_none() {
            return Self {
                layout,
                transfer: None,
                bins: Vec::new(),
            };
        }
        let (bits, shift) = (LUT_BITS, 8 - LUT_BITS);
        let levels = 1u32 << bits;
        let centre = |c: usize, q: u32| {
            let v = ((q << shift) + (1 << (shift - 1))) as u8;
            transfer.map_or(v, |t| t[c][usize::from(v)])
        };
        let mut bins = Vec::with_capacity(1 << (3 * bits));
        for r in 0..levels {
            for g in 0..levels {
                for b in 0..levels {
                    bins.push(layout.bin([centre(0, r), centre(1, g), centre(2, b)]) as u32);
                }
            }
        }
        Self {
            layout,
            transfer: transfer.map(|t| Box::new(*t)),
            bins,
        }
    }

    /// Whether these are the cells of `layout` through `transfer`.
    pub fn fits(&self, layout: ColourLayout, transfer: Option<&ChannelTransfer>) -> bool {
        self.layout == layout && self.transfer.as_deref() == transfer
    }

    /// The layout.
    pub fn layout(&self) -> ColourLayout {
        self.layout
    }

    /// The classifier of a per-bin decision (`free_bin[b]`: bin `b` is free); an error if
    /// `free_bin` is not one decision per bin of the layout.
    pub fn classifier(&self, free_bin: &[bool]) -> Result<FreeSpaceClassifier, HistogramError> {
        if free_bin.len() != self.layout.bins() {
            return Err(HistogramError::BinIndex {
                index: free_bin.len() as u32,
                bins: self.layout.bins() as u32,
            });
        }
        Ok(self.table(free_bin))
    }

    /// [`CellBins::classifier`] of a decision known to have one entry per bin.
    pub(crate) fn table(&self, free_bin: &[bool]) -> FreeSpaceClassifier {
        if self.bins.is_empty() {
            let bits = self.layout.bins_per_channel.trailing_zeros();
            return FreeSpaceClassifier::new(bits, free_bin.iter().copied());
        }
        FreeSpaceClassifier::new(LUT_BITS, self.bins.iter().map(|&b| free_bin[b as usize]))
    }
}
