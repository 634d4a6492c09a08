//! The trainer's provisional selection (`provisional_frames`): an early model the full
//! selection replaces, on rendered frames of the small room.

use crate::tests::{ROOM, settings, stamp_ns, view};
use crate::{RangerCore, TrainerCore, TrainerOutput};
use proto::HistogramUpdate;
use world::{Simulation, parse_scenario};

/// The room, an automatic trainer (full selection on 8 frames, provisional on 4; `beside`: the
/// selections on a thread of their own) and a ranger.
fn room(beside: bool) -> (Simulation, TrainerCore, RangerCore) {
    let scenario = parse_scenario(ROOM, "small_room.toml").expect("scenario");
    let mut r = scenario.rangefinder.clone();
    r.probability_threshold = config::Threshold::Auto;
    let sim = Simulation::new(scenario);
    let camera = *sim.robots[0].camera();
    let mut s = settings(&r, 8, 0);
    s.auto = Some(r.selection_settings());
    s.provisional_frames = 4;
    s.select_beside = beside;
    let trainer = TrainerCore::new(s, camera).expect("trainer");
    let ranger = RangerCore::new("r1", camera.geometry, r.scanner_params());
    (sim, trainer, ranger)
}

/// Frame `k` through the trainer; its messages through the wire into the ranger.
fn step(sim: &mut Simulation, trainer: &mut TrainerCore, ranger: &mut RangerCore, k: u64) -> TrainerOutput {
    let g = sim.robots[0].camera().geometry;
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    sim.render_frame(0, k, &mut frame, g.packed_stride_bytes(), None)
        .expect("render");
    let laser = sim.laser_scan(0, k).expect("laser");
    let out = trainer
        .on_frame(&frame, &view(&laser), stamp_ns(sim, k))
        .expect("train");
    for update in out.increment.iter().chain(&out.full) {
        let back: HistogramUpdate = proto::decode(&proto::encode(update).expect("encode")).expect("decode");
        ranger.on_histogram(&back).expect("applies");
    }
    if let Some(c) = &out.calibration {
        ranger.on_calibration(c).expect("calibration");
    }
    out
}

#[test]
fn a_provisional_model_lets_rangers_scan_early_and_the_full_selection_replaces_it() {
    let (mut sim, mut trainer, mut ranger) = room(false);
    for k in 0..3 {
        let out = step(&mut sim, &mut trainer, &mut ranger, k);
        assert!(
            out.full.is_none() && out.selection.is_none(),
            "frame {k}: keeping frames"
        );
    }
    let out = step(&mut sim, &mut trainer, &mut ranger, 3);
    assert!(out.provisional, "the 4th frame: the provisional selection");
    assert!(
        matches!(out.selection, Some(Ok(_))),
        "{:?}",
        out.selection.map(|s| s.map(|_| ()))
    );
    // Four frames do not tune the false-positive filter: the provisional model scans with the
    // strictest candidate (issue 32).
    let chosen = out.selection.as_ref().and_then(|s| s.as_ref().ok()).map(|s| s.chosen);
    assert_eq!(
        chosen.map(|c| (c.nonfree_run, c.grouped_free)),
        Some((30, 4)),
        "{chosen:?}"
    );
    assert!(out.full.is_some() && out.calibration.as_ref().map(|c| c.version) == Some(1));
    assert_eq!(ranger.waiting_for(), None, "the ranger scans from the 4th frame on");
    let provisional_version = ranger.histogram_version();
    assert!(trainer.saved_state().expect("published").awaiting_selection);
    for k in 4..7 {
        let out = step(&mut sim, &mut trainer, &mut ranger, k);
        assert!(
            out.full.is_none() && out.increment.is_none() && out.selection.is_none(),
            "frame {k}"
        );
    }
    let out = step(&mut sim, &mut trainer, &mut ranger, 7);
    assert!(
        !out.provisional && matches!(out.selection, Some(Ok(_))),
        "the full selection on the 8th"
    );
    assert_eq!(
        out.calibration.as_ref().map(|c| c.version),
        Some(2),
        "a new calibration"
    );
    assert!(
        ranger.histogram_version() > provisional_version,
        "the full model is numbered after the provisional one"
    );
    // Trained on the 8 kept frames once each (the provisional 4 are not counted twice).
    let (mine, theirs) = (trainer.model(), ranger.model().expect("model"));
    assert_eq!(mine.floor.to_sparse().entries, theirs.floor.to_sparse().entries);
    assert_eq!(mine.floor.version(), theirs.floor.version());
    assert_eq!(trainer.rule_published(), theirs.rule);
    assert!(!trainer.saved_state().expect("published").awaiting_selection);
    let out = step(&mut sim, &mut trainer, &mut ranger, 8);
    assert!(
        out.increment.is_some(),
        "then increments, as without the provisional model"
    );
    assert_eq!(ranger.waiting_for(), None);
}

