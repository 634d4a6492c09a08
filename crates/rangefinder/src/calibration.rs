//! Range models (pixel radius -> floor distance) and their calibration from (pixel radius,
//! laser distance) samples that the trainer collects itself (§3.2.2, §4.3.1).

use serde::{Deserialize, Serialize};

/// One calibration sample: the scanner's hit radius and the laser's distance on that bearing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationSample {
    /// Hit radius in pixels from the image centre.
    pub radius_px: f64,
    /// Laser distance, metres.
    pub distance_m: f64,
}

/// Why a calibration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Too few usable samples.
    #[error("{got} usable calibration samples, need at least {need}")]
    TooFewSamples {
        /// Usable samples.
        got: usize,
        /// Needed.
        need: usize,
    },
    /// The viewpoint height is not a positive finite number.
    #[error("viewpoint height {0} m must be > 0")]
    Height(f64),
}

/// The result of fitting eq. 6.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EquiangularFit {
    /// alpha of eq. 6, pixels per radian.
    pub alpha_px_per_rad: f64,
    /// RMS distance error of the inliers, metres.
    pub rms_m: f64,
    /// Samples kept after outlier trimming.
    pub inliers: usize,
    /// Samples given.
    pub samples: usize,
}

const MIN_SAMPLES: usize = 8;

/// Residual beyond which a sample is an outlier in the robust first fit, metres.
const ROBUST_CUT_M: f64 = 0.2;

/// Width of a lookup-table bin, pixels: wide enough to average the half-pixel quantisation of
/// hit radii, narrow enough that the curve is straight within a bin.
const KNOT_SPACING_PX: f64 = 4.0;

fn eq6(h: f64, alpha: f64, radius_px: f64) -> f64 {
    let angle = radius_px / alpha;
    if angle >= std::f64::consts::FRAC_PI_2 {
        f64::INFINITY
    } else {
        h * angle.tan()
    }
}

fn sum_sq(h: f64, alpha: f64, samples: &[CalibrationSample]) -> f64 {
    samples
        .iter()
        .map(|s| (eq6(h, alpha, s.radius_px) - s.distance_m).powi(2))
        .sum()
}

/// Fits alpha of eq. 6 (`d = h tan(rho / alpha)`) by minimising the squared error in metres
/// (a 1-D search: a log-spaced grid, then golden-section refinement), starting from a robust
/// fit (squared error truncated at 0.2 m), then repeatedly drops the
/// samples whose residual exceeds max(3 * 1.4826 * MAD, 5 cm) (the laser looking through
/// objects, misclassified pixels) and refits, until the inlier set is stable.
pub fn fit_alpha(samples: &[CalibrationSample], viewpoint_height_m: f64) -> Result<EquiangularFit, CalibrationError> {
    let h = viewpoint_height_m;
    if !(h.is_finite() && h > 0.0) {
        return Err(CalibrationError::Height(h));
    }
    let usable: Vec<CalibrationSample> = samples
        .iter()
        .copied()
        .filter(|s| s.radius_px.is_finite() && s.radius_px > 0.0 && s.distance_m.is_finite() && s.distance_m > 0.0)
        .collect();
    if usable.len() < MIN_SAMPLES {
        return Err(CalibrationError::TooFewSamples {
            got: usable.len(),
            need: MIN_SAMPLES,
        });
    }
    // A robust start (squared error truncated at ROBUST_CUT_M: up to about half the samples may
    // be wrong), then fit the inliers, trim, refit until the inlier set stops changing.
    let start = robust_alpha(h, &usable);
    let mut inliers: Vec<CalibrationSample> = usable
        .iter()
        .copied()
        .filter(|s| (eq6(h, start, s.radius_px) - s.distance_m).abs() <= ROBUST_CUT_M)
        .collect();
    if inliers.len() < MIN_SAMPLES {
        return Err(CalibrationError::TooFewSamples {
            got: inliers.len(),
            need: MIN_SAMPLES,
        });
    }
    let mut alpha = minimise_alpha(h, &inliers);
    for _ in 0..8 {
        let mut residuals: Vec<f64> = inliers
            .iter()
            .map(|s| (eq6(h, alpha, s.radius_px) - s.distance_m).abs())
            .collect();
        residuals.sort_by(f64::total_cmp);
        let cut = (3.0 * 1.4826 * residuals[residuals.len() / 2]).max(0.05);
        let next: Vec<CalibrationSample> = usable
            .iter()
            .copied()
            .filter(|s| (eq6(h, alpha, s.radius_px) - s.distance_m).abs() <= cut)
            .collect();
        if next.len() < MIN_SAMPLES {
            return Err(CalibrationError::TooFewSamples {
                got: next.len(),
                need: MIN_SAMPLES,
            });
        }
        let same = next == inliers;
        inliers = next;
        alpha = minimise_alpha(h, &inliers);
        if same {
            break;
        }
    }
    Ok(EquiangularFit {
        alpha_px_per_rad: alpha,
        rms_m: (sum_sq(h, alpha, &inliers) / inliers.len() as f64).sqrt(),
        inliers: inliers.len(),
        samples: samples.len(),
    })
}

