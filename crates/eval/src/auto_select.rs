//! Automatic parameters in the experiments: the trainer's first frames are rendered and handed
//! to [`rangefinder::selection::select`] — the same search the fleet's trainer runs (see there
//! for how candidates are scored).

use crate::experiment_error::{AccuracyError, laser_view};
use config::RangefinderConfig;
use rangefinder::selection::{Candidate, Scored, SelectionError, SelectionFrame, select};
use serde::Serialize;
use world::Simulation;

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
    /// `params` with the chosen colour space, rule, θ, N and K.
    pub fn applied_to(&self, params: &RangefinderConfig) -> RangefinderConfig {
        params.with_choice(&self.chosen)
    }
}

/// Chooses on the first `frames` frames of robot `robot`; the other fields of `params` (bins,
/// ranges) stay.
pub fn choose(
    sim: &mut Simulation,
    robot: usize,
    frames: u64,
    params: &RangefinderConfig,
) -> Result<AutoChoice, AccuracyError> {
    let camera = *sim.robots[robot].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let mut rgb = Vec::new();
    let mut lasers = Vec::new();
    for k in 0..frames {
        let mut frame = vec![0u8; g.packed_frame_bytes()];
        sim.render_frame(robot, k, &mut frame, stride, None)
            .map_err(|source| AccuracyError::Render { frame: k, source })?;
        rgb.push(frame);
        lasers.push(sim.laser_scan(robot, k).ok_or(AccuracyError::NoTrainer)?);
    }
    let odometry = &sim.robots[robot].odometry;
    let frames: Vec<SelectionFrame<'_>> = (rgb.iter().zip(&lasers).enumerate())
        .map(|(k, (rgb, laser))| SelectionFrame {
            rgb,
            laser: laser_view(laser),
            pose: odometry.get(k).copied(),
        })
        .collect();
    let selection = select(&camera, &frames, &params.selection_settings()).map_err(|e| match e {
        SelectionError::Training(e) => AccuracyError::Training(e),
        SelectionError::Histogram(e) => AccuracyError::Histogram(e),
        SelectionError::Scan(e) => AccuracyError::Scan(e),
        SelectionError::TooFewFrames(_) | SelectionError::NoCandidate => AccuracyError::NoCandidate,
    })?;
    Ok(AutoChoice {
        chosen: selection.chosen,
        score_m: selection.score_m,
        held_back_frames: selection.held_back_frames,
        candidates: selection.candidates,
    })
}