#[test]
fn a_trainer_restarted_on_a_provisional_model_still_runs_the_full_selection() {
    let (mut sim, mut trainer, mut ranger) = room(false);
    for k in 0..4 {
        step(&mut sim, &mut trainer, &mut ranger, k);
    }
    let state = trainer.saved_state().expect("the provisional model is saved");
    let state: crate::TrainerState = serde_json::from_str(&serde_json::to_string(&state).expect("json")).expect("json");
    assert!(state.awaiting_selection);
    let (_, mut restarted, _) = room(false);
    restarted.restore(&state).expect("restore");
    let before = ranger.histogram_version();
    let mut full = None;
    for k in 4..12 {
        let out = step(&mut sim, &mut restarted, &mut ranger, k);
        assert!(!out.provisional, "frame {k}: no second provisional model");
        if out.selection.is_some() {
            full = Some(k);
            assert!(out.full.is_some());
        }
    }
    assert_eq!(full, Some(11), "the full selection on 8 frames after the restart");
    assert!(ranger.histogram_version() > before, "numbered after the restored model");
    // A state file written before the field existed reads as not awaiting.
    let mut old = serde_json::to_value(&state).expect("json");
    old.as_object_mut().expect("object").remove("awaiting_selection");
    let old: crate::TrainerState = serde_json::from_value(old).expect("old state");
    assert!(!old.awaiting_selection);
}

#[test]
fn a_selection_beside_the_frames_keeps_them_coming_and_trains_the_chosen_model_on_all_kept() {
    let (mut sim, mut inside, mut inside_ranger) = room(false);
    let (_, mut beside, mut ranger) = room(true);
    let describe = |out: &TrainerOutput| match &out.selection {
        Some(Ok(s)) => Some((out.provisional, s.chosen.describe())),
        _ => None,
    };
    let mut chosen_inside = Vec::new();
    for k in 0..4 {
        chosen_inside.extend(describe(&step(&mut sim, &mut inside, &mut inside_ranger, k)));
    }
    // Beside: the frame that starts a selection returns at once, without it.
    for k in 0..4 {
        let out = step(&mut sim, &mut beside, &mut ranger, k);
        assert!(out.selection.is_none() && out.full.is_none(), "frame {k}");
    }
    assert_eq!(
        beside.selection_running(),
        Some(true),
        "the provisional selection runs beside"
    );
    // The frames go on until both results land (a bound, not a timing: a selection here takes
    // well under a second, more on a loaded test host).
    let (mut chosen_beside, mut full_started_with) = (Vec::new(), None);
    let mut k = 4;
    while chosen_beside.len() < 2 && k < 3_000 {
        let kept_before = beside.frames_kept();
        let out = step(&mut sim, &mut beside, &mut ranger, k);
        if beside.selection_running() == Some(false) && full_started_with.is_none() {
            full_started_with = Some(beside.frames_kept());
        }
        if let Some(chosen) = describe(&out) {
            assert!(out.full.is_some() && out.calibration.is_some(), "frame {k}");
            chosen_beside.push(chosen);
            if !out.provisional {
                let started = full_started_with.expect("the full selection ran beside");
                // Frames that come during a selection are kept, up to twice the warm-up (16),
                // and the chosen model holds every kept frame.
                let kept = kept_before + usize::from(kept_before < 16);
                assert_eq!(beside.frames_trained() as usize, kept, "frame {k}");
                assert!(
                    kept > started || started >= 16,
                    "frame {k}: {kept} kept, {started} selected on"
                );
            }
        }
        k += 1;
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(chosen_beside.len(), 2, "both selections landed by frame {k}");
    assert_eq!(
        chosen_beside[0], chosen_inside[0],
        "the provisional choice, on the same 4 frames"
    );
    let (mine, theirs) = (beside.model(), ranger.model().expect("model"));
    assert_eq!(mine.floor.to_sparse().entries, theirs.floor.to_sparse().entries);
    assert!(!beside.saved_state().expect("published").awaiting_selection);
    let out = step(&mut sim, &mut beside, &mut ranger, k);
    assert!(out.increment.is_some(), "then increments");
}
