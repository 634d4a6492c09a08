//! Automatic parameters (paper §6): the trainer picks its colour space, free-space rule and θ by
//! how well each candidate agrees with its own laser on frames it held back from training.
//!
//! Every fourth frame of the training segment is held back; the others train a floor (and an
//! obstacle) histogram per colour space. Each candidate then calibrates its lookup table on the
//! training frames and scans the held-back ones; its score is the mean range error over every
//! laser beam of those frames inside the omnicam's range band: |laser − omnicam| where both see
//! a boundary, the distance it missed where only the laser does (a `Max`, `Min` or rejected
//! beam), and the distance it invented where only the omnicam does. A candidate that cannot
//! calibrate (too few samples, a table that leaves the image) is out. The lowest score wins.

use crate::accuracy::{AccuracyError, TWO_CLASS_MIN_FREE_SHARE, laser_view};
use config::{Decision, RangefinderConfig};
use rangefinder::{
    BeamFlag, ColourHistogram, ColourLayout, ColourSpace, FreeSpaceClassifier, LookupTable, PolarScanner, RangeModel,
    RangeScan, TrainingPixels, pair_calibration_samples, scanline_of,
};
use serde::Serialize;
use world::{LaserScan, Simulation};

/// The thresholds θ of the one-class rule tried.
pub const THETAS: [f64; 5] = [0.01, 0.025, 0.05, 0.075, 0.1];

/// One set of choices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Candidate {
    /// Colour space.
    pub colour_space: ColourSpace,
    /// Free-space rule.
    pub decision: Decision,
    /// θ of the one-class rule (unused by the two-class rule).
    pub theta: f64,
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

/// What the selection chose and why.
#[derive(Debug, Clone, Serialize)]
pub struct AutoChoice {
    /// The winner.
    pub chosen: Candidate,
    /// Its score, metres.
    pub score_m: f64,
    /// Frames held back.
    pub held_back_frames: usize,
    /// Every candidate, in the order tried.
    pub candidates: Vec<Scored>,
}

impl AutoChoice {
    /// `params` with the chosen colour space, rule and θ.
    pub fn applied_to(&self, params: &RangefinderConfig) -> RangefinderConfig {
        RangefinderConfig {
            colour_space: self.chosen.colour_space,
            decision: self.chosen.decision,
            probability_threshold: self.chosen.theta,
            ..params.clone()
        }
    }
}

struct Frames {
    rgb: Vec<Vec<u8>>,
    lasers: Vec<LaserScan>,
}

fn held_back(k: usize) -> bool {
    k % 4 == 3
}

/// Chooses colour space, rule and θ on the first `frames` frames of robot `robot`; the other
/// fields of `params` (bins, N, K, ranges) stay.
pub fn choose(
    sim: &mut Simulation,
    robot: usize,
    frames: u64,
    params: &RangefinderConfig,
) -> Result<AutoChoice, AccuracyError> {
    let camera = *sim.robots[robot].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let mut data = Frames {
        rgb: Vec::new(),
        lasers: Vec::new(),
    };
    for k in 0..frames {
        let mut frame = vec![0u8; g.packed_frame_bytes()];
        sim.render_frame(robot, k, &mut frame, stride, None)
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        data.rgb.push(frame);
        data.lasers
            .push(sim.laser_scan(robot, k).ok_or(AccuracyError::NoTrainer)?);
    }
    let training = TrainingPixels::new(&camera, stride, params.max_range_m);
    let rim_scanner = PolarScanner::to_rim(g, stride, params.scanner_params())?;
    let mut scored = Vec::new();
    for colour_space in ColourSpace::ALL {
        let layout = ColourLayout {
            space: colour_space,
            bins_per_channel: params.bins_per_channel,
        };
        let (floor, obstacles) = histograms(&data, &training, layout, params.training_margin_m)?;
        let mut rules: Vec<(Decision, f64)> = THETAS.iter().map(|&t| (Decision::OneClass, t)).collect();
        if obstacles.total() >= params.min_obstacle_pixels {
            rules.push((Decision::TwoClass, params.probability_threshold));
        }
        for (decision, theta) in rules {
            let candidate = Candidate {
                colour_space,
                decision,
                theta,
            };
            let classifier = match decision {
                Decision::OneClass => floor.classifier(theta)?,
                Decision::TwoClass => {
                    floor.two_class_classifier(&obstacles, params.obstacle_prior_ratio, TWO_CLASS_MIN_FREE_SHARE)?
                }
            };
            let (score_m, failure) = match score(&data, &rim_scanner, &classifier, params, camera.viewpoint_height_m) {
                Ok(s) => (Some(s), None),
                Err(e) => (None, Some(e)),
            };
            scored.push(Scored {
                candidate,
                score_m,
                failure,
            });
        }
    }
    let best = scored
        .iter()
        .filter_map(|s| s.score_m.map(|m| (m, s.candidate)))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let Some((score_m, chosen)) = best else {
        return Err(AccuracyError::NoCandidate);
    };
    Ok(AutoChoice {
        chosen,
        score_m,
        held_back_frames: (0..data.rgb.len()).filter(|&k| held_back(k)).count(),
        candidates: scored,
    })
}

