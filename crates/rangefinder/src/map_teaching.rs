//! Labels from the fleet's map (beyond the paper, issue 30): a camera-only robot that knows
//! where it stands in the map labels its own pixels with what the map says of their floor
//! point, as the trainer labels its pixels with its laser (§3.1.1). The map is cast like a laser
//! from the robot's map pose ([`LabelScan`]): along each bearing, floor out to the first cell
//! the map does not call floor, and the first obstacle if that cell is one. A pixel whose
//! floor point lies short of that (by `margin_m`) is a floor sample of this camera; one whose
//! floor point lies beyond an obstacle (by `margin_m`, within `obstacle_band_m`: a pixel far
//! beyond a low obstacle shows the floor behind it) shows the obstacle. The colours are the
//! camera's own: what its model should call free and what not.
//!
//! Which cells the map may label (confidence, how long they have held, who made them) is the
//! caller's: a label function, so that this stays free of the map's storage.

use crate::TrainingError;
use crate::footprint::FloorPixelTable;
use crate::scan::{BeamFlag, RangeScan};
use std::f64::consts::TAU;

/// What the map says of one floor point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellLabel {
    /// Confidently free.
    Floor,
    /// Confidently occupied.
    Obstacle,
    /// Neither, or not to be taught from.
    Unknown,
}

/// How the map is cast and its pixels labelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapTeachingSettings {
    /// Bearings cast, evenly over the full circle.
    pub beams: usize,
    /// Step along a bearing, metres (a map cell: a diagonal may skip a corner cell, which
    /// only ends the floor a cell later or sooner).
    pub step_m: f64,
    /// Floor pixels stop this short of the first non-floor cell, and obstacle pixels start this
    /// far beyond the obstacle, metres (the map pose's error and the cell size).
    pub margin_m: f64,
    /// Obstacle pixels end this far beyond the obstacle, metres.
    pub obstacle_band_m: f64,
    /// Floor points nearer the robot than this are never taught, metres (its own body).
    pub min_distance_m: f64,
    /// Every this many of the camera's floor pixels is labelled.
    pub pixel_every: usize,
    /// Where the floor ends at a cell neither free nor occupied, an obstacle this little
    /// farther on is still the obstacle the floor ended at (a wall's face is often a cell of
    /// mixed evidence before its confident cells), metres.
    pub lookahead_m: f64,
    /// Where this frame's own scan sees a boundary well short of the map's floor over a span
    /// at most this wide (a person, a robot, a forklift end on: something that moved in since
    /// the map was made), that span teaches no floor beyond the boundary, metres. A wider span
    /// is the ranger's model failing on the floor, which is what the map is there to teach.
    pub mover_width_m: f64,
}

impl Default for MapTeachingSettings {
    fn default() -> Self {
        Self {
            beams: 180,
            step_m: 0.05,
            margin_m: 0.15,
            obstacle_band_m: 0.4,
            min_distance_m: 0.35,
            pixel_every: 8,
            lookahead_m: 0.15,
            mover_width_m: 1.5,
        }
    }
}

/// What the map says along each bearing from one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelScan {
    /// Floor is known out to this distance per beam, metres.
    floor_to_m: Vec<f32>,
    /// The first obstacle per beam, metres (NaN: none before the floor ended).
    obstacle_m: Vec<f32>,
}

impl LabelScan {
    /// Casts `label` (world x, y metres → label) from `pose` (world x m, y m, yaw rad) out to
    /// `max_distance_m` plus the obstacle band.
    pub fn cast(
        pose: [f64; 3],
        max_distance_m: f64,
        settings: &MapTeachingSettings,
        mut label: impl FnMut(f64, f64) -> CellLabel,
    ) -> Self {
        let beams = settings.beams.max(1);
        let reach_m = max_distance_m + settings.obstacle_band_m;
        let step_m = settings.step_m.max(0.005);
        let steps = (reach_m / step_m).ceil() as usize;
        let mut scan = Self {
            floor_to_m: vec![0.0; beams],
            obstacle_m: vec![f32::NAN; beams],
        };
        if !pose.iter().all(|v| v.is_finite()) {
            return scan;
        }
        for b in 0..beams {
            let (sin, cos) = (pose[2] + b as f64 * TAU / beams as f64).sin_cos();
            let mut floor_to = reach_m;
            let ahead = (settings.lookahead_m.max(0.0) / step_m).round() as usize;
            let mut at = |d: f64| label(pose[0] + d * cos, pose[1] + d * sin);
            for k in 1..=steps {
                let d = k as f64 * step_m;
                match at(d) {
                    CellLabel::Floor => continue,
                    CellLabel::Obstacle => scan.obstacle_m[b] = d as f32,
                    CellLabel::Unknown => {
                        // The first cell that is not unknown within the lookahead.
                        let next = (1..=ahead)
                            .map(|j| (k + j) as f64 * step_m)
                            .map(|d| (d, at(d)))
                            .find(|(_, l)| *l != CellLabel::Unknown);
                        if let Some((d_obstacle, CellLabel::Obstacle)) = next {
                            scan.obstacle_m[b] = d_obstacle as f32;
                        }
                    }
                }
                floor_to = d;
                break;
            }
            scan.floor_to_m[b] = floor_to as f32;
        }
        scan
    }