const GRID_STEPS: usize = 400;

/// A log-spaced alpha grid from just above `max_radius_px / (pi/2)` (eq. 6 needs
/// rho / alpha < pi/2) to 50 times that.
fn alpha_grid(max_radius_px: f64) -> impl Fn(usize) -> f64 {
    let lo = max_radius_px / std::f64::consts::FRAC_PI_2 * 1.0001;
    move |i: usize| lo * 50f64.powf(i as f64 / GRID_STEPS as f64)
}

/// The grid alpha with the least truncated squared error. The grid starts at the 90th
/// percentile radius so that a few overshooting samples at huge radii cannot exclude the true
/// alpha; samples whose angle leaves the model's domain cost the truncation constant.
fn robust_alpha(h: f64, samples: &[CalibrationSample]) -> f64 {
    let mut radii: Vec<f64> = samples.iter().map(|s| s.radius_px).collect();
    radii.sort_by(f64::total_cmp);
    let at = alpha_grid(radii[(radii.len() * 9) / 10]);
    let cut2 = ROBUST_CUT_M * ROBUST_CUT_M;
    let cost = |alpha: f64| {
        samples
            .iter()
            .map(|s| (eq6(h, alpha, s.radius_px) - s.distance_m).powi(2).min(cut2))
            .sum::<f64>()
    };
    let best = (0..=GRID_STEPS)
        .min_by(|&a, &b| cost(at(a)).total_cmp(&cost(at(b))))
        .unwrap_or(0);
    at(best)
}

fn minimise_alpha(h: f64, samples: &[CalibrationSample]) -> f64 {
    let at = alpha_grid(samples.iter().map(|s| s.radius_px).fold(0.0, f64::max));
    let best = (0..=GRID_STEPS)
        .min_by(|&a, &b| sum_sq(h, at(a), samples).total_cmp(&sum_sq(h, at(b), samples)))
        .unwrap_or(0);
    let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(GRID_STEPS)));
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..100 {
        let (c, d) = (b - phi * (b - a), a + phi * (b - a));
        if sum_sq(h, c, samples) < sum_sq(h, d, samples) {
            b = d;
        } else {
            a = c;
        }
    }
    (a + b) / 2.0
}

/// A monotone radius -> distance table fitted to calibration samples: mean radius and mean
/// distance per `KNOT_SPACING_PX` radius bin (of the samples that agree with an eq. 6 fit within
/// 3 RMS), made non-decreasing by pool-adjacent-violators, interpolated linearly;
/// outside the sampled radii it follows eq. 6 with the fitted alpha, offset to meet the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LookupTable {
    /// Knot radii, pixels, ascending.
    pub radius_px: Vec<f64>,
    /// Distance at each knot, metres, non-decreasing.
    pub distance_m: Vec<f64>,
    /// Eq. 6 used beyond the knots.
    pub viewpoint_height_m: f64,
    /// Eq. 6 alpha used beyond the knots.
    pub alpha_px_per_rad: f64,
}

