//! What a ranger's CPU per frame is made of (issue 30's cost target): the default fleet's
//! trainer (`scenarios/fleet.toml`, its automatic selection, its half-life) trained on its own
//! rendered frames, its increments and full models through the wire into r1's `RangerCore`
//! (self-supervision and competence as configured, and once without them); then, timed: one
//! increment applied, one frame scanned,
//! and one frame with one increment before it (the trainer publishes one per frame, so at a
//! shared frame rate this is a ranger's work per frame).
//! Run: `cargo bench -p service_cores --bench ranger_updates`.
#![allow(clippy::expect_used, clippy::print_stdout)] // a benchmark of a shipped scenario: failing loudly and printing are its job

use config::Role;
use criterion::{Criterion, criterion_group, criterion_main};
use proto::{FrameHeader, HistogramUpdate};
use rangefinder::LaserScanView;
use service_cores::{RangerCore, TrainerCore, TrainerSettings};
use std::hint::black_box;
use std::time::{Duration, Instant};
use world::{Simulation, parse_scenario};

const FLEET: &str = include_str!("../../../scenarios/fleet.toml");
/// Trainer frames before the increments are recorded (the selection runs on the first 30).
const TRAINED_FRAMES: u64 = 40;
const RECORDED: u64 = 40;

/// The simulated stamp of frame `k`, nanoseconds.
fn stamp_ns(sim: &world::Simulation, k: u64) -> u64 {
    (sim.frame_time_s(k) * 1e9).round() as u64
}

fn view(s: &world::LaserScan) -> LaserScanView<'_> {
    LaserScanView {
        angle_min_rad: s.angle_min_rad,
        angle_increment_rad: s.angle_increment_rad,
        ranges_m: &s.ranges_m,
        max_range_m: s.max_range_m,
    }
}

/// The ranger as it stands after the trainer's first frames, and the next increments.
struct Setup {
    full: HistogramUpdate,
    calibration: proto::CameraCalibration,
    increments: Vec<HistogramUpdate>,
    frames: Vec<(FrameHeader, Vec<u8>)>,
    sim: Simulation,
    ranger_index: usize,
}

fn wire(update: &HistogramUpdate) -> HistogramUpdate {
    proto::decode(&proto::encode(update).expect("encode")).expect("decode")
}

fn setup() -> Setup {
    let scenario = parse_scenario(FLEET, "fleet.toml").expect("scenario");
    let r = scenario.rangefinder.clone();
    let f = scenario.fleet.clone();
    let trainer_index = scenario
        .robots
        .iter()
        .position(|b| b.role == Role::Trainer)
        .expect("a trainer");
    let ranger_index = scenario
        .robots
        .iter()
        .position(|b| b.role == Role::Ranger)
        .expect("a ranger");
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[trainer_index].camera();
    let settings = TrainerSettings {
        provisional_frames: 0,
        select_beside: false,
        ..TrainerSettings::of_config(&r, &f, "t1", "cam")
    };
    let mut trainer = TrainerCore::new(settings, camera).expect("trainer");
    let g = camera.geometry;
    let (mut full, mut calibration, mut increments) = (None, None, Vec::new());
    for k in 0..TRAINED_FRAMES + RECORDED {
        let mut frame = vec![0u8; g.packed_frame_bytes()];
        sim.render_frame(trainer_index, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(trainer_index, k).expect("laser");
        let out = trainer
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("train");
        if k < TRAINED_FRAMES {
            full = out.full.map(|u| wire(&u)).or(full);
        } else {
            increments.extend(out.increment.map(|u| wire(&u)));
        }
        calibration = out.calibration.or(calibration);
    }
    let full = full.expect("a full model");
    // Only increments that follow the full model in version order.
    increments.retain(|u| u.version > full.version);
    let ranger_camera = *sim.robots[ranger_index].camera();
    let rg = ranger_camera.geometry;
    let frames = (0..8u64)
        .map(|k| {
            let mut pixels = vec![0u8; rg.packed_frame_bytes()];
            sim.render_frame(ranger_index, 20 + k, &mut pixels, rg.packed_stride_bytes(), None)
                .expect("render");
            let mut header = FrameHeader::rgb8("r1", k, k * 100_000_000, rg.width_px, rg.height_px);
            header.odometry_pose = [0.1 * k as f64, 0.0, 0.0];
            (header, pixels)
        })
        .collect();
    Setup {
        full,
        calibration: calibration.expect("a calibration"),
        increments,
        frames,
        sim,
        ranger_index,
    }
}

impl Setup {
    /// The ranger, with its footprint (self-supervision and competence, as configured) or not.
    fn ranger(&self, footprint: bool) -> RangerCore {
        let scenario = parse_scenario(FLEET, "fleet.toml").expect("scenario");
        let r = scenario.rangefinder;
        let camera = *self.sim.robots[self.ranger_index].camera();
        let mut ranger = RangerCore::new("r1", camera.geometry, r.scanner_params());
        if let Some(s) = r.self_supervision().filter(|_| footprint) {
            ranger.enable_self_supervision(s).expect("self-supervision");
            ranger.set_competence_threshold(r.competence_threshold);
        }
        ranger.on_histogram(&self.full).expect("full");
        ranger.on_calibration(&self.calibration).expect("calibration");
        ranger
    }

    /// Times `iters` frames, each after `increments_per_frame` increments (re-versioned in
    /// order so that every one is taken).
    fn time(&self, iters: u64, increments_per_frame: u64, scan: bool) -> Duration {
        self.time_with(iters, increments_per_frame, scan, true)
    }

    fn time_with(&self, iters: u64, increments_per_frame: u64, scan: bool, footprint: bool) -> Duration {
        let mut ranger = self.ranger(footprint);
        let mut version = self.full.version;
        let mut spent = Duration::ZERO;
        for i in 0..iters {
            let frame = &self.frames[(i % self.frames.len() as u64) as usize];
            let updates: Vec<HistogramUpdate> = (0..increments_per_frame)
                .map(|j| {
                    version += 1;
                    let k = (i * increments_per_frame + j) as usize % self.increments.len();
                    HistogramUpdate {
                        version,
                        ..self.increments[k].clone()
                    }
                })
                .collect();
            let started = Instant::now();
            for u in &updates {
                ranger.on_histogram(u).expect("increment");
            }
            if scan {
                black_box(ranger.scan_frame(&frame.0, &frame.1).expect("scan"));
            }
            spent += started.elapsed();
        }
        spent
    }
}

fn bench(c: &mut Criterion) {
    let s = setup();
    let entries: usize = s
        .increments
        .iter()
        .map(|u| u.entries.len() + u.obstacle_entries.len())
        .sum();
    println!(
        "{} increments recorded, {:.0} bin entries each on average; model {:?} {} bins",
        s.increments.len(),
        entries as f64 / s.increments.len() as f64,
        s.full.colour_space,
        s.full.bins_per_channel
    );
    let mut group = c.benchmark_group("ranger");
    group.sample_size(20);
    group.bench_function("one_increment", |b| b.iter_custom(|iters| s.time(iters, 1, false)));
    group.bench_function("one_frame", |b| b.iter_custom(|iters| s.time(iters, 0, true)));
    group.bench_function("one_frame_without_footprint", |b| {
        b.iter_custom(|iters| s.time_with(iters, 0, true, false))
    });
    group.bench_function("one_frame_after_one_increment", |b| {
        b.iter_custom(|iters| s.time(iters, 1, true))
    });
    group.bench_function("one_frame_after_five_increments", |b| {
        b.iter_custom(|iters| s.time(iters, 5, true))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
