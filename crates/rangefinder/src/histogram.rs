//! The colour histogram of §3.1.2: counts per colour bin (RGB, the paper's, or another colour
//! space, see [`crate::colour`]), `P(rgb) = c[bin] / T` (eq. 4), free if `P >= theta` (eq. 5).

use crate::cell_bins::CellBins;
pub use crate::classifier::FreeSpaceClassifier;
pub use crate::colour::ChannelTransfer;
use crate::colour::{ColourLayout, ColourSpace};
pub use crate::histogram_error::HistogramError;
use serde::{Deserialize, Serialize};

/// The largest `bins_per_channel` of a non-RGB space (its bins grow as b³ · 2 at most).
pub const MAX_FEATURE_BINS: u32 = 64;

/// A colour histogram over RGB8 pixels, binned by a [`ColourLayout`].
#[derive(Debug, Clone, PartialEq)]
pub struct ColourHistogram {
    layout: ColourLayout,
    counts: Vec<u64>,
    total: u64,
    version: u64,
}

/// The compact form of a histogram: only non-empty bins. This is what travels over the network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SparseHistogram {
    /// The colour space of the bins.
    pub colour_space: ColourSpace,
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
    /// An empty RGB histogram (the paper's) with `bins_per_channel` bins per channel.
    pub fn new(bins_per_channel: u32) -> Result<Self, HistogramError> {
        Self::with_layout(ColourLayout::rgb(bins_per_channel))
    }

    /// An empty histogram with a layout.
    pub fn with_layout(layout: ColourLayout) -> Result<Self, HistogramError> {
        let b = layout.bins_per_channel;
        let max = if layout.space == ColourSpace::Rgb {
            256
        } else {
            MAX_FEATURE_BINS
        };
        if !b.is_power_of_two() || !(2..=max).contains(&b) {
            return Err(HistogramError::BinCount(b));
        }
        Ok(Self {
            layout,
            counts: vec![0; layout.bins()],
            total: 0,
            version: 0,
        })
    }

    /// Bins per channel.
    pub fn bins_per_channel(&self) -> u32 {
        self.layout.bins_per_channel
    }

    /// The bin layout.
    pub fn layout(&self) -> ColourLayout {
        self.layout
    }

    /// Total count T_c.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The count of each bin.
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }

    /// Version: grows by one with every update.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Bin index of a colour.
    #[inline]
    pub fn bin(&self, rgb: [u8; 3]) -> usize {
        self.layout.bin(rgb)
    }

    fn same_layout(&self, theirs: ColourLayout) -> Result<(), HistogramError> {
        if theirs == self.layout {
            Ok(())
        } else {
            Err(HistogramError::Layout {
                ours: self.layout,
                theirs,
            })
        }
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

    /// Numbers this histogram after `version` if it is not already (a new model that replaces
    /// one holders have, e.g. the trainer's full selection after its provisional one).
    pub fn renumber_after(&mut self, version: u64) {
        self.version = self.version.max(version + 1);
    }

    /// The mean log-likelihood of `colours` under this histogram, Laplace-smoothed over its
    /// bins: `mean ln((c[bin] + 1) / (T + B))` (how alike a set of colours is to what it
    /// learned; `None` for no colours).
    pub fn mean_log_likelihood(&self, colours: impl IntoIterator<Item = [u8; 3]>) -> Option<f64> {
        let norm = (self.total as f64 + self.counts.len() as f64).ln();
        let (mut sum, mut n) = (0.0, 0usize);
        for rgb in colours {
            sum += ((self.counts[self.bin(rgb)] + 1) as f64).ln();
            n += 1;
        }
        (n > 0).then(|| sum / n as f64 - norm)
    }

    /// Takes the sender's version as its own (an increment applied: see
    /// [`crate::ColourModel::apply_increment`]).
    pub(crate) fn set_version(&mut self, version: u64) {
        self.version = version;
    }

    /// P_HIST(rgb) = c\[rgb\] / T_c (eq. 4).
    pub fn probability(&self, rgb: [u8; 3]) -> Result<f64, HistogramError> {
        if self.total == 0 {
            return Err(HistogramError::Empty);
        }
        Ok(self.counts[self.bin(rgb)] as f64 / self.total as f64)
    }

    /// Multiplies every count by `factor` (0..=1, rounded to the nearest count) and bumps the
    /// version: forgetting, e.g. `0.5^(1/h)` per frame for a half-life of `h` frames.
    pub fn scale(&mut self, factor: f64) {
        let factor = factor.clamp(0.0, 1.0);
        let mut total = 0;
        for c in &mut self.counts {
            *c = (*c as f64 * factor).round() as u64;
            total += *c;
        }
        self.total = total;
        self.version += 1;
    }

    /// Adds another histogram's counts (same layout) and bumps the version.
    pub fn merge(&mut self, other: &ColourHistogram) -> Result<(), HistogramError> {
        self.same_layout(other.layout)?;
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
        self.check_update(update)?;
        for &(index, count) in &update.entries {
            self.counts[index as usize] += count;
        }
        self.total += update.total;
        // Follow the sender's numbering so that every holder of a histogram names it alike.
        self.version = (self.version + 1).max(update.version);
        Ok(())
    }

    /// Whether [`ColourHistogram::apply_update`] would take `update`: its layout, bins and
    /// total, and no count overflowing when added (nor after any scaling down first).
    pub fn check_update(&self, update: &SparseHistogram) -> Result<(), HistogramError> {
        self.check_sparse(update)?;
        for &(index, count) in &update.entries {
            self.counts[index as usize]
                .checked_add(count)
                .ok_or(HistogramError::Overflow(index))?;
        }
        self.total
            .checked_add(update.total)
            .map(|_| ())
            .ok_or(HistogramError::Overflow(u32::MAX))
    }

    fn check_sparse(&self, s: &SparseHistogram) -> Result<(), HistogramError> {
        self.same_layout(s.layout())?;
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
            colour_space: self.layout.space,
            bins_per_channel: self.layout.bins_per_channel,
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
        let mut h = Self::with_layout(s.layout())?;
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
        self.same_layout(older.layout)?;
        let mut entries = Vec::new();
        for (i, (now, then)) in self.counts.iter().zip(&older.counts).enumerate() {
            let delta = now.checked_sub(*then).ok_or(HistogramError::Overflow(i as u32))?;
            if delta > 0 {
                entries.push((i as u32, delta));
            }
        }
        Ok(SparseHistogram {
            colour_space: self.layout.space,
            bins_per_channel: self.layout.bins_per_channel,
            total: entries.iter().map(|e| e.1).sum(),
            entries,
            version: self.version,
        })
    }

    /// The eq. 5 classifier for a threshold.
    pub fn classifier(&self, theta: f64) -> Result<FreeSpaceClassifier, HistogramError> {
        Ok(self.table_of(self.one_class_bins(theta)?, None))
    }

    /// The eq. 5 decision per bin.
    pub fn one_class_bins(&self, theta: f64) -> Result<Vec<bool>, HistogramError> {
        if theta.is_nan() || !(0.0..=1.0).contains(&theta) {
            return Err(HistogramError::Threshold(theta));
        }
        if self.total == 0 {
            return Err(HistogramError::Empty);
        }
        let min_count = theta * self.total as f64;
        Ok(self.counts.iter().map(|&c| c as f64 >= min_count && c > 0).collect())
    }

    /// The two-class (Bayes) classifier: a colour is free where its likelihood under the free
    /// floor, `(c_free + 1) / (T_free + B)`, is at least `ratio` times its likelihood under the
    /// obstacles, `(c_obst + 1) / (T_obst + B)` (Laplace-smoothed over the B bins; `ratio` is the
    /// prior odds of an obstacle), and the floor has seen it at least `min_free_share` of the
    /// time (so that a colour seen once on the floor and never on an obstacle is not free).
    pub fn two_class_classifier(
        &self,
        obstacles: &ColourHistogram,
        ratio: f64,
        min_free_share: f64,
    ) -> Result<FreeSpaceClassifier, HistogramError> {
        Ok(self.table_of(self.two_class_bins(obstacles, ratio, min_free_share)?, None))
    }

    /// The two-class decision per bin (see [`ColourHistogram::two_class_classifier`]).
    pub fn two_class_bins(
        &self,
        obstacles: &ColourHistogram,
        ratio: f64,
        min_free_share: f64,
    ) -> Result<Vec<bool>, HistogramError> {
        self.same_layout(obstacles.layout)?;
        if !(ratio.is_finite() && ratio > 0.0) {
            return Err(HistogramError::Threshold(ratio));
        }
        if min_free_share.is_nan() || !(0.0..=1.0).contains(&min_free_share) {
            return Err(HistogramError::Threshold(min_free_share));
        }
        if self.total == 0 {
            return Err(HistogramError::Empty);
        }
        let bins = self.counts.len() as f64;
        let free_norm = self.total as f64 + bins;
        let obstacle_norm = obstacles.total as f64 + bins;
        let min_count = min_free_share * self.total as f64;
        Ok((self.counts.iter().zip(&obstacles.counts))
            .map(|(&f, &o)| {
                f > 0
                    && f as f64 >= min_count
                    && (f as f64 + 1.0) / free_norm >= ratio * (o as f64 + 1.0) / obstacle_norm
            })
            .collect())
    }

    /// The pixel lookup table of a per-bin decision (one of this layout's bins per entry).
    /// With a colour transfer (per channel: the colour this camera records → the colour the
    /// histogram's camera would have), each table cell is judged by the bin its transferred
    /// colour falls in; the table is then always the 2^(3·LUT_BITS)-cell one. Makes the
    /// layout's [`CellBins`] each time: a caller that rebuilds often keeps one instead.
    pub fn table_of(&self, free_bin: Vec<bool>, transfer: Option<&ChannelTransfer>) -> FreeSpaceClassifier {
        CellBins::new(self.layout, transfer).table(&free_bin)
    }
}

