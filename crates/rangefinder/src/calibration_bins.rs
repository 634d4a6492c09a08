//! Calibration samples kept across time in distance bins over the whole scanner band, and when
//! a re-fit is due (issue 32).
//!
//! A window of the latest frames covers only the distances seen on that stretch of route, and
//! at a higher frame rate a shorter stretch. Here every laser distance of the band has a bin
//! (`bin_width_m` wide) holding its latest `per_bin` samples: a bin is refreshed when the robot
//! sees that distance again and is never emptied merely because it is old, so the fit always
//! spans every distance seen so far, whatever the frame rate. A re-fit is due when
//! - the coverage grew (a bin reached `min_per_bin` samples since the last fit),
//! - the table in use measurably disagrees with the newest samples (the running median
//!   residual of the newest batches is over [`DRIFT_FACTOR`] × the fit's own plus
//!   [`DRIFT_SLACK_M`]: a histogram that matured, a camera that moved on its mount), or
//! - half the kept samples are newer than the fit (every bin's content turns over in time).
//!
//! Pure: no clock. The caller decides which frames give samples (the trainer spaces them in
//! time, so that 10 frames/s does not fill the bins with five copies of one place).

use std::collections::VecDeque;

use crate::{CalibrationError, CalibrationSample, LookupTable};

/// A re-fit is due when the newest batches' running median residual exceeds this many times the
/// fit's own median residual (plus [`DRIFT_SLACK_M`]).
pub const DRIFT_FACTOR: f64 = 1.5;
/// See [`DRIFT_FACTOR`], metres.
pub const DRIFT_SLACK_M: f64 = 0.01;
/// Weight of the newest batch in the running residual.
const DRIFT_EWMA: f64 = 0.25;

/// How the band is binned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinSettings {
    /// Nearest laser distance kept, metres.
    pub min_m: f64,
    /// Farthest laser distance kept, metres.
    pub max_m: f64,
    /// Bin width, metres.
    pub bin_width_m: f64,
    /// Samples a bin keeps (its latest).
    pub per_bin: usize,
    /// Samples a bin needs to count as covered.
    pub min_per_bin: usize,
}

impl BinSettings {
    /// The shipped binning of a scanner band: 0.1 m bins of 256 samples, covered from 8.
    pub fn over(min_m: f64, max_m: f64) -> Self {
        Self {
            min_m,
            max_m,
            bin_width_m: 0.1,
            per_bin: 256,
            min_per_bin: 8,
        }
    }
}

/// Why a re-fit is due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RefitReason {
    /// No fit yet and enough coverage for one.
    First,
    /// More of the band is covered than at the last fit.
    Coverage,
    /// The table in use disagrees with the newest samples.
    Drift,
    /// Half the kept samples are newer than the last fit.
    Turnover,
}

/// Samples in distance bins, and what the last fit left.
#[derive(Debug, Clone)]
pub struct CalibrationBins {
    settings: BinSettings,
    bins: Vec<VecDeque<CalibrationSample>>,
    /// Samples added since the last fit (replacing or not).
    added_since_fit: usize,
    /// Covered bins at the last fit (`None`: no fit yet).
    covered_at_fit: Option<usize>,
    /// The last fit's median absolute residual on its own samples, metres.
    fit_residual_m: f64,
    /// Running median residual of the newest batches under the table in use, metres.
    recent_residual_m: Option<f64>,
}

impl CalibrationBins {
    /// Empty bins over a band.
    pub fn new(settings: BinSettings) -> Self {
        let span = (settings.max_m - settings.min_m).max(0.0);
        let count = ((span / settings.bin_width_m.max(1e-3)).ceil() as usize).clamp(1, 1000);
        Self {
            settings,
            bins: vec![VecDeque::new(); count],
            added_since_fit: 0,
            covered_at_fit: None,
            fit_residual_m: 0.0,
            recent_residual_m: None,
        }
    }

    fn bin_of(&self, distance_m: f64) -> Option<usize> {
        let s = &self.settings;
        if !distance_m.is_finite() || distance_m < s.min_m || distance_m > s.max_m {
            return None;
        }
        let k = ((distance_m - s.min_m) / s.bin_width_m) as usize;
        Some(k.min(self.bins.len() - 1))
    }

