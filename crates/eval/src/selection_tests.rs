//! The automatic selection when the trainer's warm-up frames are all beside one crate (issue
//! 32): its choice, scanned on frames along the whole route, must range within 10 % of the
//! choice made on the usual warm-up.

use crate::accuracy::laser_view;
use rangefinder::selection::{GOOD_HIT_M, MISS_COST_M, Selection, SelectionFrame, select};
use rangefinder::{BeamFlag, PolarScanner, RangeModel, RangeScan, scanline_of};
use world::{LaserScan, Simulation, parse_scenario};

const FLEET: &str = include_str!("../../../scenarios/fleet.toml");

/// The shipped fleet's world and trainer at `frame_rate_hz`.
fn fleet_at(frame_rate_hz: f64) -> Simulation {
    let mut scenario = parse_scenario(FLEET, "fleet.toml").expect("fleet scenario");
    scenario.run.frame_rate_hz = frame_rate_hz;
    scenario.robots.retain(|r| r.id == "t1");
    Simulation::new(scenario)
}

fn frames_of(sim: &mut Simulation, frames: impl Iterator<Item = u64>) -> Vec<(Vec<u8>, LaserScan)> {
    let g = sim.robots[0].camera().geometry;
    frames
        .map(|k| {
            let mut rgb = vec![0u8; g.packed_frame_bytes()];
            sim.render_frame(0, k, &mut rgb, g.packed_stride_bytes(), None)
                .expect("render");
            (rgb, sim.laser_scan(0, k).expect("laser"))
        })
        .collect()
}

fn choose(sim: &Simulation, frames: &[(Vec<u8>, LaserScan)]) -> Selection {
    choose_at(sim, frames, None)
}

/// The selection on `frames`, given the poses of frames `first..` if `first` is given.
fn choose_at(sim: &Simulation, frames: &[(Vec<u8>, LaserScan)], first: Option<usize>) -> Selection {
    let frames: Vec<SelectionFrame<'_>> = (frames.iter().enumerate())
        .map(|(k, (rgb, laser))| SelectionFrame {
            rgb,
            laser: laser_view(laser),
            pose: first.map(|first| sim.robots[0].odometry[first + k]),
        })
        .collect();
    let settings = sim.scenario.rangefinder.selection_settings();
    select(sim.robots[0].camera(), &frames, &settings).expect("a selection")
}

/// A selection's model and table, ready to scan robot 0's frames.
struct Chosen {
    params: rangefinder::ScannerParams,
    model: RangeModel,
    scanner: PolarScanner,
    classifier: rangefinder::FreeSpaceClassifier,
}

impl Chosen {
    fn of(sim: &Simulation, s: &Selection) -> Self {
        let g = sim.robots[0].camera().geometry;
        let params = sim.scenario.rangefinder.with_choice(&s.chosen).scanner_params();
        let model = RangeModel::Lookup(s.table.clone());
        let scanner = PolarScanner::new(g, g.packed_stride_bytes(), &model, params).expect("scanner");
        let classifier = s.model.classifier().expect("classifier");
        Self {
            params,
            model,
            scanner,
            classifier,
        }
    }

    fn scan(&self, rgb: &[u8], out: &mut RangeScan) {
        let mut radii = Vec::new();
        self.scanner
            .scan(rgb, &self.classifier, &self.model, &mut radii, out)
            .expect("scan");
    }
}

/// The selection's model and table on `frames`, scored as the selection scores held-back
/// beams: |laser − omnicam| on hits, [`MISS_COST_M`] for a beam the laser sees and the omnicam
/// does not; and the share of good hits.
fn range_error_m(sim: &Simulation, s: &Selection, frames: &[(Vec<u8>, LaserScan)]) -> (f64, f64) {
    let chosen = Chosen::of(sim, s);
    let p = chosen.params;
    let mut scan = RangeScan::default();
    let (mut error_m, mut beams, mut good) = (0.0, 0usize, 0usize);
    for (rgb, laser) in frames {
        chosen.scan(rgb, &mut scan);
        let view = laser_view(laser);
        for (beam, &laser_m) in laser.ranges_m.iter().enumerate() {
            if laser_m < p.min_range_m || laser_m > p.max_range_m {
                continue;
            }
            let line = scanline_of(view.bearing_rad(beam), scan.len());
            let e = match scan.flag[line] {
                BeamFlag::Hit => (laser_m - scan.range_m[line]).abs(),
                _ => MISS_COST_M,
            };
            good += usize::from(e <= GOOD_HIT_M);
            error_m += e;
            beams += 1;
        }
    }
    (error_m / beams.max(1) as f64, good as f64 / beams.max(1) as f64)
}