impl LookupTable {
    /// Fits the table to the inliers of an eq. 6 fit (samples within the fit's trimming cut).
    pub fn fit(samples: &[CalibrationSample], viewpoint_height_m: f64) -> Result<Self, CalibrationError> {
        let fit = fit_alpha(samples, viewpoint_height_m)?;
        let h = viewpoint_height_m;
        let cut = (3.0 * fit.rms_m).max(0.05);
        let mut kept: Vec<CalibrationSample> = samples
            .iter()
            .copied()
            .filter(|s| s.radius_px.is_finite() && s.distance_m.is_finite())
            .filter(|s| (eq6(h, fit.alpha_px_per_rad, s.radius_px) - s.distance_m).abs() <= cut)
            .collect();
        kept.sort_by(|a, b| a.radius_px.total_cmp(&b.radius_px));
        // Mean radius and mean distance per KNOT_SPACING_PX bin: (radius, distance, weight).
        let mut blocks: Vec<(f64, f64, f64)> = Vec::new();
        let mut i = 0;
        while i < kept.len() {
            let bin = (kept[i].radius_px / KNOT_SPACING_PX).floor();
            let mut j = i;
            while j < kept.len() && (kept[j].radius_px / KNOT_SPACING_PX).floor() == bin {
                j += 1;
            }
            let n = (j - i) as f64;
            let r = kept[i..j].iter().map(|s| s.radius_px).sum::<f64>() / n;
            let d = kept[i..j].iter().map(|s| s.distance_m).sum::<f64>() / n;
            blocks.push((r, d, n));
            i = j;
        }
        if blocks.len() < 2 {
            return Err(CalibrationError::TooFewSamples {
                got: blocks.len(),
                need: 2,
            });
        }
        // Pool adjacent violators on the distances (weights = sample counts).
        let mut pooled: Vec<(f64, f64, f64, usize)> = Vec::new(); // (sum w*d, w, _, n knots)
        for &(_, d, w) in &blocks {
            pooled.push((d * w, w, d, 1));
            while pooled.len() >= 2 {
                let n = pooled.len();
                let (a, b) = (pooled[n - 2], pooled[n - 1]);
                if a.0 / a.1 <= b.0 / b.1 {
                    break;
                }
                pooled.truncate(n - 2);
                pooled.push((a.0 + b.0, a.1 + b.1, 0.0, a.3 + b.3));
            }
        }
        let mut distance_m = Vec::with_capacity(blocks.len());
        for p in &pooled {
            distance_m.extend(std::iter::repeat_n(p.0 / p.1, p.3));
        }
        Ok(Self {
            radius_px: blocks.iter().map(|b| b.0).collect(),
            distance_m,
            viewpoint_height_m,
            alpha_px_per_rad: fit.alpha_px_per_rad,
        })
    }

    /// [`LookupTable::fit`], continued beyond the sampled radii by `tail` (the camera's own
    /// mirror model, e.g. [`intrinsic_range_model`]'s table) instead of eq. 6 with an alpha
    /// fitted on the sampled band: the tail's knots (one per `KNOT_SPACING_PX`) below the first
    /// and beyond the last sampled knot, offset to meet it. Eq. 6 then applies only beyond the
    /// tail's own knots.
    pub fn fit_with_tail(
        samples: &[CalibrationSample],
        viewpoint_height_m: f64,
        tail: Option<&LookupTable>,
    ) -> Result<Self, CalibrationError> {
        let mut table = Self::fit(samples, viewpoint_height_m)?;
        if let Some(tail) = tail {
            table.continue_with(tail);
        }
        Ok(table)
    }

    /// Adds `tail`'s knots outside this table's radii, offset to meet its end knots.
    fn continue_with(&mut self, tail: &LookupTable) {
        let (first_r, last_r) = (self.radius_px[0], self.radius_px[self.radius_px.len() - 1]);
        let (first_d, last_d) = (self.distance_m[0], self.distance_m[self.distance_m.len() - 1]);
        let knots = |from: f64, to: f64| {
            let mut r = from;
            let mut out = Vec::new();
            while r < to {
                out.push(r);
                r += KNOT_SPACING_PX;
            }
            out
        };
        let tail_first = tail.radius_px[0];
        let tail_last = tail.radius_px[tail.radius_px.len() - 1];
        let below: Vec<(f64, f64)> = knots(tail_first, first_r - 0.5 * KNOT_SPACING_PX)
            .into_iter()
            .map(|r| (r, (first_d + tail.distance_m(r) - tail.distance_m(first_r)).max(0.0)))
            .collect();
        let beyond: Vec<(f64, f64)> = knots(last_r + KNOT_SPACING_PX, tail_last + 0.5)
            .into_iter()
            .map(|r| (r, last_d + tail.distance_m(r) - tail.distance_m(last_r)))
            .filter(|(_, d)| d.is_finite())
            .collect();
        let (mut radius_px, mut distance_m): (Vec<f64>, Vec<f64>) = below.into_iter().unzip();
        radius_px.append(&mut self.radius_px);
        distance_m.append(&mut self.distance_m);
        for (r, d) in beyond {
            radius_px.push(r);
            // Non-decreasing as the table is.
            distance_m.push(d.max(*distance_m.last().unwrap_or(&d)));
        }
        for k in 1..distance_m.len() {
            distance_m[k] = distance_m[k].max(distance_m[k - 1]);
        }
        (self.radius_px, self.distance_m) = (radius_px, distance_m);
    }