    /// Adds one batch (a frame's samples); samples outside the band or not finite are left out.
    /// When a table is in use, the batch's median residual under it updates the running one.
    pub fn add(&mut self, batch: &[CalibrationSample], in_use: Option<&LookupTable>) {
        for s in batch {
            if !s.radius_px.is_finite() {
                continue;
            }
            let Some(k) = self.bin_of(s.distance_m) else {
                continue;
            };
            let bin = &mut self.bins[k];
            if bin.len() == self.settings.per_bin {
                bin.pop_front();
            }
            bin.push_back(*s);
            self.added_since_fit += 1;
        }
        if let Some(table) = in_use
            && let Some(r) = median_residual_m(table, batch.iter().filter(|s| self.bin_of(s.distance_m).is_some()))
        {
            self.recent_residual_m = Some(match self.recent_residual_m {
                Some(old) => old + DRIFT_EWMA * (r - old),
                None => r,
            });
        }
    }

    /// Bins holding at least `min_per_bin` samples.
    pub fn covered_bins(&self) -> usize {
        self.bins
            .iter()
            .filter(|b| b.len() >= self.settings.min_per_bin)
            .count()
    }

    /// The covered distance band, metres (nearest covered bin's lower edge, farthest one's
    /// upper edge), if any bin is covered.
    pub fn covered_band_m(&self) -> Option<(f64, f64)> {
        let s = &self.settings;
        let covered = |b: &VecDeque<CalibrationSample>| b.len() >= s.min_per_bin;
        let first = self.bins.iter().position(covered)?;
        let last = self.bins.iter().rposition(covered)?;
        Some((
            s.min_m + first as f64 * s.bin_width_m,
            (s.min_m + (last + 1) as f64 * s.bin_width_m).min(s.max_m),
        ))
    }

    /// Samples kept.
    pub fn len(&self) -> usize {
        self.bins.iter().map(VecDeque::len).sum()
    }

    /// No sample kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether a re-fit is due, and why; a first fit needs `min_covered` covered bins.
    pub fn refit_due(&self, min_covered: usize) -> Option<RefitReason> {
        let covered = self.covered_bins();
        let Some(at_fit) = self.covered_at_fit else {
            return (covered >= min_covered.max(2)).then_some(RefitReason::First);
        };
        if covered > at_fit {
            return Some(RefitReason::Coverage);
        }
        if let Some(recent) = self.recent_residual_m
            && recent > DRIFT_FACTOR * self.fit_residual_m + DRIFT_SLACK_M
        {
            return Some(RefitReason::Drift);
        }
        (self.added_since_fit * 2 >= self.len().max(1)).then_some(RefitReason::Turnover)
    }

    /// Fits a table on every kept sample (see [`LookupTable::fit_with_tail`]) and marks the
    /// bins fitted. A failed fit leaves the marks as they were.
    pub fn fit(
        &mut self,
        viewpoint_height_m: f64,
        tail: Option<&LookupTable>,
    ) -> Result<LookupTable, CalibrationError> {
        let samples: Vec<CalibrationSample> = self.bins.iter().flatten().copied().collect();
        let table = LookupTable::fit_with_tail(&samples, viewpoint_height_m, tail)?;
        self.fit_residual_m = median_residual_m(&table, samples.iter()).unwrap_or(0.0);
        self.covered_at_fit = Some(self.covered_bins());
        self.added_since_fit = 0;
        self.recent_residual_m = None;
        Ok(table)
    }
}

