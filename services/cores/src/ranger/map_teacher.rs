//! The fleet's map teaches the ranger its own camera's colours (issue 30, deliverable 1): the
//! map updates kept near the robot with their guards ([`super::map_labels`]), the robot's map
//! pose from the aggregator's corrections ([`super::map_pose`]), and every
//! `every_m` of driving a frame's pixels labelled from them (`rangefinder::map_teaching`) and added to
//! self-supervision's local histograms (floor and obstacle), which the scanning classifier is
//! fused with.

use super::RangerCore;
use super::map_labels::{MapLabelCounts, MapLabelSettings, MapLabels, MapUpdateRefused, PlaceBudget};
use pose::Pose2;
use proto::{FrameHeader, MapUpdate};
use rangefinder::map_teaching::{CellLabel, LabelScan, Labelled, MapTeachingSettings, TeachingPixels};

/// The map teaching's state.
#[derive(Debug, Clone)]
pub(super) struct MapTeacher {
    labels: MapLabels,
    budget: PlaceBudget,
    settings: MapTeachingSettings,
    every_m: f64,
    pub(super) pixels: Option<TeachingPixels>,
    labelled: Labelled,
    /// The odometry path driven so far (the labels' clock) and the last odometry position.
    path_m: f64,
    last_position: Option<(f64, f64)>,
    /// The path at the last frame labelled.
    last_taught_m: Option<f64>,
    /// Frames labelled.
    frames_taught: u64,
    /// Label beams cut short where the frame saw something the map has not (a mover).
    mover_beams_cut: u64,
}

/// A step of the odometry longer than this between two frames is a glitch, not driving, metres.
const MAX_STEP_M: f64 = 1.0;

impl MapTeacher {
    /// Adds the step to odometry position (x, y) to the path (a non-finite or implausibly long
    /// step is not driving).
    fn drove_to(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            return;
        }
        if let Some((px, py)) = self.last_position {
            let step = (x - px).hypot(y - py);
            if step <= MAX_STEP_M {
                self.path_m += step;
            }
        }
        self.last_position = Some((x, y));
    }
}

/// What map teaching did (for the ranger's report).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct MapTeachingCounts {
    /// Map updates taken, refused, tiles let go.
    pub updates: MapLabelCounts,
    /// Tiles held now.
    pub tiles_held: u64,
    /// Frames labelled from the map.
    pub frames_taught: u64,
    /// Pixels the map taught as floor.
    pub floor_pixels: u64,
    /// Pixels the map taught as obstacle.
    pub obstacle_pixels: u64,
    /// Labelled pixels refused by the cap per place.
    pub pixels_capped: u64,
    /// Label beams (of `MapTeachingSettings::beams` a frame) whose floor was cut short at a
    /// narrow boundary the frame saw and the map does not hold: a person, a robot, a forklift.
    #[serde(default)]
    pub mover_beams_cut: u64,
}

impl RangerCore {
    /// Also learns from the fleet's map (needs self-supervision's learner, which holds what is
    /// learned; without it nothing is taught). `every_m`: a frame is labelled at most once per
    /// this much driving.
    pub fn enable_map_teaching(&mut self, labels: MapLabelSettings, settings: MapTeachingSettings, every_m: f64) {
        self.teacher = Some(MapTeacher {
            labels: MapLabels::new(labels),
            budget: PlaceBudget::default(),
            settings,
            every_m,
            pixels: None,
            labelled: Labelled::default(),
            path_m: 0.0,
            last_position: None,
            last_taught_m: None,
            frames_taught: 0,
            mover_beams_cut: 0,
        });
        self.rebuild_floor_pixels();
    }

    /// Offers a map update (kept if map teaching is on and the update is well made).
    pub fn offer_map_update(&mut self, update: &MapUpdate) -> Result<(), MapUpdateRefused> {
        match &mut self.teacher {
            Some(t) => t.labels.offer(update),
            None => Ok(()),
        }
    }

    /// What map teaching did so far (`None`: off).
    pub fn map_teaching_counts(&self) -> Option<MapTeachingCounts> {
        let t = self.teacher.as_ref()?;
        let (floor_pixels, obstacle_pixels) = self.learner.as_ref().map_or((0, 0), |l| l.pixels_taught);
        Some(MapTeachingCounts {
            updates: t.labels.counts,
            tiles_held: t.labels.tiles_held() as u64,
            frames_taught: t.frames_taught,
            floor_pixels,
            obstacle_pixels,
            pixels_capped: t.budget.pixels_capped,
            mover_beams_cut: t.mover_beams_cut,
        })
    }

    /// Labels one frame (packed RGB8) from the map when due and teaches the learner (a failure
    /// is counted in `learn_failures`). Needs a map pose (a correction taken).
    pub(super) fn teach_from_map(&mut self, header: &FrameHeader, rgb: &[u8]) {
        let [x, y, yaw] = header.odometry_pose;
        let map_pose = self.map_pose.of(Pose2::new(x, y, yaw));
        let (Some(teacher), Some(learner), Some(model)) = (&mut self.teacher, &mut self.learner, &self.model) else {
            return;
        };
        teacher.drove_to(x, y);
        teacher.labels.set_now(teacher.path_m, map_pose.map(|p| (p.x_m, p.y_m)));
        let (Some(pose), Some(pixels)) = (map_pose, &teacher.pixels) else {
            return;
        };
        if teacher
            .last_taught_m
            .is_some_and(|at| teacher.path_m - at < teacher.every_m)
        {
            return;
        }
        teacher.last_taught_m = Some(teacher.path_m);
        let labels = &teacher.labels;
        let mut labeller = labels.labeller();
        let mut scan = LabelScan::cast(
            [pose.x_m, pose.y_m, pose.yaw_rad],
            self.params.max_range_m,
            &teacher.settings,
            |x, y| labeller.label(x, y),
        );
        // What moved in since the map was made (a person on a free cell) is not floor.
        teacher.mover_beams_cut += scan.guard_movers(&self.scan, &teacher.settings) as u64;
        let guards = *labels.settings();
        let reach_m = self.params.max_range_m + teacher.settings.obstacle_band_m;
        let mut window = teacher
            .budget
            .window((pose.x_m, pose.y_m), reach_m, teacher.path_m, &guards);
        let labelled = pixels.label(
            rgb,
            &scan,
            &teacher.settings,
            |_: CellLabel, x, y| {
                let (wx, wy) = pose.apply(f64::from(x), f64::from(y));
                window.allow(wx, wy)
            },
            &mut teacher.labelled,
        );
        teacher.budget.commit(window, &guards);
        if labelled.is_err() {
            self.learn_failures += 1;
            return;
        }
        teacher.frames_taught += 1;
        let taught = &teacher.labelled;
        if taught.floor.is_empty() && taught.obstacles.is_empty() {
            return;
        }
        if learner.teach(taught, model.layout()).is_err() {
            self.learn_failures += 1;
        }
    }

    /// The pixels the last frame labelled taught (tests).
    #[cfg(test)]
    pub(crate) fn last_labelled(&self) -> Option<&Labelled> {
        self.teacher.as_ref().map(|t| &t.labelled)
    }

    /// The teaching pixels of a new floor pixel table (a calibration).
    pub(super) fn set_teaching_pixels(&mut self, table: &rangefinder::footprint::FloorPixelTable) {
        if let Some(t) = &mut self.teacher {
            t.pixels = Some(TeachingPixels::new(table, t.settings.pixel_every));
        }
    }
}
