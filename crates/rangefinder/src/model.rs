//! The colour model a rangefinder classifies with: the free-floor histogram, the obstacle
//! histogram (pixels beyond the laser's returns) and the rule that turns them into a free/not
//! free decision per colour. One type for the trainer, the rangers and the experiments, so that
//! all of them decide, forget and fall back alike.

use crate::histogram::ChannelTransfer;
use crate::{CellBins, ColourHistogram, ColourLayout, FreeSpaceClassifier, HistogramError, SparseHistogram};
use serde::{Deserialize, Serialize};

/// Two-class rule: the least share of the floor's pixels a free colour has (a colour seen once
/// on the floor and never on an obstacle is not free).
pub const TWO_CLASS_MIN_FREE_SHARE: f64 = 0.001;

/// How a colour is judged free.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FreeSpaceRule {
    /// The paper's rule (eq. 5): free where the floor histogram's share `c / T ≥ theta`.
    OneClass {
        /// Probability threshold θ.
        theta: f64,
    },
    /// The Bayes rule against the obstacle histogram (see
    /// [`ColourHistogram::two_class_classifier`]).
    TwoClass {
        /// Prior odds of an obstacle.
        prior_ratio: f64,
        /// Least floor share of a free colour.
        min_free_share: f64,
    },
}

impl FreeSpaceRule {
    /// The two-class rule with the given prior odds and the default floor share.
    pub fn two_class(prior_ratio: f64) -> Self {
        Self::TwoClass {
            prior_ratio,
            min_free_share: TWO_CLASS_MIN_FREE_SHARE,
        }
    }

    /// Whether its parameters make sense: θ and the floor share in 0..=1, the prior odds
    /// finite and positive.
    pub fn check(&self) -> Result<(), HistogramError> {
        let share = |x: f64| (0.0..=1.0).contains(&x);
        match *self {
            Self::OneClass { theta } if !share(theta) => Err(HistogramError::Threshold(theta)),
            Self::TwoClass { prior_ratio, .. } if !(prior_ratio.is_finite() && prior_ratio > 0.0) => {
                Err(HistogramError::Threshold(prior_ratio))
            }
            Self::TwoClass { min_free_share, .. } if !share(min_free_share) => {
                Err(HistogramError::Threshold(min_free_share))
            }
            _ => Ok(()),
        }
    }

    /// A short name: `one-class θ = 0.05` or `two-class`.
    pub fn describe(&self) -> String {
        match self {
            Self::OneClass { theta } => format!("one-class θ = {theta}"),
            Self::TwoClass { .. } => "two-class".into(),
        }
    }
}

/// Floor and obstacle histograms with their rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourModel {
    /// Free-floor pixels (the laser's free space).
    pub floor: ColourHistogram,
    /// Obstacle pixels (from each laser return outwards).
    pub obstacles: ColourHistogram,
    /// The decision rule.
    pub rule: FreeSpaceRule,
}

impl ColourModel {
    /// An empty model.
    pub fn new(layout: ColourLayout, rule: FreeSpaceRule) -> Result<Self, HistogramError> {
        Ok(Self {
            floor: ColourHistogram::with_layout(layout)?,
            obstacles: ColourHistogram::with_layout(layout)?,
            rule,
        })
    }

    /// The bin layout of both histograms.
    pub fn layout(&self) -> ColourLayout {
        self.floor.layout()
    }

    /// Whether the rule needs the obstacle histogram.
    pub fn uses_obstacles(&self) -> bool {
        matches!(self.rule, FreeSpaceRule::TwoClass { .. })
    }

    /// The rule to classify with: the model's, or the one-class rule at `fallback_theta` while a
    /// two-class model has fewer than `min_obstacle_pixels` obstacle pixels.
    pub fn rule_or_fallback(&self, min_obstacle_pixels: u64, fallback_theta: f64) -> FreeSpaceRule {
        if self.uses_obstacles() && self.obstacles.total() < min_obstacle_pixels {
            FreeSpaceRule::OneClass { theta: fallback_theta }
        } else {
            self.rule
        }
    }

    /// The classifier of the rule.
    pub fn classifier(&self) -> Result<FreeSpaceClassifier, HistogramError> {
        self.classifier_through(None)
    }

    /// The classifier of the rule for a camera whose colours `transfer` maps to those of the
    /// camera the histograms were learned through (`None`: the same camera).
    pub fn classifier_through(
        &self,
        transfer: Option<&ChannelTransfer>,
    ) -> Result<FreeSpaceClassifier, HistogramError> {
        Ok(self.floor.table_of(self.free_bins()?, transfer))
    }

    /// The classifier of the rule on `cells` (made for this model's layout, or an error): what
    /// [`ColourModel::classifier_through`] gives for the cells' transfer, without working out
    /// every cell's bin again.
    pub fn classifier_in(&self, cells: &CellBins) -> Result<FreeSpaceClassifier, HistogramError> {
        if cells.layout() != self.layout() {
            return Err(HistogramError::Layout {
                ours: self.layout(),
                theirs: cells.layout(),
            });
        }
        cells.classifier(&self.free_bins()?)
    }

    /// The rule's decision per bin: free or not.
    pub fn free_bins(&self) -> Result<Vec<bool>, HistogramError> {
        match self.rule {
            FreeSpaceRule::OneClass { theta } => self.floor.one_class_bins(theta),
            FreeSpaceRule::TwoClass {
                prior_ratio,
                min_free_share,
            } => self.floor.two_class_bins(&self.obstacles, prior_ratio, min_free_share),
        }
    }