    /// Leaves out what moved in: where `own` (this frame's scan, bearings from forward) sees a
    /// boundary at least two margins short of the map's floor, over a run of bearings whose
    /// width at the boundary is at most `mover_width_m`, the floor ends at the boundary and
    /// no obstacle is named. Returns the beams so cut.
    pub fn guard_movers(&mut self, own: &RangeScan, settings: &MapTeachingSettings) -> usize {
        let beams = self.floor_to_m.len();
        if own.is_empty() || beams == 0 {
            return 0;
        }
        let dtheta = TAU / beams as f64;
        // The own scan's boundary per label beam (NaN: none short of the map's floor).
        let short: Vec<f64> = (0..beams)
            .map(|b| {
                let d = own_boundary_m(own, b as f64 * dtheta);
                let floor_to = f64::from(self.floor_to_m[b]);
                if d.is_finite() && d < floor_to - 2.0 * settings.margin_m {
                    d
                } else {
                    f64::NAN
                }
            })
            .collect();
        // Runs of short beams, around the circle: start at a beam that is not short.
        let Some(start) = (0..beams).find(|&b| short[b].is_nan()) else {
            return 0; // short all round: the model fails everywhere, the map teaches
        };
        let mut cut = 0;
        let mut run: Vec<usize> = Vec::new();
        for k in 1..=beams {
            let b = (start + k) % beams;
            if short[b].is_finite() {
                run.push(b);
                continue;
            }
            let width_m: f64 = run.iter().map(|&i| short[i] * dtheta).sum();
            if !run.is_empty() && width_m <= settings.mover_width_m {
                for &i in &run {
                    self.floor_to_m[i] = short[i] as f32;
                    self.obstacle_m[i] = f32::NAN;
                }
                cut += run.len();
            }
            run.clear();
        }
        cut
    }

    fn beam_of(&self, bearing_rad: f64) -> usize {
        let beams = self.floor_to_m.len();
        ((bearing_rad.rem_euclid(TAU) / TAU * beams as f64).round() as usize) % beams
    }

    /// Whether a floor point (distance, bearing from forward) is floor, an obstacle's pixel,
    /// or neither by this scan.
    pub fn label(&self, distance_m: f64, bearing_rad: f64, settings: &MapTeachingSettings) -> CellLabel {
        let b = self.beam_of(bearing_rad);
        let (floor_to, obstacle) = (f64::from(self.floor_to_m[b]), f64::from(self.obstacle_m[b]));
        if distance_m >= settings.min_distance_m && distance_m < floor_to - settings.margin_m {
            CellLabel::Floor
        } else if obstacle.is_finite()
            && distance_m > obstacle + settings.margin_m
            && distance_m < obstacle + settings.obstacle_band_m
        {
            CellLabel::Obstacle
        } else {
            CellLabel::Unknown
        }
    }
}

/// The boundary `own` sees at a bearing (its nearest beam), metres; NaN if it sees none.
fn own_boundary_m(own: &RangeScan, bearing_rad: f64) -> f64 {
    let nearest = own
        .bearing_rad
        .iter()
        .enumerate()
        .map(|(i, b)| {
            (
                i,
                (b - bearing_rad + std::f64::consts::PI).rem_euclid(TAU) - std::f64::consts::PI,
            )
        })
        .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
    match nearest {
        // A hit the outlier rejection refused is still a boundary the colours saw: a person
        // is narrow, and narrow is what the rejection refuses.
        Some((i, _)) if matches!(own.flag[i], BeamFlag::Hit | BeamFlag::Min | BeamFlag::Rejected) => own.range_m[i],
        _ => f64::NAN,
    }
}