/// The selection's model and table on frames `frames` of robot 0: mean |truth − omnicam| over
/// the hits inside the band (the simulator's first boundary on each scanline's bearing).
fn truth_error_m(sim: &mut Simulation, s: &Selection, frames: impl Iterator<Item = u64>) -> f64 {
    let chosen = Chosen::of(sim, s);
    let g = sim.robots[0].camera().geometry;
    let mut scan = RangeScan::default();
    let (mut scratch, mut hits) = (world::scene::CastScratch::default(), Vec::new());
    let (mut error_m, mut n) = (0.0, 0usize);
    let mut rgb = vec![0u8; g.packed_frame_bytes()];
    for k in frames {
        sim.render_frame(0, k, &mut rgb, g.packed_stride_bytes(), None)
            .expect("render");
        chosen.scan(&rgb, &mut scan);
        let pose = sim.true_pose(0, k);
        for (line, &bearing) in scan.bearing_rad.iter().enumerate() {
            let truth = world::ground_truth_range(&sim.world, pose, bearing, 1e3, &mut scratch, &mut hits);
            if let (BeamFlag::Hit, Some(truth)) = (scan.flag[line], truth) {
                error_m += (truth - scan.range_m[line]).abs();
                n += 1;
            }
        }
    }
    error_m / n.max(1) as f64
}

#[test]
fn hedges_the_laser_sees_through_do_not_spoil_the_choice_when_the_frames_have_poses() {
    // The park's hedges let half the laser's beams through: without poses the candidates are
    // calibrated on and judged by the laser's ranges through them.
    let scenario = include_str!("../../../scenarios/park_see_through.toml");
    let mut sim = Simulation::new(parse_scenario(scenario, "park_see_through.toml").expect("park scenario"));
    let warm_up = frames_of(&mut sim, 0..40);
    let blind = choose_at(&sim, &warm_up, None);
    let placed = choose_at(&sim, &warm_up, Some(0));
    let along = || (40..400).step_by(24);
    let (blind_m, placed_m) = (
        truth_error_m(&mut sim, &blind, along()),
        truth_error_m(&mut sim, &placed, along()),
    );
    eprintln!(
        "without poses: {} ({:.4} m held back), {blind_m:.4} m against the truth; with poses: {} ({:.4} m), \
         {placed_m:.4} m",
        blind.chosen.describe(),
        blind.score_m,
        placed.chosen.describe(),
        placed.score_m
    );
    assert!(placed_m < 0.05, "with poses {placed_m:.4} m against the truth");
    assert!(
        placed_m < 0.5 * blind_m,
        "with poses {placed_m:.4} m, without {blind_m:.4} m"
    );
}

#[test]
fn a_warm_up_beside_one_crate_selects_within_ten_percent_of_the_usual_warm_up() {
    // The usual warm-up: the first 30 frames at 2 frames/s (x 3.0 to 11.7 m along y = 3 m).
    let mut usual = fleet_at(2.0);
    let usual_frames = frames_of(&mut usual, 0..30);
    // Beside the crate (x 6.0-7.6 m, y 0.3-1.4 m): 30 frames at 10 frames/s from x = 5.9 m,
    // the case that chose at 34-38 cm when eq. 6 continued a table fitted out to 2.5 m.
    let mut crate_sim = fleet_at(10.0);
    let start = (((5.9 - 3.0) / 0.6) * 10.0_f64).round() as u64;
    let crate_frames = frames_of(&mut crate_sim, start..start + 30);
    let usual_choice = choose(&usual, &usual_frames);
    let crate_choice = choose(&crate_sim, &crate_frames);
    // Judged on the same frames, every 6 s along the first 84 s of the route (its first three
    // legs: the open hall, the far end, the return).
    let along = frames_of(&mut usual, (0..15).map(|i| i * 12));
    let (usual_m, usual_good) = range_error_m(&usual, &usual_choice, &along);
    let (crate_m, crate_good) = range_error_m(&usual, &crate_choice, &along);
    eprintln!(
        "usual: {} at {:.4} m, along the route {usual_m:.4} m ({usual_good:.3} good); beside the crate: {} at {:.4} m, \
         along the route {crate_m:.4} m ({crate_good:.3} good)",
        usual_choice.chosen.describe(),
        usual_choice.score_m,
        crate_choice.chosen.describe(),
        crate_choice.score_m,
    );
    assert!(
        crate_m <= 1.1 * usual_m,
        "beside the crate {crate_m:.4} m against {usual_m:.4} m along the route"
    );
    // Eq. 6 beyond a table fitted out to 2.5 m scored 0.34 m here (chromaticity, 0.84 m along
    // the route); the mirror model beyond the samples leaves the held-back misses only.
    assert!(
        crate_choice.score_m < 0.2,
        "its own score: {:.4} m",
        crate_choice.score_m
    );
}