    /// Distance at a radius.
    pub fn distance_m(&self, radius_px: f64) -> f64 {
        let (r, d) = (&self.radius_px, &self.distance_m);
        let n = r.len();
        let h = self.viewpoint_height_m;
        let a = self.alpha_px_per_rad;
        if radius_px <= r[0] {
            return (d[0] + eq6(h, a, radius_px) - eq6(h, a, r[0])).max(0.0);
        }
        if radius_px >= r[n - 1] {
            return d[n - 1] + eq6(h, a, radius_px) - eq6(h, a, r[n - 1]);
        }
        let k = r.partition_point(|&x| x <= radius_px);
        let t = (radius_px - r[k - 1]) / (r[k] - r[k - 1]);
        d[k - 1] + t * (d[k] - d[k - 1])
    }
}

/// How the rangefinder turns a hit radius into metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeModel {
    /// The paper's eq. 6: `d = h tan(rho / alpha)`.
    Equiangular {
        /// h, metres.
        viewpoint_height_m: f64,
        /// alpha, pixels per radian.
        alpha_px_per_rad: f64,
    },
    /// A calibrated monotone lookup table.
    Lookup(LookupTable),
}

impl RangeModel {
    /// Floor distance (metres) of a hit at `radius_px`.
    pub fn distance_m(&self, radius_px: f64) -> f64 {
        match self {
            RangeModel::Equiangular {
                viewpoint_height_m,
                alpha_px_per_rad,
            } => eq6(*viewpoint_height_m, *alpha_px_per_rad, radius_px),
            RangeModel::Lookup(table) => table.distance_m(radius_px),
        }
    }

