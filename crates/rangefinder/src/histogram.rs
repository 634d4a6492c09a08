//! The colour histogram of §3.1.2: counts per RGB bin, `P(rgb) = c[bin] / T` (eq. 4), free if
//! `P >= theta` (eq. 5).

use serde::{Deserialize, Serialize};

/// Why a histogram operation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HistogramError {
    /// Bins per channel must be a power of two from 2 to 256.
    #[error("{0} bins per channel: need a power of two from 2 to 256")]
    BinCount(u32),
    /// The probability threshold is outside [0, 1] (or NaN).
    #[error("probability threshold {0} is outside [0, 1]")]
    Threshold(f64),
    /// Classifying needs at least one training pixel.
    #[error("the histogram has no training pixels (total count 0)")]
    Empty,
    /// Two histograms (or an update) with different bin layouts.
    #[error("bin layout mismatch: {ours} bins per channel here, {theirs} in the other histogram")]
    Layout {
        /// Our bins per channel.
        ours: u32,
        /// The other's.
        theirs: u32,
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

/// A colour histogram over RGB8 with `bins_per_channel`^3 bins.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourHistogram {
    bins_per_channel: u32,
    shift: u32,
    counts: Vec<u64>,
    total: u64,
    version: u64,
}

/// The compact form of a histogram: only non-empty bins. This is what travels over the network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SparseHistogram {
    /// Bins per channel.
    pub bins_per_channel: u32,
    /// (bin index, count) for every non-empty bin, bin index ascending.
    pub entries: Vec<(u32, u64)>,
    /// Sum of all counts.
    pub total: u64,
    /// Version of the histogram this was taken from.
    pub version: u64,
}

impl ColourHistogram {
    /// An empty histogram.
    pub fn new(bins_per_channel: u32) -> Result<Self, HistogramError> {
        if !bins_per_channel.is_power_of_two() || !(2..=256).contains(&bins_per_channel) {
            return Err(HistogramError::BinCount(bins_per_channel));
        }
        let bins = (bins_per_channel as usize).pow(3);
        Ok(Self {
            bins_per_channel,
            shift: 8 - bins_per_channel.trailing_zeros(),
            counts: vec![0; bins],
            total: 0,
            version: 0,
        })
    }

    /// Bins per channel.
    pub fn bins_per_channel(&self) -> u32 {
        self.bins_per_channel
    }

    /// Total count T_c.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Version: grows by one with every update.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Bin index of a colour.
    #[inline]
    pub fn bin(&self, rgb: [u8; 3]) -> usize {
        let k = self.bins_per_channel.trailing_zeros();
        let [r, g, b] = rgb.map(|c| u32::from(c) >> self.shift);
        ((r << (2 * k)) | (g << k) | b) as usize
    }

    /// Adds training pixels (RGB8 triples) and bumps the version.
    pub fn add_pixels(&mut self, pixels: impl IntoIterator<Item = [u8; 3]>) {
        for rgb in pixels {
            let bin = self.bin(rgb);
            self.counts[bin] += 1;
            self.total += 1;
        }
        self.version += 1;
    }

    /// P_HIST(rgb) = c[rgb] / T_c (eq. 4).
    pub fn probability(&self, rgb: [u8; 3]) -> Result<f64, HistogramError> {
        if self.total == 0 {
            return Err(HistogramError::Empty);
        }
        Ok(self.counts[self.bin(rgb)] as f64 / self.total as f64)
    }

    /// Adds another histogram's counts (same layout) and bumps the version.
    pub fn merge(&mut self, other: &ColourHistogram) -> Result<(), HistogramError> {
        if other.bins_per_channel != self.bins_per_channel {
            return Err(HistogramError::Layout {
                ours: self.bins_per_channel,
                theirs: other.bins_per_channel,
            });
        }
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            *mine += theirs;
        }
        self.total += other.total;
        self.version += 1;
        Ok(())
    }

    /// Adds a sparse update (counts to add) after checking it completely: nothing changes if
    /// any part of it is invalid.
    pub fn apply_update(&mut self, update: &SparseHistogram) -> Result<(), HistogramError> {
        self.check_sparse(update)?;
        for &(index, count) in &update.entries {
            let slot = &mut self.counts[index as usize];
            *slot = slot.checked_add(count).ok_or(HistogramError::Overflow(index))?;
        }
        self.total += update.total;
        // Follow the sender's numbering so that every holder of a histogram names it alike.
        self.version = (self.version + 1).max(update.version);
        Ok(())
    }

    fn check_sparse(&self, s: &SparseHistogram) -> Result<(), HistogramError> {
        if s.bins_per_channel != self.bins_per_channel {
            return Err(HistogramError::Layout {
                ours: self.bins_per_channel,
                theirs: s.bins_per_channel,
            });
        }
        let bins = self.counts.len() as u32;
        let mut sum = 0u64;
        for &(index, count) in &s.entries {
            if index >= bins {
                return Err(HistogramError::BinIndex { index, bins });
            }
            sum = sum.checked_add(count).ok_or(HistogramError::Overflow(index))?;
        }
        if sum != s.total {
            return Err(HistogramError::Total { total: s.total, sum });
        }
        Ok(())
    }

    /// The whole histogram in sparse form.
    pub fn to_sparse(&self) -> SparseHistogram {
        SparseHistogram {
            bins_per_channel: self.bins_per_channel,
            entries: self
                .counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, &c)| (i as u32, c))
                .collect(),
            total: self.total,
            version: self.version,
        }
    }

    /// A histogram from its sparse form (validated).
    pub fn from_sparse(s: &SparseHistogram) -> Result<Self, HistogramError> {
        let mut h = Self::new(s.bins_per_channel)?;
        h.check_sparse(s)?;
        for &(index, count) in &s.entries {
            h.counts[index as usize] = count;
        }
        h.total = s.total;
        h.version = s.version;
        Ok(h)
    }

    /// The difference `self - older` as a sparse update (for incremental publishing). `older`
    /// must be an earlier state of this histogram (every count no larger).
    pub fn update_since(&self, older: &ColourHistogram) -> Result<SparseHistogram, HistogramError> {
        if older.bins_per_channel != self.bins_per_channel {
            return Err(HistogramError::Layout {
                ours: self.bins_per_channel,
                theirs: older.bins_per_channel,
            });
        }
        let mut entries = Vec::new();
        for (i, (now, then)) in self.counts.iter().zip(&older.counts).enumerate() {
            let delta = now.checked_sub(*then).ok_or(HistogramError::Overflow(i as u32))?;
            if delta > 0 {
                entries.push((i as u32, delta));
            }
        }
        Ok(SparseHistogram {
            bins_per_channel: self.bins_per_channel,
            total: entries.iter().map(|e| e.1).sum(),
            entries,
            version: self.version,
        })
    }

    /// The eq. 5 classifier for a threshold.
    pub fn classifier(&self, theta: f64) -> Result<FreeSpaceClassifier, HistogramError> {
        if theta.is_nan() || !(0.0..=1.0).contains(&theta) {
            return Err(HistogramError::Threshold(theta));
        }
        if self.total == 0 {
            return Err(HistogramError::Empty);
        }
        let min_count = theta * self.total as f64;
        Ok(FreeSpaceClassifier {
            bits: self.bins_per_channel.trailing_zeros(),
            shift: self.shift,
            free: self.counts.iter().map(|&c| c as f64 >= min_count && c > 0).collect(),
        })
    }
}

