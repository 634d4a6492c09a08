//! The accuracy experiment (§4.2): the trainer drives its route; on the training segment it
//! trains the colour histogram and calibrates the range model from its own laser; on every later
//! frame its omnicam scan is compared beam by beam with its laser (and with the simulator's
//! ground truth).

pub use crate::experiment_error::{AccuracyError, laser_view};
use crate::stats::{Classification, DifferenceStats, difference_stats};
use config::Role;
use config::{Decision, Protocol, RangefinderConfig};
use omnicam::Omnicam;
use rangefinder::consistency::{ConsistencySettings, drop_marked, seen_through_frames};
use rangefinder::footprint::FloorPixelTable;
use rangefinder::selection::GOOD_HIT_M;
use rangefinder::self_supervision::SelfSupervisedLearner;
use rangefinder::{
    BeamFlag, CalibrationSample, ColourModel, EquiangularFit, FreeSpaceClassifier, LookupTable, PolarScanner,
    RangeModel, RangeScan, TrainingPixels, decay_per_frame, fit_alpha, intrinsic_tail, pair_calibration_samples,
    scanline_of,
};
use serde::Serialize;
use world::scene::CastScratch;
use world::{LaserScan, PixelLabel, Scenario, Simulation, ground_truth_range};

/// Figures of one range model against one reference.
#[derive(Debug, Clone, Serialize)]
pub struct ModelComparison {
    /// Against the laser (the paper's reference).
    pub vs_laser: DifferenceStats,
    /// Against the simulator's ground-truth floor boundary.
    pub vs_truth: DifferenceStats,
    /// Beam flags over the evaluated scans: hit, max, min, rejected.
    pub flags: [u64; 4],
}

/// Everything the accuracy experiment measured.
#[derive(Debug, Clone, Serialize)]
pub struct AccuracyReport {
    /// World name.
    pub world: String,
    /// Trainer robot id.
    pub robot: String,
    /// Run seed.
    pub seed: u64,
    /// Parameters used (Table 1 and more).
    pub params: RangefinderConfig,
    /// Frames in the run.
    pub frames: u64,
    /// Frames in the training segment (from the start).
    pub training_frames: u64,
    /// The free-space rule used (`two_class` asked for but too few obstacle pixels: `one_class`).
    pub decision_used: Decision,
    /// The automatic choice of colour space, rule and θ (`auto_select`), with every
    /// candidate's score; `params` holds what it chose.
    pub auto: Option<crate::auto_select::AutoChoice>,
    /// Obstacle pixels collected (two-class rule).
    pub obstacle_pixels: u64,
    /// Pixels self-supervision learned from the robot's own path (0 when off).
    pub pixels_self_learned: u64,
    /// Training pixels collected.
    pub training_pixels: u64,
    /// Histogram bins classified free at theta.
    pub free_bins: usize,
    /// Calibration samples collected.
    pub calibration_samples: usize,
    /// Eq. 6 fit.
    pub alpha_fit: EquiangularFit,
    /// Lookup table knots.
    pub lookup_knots: usize,
    /// Pixel classification against the renderer's labels (floor pixels within max range).
    pub classification: Classification,
    /// Eq. 6 (the paper's range model).
    pub eq6: ModelComparison,
    /// The calibrated lookup table.
    pub lookup: ModelComparison,
    /// (laser range, laser - omnicam) per compared beam with eq. 6 (figures 9 and 10).
    #[serde(skip)]
    pub eq6_laser_pairs: Vec<(f64, f64)>,
    /// The same with the lookup table.
    #[serde(skip)]
    pub lookup_laser_pairs: Vec<(f64, f64)>,
    /// The evaluated frame with the largest mean |laser - omnicam| (eq. 6), for figure 2.
    pub worst_frame: u64,
    /// Its mean |difference|, metres.
    pub worst_frame_mean_abs_m: f64,
    /// The trained classifier (for pictures).
    #[serde(skip)]
    pub trained_classifier: FreeSpaceClassifier,
    /// The calibrated lookup table (for pictures).
    #[serde(skip)]
    pub trained_lookup: LookupTable,
}