    /// The radius (pixels) at which the model gives `distance_m` (bisection; the models are
    /// non-decreasing).
    pub fn radius_px(&self, distance_m: f64) -> f64 {
        if let RangeModel::Equiangular {
            viewpoint_height_m,
            alpha_px_per_rad,
        } = self
        {
            return alpha_px_per_rad * (distance_m / viewpoint_height_m).atan();
        }
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        while self.distance_m(hi) < distance_m && hi < 1e6 {
            hi *= 2.0;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.distance_m(mid) < distance_m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }
}

/// A camera's calibration from its own mirror model (what a maker's calibration sheet gives):
/// a lookup table with a knot every pixel of radius from the self-mask out to 1.5 x
/// `max_range_m` (exact at the knots, linear between them), eq. 6 fitted to the same points
/// beyond them. For rangers whose camera no trainer shares, and as the tail of a fitted table.
pub fn intrinsic_range_model(camera: &omnicam::Omnicam, max_range_m: f64) -> Result<RangeModel, CalibrationError> {
    let g = camera.geometry;
    let mut samples = Vec::new();
    let mut r = g.self_mask_radius_px + 2.0;
    while r < g.rim_radius_px {
        match camera.floor_distance_m(r) {
            Some(d) if d <= max_range_m * 1.5 => samples.push(CalibrationSample {
                radius_px: r,
                distance_m: d,
            }),
            _ => break,
        }
        r += 1.0;
    }
    let fit = fit_alpha(&samples, camera.viewpoint_height_m)?;
    Ok(RangeModel::Lookup(LookupTable {
        radius_px: samples.iter().map(|s| s.radius_px).collect(),
        distance_m: samples.iter().map(|s| s.distance_m).collect(),
        viewpoint_height_m: camera.viewpoint_height_m,
        alpha_px_per_rad: fit.alpha_px_per_rad,
    }))
}

/// [`intrinsic_range_model`]'s table, the tail of a fitted one (`None` when the mirror model
/// gives too few points to fit).
pub fn intrinsic_tail(camera: &omnicam::Omnicam, max_range_m: f64) -> Option<LookupTable> {
    match intrinsic_range_model(camera, max_range_m) {
        Ok(RangeModel::Lookup(table)) => Some(table),
        _ => None,
    }
}

/// Index of the scanline nearest a robot-frame bearing, of `scanlines` evenly spaced from
/// forward (scanline 0) counter-clockwise.
pub fn scanline_of(bearing_rad: f64, scanlines: usize) -> usize {
    let step = std::f64::consts::TAU / scanlines as f64;
    ((bearing_rad.rem_euclid(std::f64::consts::TAU) / step).round() as usize) % scanlines
}

/// Calibration samples of one frame: each laser beam whose distance lies in
/// `min_range_m..=max_range_m` paired with the hit radius of the scanline nearest its bearing
/// (`radii`, one per scanline, from [`crate::PolarScanner::hit_radii`]), where that scanline
/// has a hit. Appended to `out`.
pub fn pair_calibration_samples(
    radii: &[Option<f64>],
    laser: &crate::LaserScanView<'_>,
    min_range_m: f64,
    max_range_m: f64,
    out: &mut Vec<CalibrationSample>,
) {
    if radii.is_empty() {
        return;
    }
    for (beam, &d) in laser.ranges_m.iter().enumerate() {
        if d < min_range_m || d > max_range_m {
            continue;
        }
        if let Some(radius_px) = radii[scanline_of(laser.bearing_rad(beam), radii.len())] {
            out.push(CalibrationSample {
                radius_px,
                distance_m: d,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq6_round_trip() {
        let m = RangeModel::Equiangular {
            viewpoint_height_m: 0.931,
            alpha_px_per_rad: 250.0,
        };
        for d in [0.3, 1.0, 2.0, 3.8] {
            let r = m.radius_px(d);
            assert!((m.distance_m(r) - d).abs() < 1e-9);
        }
    }

    #[test]
    fn fit_recovers_alpha_from_exact_samples_despite_outliers() {
        let (h, alpha) = (0.931, 260.0);
        let mut samples: Vec<CalibrationSample> = (20..300)
            .map(|r| CalibrationSample {
                radius_px: f64::from(r),
                distance_m: eq6(h, alpha, f64::from(r)),
            })
            .filter(|s| s.distance_m < 4.0)
            .collect();
        // The laser looking through a cabinet: far too long.
        samples.extend((0..10).map(|i| CalibrationSample {
            radius_px: 150.0 + f64::from(i),
            distance_m: 6.0,
        }));
        let fit = fit_alpha(&samples, h).expect("fit");
        assert!((fit.alpha_px_per_rad - alpha).abs() / alpha < 1e-4, "{fit:?}");
        assert_eq!(fit.inliers, samples.len() - 10);
        let table = LookupTable::fit(&samples, h).expect("table");
        assert!((table.distance_m(200.5) - eq6(h, alpha, 200.5)).abs() < 0.01);
        assert!(fit_alpha(&samples[..3], h).is_err());
    }

    #[test]
    fn a_narrow_band_fit_follows_the_mirror_model_beyond_its_samples_not_eq6() {
        // A mirror that is not equiangular: its resolution falls with the radius.
        let h = 0.931;
        let truth = |r: f64| h * (r / (200.0 + 0.3 * r)).tan();
        let tail = LookupTable {
            radius_px: (20..450).map(f64::from).collect(),
            distance_m: (20..450).map(|r| truth(f64::from(r))).collect(),
            viewpoint_height_m: h,
            alpha_px_per_rad: 300.0,
        };
        // Samples on 0.8-1.2 m only (a stretch of route beside one crate), 2 cm long (the
        // camera sits a little higher than its sheet says).
        let samples: Vec<CalibrationSample> = (0..2000)
            .map(|i| 20.0 + f64::from(i) * 0.215)
            .filter(|&r| (0.8..1.2).contains(&truth(r)))
            .map(|r| CalibrationSample {
                radius_px: r,
                distance_m: truth(r) + 0.02,
            })
            .collect();
        assert!(samples.len() > 50);
        let plain = LookupTable::fit(&samples, h).expect("plain");
        let tailed = LookupTable::fit_with_tail(&samples, h, Some(&tail)).expect("tailed");
        let far_r = (300..450).map(f64::from).find(|&r| truth(r) > 3.0).expect("3 m radius");
        let near_r = 60.0;
        for r in [near_r, far_r] {
            let want = truth(r) + 0.02;
            let got = tailed.distance_m(r);
            assert!(
                (got - want).abs() < 0.03 * want.max(1.0),
                "radius {r}: {got} m, want {want} m"
            );
        }
        // Eq. 6 with the band's alpha is far off at 3 m: what the tail is for.
        assert!(
            (plain.distance_m(far_r) - truth(far_r)).abs() > 0.2,
            "{}",
            plain.distance_m(far_r)
        );
        // In the band the tail changes nothing.
        let mid = samples[samples.len() / 2].radius_px;
        assert!((tailed.distance_m(mid) - plain.distance_m(mid)).abs() < 1e-9);
        // Non-decreasing everywhere.
        assert!(tailed.distance_m.windows(2).all(|w| w[1] >= w[0]));
    }
}