/// Median of |table(radius) − distance| over `samples`, metres (`None` when there are none).
fn median_residual_m<'s>(table: &LookupTable, samples: impl Iterator<Item = &'s CalibrationSample>) -> Option<f64> {
    let mut residuals: Vec<f64> = samples
        .filter(|s| s.radius_px.is_finite() && s.distance_m.is_finite())
        .map(|s| (table.distance_m(s.radius_px) - s.distance_m).abs())
        .filter(|r| r.is_finite())
        .collect();
    if residuals.is_empty() {
        return None;
    }
    let mid = residuals.len() / 2;
    residuals.select_nth_unstable_by(mid, f64::total_cmp);
    Some(residuals[mid])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples of an equiangular camera (h = 0.4 m, alpha = 120 px/rad) at distances `d`.
    fn batch(distances_m: impl Iterator<Item = f64>) -> Vec<CalibrationSample> {
        distances_m
            .map(|d| CalibrationSample {
                radius_px: 120.0 * (d / 0.4f64).atan(),
                distance_m: d,
            })
            .collect()
    }

    fn steps(from_m: f64, to_m: f64, n: usize) -> impl Iterator<Item = f64> {
        (0..n).map(move |i| from_m + (to_m - from_m) * i as f64 / (n - 1) as f64)
    }

    #[test]
    fn old_bins_are_kept_when_the_newest_batches_see_a_narrow_band() {
        let mut bins = CalibrationBins::new(BinSettings::over(0.3, 3.8));
        bins.add(&batch(steps(0.3, 3.8, 400)), None);
        let wide = bins.covered_band_m().expect("covered");
        for _ in 0..200 {
            bins.add(&batch(steps(0.5, 1.0, 50)), None);
        }
        assert_eq!(
            bins.covered_band_m(),
            Some(wide),
            "a narrow stretch must not drop the far bins"
        );
        assert!(bins.len() <= 35 * 256, "bounded: {}", bins.len());
    }

    #[test]
    fn refits_follow_coverage_drift_and_turnover_not_batch_counts() {
        let mut bins = CalibrationBins::new(BinSettings::over(0.3, 3.8));
        bins.add(&batch(steps(0.3, 0.35, 20)), None);
        assert_eq!(bins.refit_due(5), None, "one bin is not enough for a first fit");
        bins.add(&batch(steps(0.3, 1.0, 200)), None);
        assert_eq!(bins.refit_due(5), Some(RefitReason::First));
        let table = bins.fit(0.4, None).expect("fit");
        assert_eq!(bins.refit_due(5), None);
        // The same distances again, a few times: nothing new, nothing changed.
        for _ in 0..3 {
            bins.add(&batch(steps(0.3, 1.0, 40)), Some(&table));
        }
        assert_eq!(bins.refit_due(5), None);
        // Farther distances: coverage grew.
        bins.add(&batch(steps(1.0, 2.0, 200)), Some(&table));
        assert_eq!(bins.refit_due(5), Some(RefitReason::Coverage));
        let table = bins.fit(0.4, None).expect("fit");
        // The camera's response moved by 8 cm at every distance: drift.
        let shifted: Vec<CalibrationSample> = batch(steps(0.3, 2.0, 60))
            .into_iter()
            .map(|s| CalibrationSample {
                distance_m: s.distance_m + 0.08,
                ..s
            })
            .collect();
        bins.add(&shifted, Some(&table));
        assert_eq!(bins.refit_due(5), Some(RefitReason::Drift));
        // Unchanged samples, many of them: every bin turns over.
        let table = bins.fit(0.4, None).expect("fit");
        // (Below 1.95 m: the shifted batch left a few samples in the 2.0-2.1 m bin, which more
        // samples there would cover.)
        for _ in 0..40 {
            bins.add(&batch(steps(0.3, 1.95, 60)), Some(&table));
            if bins.refit_due(5).is_some() {
                break;
            }
        }
        assert!(
            matches!(bins.refit_due(5), Some(RefitReason::Turnover | RefitReason::Drift)),
            "{:?}",
            bins.refit_due(5)
        );
    }

    #[test]
    fn samples_outside_the_band_or_not_finite_are_left_out() {
        let mut bins = CalibrationBins::new(BinSettings::over(0.3, 3.8));
        let bad = [
            CalibrationSample {
                radius_px: f64::NAN,
                distance_m: 1.0,
            },
            CalibrationSample {
                radius_px: 50.0,
                distance_m: f64::INFINITY,
            },
            CalibrationSample {
                radius_px: 50.0,
                distance_m: 9.0,
            },
            CalibrationSample {
                radius_px: 50.0,
                distance_m: 0.1,
            },
        ];
        bins.add(&bad, None);
        assert!(bins.is_empty());
    }
}