/// A camera's floor pixels to be labelled (every `pixel_every`-th of a [`FloorPixelTable`]),
/// with their floor point's distance and bearing, made once per calibration.
#[derive(Debug, Clone)]
pub struct TeachingPixels {
    /// (byte offset, distance m, bearing rad, x m forward, y m left) per pixel.
    pixels: Vec<(u32, f32, f32, f32, f32)>,
    needed_bytes: usize,
}

/// A frame's labelled pixels, in its own camera's colours.
#[derive(Debug, Clone, Default)]
pub struct Labelled {
    /// Pixels over floor.
    pub floor: Vec<[u8; 3]>,
    /// Pixels showing an obstacle.
    pub obstacles: Vec<[u8; 3]>,
}

impl TeachingPixels {
    /// The pixels of `table` to label.
    pub fn new(table: &FloorPixelTable, every: usize) -> Self {
        let pixels = table
            .pixels()
            .step_by(every.max(1))
            .map(|(offset, x, y)| {
                let (x64, y64) = (f64::from(x), f64::from(y));
                (offset, x64.hypot(y64) as f32, y64.atan2(x64) as f32, x, y)
            })
            .collect();
        Self {
            pixels,
            needed_bytes: table.needed_bytes(),
        }
    }

    /// Pixels to label.
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// True if the camera has no floor pixels to label.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Labels one frame's pixels by `scan`; `keep(label, x m forward, y m left)` may still
    /// refuse each labelled pixel (a place that has taught enough). Clears `out` first.
    pub fn label(
        &self,
        frame: &[u8],
        scan: &LabelScan,
        settings: &MapTeachingSettings,
        mut keep: impl FnMut(CellLabel, f32, f32) -> bool,
        out: &mut Labelled,
    ) -> Result<(), TrainingError> {
        if frame.len() < self.needed_bytes {
            return Err(TrainingError::FrameSize {
                actual: frame.len(),
                needed: self.needed_bytes,
            });
        }
        out.floor.clear();
        out.obstacles.clear();
        for &(offset, d, bearing, x, y) in &self.pixels {
            let label = scan.label(f64::from(d), f64::from(bearing), settings);
            if label == CellLabel::Unknown || !keep(label, x, y) {
                continue;
            }
            let o = offset as usize;
            let rgb = [frame[o], frame[o + 1], frame[o + 2]];
            match label {
                CellLabel::Floor => out.floor.push(rgb),
                _ => out.obstacles.push(rgb),
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world with a wall at x = 2 m (occupied 2.0..2.2), unknown beyond it, floor elsewhere.
    fn wall(x: f64, _y: f64) -> CellLabel {
        if (2.0..2.2).contains(&x) {
            CellLabel::Obstacle
        } else if x > 2.2 {
            CellLabel::Unknown
        } else {
            CellLabel::Floor
        }
    }

    #[test]
    fn the_cast_finds_the_wall_ahead_and_open_floor_behind() {
        let s = MapTeachingSettings::default();
        let scan = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, wall);
        // Ahead: floor to the wall, the wall's pixels just beyond it, nothing far beyond.
        assert_eq!(scan.label(1.0, 0.0, &s), CellLabel::Floor);
        assert_eq!(scan.label(1.9, 0.0, &s), CellLabel::Unknown, "within the margin");
        assert_eq!(scan.label(2.3, 0.0, &s), CellLabel::Obstacle);
        assert_eq!(scan.label(2.6, 0.0, &s), CellLabel::Unknown, "beyond the band");
        // Behind (bearing π): floor as far as the camera sees; under the robot: nothing.
        assert_eq!(scan.label(3.5, std::f64::consts::PI, &s), CellLabel::Floor);
        assert_eq!(scan.label(0.2, std::f64::consts::PI, &s), CellLabel::Unknown);
    }

    #[test]
    fn the_cast_turns_with_the_robot_and_moves_with_it() {
        let s = MapTeachingSettings::default();
        // Facing +y from (1, 0): the wall is to the robot's right (bearing −π/2), 1 m away.
        let scan = LabelScan::cast([1.0, 0.0, std::f64::consts::FRAC_PI_2], 3.8, &s, wall);
        assert_eq!(scan.label(1.3, -std::f64::consts::FRAC_PI_2, &s), CellLabel::Obstacle);
        assert_eq!(scan.label(0.6, -std::f64::consts::FRAC_PI_2, &s), CellLabel::Floor);
        assert_eq!(scan.label(3.0, 0.0, &s), CellLabel::Floor);
    }

    #[test]
    fn a_wall_behind_a_thin_band_of_mixed_evidence_is_still_the_wall() {
        let s = MapTeachingSettings::default();
        // Unknown 1.9..2.0 (the wall's face), the wall 2.0..2.2.
        let scan = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, |x, y| {
            if (1.9..2.0).contains(&x) {
                CellLabel::Unknown
            } else {
                wall(x, y)
            }
        });
        assert_eq!(scan.label(1.5, 0.0, &s), CellLabel::Floor);
        assert_eq!(scan.label(2.3, 0.0, &s), CellLabel::Obstacle);
        // A band wider than the lookahead: the floor ends, no obstacle is named.
        let wide = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, |x, y| {
            if (1.5..2.0).contains(&x) {
                CellLabel::Unknown
            } else {
                wall(x, y)
            }
        });
        assert_eq!(wide.label(2.3, 0.0, &s), CellLabel::Unknown);
    }