struct Trainer {
    index: usize,
    camera: Omnicam,
    stride: usize,
}

/// The robot to train with: `robot` if given (it must carry a laser), else the first trainer.
pub(crate) fn trainer_index(sim: &Simulation, robot: Option<&str>) -> Result<usize, AccuracyError> {
    match robot {
        Some(id) => sim
            .robot_index(id)
            .filter(|&i| sim.robots[i].laser.is_some())
            .ok_or_else(|| AccuracyError::NotATrainer(id.to_owned())),
        None => sim
            .robots
            .iter()
            .position(|r| r.config.role == Role::Trainer && r.laser.is_some())
            .ok_or(AccuracyError::NoTrainer),
    }
}

/// Frames in the training segment: `training_fraction` of the run, at least one, leaving one.
pub(crate) fn training_frames(sim: &Simulation, params: &RangefinderConfig) -> Result<u64, AccuracyError> {
    if sim.frame_count < 2 {
        return Err(AccuracyError::TooFewFrames {
            frames: sim.frame_count,
        });
    }
    Ok(((sim.frame_count as f64 * params.training_fraction).round() as u64).clamp(1, sim.frame_count - 1))
}

fn trainer(sim: &Simulation, robot: Option<&str>) -> Result<Trainer, AccuracyError> {
    let index = trainer_index(sim, robot)?;
    let camera = *sim.robots[index].camera();
    Ok(Trainer {
        index,
        camera,
        stride: camera.geometry.packed_stride_bytes(),
    })
}

/// The outcome of the training segment: a classifier and both calibrated range models.
#[derive(Debug)]
pub struct Trained {
    /// The floor and obstacle histograms and the rule used (the two-class rule falls back to
    /// the one-class rule with too few obstacle pixels).
    pub model: ColourModel,
    /// Its classifier.
    pub classifier: FreeSpaceClassifier,
    /// Calibration samples.
    pub samples: Vec<CalibrationSample>,
    /// Eq. 6 fit.
    pub alpha_fit: EquiangularFit,
    /// Lookup table.
    pub lookup: LookupTable,
    /// Training pixels.
    pub training_pixels: u64,
}

impl Trained {
    /// The rule the classifier uses.
    pub fn decision_used(&self) -> Decision {
        if self.model.uses_obstacles() {
            Decision::TwoClass
        } else {
            Decision::OneClass
        }
    }
}

