//! Automatic parameters (paper §6): a trainer picks its colour space, free-space rule and θ,
//! then the scanner's N and K, by how well each candidate agrees with its own laser on frames it
//! held back from training.
//!
//! Every fourth frame is held back; the others train a floor and an obstacle histogram per
//! colour space. The rule is the two-class one where the obstacle histogram holds
//! `min_obstacle_pixels`, else the one-class rule at each θ of [`THETAS`]. Each candidate calibrates its lookup table on the training frames and scans the
//! held-back ones; its score is the mean range error over every laser beam of those frames
//! inside the omnicam's range band: |laser − omnicam| where both see a boundary,
//! [`MISS_COST_M`] where only the laser does (a `Max`, `Min` or rejected beam), and the distance
//! it invented where only the omnicam does. A candidate that cannot calibrate (too few samples, a
//! table that leaves the image) is out. The winner: of the candidates within
//! [`LIGHT_TOLERANCE`] of the best score, those within [`SCORE_TOLERANCE`] of the best score
//! under other light (below), the one with the most good hits; then N ("Nonfreepixels") and K
//! ("Groupedpixels") for the winner (a second, smaller search): the configured pair stays unless
//! another is better by more than [`SCORE_TOLERANCE`] both as recorded and under other light.
//!
//! The light a fleet meets is not the light of the trainer's first frames: each held-back
//! frame is also judged with its pixels scaled by `light_factors` (e.g. × 0.7 and × 1.3). A
//! colour space that holds only under the light it was trained in loses to one that holds under
//! all of them, unless it is much better (more than [`LIGHT_TOLERANCE`]) under the light seen.

use crate::consistency::{ConsistencySettings, drop_marked, seen_through_frames};
use crate::{
    BeamFlag, BinSettings, CalibrationBins, ColourLayout, ColourModel, ColourSpace, FreeSpaceClassifier, FreeSpaceRule,
    HistogramError, LaserScanView, LookupTable, PolarScanner, RangeModel, RangeScan, ScanError, ScannerParams,
    TrainingError, TrainingPixels, pair_calibration_samples, scanline_of,
};
use omnicam::Omnicam;
use pose::Pose2;
use serde::Serialize;

/// The thresholds θ of the one-class rule tried.
pub const THETAS: [f64; 5] = [0.01, 0.025, 0.05, 0.075, 0.1];
/// What a boundary the laser sees and the omnicam misses costs in the score: a map loses the
/// cell either way, so a miss counts as a 1 m error (the reports' "beams ≥ 1 m off") whatever
/// the distance.
pub const MISS_COST_M: f64 = 1.0;
/// N ("Nonfreepixels") values tried.
pub const NONFREE_RUNS: [u32; 3] = [10, 20, 30];
/// K ("Groupedpixels") values tried.
pub const GROUPED_FREE: [u32; 3] = [1, 2, 4];

/// What to search.
#[derive(Debug, Clone)]
pub struct SelectionSettings {
    /// Colour spaces tried (all four, or the one the configuration pins).
    pub spaces: Vec<ColourSpace>,
    /// Bins per colour axis.
    pub bins_per_channel: u32,
    /// Prior odds of an obstacle for the two-class candidates.
    pub prior_ratio: f64,
    /// The two-class rule is tried only with at least this many obstacle pixels.
    pub min_obstacle_pixels: u64,
    /// Laser free space shrunk by this margin, metres.
    pub margin_m: f64,
    /// Scanner parameters (N and K are the starting point of the second search).
    pub scanner: ScannerParams,
    /// Search N and K too.
    pub tune_scanner: bool,
    /// The held-back frames are judged as recorded and with every pixel scaled by each of
    /// these factors (light that changes: a dimmer bay, a brighter one; see the module docs).
    /// `[1.0]`: as recorded only.
    pub light_factors: Vec<f64>,
}

/// One set of choices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Candidate {
    /// Colour space.
    pub colour_space: ColourSpace,
    /// Free-space rule.
    pub rule: FreeSpaceRule,
    /// N.
    pub nonfree_run: u32,
    /// K.
    pub grouped_free: u32,
}

