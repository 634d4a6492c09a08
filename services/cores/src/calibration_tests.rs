//! The trainer's calibration at two frame rates on the same route (issue 32): samples in
//! distance bins, taken at most every 0.4 s, give the same table at 2 and 10 frames/s.

use crate::TrainerCore;
use crate::tests::{ROOM, settings, stamp_ns, view};
use rangefinder::{LookupTable, RangeModel};
use world::{Simulation, parse_scenario};

/// The small room's trainer route at `frame_rate_hz`, warm-up 4 learning frames (2 s): the calibration in use at
/// the end, how many versions were published, and how many frames were trained on (histogram
/// messages out).
fn table_at(frame_rate_hz: f64) -> (LookupTable, u64, usize) {
    let mut scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    scenario.run.frame_rate_hz = frame_rate_hz;
    let r = scenario.rangefinder.clone();
    let mut sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    // 4 learning frames (2 s) at either rate: the counts are the same, not scaled by the rate.
    let mut trainer = TrainerCore::new(settings(&r, 4, 2), camera).expect("trainer");
    let g = camera.geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let mut trained = 0;
    for k in 0..sim.frame_count {
        sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
            .expect("render");
        let laser = sim.laser_scan(0, k).expect("laser");
        let out = trainer
            .on_frame(&frame, &view(&laser), stamp_ns(&sim, k))
            .expect("frame");
        assert!(
            out.calibration_error.is_none(),
            "{frame_rate_hz} Hz frame {k}: {:?}",
            out.calibration_error
        );
        trained += usize::from(out.increment.is_some() || out.full.is_some());
    }
    let c = trainer.calibration().expect("calibrated");
    match crate::convert::range_model_of(&c.range_model) {
        RangeModel::Lookup(table) => (table, c.version, trained),
        other => panic!("a lookup table, not {other:?}"),
    }
}

#[test]
fn the_same_route_at_2_and_10_frames_per_second_gives_the_same_table() {
    let (slow, slow_versions, slow_trained) = table_at(2.0);
    let (fast, fast_versions, fast_trained) = table_at(10.0);
    // Learning frames: two a second at either rate (every frame at 2, every fifth at 10).
    assert!(
        slow_trained.abs_diff(fast_trained) <= 2,
        "trained on {slow_trained} frames at 2 Hz, {fast_trained} at 10 Hz"
    );
    // Compared at every radius from the nearest to the farthest distance of the band.
    let first = slow.radius_px[0].max(fast.radius_px[0]);
    let mut worst_m: f64 = 0.0;
    let mut r = first;
    while slow.distance_m(r).min(fast.distance_m(r)) <= 3.8 {
        let (a, b) = (slow.distance_m(r), fast.distance_m(r));
        worst_m = worst_m.max((a - b).abs() / (0.03 + 0.02 * a));
        r += 1.0;
    }
    eprintln!(
        "trained {slow_trained} / {fast_trained}, versions {slow_versions} / {fast_versions}; worst |2 Hz - 10 Hz| / (3 cm + 2 %) = {worst_m:.3} out to {r} px"
    );
    assert!(r > first + 50.0, "compared out to {r} px only");
    assert!(
        worst_m <= 1.0,
        "the tables differ by more than 3 cm + 2 % of the distance: {worst_m:.3} of it"
    );
}