/// Trains the histogram on frames `0..frames` and calibrates both range models from the same
/// frames (scanner hit radii against laser distances).
pub fn train(
    sim: &mut Simulation,
    robot: usize,
    frames: u64,
    params: &RangefinderConfig,
) -> Result<Trained, AccuracyError> {
    let camera = *sim.robots[robot].camera();
    let stride = camera.geometry.packed_stride_bytes();
    let training = TrainingPixels::new(&camera, stride, params.max_range_m);
    let mut model = ColourModel::new(params.colour_layout(), params.rule())?;
    let mut frame = vec![0u8; camera.geometry.packed_frame_bytes()];
    let mut pixels = Vec::new();
    let mut training_pixels = 0u64;
    let mut lasers = Vec::new();
    for k in 0..frames {
        sim.render_frame(robot, k, &mut frame, stride, None)
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        let Some(scan) = sim.laser_scan(robot, k) else {
            return Err(AccuracyError::NoTrainer);
        };
        pixels.clear();
        training_pixels += training.collect(&frame, &laser_view(&scan), params.training_margin_m, &mut pixels)? as u64;
        model.floor.add_pixels(pixels.iter().copied());
        if model.uses_obstacles() {
            pixels.clear();
            training.collect_obstacles(&frame, &laser_view(&scan), params.training_margin_m, &mut pixels)?;
            model.obstacles.add_pixels(pixels.iter().copied());
        }
        lasers.push(scan);
    }
    model.rule = model.rule_or_fallback(params.min_obstacle_pixels, params.theta());
    let classifier = model.classifier()?;
    // Calibration scans go out to the rim: alpha (and so the max-range radius) is not known yet.
    let g = camera.geometry;
    let scanner = PolarScanner::to_rim(g, stride, params.scanner_params())?;
    let mut samples = Vec::new();
    let mut radii = Vec::with_capacity(lasers.len());
    for k in 0..frames {
        sim.render_frame(robot, k, &mut frame, stride, None)
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        let mut frame_radii = Vec::new();
        scanner.hit_radii(&frame, &classifier, &mut frame_radii)?;
        radii.push(frame_radii);
    }
    // A hit the laser sees through where other frames see it too (a hedge) is no calibration
    // sample: there the laser is wrong (`rangefinder::consistency`), as in the trainer's
    // automatic selection.
    let odometry = &sim.robots[robot].odometry;
    if let (Some(place), true) = (
        intrinsic_tail(&camera, params.max_range_m),
        odometry.len() >= lasers.len(),
    ) {
        let views: Vec<_> = (odometry.iter().zip(&lasers))
            .map(|(p, l)| (*p, laser_view(l)))
            .collect();
        let settings = ConsistencySettings::over(params.min_range_m, params.max_range_m);
        let through = seen_through_frames(&views, &radii, &place, &settings, GOOD_HIT_M);
        for (frame_radii, through) in radii.iter_mut().zip(&through) {
            drop_marked(frame_radii, through);
        }
    }
    for (frame_radii, scan) in radii.iter().zip(&lasers) {
        pair_calibration_samples(
            frame_radii,
            &laser_view(scan),
            params.min_range_m,
            params.max_range_m,
            &mut samples,
        );
    }
    let h = camera.viewpoint_height_m;
    let alpha_fit = fit_alpha(&samples, h)?;
    let lookup = LookupTable::fit(&samples, h)?;
    Ok(Trained {
        model,
        classifier,
        samples,
        alpha_fit,
        lookup,
        training_pixels,
    })
}