impl Candidate {
    /// `hsv two-class N 20 K 2`.
    pub fn describe(&self) -> String {
        format!(
            "{} {} N {} K {}",
            self.colour_space.name(),
            self.rule.describe(),
            self.nonfree_run,
            self.grouped_free
        )
    }
}

/// A candidate and how it did on the held-back frames.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// The candidate.
    pub candidate: Candidate,
    /// Mean range error over the held-back beams, metres; `None`: it could not calibrate.
    pub score_m: Option<f64>,
    /// The same under the other light levels (`light_factors`).
    pub relit_score_m: Option<f64>,
    /// Good hits (within [`GOOD_HIT_M`] of the laser) on the held-back frames, every light
    /// level.
    pub hits: Option<usize>,
    /// Why it is out, if it is.
    pub failure: Option<String>,
}

/// What the selection chose, why, and the winner's model trained on the non-held-back frames.
#[derive(Debug, Clone)]
pub struct Selection {
    /// The winner.
    pub chosen: Candidate,
    /// Its score, metres.
    pub score_m: f64,
    /// Frames held back.
    pub held_back_frames: usize,
    /// Every candidate, in the order tried.
    pub candidates: Vec<Scored>,
    /// The winner's histograms (training frames only) and rule.
    pub model: ColourModel,
    /// Its lookup table, calibrated on the training frames.
    pub table: LookupTable,
}