/// The floor and obstacle histograms of the training (not held-back) frames.
fn histograms(
    data: &Frames,
    training: &TrainingPixels,
    layout: ColourLayout,
    margin_m: f64,
) -> Result<(ColourHistogram, ColourHistogram), AccuracyError> {
    let mut floor = ColourHistogram::with_layout(layout)?;
    let mut obstacles = ColourHistogram::with_layout(layout)?;
    let mut pixels = Vec::new();
    for (k, (frame, laser)) in data.rgb.iter().zip(&data.lasers).enumerate() {
        if held_back(k) {
            continue;
        }
        pixels.clear();
        training.collect(frame, &laser_view(laser), margin_m, &mut pixels)?;
        floor.add_pixels(pixels.iter().copied());
        pixels.clear();
        training.collect_obstacles(frame, &laser_view(laser), margin_m, &mut pixels)?;
        obstacles.add_pixels(pixels.iter().copied());
    }
    Ok((floor, obstacles))
}

/// A classifier's mean range error on the held-back frames (see the module docs), or why it
/// cannot be calibrated.
fn score(
    data: &Frames,
    rim_scanner: &PolarScanner,
    classifier: &FreeSpaceClassifier,
    params: &RangefinderConfig,
    viewpoint_height_m: f64,
) -> Result<f64, String> {
    let mut samples = Vec::new();
    let mut radii = Vec::new();
    for (k, (frame, laser)) in data.rgb.iter().zip(&data.lasers).enumerate() {
        if held_back(k) {
            continue;
        }
        rim_scanner
            .hit_radii(frame, classifier, &mut radii)
            .map_err(|e| e.to_string())?;
        pair_calibration_samples(
            &radii,
            &laser_view(laser),
            params.min_range_m,
            params.max_range_m,
            &mut samples,
        );
    }
    let table = LookupTable::fit(&samples, viewpoint_height_m).map_err(|e| e.to_string())?;
    let model = RangeModel::Lookup(table);
    let g = rim_scanner.geometry();
    let scanner =
        PolarScanner::new(g, g.packed_stride_bytes(), &model, params.scanner_params()).map_err(|e| e.to_string())?;
    let (mut scan, mut error_m, mut beams) = (RangeScan::default(), 0.0, 0usize);
    for (k, (frame, laser)) in data.rgb.iter().zip(&data.lasers).enumerate() {
        if !held_back(k) {
            continue;
        }
        scanner
            .scan(frame, classifier, &model, &mut radii, &mut scan)
            .map_err(|e| e.to_string())?;
        for (beam, &laser_m) in laser.ranges_m.iter().enumerate() {
            let line = scanline_of(laser.bearing_rad(beam), scan.len());
            let omni_m = scan.range_m[line];
            let laser_sees = laser_m >= params.min_range_m && laser_m <= params.max_range_m;
            let e = match (laser_sees, scan.flag[line]) {
                (true, BeamFlag::Hit) => (laser_m - omni_m).abs(),
                (true, BeamFlag::Max) => params.max_range_m - laser_m,
                (true, BeamFlag::Min | BeamFlag::Rejected) => laser_m - params.min_range_m,
                (false, BeamFlag::Hit) if laser_m > params.max_range_m => params.max_range_m - omni_m,
                (false, _) => continue,
            };
            error_m += e;
            beams += 1;
        }
    }
    if beams == 0 {
        return Err("no held-back beam to judge it on".into());
    }
    Ok(error_m / beams as f64)
}