/// Runs the experiment on a scenario with its `[rangefinder]` parameters.
pub fn run_accuracy(scenario: Scenario, robot: Option<&str>) -> Result<AccuracyReport, AccuracyError> {
    let mut params = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let t = trainer(&sim, robot)?;
    let training_frames = training_frames(&sim, &params)?;
    let auto = if params.is_auto() {
        let choice = crate::auto_select::choose(&mut sim, t.index, training_frames, &params)?;
        params = choice.applied_to(&params);
        Some(choice)
    } else {
        None
    };
    let trained = train(&mut sim, t.index, training_frames, &params)?;
    let mut learner = OnlineLearner::new(&t.camera, &params, &trained);
    let mut classifier = trained.classifier.clone();
    let h = t.camera.viewpoint_height_m;
    let eq6 = RangeModel::Equiangular {
        viewpoint_height_m: h,
        alpha_px_per_rad: trained.alpha_fit.alpha_px_per_rad,
    };
    let lookup = RangeModel::Lookup(trained.lookup.clone());
    let g = t.camera.geometry;
    let scanner_eq6 = PolarScanner::new(g, t.stride, &eq6, params.scanner_params())?;
    let scanner_lut = PolarScanner::new(g, t.stride, &lookup, params.scanner_params())?;
    let floor_pixels = floor_pixels_within(&t.camera, params.max_range_m);
    // Self-supervision: after the training segment the robot also learns from its own path
    // (odometry poses), as a camera-only robot would.
    let mut own = params.self_supervision().filter(|s| s.learn).map(|settings| {
        let mut l = SelfSupervisedLearner::new(settings);
        let table = FloorPixelTable::new(g, t.stride, &lookup, params.max_range_m, 2);
        l.set_floor_pixels(table, params.max_range_m);
        l
    });
    let mut gatekeeper = match &own {
        Some(l) => Some(l.gatekeeper(&trained.model)?),
        None => None,
    };

    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut labels = vec![0u8; g.pixel_count()];
    let (mut radii, mut scan_eq6, mut scan_lut) = (Vec::new(), RangeScan::default(), RangeScan::default());
    let mut classification = Classification::default();
    let mut acc_eq6 = Accumulator::default();
    let mut acc_lut = Accumulator::default();
    let (mut scratch, mut hits) = (CastScratch::default(), Vec::new());
    let mut worst = (0u64, -1.0f64);
    for k in training_frames..sim.frame_count {
        let before = acc_eq6.laser.len();
        sim.render_frame(t.index, k, &mut frame, t.stride, Some(&mut labels))
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        let Some(laser) = sim.laser_scan(t.index, k) else {
            return Err(AccuracyError::NoTrainer);
        };
        let pose = sim.true_pose(t.index, k);
        count_classification(&mut classification, &classifier, &frame, &labels, &floor_pixels);
        scanner_eq6.scan(&frame, &classifier, &eq6, &mut radii, &mut scan_eq6)?;
        scanner_lut.scan(&frame, &classifier, &lookup, &mut radii, &mut scan_lut)?;
        if params.protocol == Protocol::Online {
            // Learning never stops: this frame trains the model the next frame is scanned with.
            let learned = learner.learn(&frame, &laser)?;
            if own.is_none() {
                classifier = learned;
            }
        }
        if let (Some(l), Some(gate)) = (&mut own, &gatekeeper) {
            let odometry = sim.robots[t.index].odometry[k as usize];
            let layout = trained.model.layout();
            l.learn(
                &frame,
                [odometry.x_m, odometry.y_m, odometry.yaw_rad],
                &classifier,
                gate,
                layout,
            )?;
            if l.refresh_due() {
                let base = match params.protocol {
                    Protocol::Online => learner.model(),
                    Protocol::Paper => &trained.model,
                };
                let fused = l.fused(base)?;
                classifier = fused.classifier()?;
                gatekeeper = Some(l.gatekeeper(&fused)?);
            }
        }
        for beam in 0..laser.ranges_m.len() {
            let bearing = laser.bearing_rad(beam);
            let line = scanline_of(bearing, scan_eq6.len());
            let truth = ground_truth_range(&sim.world, pose, bearing, 1e3, &mut scratch, &mut hits);
            let laser_m = (laser.ranges_m[beam] < laser.max_range_m).then_some(laser.ranges_m[beam]);
            acc_eq6.add(&scan_eq6, line, laser_m, truth);
            acc_lut.add(&scan_lut, line, laser_m, truth);
        }
        let frame_pairs = &acc_eq6.laser[before..];
        if !frame_pairs.is_empty() {
            let mean = frame_pairs.iter().map(|(l, o)| (l - o).abs()).sum::<f64>() / frame_pairs.len() as f64;
            if mean > worst.1 {
                worst = (k, mean);
            }
        }
    }
    Ok(AccuracyReport {
        world: sim.world.name.clone(),
        robot: sim.robots[t.index].config.id.clone(),
        seed: sim.scenario.run.seed,
        params,
        frames: sim.frame_count,
        training_frames,
        training_pixels: trained.training_pixels,
        decision_used: trained.decision_used(),
        obstacle_pixels: trained.model.obstacles.total(),
        pixels_self_learned: own.as_ref().map_or(0, |l| l.pixels_learned),
        auto,
        free_bins: classifier.free_bins(),
        calibration_samples: trained.samples.len(),
        alpha_fit: trained.alpha_fit,
        lookup_knots: trained.lookup.radius_px.len(),
        classification,
        eq6: acc_eq6.comparison(),
        lookup: acc_lut.comparison(),
        eq6_laser_pairs: acc_eq6.laser.iter().map(|(r, o)| (*r, r - o)).collect(),
        lookup_laser_pairs: acc_lut.laser.iter().map(|(r, o)| (*r, r - o)).collect(),
        worst_frame: worst.0,
        worst_frame_mean_abs_m: worst.1,
        trained_classifier: classifier,
        trained_lookup: trained.lookup,
    })
}