    /// Whether [`ColourModel::apply_increment`] would take the increment.
    pub fn check_increment(
        &self,
        decay: f64,
        floor: &SparseHistogram,
        obstacles: &SparseHistogram,
        rule: FreeSpaceRule,
    ) -> Result<(), HistogramError> {
        if !(0.0..=1.0).contains(&decay) {
            return Err(HistogramError::Threshold(decay));
        }
        rule.check()?;
        self.floor.check_update(floor)?;
        self.obstacles.check_update(obstacles)
    }

    /// A trainer's increment, in place: forgets by `decay` (see [`ColourModel::decay`]), adds
    /// the floor and obstacle counts and takes `rule` and the increment's versions. Checked completely first: nothing
    /// changes if any part is invalid (another layout, a bin out of range, a total that
    /// disagrees, an overflow, a decay outside 0..=1, a rule's parameter out of range).
    pub fn apply_increment(
        &mut self,
        decay: f64,
        floor: &SparseHistogram,
        obstacles: &SparseHistogram,
        rule: FreeSpaceRule,
    ) -> Result<(), HistogramError> {
        self.check_increment(decay, floor, obstacles, rule)?;
        self.decay(decay);
        self.floor.apply_update(floor)?;
        self.obstacles.apply_update(obstacles)?;
        // The sender's numbering exactly, whatever steps it takes (forgetting bumps a
        // histogram's version here; a sender that numbers its increments one apart must not
        // see every second one taken for a repeat).
        self.floor.set_version(floor.version);
        self.obstacles.set_version(obstacles.version);
        self.rule = rule;
        Ok(())
    }

    /// The same histograms under a rule `factor` times as lenient (θ or the prior odds times
    /// `factor`, e.g. 0.5: "half-accepts").
    pub fn relaxed(&self, factor: f64) -> ColourModel {
        let rule = match self.rule {
            FreeSpaceRule::OneClass { theta } => FreeSpaceRule::OneClass { theta: theta * factor },
            FreeSpaceRule::TwoClass {
                prior_ratio,
                min_free_share,
            } => FreeSpaceRule::TwoClass {
                prior_ratio: prior_ratio * factor,
                min_free_share: min_free_share * factor,
            },
        };
        ColourModel { rule, ..self.clone() }
    }

    /// This model's floor fused with `local` floor counts (same layout, or an error): the
    /// local counts make `max_share` of the fused floor histogram once they hold at least
    /// [`FULL_SHARE_PIXELS`] pixels, proportionally less below. Whichever side is heavier is
    /// scaled down, so that a robot's few pixels of its own floor weigh against the trainer's
    /// many; the obstacle histogram stays the trainer's.
    pub fn fused_with(&self, local: &ColourHistogram, max_share: f64) -> Result<ColourModel, HistogramError> {
        let mut fused = self.clone();
        fuse_into(&mut fused.floor, local, max_share)?;
        Ok(fused)
    }

    /// [`ColourModel::fused_with`], and the obstacle histogram fused with `local_obstacles`
    /// the same way (a robot's own obstacle pixels, issue 30's map teaching).
    pub fn fused_with_both(
        &self,
        local_floor: &ColourHistogram,
        local_obstacles: &ColourHistogram,
        max_share: f64,
    ) -> Result<ColourModel, HistogramError> {
        let mut fused = self.fused_with(local_floor, max_share)?;
        fuse_into(&mut fused.obstacles, local_obstacles, max_share)?;
        Ok(fused)
    }

    /// Forgets: both histograms are scaled by `factor` (in 0..=1; 1 changes nothing).
    pub fn decay(&mut self, factor: f64) {
        if factor < 1.0 {
            self.floor.scale(factor);
            self.obstacles.scale(factor);
        }
    }
}

/// `histogram` fused with `local` counts at most `max_share` of the result (see
/// [`ColourModel::fused_with`]); an empty side changes nothing.
fn fuse_into(histogram: &mut ColourHistogram, local: &ColourHistogram, max_share: f64) -> Result<(), HistogramError> {
    let (f, l) = (histogram.total() as f64, local.total() as f64);
    if l == 0.0 || max_share <= 0.0 || f == 0.0 {
        return Ok(());
    }
    let share = max_share.min(0.9) * (l / FULL_SHARE_PIXELS).min(1.0);
    // Local mass wanted beside a histogram of total f: l' / (f + l') = share.
    let wanted = share / (1.0 - share) * f;
    if l > wanted {
        let mut scaled = local.clone();
        scaled.scale(wanted / l);
        histogram.merge(&scaled)
    } else {
        histogram.scale(l / wanted);
        histogram.merge(local)
    }
}

/// Local pixels at which self-supervision reaches its full share.
pub const FULL_SHARE_PIXELS: f64 = 20_000.0;

/// The per-frame decay factor of a half-life in frames (0 or less: never forget).
pub fn decay_per_frame(half_life_frames: f64) -> f64 {
    if half_life_frames > 0.0 {
        0.5f64.powf(1.0 / half_life_frames)
    } else {
        1.0
    }
}

/// The per-channel transfer from camera `own`'s colours to camera `reference`'s (both
/// responses known, e.g. from their calibration sheets); `None` when they are equal.
pub fn channel_transfer(own: &omnicam::ColourResponse, reference: &omnicam::ColourResponse) -> Option<ChannelTransfer> {
    if own == reference {
        return None;
    }
    let mut t = [[0u8; 256]; 3];
    for (c, row) in t.iter_mut().enumerate() {
        for (v, out) in row.iter_mut().enumerate() {
            *out = reference.apply(c, own.invert(c, v as f64)).round().clamp(0.0, 255.0) as u8;
        }
    }
    Some(t)
}