impl SparseHistogram {
    /// Its bin layout.
    pub fn layout(&self) -> ColourLayout {
        ColourLayout {
            space: self.colour_space,
            bins_per_channel: self.bins_per_channel,
        }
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
    fn a_classifier_outside_rgb_decides_like_the_bins_and_lets_a_dimmer_floor_through() {
        let layout = ColourLayout {
            space: ColourSpace::C1c2c3,
            bins_per_channel: 8,
        };
        let mut h = ColourHistogram::with_layout(layout).expect("layout");
        // Concrete under full light only.
        let floor = [[128u8, 127, 123], [124, 124, 120], [131, 128, 126]];
        h.add_pixels(floor.iter().copied().cycle().take(300));
        h.add_pixels(std::iter::repeat_n([200u8, 60, 20], 10));
        let c = h.classifier(0.05).expect("classifier");
        for [r, g, b] in floor {
            assert!(c.is_free(r, g, b));
            // The same concrete at 0.75 of the light (a dim bay): still floor.
            let [r2, g2, b2] = [r, g, b].map(|v| (f32::from(v) * 0.75) as u8);
            assert!(c.is_free(r2, g2, b2), "{r2} {g2} {b2}");
        }
        // Orange (3 % of the pixels) is below θ; black and a green are not floor.
        assert!(!c.is_free(200, 60, 20) && !c.is_free(5, 5, 5) && !c.is_free(40, 160, 60));
        // The table agrees with the bins wherever a colour sits at its cell's centre.
        let free_bin =
            |rgb: [u8; 3]| h.counts[h.bin(rgb)] as f64 >= 0.05 * h.total() as f64 && h.counts[h.bin(rgb)] > 0;
        for r in (2..=254u8).step_by(12) {
            for g in (2..=254u8).step_by(12) {
                for b in (2..=254u8).step_by(12) {
                    assert_eq!(c.is_free(r, g, b), free_bin([r, g, b]), "{r} {g} {b}");
                }
            }
        }
        // Sparse form keeps the space; another layout is refused.
        let sparse = h.to_sparse();
        assert_eq!(sparse.colour_space, ColourSpace::C1c2c3);
        assert_eq!(
            ColourHistogram::from_sparse(&sparse).expect("round trip").to_sparse(),
            sparse
        );
        let mut rgb = ColourHistogram::new(8).expect("rgb");
        assert!(matches!(rgb.apply_update(&sparse), Err(HistogramError::Layout { .. })));
        assert_eq!(
            ColourHistogram::with_layout(ColourLayout {
                space: ColourSpace::Hsv,
                bins_per_channel: 128
            }),
            Err(HistogramError::BinCount(128))
        );
    }

    #[test]
    fn the_two_class_rule_frees_what_the_floor_shows_more_often_than_the_obstacles() {
        let mut floor = ColourHistogram::new(8).expect("layout");
        let mut obstacles = ColourHistogram::new(8).expect("layout");
        // Grey floor, a little of it dark grey; the wall is dark grey too, and orange.
        floor.add_pixels(std::iter::repeat_n([128u8, 128, 128], 900).chain(std::iter::repeat_n([70, 70, 70], 100)));
        obstacles.add_pixels(std::iter::repeat_n([70u8, 70, 70], 500).chain(std::iter::repeat_n([230, 110, 20], 500)));
        let c = floor.two_class_classifier(&obstacles, 1.0, 0.001).expect("classifier");
        assert!(c.is_free(128, 128, 128));
        // Dark grey: 10 % of the floor, 50 % of the obstacles: an obstacle colour.
        assert!(!c.is_free(70, 70, 70));
        assert!(!c.is_free(230, 110, 20) && !c.is_free(0, 255, 0));
        // The one-class rule at θ = 0.05 calls dark grey free.
        assert!(floor.classifier(0.05).expect("one class").is_free(70, 70, 70));
        // Low prior odds of an obstacle let it through.
        assert!(
            floor
                .two_class_classifier(&obstacles, 0.1, 0.001)
                .expect("c")
                .is_free(70, 70, 70)
        );
        assert!(matches!(
            floor.two_class_classifier(&ColourHistogram::new(16).expect("l"), 1.0, 0.001),
            Err(HistogramError::Layout { .. })
        ));
        assert!(floor.two_class_classifier(&obstacles, 0.0, 0.001).is_err());
    }

    #[test]
    fn scaling_forgets_counts_and_keeps_the_total_consistent() {
        let mut h = ColourHistogram::new(8).expect("layout");
        h.add_pixels(std::iter::repeat_n([100u8, 100, 100], 1000).chain(std::iter::repeat_n([10, 200, 30], 3)));
        let v = h.version();
        h.scale(0.5);
        assert_eq!(h.total(), 500 + 2, "1000 → 500, 3 → 1.5 → 2");
        assert!(h.version() > v);
        assert_eq!(h.to_sparse().entries.iter().map(|e| e.1).sum::<u64>(), h.total());
        h.scale(0.0);
        assert_eq!(h.total(), 0);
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
        assert_eq!(
            h.merge(&other),
            Err(HistogramError::Layout {
                ours: ColourLayout::rgb(4),
                theirs: ColourLayout::rgb(8)
            })
        );
        let bad = SparseHistogram {
            colour_space: ColourSpace::Rgb,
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
            colour_space: ColourSpace::Rgb,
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
