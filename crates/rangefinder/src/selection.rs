//! Automatic parameters (paper §6): a trainer picks its colour space, free-space rule and θ,
//! then the scanner's N and K, by how well each candidate agrees with its own laser on frames it
//! held back from training.
//!
//! Every fourth frame is held back; the others train a floor and an obstacle histogram per
//! colour space. Each candidate calibrates its lookup table on the training frames and scans the
//! held-back ones; its score is the mean range error over every laser beam of those frames
//! inside the omnicam's range band: |laser − omnicam| where both see a boundary, the distance it
//! missed where only the laser does (a `Max`, `Min` or rejected beam), and the distance it
//! invented where only the omnicam does. A candidate that cannot calibrate (too few samples, a
//! table that leaves the image) is out. The lowest score wins; then N ("Nonfreepixels") and K
//! ("Groupedpixels") are chosen the same way for the winner (a second, smaller search).

use crate::{
    BeamFlag, ColourLayout, ColourModel, ColourSpace, FreeSpaceClassifier, FreeSpaceRule, HistogramError,
    LaserScanView, LookupTable, PolarScanner, RangeModel, RangeScan, ScanError, ScannerParams, TrainingError,
    TrainingPixels, pair_calibration_samples, scanline_of,
};
use omnicam::Omnicam;
use serde::Serialize;

/// The thresholds θ of the one-class rule tried.
pub const THETAS: [f64; 5] = [0.01, 0.025, 0.05, 0.075, 0.1];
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
    let judge = Judge {
        frames,
        viewpoint_height_m: camera.viewpoint_height_m,
        rim_scanner: &rim_scanner,
    };
    let mut scored = Vec::new();
    let mut best: Option<(f64, ColourModel, LookupTable)> = None;
    for &space in &settings.spaces {
        let layout = ColourLayout {
            space,
            bins_per_channel: settings.bins_per_channel,
        };
        let mut model = trained_model(frames, &training, layout, settings.margin_m)?;
        let mut rules: Vec<FreeSpaceRule> = THETAS.iter().map(|&theta| FreeSpaceRule::OneClass { theta }).collect();
        if model.obstacles.total() >= settings.min_obstacle_pixels {
            rules.push(FreeSpaceRule::two_class(settings.prior_ratio));
        }
        for rule in rules {
            model.rule = rule;
            let candidate = Candidate {
                colour_space: space,
                rule,
                nonfree_run: settings.scanner.nonfree_run,
                grouped_free: settings.scanner.grouped_free,
            };
            let classifier = model.classifier()?;
            let outcome = judge.score(&classifier, settings.scanner);
            if let Ok((s, table)) = &outcome
                && best.as_ref().is_none_or(|b| *s < b.0)
            {
                best = Some((*s, model.clone(), table.clone()));
            }
            scored.push(Scored::of(candidate, outcome.map(|o| o.0)));
        }
    }
    let Some((mut score_m, model, mut table)) = best else {
        return Err(SelectionError::NoCandidate);
    };
    let mut chosen = Candidate {
        colour_space: model.layout().space,
        rule: model.rule,
        nonfree_run: settings.scanner.nonfree_run,
        grouped_free: settings.scanner.grouped_free,
    };
    if settings.tune_scanner {
        let classifier = model.classifier()?;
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
                let outcome = Judge {
                    rim_scanner: &rim_scanner,
                    ..judge
                }
                .score(&classifier, params);
                if let Ok((s, t)) = &outcome
                    && *s < score_m
                {
                    (score_m, table) = (*s, t.clone());
                    chosen = candidate;
                }
                scored.push(Scored::of(candidate, outcome.map(|o| o.0)));
            }
        }
    }
    Ok(Selection {
        chosen,
        score_m,
        held_back_frames: (0..frames.len()).filter(|&k| held_back(k)).count(),
        candidates: scored,
        model,
        table,
    })
}

impl Scored {
    fn of(candidate: Candidate, outcome: Result<f64, String>) -> Self {
        match outcome {
            Ok(s) => Self {
                candidate,
                score_m: Some(s),
                failure: None,
            },
            Err(e) => Self {
                candidate,
                score_m: None,
                failure: Some(e),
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

#[derive(Clone, Copy)]
struct Judge<'f, 'a> {
    frames: &'f [SelectionFrame<'a>],
    viewpoint_height_m: f64,
    rim_scanner: &'f PolarScanner,
}

impl Judge<'_, '_> {
    /// A classifier's mean range error on the held-back frames (see the module docs) and its
    /// table, or why it cannot be calibrated.
    fn score(&self, classifier: &FreeSpaceClassifier, p: ScannerParams) -> Result<(f64, LookupTable), String> {
        let mut samples = Vec::new();
        let mut radii = Vec::new();
        for (k, f) in self.frames.iter().enumerate() {
            if held_back(k) {
                continue;
            }
            self.rim_scanner
                .hit_radii(f.rgb, classifier, &mut radii)
                .map_err(|e| e.to_string())?;
            pair_calibration_samples(&radii, &f.laser, p.min_range_m, p.max_range_m, &mut samples);
        }
        let table = LookupTable::fit(&samples, self.viewpoint_height_m).map_err(|e| e.to_string())?;
        let model = RangeModel::Lookup(table.clone());
        let g = self.rim_scanner.geometry();
        let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, p).map_err(|e| e.to_string())?;
        let (mut scan, mut error_m, mut beams) = (RangeScan::default(), 0.0, 0usize);
        for (k, f) in self.frames.iter().enumerate() {
            if !held_back(k) {
                continue;
            }
            scanner
                .scan(f.rgb, classifier, &model, &mut radii, &mut scan)
                .map_err(|e| e.to_string())?;
            for (beam, &laser_m) in f.laser.ranges_m.iter().enumerate() {
                let line = scanline_of(f.laser.bearing_rad(beam), scan.len());
                let omni_m = scan.range_m[line];
                let laser_sees = laser_m >= p.min_range_m && laser_m <= p.max_range_m;
                let e = match (laser_sees, scan.flag[line]) {
                    (true, BeamFlag::Hit) => (laser_m - omni_m).abs(),
                    (true, BeamFlag::Max) => p.max_range_m - laser_m,
                    (true, BeamFlag::Min | BeamFlag::Rejected) => laser_m - p.min_range_m,
                    (false, BeamFlag::Hit) if laser_m > p.max_range_m => p.max_range_m - omni_m,
                    (false, _) => continue,
                };
                error_m += e;
                beams += 1;
            }
        }
        if beams == 0 {
            return Err("no held-back beam to judge it on".into());
        }
        Ok((error_m / beams as f64, table))
    }
}