/// A precomputed eq. 5 decision per bin: one table lookup per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeSpaceClassifier {
    bits: u32,
    shift: u32,
    free: Vec<bool>,
}

impl FreeSpaceClassifier {
    /// True if the colour is classified as free space.
    #[inline(always)]
    pub fn is_free(&self, r: u8, g: u8, b: u8) -> bool {
        let index = ((u32::from(r) >> self.shift) << (2 * self.bits))
            | ((u32::from(g) >> self.shift) << self.bits)
            | (u32::from(b) >> self.shift);
        self.free[index as usize]
    }

    /// Number of bins classified free.
    pub fn free_bins(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probability_and_threshold_follow_eq_4_and_5() {
        let mut h = ColourHistogram::new(8).expect("layout");
        h.add_pixels(std::iter::repeat_n([100, 100, 100], 90).chain(std::iter::repeat_n([10, 200, 30], 10)));
        assert!((h.probability([100, 101, 99]).expect("p") - 0.9).abs() < 1e-12);
        assert!((h.probability([10, 200, 30]).expect("p") - 0.1).abs() < 1e-12);
        let c = h.classifier(0.1).expect("classifier");
        assert!(c.is_free(100, 100, 100) && c.is_free(10, 200, 30) && !c.is_free(255, 0, 0));
        let c = h.classifier(0.11).expect("classifier");
        assert!(!c.is_free(10, 200, 30));
        assert_eq!(c.free_bins(), 1);
    }

    #[test]
    fn errors_are_typed() {
        assert_eq!(ColourHistogram::new(12), Err(HistogramError::BinCount(12)));
        let mut h = ColourHistogram::new(4).expect("layout");
        assert_eq!(h.classifier(0.1), Err(HistogramError::Empty));
        assert_eq!(h.probability([0, 0, 0]), Err(HistogramError::Empty));
        h.add_pixels([[1, 2, 3]]);
        assert_eq!(h.classifier(1.5), Err(HistogramError::Threshold(1.5)));
        assert!(matches!(h.classifier(f64::NAN), Err(HistogramError::Threshold(_))));
        let other = ColourHistogram::new(8).expect("layout");
        assert_eq!(h.merge(&other), Err(HistogramError::Layout { ours: 4, theirs: 8 }));
        let bad = SparseHistogram {
            bins_per_channel: 4,
            entries: vec![(64, 1)],
            total: 1,
            version: 1,
        };
        assert_eq!(
            h.apply_update(&bad),
            Err(HistogramError::BinIndex { index: 64, bins: 64 })
        );
        let bad = SparseHistogram {
            bins_per_channel: 4,
            entries: vec![(3, 1), (5, 2)],
            total: 4,
            version: 1,
        };
        assert_eq!(h.apply_update(&bad), Err(HistogramError::Total { total: 4, sum: 3 }));
        assert_eq!(h.total(), 1, "a rejected update changes nothing");
    }

    #[test]
    fn sparse_round_trip_merge_and_incremental_updates() {
        let mut a = ColourHistogram::new(16).expect("layout");
        a.add_pixels([[0, 0, 0], [255, 255, 255], [255, 255, 255]]);
        let snapshot = a.clone();
        a.add_pixels([[128, 64, 32]; 5]);
        assert!(a.version() > snapshot.version());
        let update = a.update_since(&snapshot).expect("update");
        assert_eq!(update.total, 5);
        assert_eq!(update.entries.len(), 1);
        let mut b = ColourHistogram::from_sparse(&snapshot.to_sparse()).expect("sparse");
        b.apply_update(&update).expect("apply");
        assert_eq!(b.to_sparse().entries, a.to_sparse().entries);
        assert_eq!(b.total(), a.total());
        let mut merged = a.clone();
        merged.merge(&b).expect("merge");
        assert_eq!(merged.total(), 2 * a.total());
        assert_eq!(
            ColourHistogram::from_sparse(&a.to_sparse())
                .expect("round trip")
                .to_sparse(),
            a.to_sparse()
        );
    }
}