    /// A 360-beam scan that sees nothing, but a boundary at `range_m` over bearings `from..=to`
    /// degrees.
    fn own_scan(range_m: f64, from_deg: i32, to_deg: i32) -> RangeScan {
        let mut scan = RangeScan {
            bearing_rad: (0..360).map(|d| f64::from(d).to_radians()).collect(),
            range_m: vec![3.8; 360],
            flag: vec![BeamFlag::Max; 360],
            hit_radius_px: vec![f64::NAN; 360],
        };
        for d in from_deg..=to_deg {
            let i = d.rem_euclid(360) as usize;
            scan.range_m[i] = range_m;
            scan.flag[i] = BeamFlag::Hit;
        }
        scan
    }

    #[test]
    fn a_narrow_boundary_the_map_does_not_hold_teaches_no_floor_beyond_it() {
        let s = MapTeachingSettings::default();
        let open = |_: f64, _: f64| CellLabel::Floor;
        // A person 2 m ahead, 15° wide (0.52 m): the floor before it teaches, beyond it not.
        let mut scan = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, open);
        let cut = scan.guard_movers(&own_scan(2.0, -7, 7), &s);
        assert!((6..=9).contains(&cut), "{cut} beams cut");
        assert_eq!(scan.label(1.5, 0.0, &s), CellLabel::Floor);
        assert_eq!(scan.label(2.5, 0.0, &s), CellLabel::Unknown);
        assert_eq!(scan.label(2.5, 0.1, &s), CellLabel::Unknown);
        assert_eq!(scan.label(2.5, std::f64::consts::FRAC_PI_2, &s), CellLabel::Floor);
        // A boundary 120° wide (4 m at 2 m): the ranger's model fails on the floor there,
        // which is what the map teaches; nothing is cut.
        let mut wide = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, open);
        assert_eq!(wide.guard_movers(&own_scan(2.0, -60, 60), &s), 0);
        assert_eq!(wide.label(2.5, 0.0, &s), CellLabel::Floor);
        // Short all round: nothing is cut either.
        let mut round = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, open);
        assert_eq!(round.guard_movers(&own_scan(1.0, 0, 359), &s), 0);
        // A boundary where the map's floor ends anyway (a wall): not a mover.
        let mut at_wall = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, wall);
        assert_eq!(at_wall.guard_movers(&own_scan(1.95, -7, 7), &s), 0);
        assert_eq!(at_wall.label(2.3, 0.0, &s), CellLabel::Obstacle);
        // A person in front of the wall: the wall's pixels behind it are not named either.
        let mut in_front = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, wall);
        assert!(in_front.guard_movers(&own_scan(1.2, -10, 10), &s) > 0);
        assert_eq!(in_front.label(2.3, 0.0, &s), CellLabel::Unknown);
        assert_eq!(in_front.label(0.8, 0.0, &s), CellLabel::Floor);
    }

    #[test]
    fn unknown_cells_end_the_floor_without_an_obstacle() {
        let s = MapTeachingSettings::default();
        let scan = LabelScan::cast([0.0, 0.0, 0.0], 3.8, &s, |x, _| {
            if x > 1.0 { CellLabel::Unknown } else { CellLabel::Floor }
        });
        assert_eq!(scan.label(0.6, 0.0, &s), CellLabel::Floor);
        assert_eq!(scan.label(1.3, 0.0, &s), CellLabel::Unknown);
        // A pose that is not finite labels nothing.
        let none = LabelScan::cast([f64::NAN, 0.0, 0.0], 3.8, &s, |_, _| CellLabel::Floor);
        assert_eq!(none.label(1.0, 0.0, &s), CellLabel::Unknown);
    }
}