/// Why no selection could be made.
#[derive(Debug, thiserror::Error)]
pub enum SelectionError {
    /// Training pixels.
    #[error(transparent)]
    Training(#[from] TrainingError),
    /// Histogram.
    #[error(transparent)]
    Histogram(#[from] HistogramError),
    /// Scanner.
    #[error(transparent)]
    Scan(#[from] ScanError),
    /// Too few frames to hold any back.
    #[error("{0} frames: automatic parameters need at least 4 (every fourth is held back)")]
    TooFewFrames(usize),
    /// Nothing calibrated.
    #[error("automatic parameters: no colour space, rule and θ could be calibrated on the held-back frames")]
    NoCandidate,
}

/// A frame and the laser sweep taken with it.
#[derive(Debug, Clone, Copy)]
pub struct SelectionFrame<'a> {
    /// Tightly packed RGB8 pixels.
    pub rgb: &'a [u8],
    /// The laser sweep.
    pub laser: LaserScanView<'a>,
    /// Where the frame was taken (odometry is enough), if known: with every frame's pose a
    /// camera hit the laser sees through but other frames see at the same world point is
    /// neither calibrated on nor judged (module docs, [`crate::consistency`]).
    pub pose: Option<Pose2>,
}

fn held_back(k: usize) -> bool {
    k % 4 == 3
}

/// Chooses the colour space, rule and θ (and N, K if asked) on `frames`.
pub fn select(
    camera: &Omnicam,
    frames: &[SelectionFrame<'_>],
    settings: &SelectionSettings,
) -> Result<Selection, SelectionError> {
    if frames.len() < 4 {
        return Err(SelectionError::TooFewFrames(frames.len()));
    }
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let training = TrainingPixels::new(camera, stride, settings.scanner.max_range_m);
    let rim_scanner = PolarScanner::to_rim(g, stride, settings.scanner)?;
    let relit = relit_held_back(frames, &settings.light_factors);
    // Candidates are calibrated as the trainer calibrates (distance bins, the mirror's own
    // model beyond the sampled band), so that warm-up frames on a narrow band of distances do
    // not judge them by an eq. 6 extrapolation.
    let tail = crate::intrinsic_tail(camera, settings.scanner.max_range_m);
    let judge = Judge {
        frames,
        relit: &relit,
        viewpoint_height_m: camera.viewpoint_height_m,
        rim_scanner: &rim_scanner,
        tail: tail.as_ref(),
    };
    let mut scored = Vec::new();
    // Stage 1: colour space and rule at the configured N and K.
    let mut stage: Vec<(Outcome, ColourModel, Candidate)> = Vec::new();
    for &space in &settings.spaces {
        let layout = ColourLayout {
            space,
            bins_per_channel: settings.bins_per_channel,
        };
        let mut model = trained_model(frames, &training, layout, settings.margin_m)?;
        // The two-class rule wherever there are obstacle pixels enough: measured better than or
        // equal to the one-class rule (θ 0.025) in every world, colour space and protocol
        // (BENCHMARKS.md, "The full comparison"); the one-class θ only as its fall-back.
        let rules: Vec<FreeSpaceRule> = if model.obstacles.total() >= settings.min_obstacle_pixels {
            vec![FreeSpaceRule::two_class(settings.prior_ratio)]
        } else {
            THETAS.iter().map(|&theta| FreeSpaceRule::OneClass { theta }).collect()
        };
        for rule in rules {
            model.rule = rule;
            let candidate = Candidate {
                colour_space: space,
                rule,
                nonfree_run: settings.scanner.nonfree_run,
                grouped_free: settings.scanner.grouped_free,
            };
            let outcome = judge.score(&model.classifier()?, settings.scanner);
            scored.push(Scored::of(candidate, &outcome));
            if let Ok(o) = outcome {
                stage.push((o, model.clone(), candidate));
            }
        }
    }
    let Some(i) = pick(stage.iter().map(|s| &s.0)) else {
        return Err(SelectionError::NoCandidate);
    };
    let (mut outcome, model, mut chosen) = stage.swap_remove(i);
    // Stage 2: N and K for the winner.
    if settings.tune_scanner {
        let classifier = model.classifier()?;
        let mut stage = Vec::new();
        for n in NONFREE_RUNS {
            for k in GROUPED_FREE {
                if (n, k) == (chosen.nonfree_run, chosen.grouped_free) {
                    continue;
                }
                let params = ScannerParams {
                    nonfree_run: n,
                    grouped_free: k,
                    ..settings.scanner
                };
                let candidate = Candidate {
                    nonfree_run: n,
                    grouped_free: k,
                    ..chosen
                };
                let rim_scanner = PolarScanner::to_rim(g, stride, params)?;
                let o = Judge {
                    rim_scanner: &rim_scanner,
                    ..judge
                }
                .score(&classifier, params);
                scored.push(Scored::of(candidate, &o));
                if let Ok(o) = o {
                    stage.push((o, candidate));
                }
            }
        }
        // The configured N and K stay unless another pair is clearly better (by more than
        // SCORE_TOLERANCE as recorded and under other light): no change without evidence.
        let incumbent = outcome.clone();
        let clearly_better = |o: &Outcome| {
            o.score_m < incumbent.score_m * (1.0 - SCORE_TOLERANCE)
                && o.relit_m < incumbent.relit_m * (1.0 - SCORE_TOLERANCE)
        };
        stage.retain(|s| clearly_better(&s.0));
        if let Some(i) = pick(stage.iter().map(|s| &s.0)) {
            (outcome, chosen) = stage.swap_remove(i);
        }
    }
    Ok(Selection {
        chosen,
        score_m: outcome.score_m,
        held_back_frames: (0..frames.len()).filter(|&k| held_back(k)).count(),
        candidates: scored,
        model,
        table: outcome.table,
    })
}

/// A candidate may score this fraction worse than the best on the frames as recorded and
/// still win, if it holds better under the other light levels.
pub const LIGHT_TOLERANCE: f64 = 0.5;
/// Candidates within this fraction of the best score under other light are equally good:
/// among them the one with the most good hits wins (a map is built from hits; more of them at
/// the same accuracy is more map).
pub const SCORE_TOLERANCE: f64 = 0.05;
/// A hit within this of the laser is a good hit.
pub const GOOD_HIT_M: f64 = 0.25;

/// The winner among outcomes: of those within [`LIGHT_TOLERANCE`] of the best score as
/// recorded, those within [`SCORE_TOLERANCE`] of the best score under other light, the one with
/// the most good hits (then the lower score).
fn pick<'o>(outcomes: impl Iterator<Item = &'o Outcome> + Clone) -> Option<usize> {
    let best = outcomes.clone().map(|o| o.score_m).min_by(f64::total_cmp)?;
    let eligible = |o: &Outcome| o.score_m <= best * (1.0 + LIGHT_TOLERANCE);
    let best_relit = outcomes
        .clone()
        .filter(|o| eligible(o))
        .map(|o| o.relit_m)
        .min_by(f64::total_cmp)?;
    outcomes
        .enumerate()
        .filter(|(_, o)| eligible(o) && o.relit_m <= best_relit * (1.0 + SCORE_TOLERANCE))
        .max_by(|(_, a), (_, b)| a.hits.cmp(&b.hits).then(b.score_m.total_cmp(&a.score_m)))
        .map(|(i, _)| i)
}

/// How a candidate did on the held-back frames.
#[derive(Debug, Clone)]
struct Outcome {
    /// Mean error on the held-back frames as recorded.
    score_m: f64,
    /// Mean error on them under the other light levels (the recorded score without any).
    relit_m: f64,
    hits: usize,
    table: LookupTable,
}

impl Scored {
    fn of(candidate: Candidate, outcome: &Result<Outcome, String>) -> Self {
        match outcome {
            Ok(o) => Self {
                candidate,
                score_m: Some(o.score_m),
                relit_score_m: Some(o.relit_m),
                hits: Some(o.hits),
                failure: None,
            },
            Err(e) => Self {
                candidate,
                score_m: None,
                relit_score_m: None,
                hits: None,
                failure: Some(e.clone()),
            },
        }
    }
}

/// The floor and obstacle histograms of the training (not held-back) frames.
fn trained_model(
    frames: &[SelectionFrame<'_>],
    training: &TrainingPixels,
    layout: ColourLayout,
    margin_m: f64,
) -> Result<ColourModel, SelectionError> {
    let mut model = ColourModel::new(layout, FreeSpaceRule::OneClass { theta: THETAS[0] })?;
    let mut pixels = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        if held_back(k) {
            continue;
        }
        pixels.clear();
        training.collect(f.rgb, &f.laser, margin_m, &mut pixels)?;
        model.floor.add_pixels(pixels.iter().copied());
        pixels.clear();
        training.collect_obstacles(f.rgb, &f.laser, margin_m, &mut pixels)?;
        model.obstacles.add_pixels(pixels.iter().copied());
    }
    Ok(model)
}

/// Each held-back frame's pixels scaled by each light factor other than 1: per factor, the
/// (frame index, pixels) pairs.
type Relit = Vec<Vec<(usize, Vec<u8>)>>;

fn relit_held_back(frames: &[SelectionFrame<'_>], factors: &[f64]) -> Relit {
    factors
        .iter()
        .filter(|&&f| f != 1.0)
        .map(|&factor| {
            let table: Vec<u8> = (0..=255u32)
                .map(|v| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8)
                .collect();
            (0..frames.len())
                .filter(|&k| held_back(k))
                .map(|k| (k, frames[k].rgb.iter().map(|&v| table[usize::from(v)]).collect()))
                .collect()
        })
        .collect()
}

#[derive(Clone, Copy)]
struct Judge<'f, 'a> {
    frames: &'f [SelectionFrame<'a>],
    relit: &'f Relit,
    viewpoint_height_m: f64,
    rim_scanner: &'f PolarScanner,
    tail: Option<&'f LookupTable>,
}

impl Judge<'_, '_> {
    /// A classifier's mean range error on the held-back frames (see the module docs) and its
    /// table, or why it cannot be calibrated.
    fn score(&self, classifier: &FreeSpaceClassifier, p: ScannerParams) -> Result<Outcome, String> {
        let mut bins = CalibrationBins::new(BinSettings::over(p.min_range_m, p.max_range_m));
        let mut samples = Vec::new();
        // Every frame's hit radii: the training frames' calibrate, and with poses every frame's
        // place the hits in the world.
        let mut all_radii = Vec::with_capacity(self.frames.len());
        for (k, f) in self.frames.iter().enumerate() {
            let mut radii = Vec::new();
            if !held_back(k) || self.has_poses() {
                self.rim_scanner
                    .hit_radii(f.rgb, classifier, &mut radii)
                    .map_err(|e| e.to_string())?;
            }
            all_radii.push(radii);
        }
        let through = self.seen_through(&all_radii, p);
        for (k, (f, mut radii)) in self.frames.iter().zip(all_radii).enumerate() {
            if held_back(k) {
                continue;
            }
            if let Some(through) = through.get(k) {
                drop_marked(&mut radii, through);
            }
            samples.clear();
            pair_calibration_samples(&radii, &f.laser, p.min_range_m, p.max_range_m, &mut samples);
            bins.add(&samples, None);
        }
        let table = bins
            .fit(self.viewpoint_height_m, self.tail)
            .map_err(|e| e.to_string())?;
        let model = RangeModel::Lookup(table.clone());
        let mut radii = Vec::new();
        let g = self.rim_scanner.geometry();
        let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, p).map_err(|e| e.to_string())?;
        let mut scan = RangeScan::default();
        let mut judge = |k: usize, rgb: &[u8], laser: &LaserScanView<'_>, sum: &mut Sum| -> Result<(), String> {
            scanner
                .scan(rgb, classifier, &model, &mut radii, &mut scan)
                .map_err(|e| e.to_string())?;
            let through = through.get(k).map(Vec::as_slice).unwrap_or_default();
            for (beam, &laser_m) in laser.ranges_m.iter().enumerate() {
                if through.get(scanline_of(laser.bearing_rad(beam), through.len().max(1))) == Some(&true) {
                    continue;
                }
                let line = scanline_of(laser.bearing_rad(beam), scan.len());
                let omni_m = scan.range_m[line];
                let laser_sees = laser_m >= p.min_range_m && laser_m <= p.max_range_m;
                let e = match (laser_sees, scan.flag[line]) {
                    (true, BeamFlag::Hit) => {
                        let e = (laser_m - omni_m).abs();
                        sum.hits += usize::from(e <= GOOD_HIT_M);
                        e
                    }
                    (true, BeamFlag::Max | BeamFlag::Min | BeamFlag::Rejected) => MISS_COST_M,
                    (false, BeamFlag::Hit) if laser_m > p.max_range_m => p.max_range_m - omni_m,
                    (false, _) => continue,
                };
                sum.error_m += e;
                sum.beams += 1;
            }
            Ok(())
        };
        let (mut recorded, mut relit) = (Sum::default(), Sum::default());
        for (k, f) in self.frames.iter().enumerate().filter(|(k, _)| held_back(*k)) {
            judge(k, f.rgb, &f.laser, &mut recorded)?;
        }
        for (k, rgb) in self.relit.iter().flatten() {
            judge(*k, rgb, &self.frames[*k].laser, &mut relit)?;
        }
        let Some(score_m) = recorded.mean() else {
            return Err("no held-back beam to judge it on".into());
        };
        Ok(Outcome {
            score_m,
            relit_m: relit.mean().unwrap_or(score_m),
            hits: recorded.hits + relit.hits,
            table,
        })
    }

    fn has_poses(&self) -> bool {
        self.tail.is_some() && self.frames.iter().all(|f| f.pose.is_some())
    }

    /// Per frame and scanline: whether the hit there (`radii`, every frame's) is
    /// world-consistent and the laser sees through it ([`crate::consistency`]); empty unless
    /// every frame has a pose and the mirror's own model can place the hits.
    fn seen_through(&self, radii: &[Vec<Option<f64>>], p: ScannerParams) -> Vec<Vec<bool>> {
        let Some(tail) = self.tail.filter(|_| self.has_poses()) else {
            return Vec::new();
        };
        let frames: Vec<_> = (self.frames.iter())
            .map(|f| (f.pose.unwrap_or_default(), f.laser))
            .collect();
        let settings = ConsistencySettings::over(p.min_range_m, p.max_range_m);
        seen_through_frames(&frames, radii, tail, &settings, GOOD_HIT_M)
    }
}

/// Errors and hits summed over frames.
#[derive(Default)]
struct Sum {
    error_m: f64,
    beams: usize,
    hits: usize,
}

impl Sum {
    fn mean(&self) -> Option<f64> {
        (self.beams > 0).then(|| self.error_m / self.beams as f64)
    }
}