/// The `online` protocol's learner: after each evaluated frame, the floor (and obstacle)
/// histogram forgets (the half-life) and learns that frame's pixels, and the classifier is
/// rebuilt with the rule the training segment chose.
pub(crate) struct OnlineLearner<'p> {
    params: &'p RangefinderConfig,
    training: TrainingPixels,
    model: ColourModel,
    decay: f64,
    pixels: Vec<[u8; 3]>,
}

impl<'p> OnlineLearner<'p> {
    pub(crate) fn new(camera: &Omnicam, params: &'p RangefinderConfig, trained: &Trained) -> Self {
        Self {
            params,
            training: TrainingPixels::new(camera, camera.geometry.packed_stride_bytes(), params.max_range_m),
            model: trained.model.clone(),
            decay: decay_per_frame(params.half_life_frames),
            pixels: Vec::new(),
        }
    }

    pub(crate) fn model(&self) -> &ColourModel {
        &self.model
    }

    pub(crate) fn learn(&mut self, frame: &[u8], laser: &LaserScan) -> Result<FreeSpaceClassifier, AccuracyError> {
        let margin_m = self.params.training_margin_m;
        self.model.decay(self.decay);
        self.pixels.clear();
        self.training
            .collect(frame, &laser_view(laser), margin_m, &mut self.pixels)?;
        self.model.floor.add_pixels(self.pixels.iter().copied());
        if self.model.uses_obstacles() {
            self.pixels.clear();
            self.training
                .collect_obstacles(frame, &laser_view(laser), margin_m, &mut self.pixels)?;
            self.model.obstacles.add_pixels(self.pixels.iter().copied());
        }
        Ok(self.model.classifier()?)
    }
}

/// Counts one frame's pixel classification (`floor_pixels`: pixel indices whose ray meets the
/// floor within range) against the renderer's labels.
fn count_classification(
    counts: &mut Classification,
    classifier: &FreeSpaceClassifier,
    frame: &[u8],
    labels: &[u8],
    floor_pixels: &[u32],
) {
    for &p in floor_pixels {
        let o = p as usize * omnicam::RGB_BYTES_PER_PIXEL;
        let free = classifier.is_free(frame[o], frame[o + 1], frame[o + 2]);
        let floor = labels[p as usize] == PixelLabel::Floor as u8;
        match (free, floor) {
            (true, true) => counts.true_free += 1,
            (true, false) => counts.false_free += 1,
            (false, true) => counts.missed_free += 1,
            (false, false) => counts.true_obstacle += 1,
        }
    }
}

#[derive(Default)]
struct Accumulator {
    laser: Vec<(f64, f64)>,
    truth: Vec<(f64, f64)>,
    flags: [u64; 4],
}

impl Accumulator {
    /// Compares one laser beam's scanline: only omnicam hits are measurements; the laser pair
    /// needs a laser return short of its maximum, the truth pair a boundary at all.
    fn add(&mut self, scan: &RangeScan, line: usize, laser_m: Option<f64>, truth_m: Option<f64>) {
        self.flags[scan.flag[line] as usize] += 1;
        if scan.flag[line] != BeamFlag::Hit {
            return;
        }
        let omni = scan.range_m[line];
        if let Some(l) = laser_m {
            self.laser.push((l, omni));
        }
        if let Some(t) = truth_m {
            self.truth.push((t, omni));
        }
    }

    fn comparison(&self) -> ModelComparison {
        ModelComparison {
            vs_laser: difference_stats(&self.laser),
            vs_truth: difference_stats(&self.truth),
            flags: self.flags,
        }
    }
}

/// Pixel indices whose ray would meet the floor within `max_m` (what the scanner looks at).
pub fn floor_pixels_within(camera: &Omnicam, max_m: f64) -> Vec<u32> {
    let g = camera.geometry;
    let mut out = Vec::new();
    for v in 0..g.height_px {
        for u in 0..g.width_px {
            if let Some((beta, _)) = camera.ray_of_pixel(f64::from(u) + 0.5, f64::from(v) + 0.5)
                && beta < std::f64::consts::FRAC_PI_2
                && camera.viewpoint_height_m * beta.tan() <= max_m
            {
                out.push(v * g.width_px + u);
            }
        }
    }
    out
}
