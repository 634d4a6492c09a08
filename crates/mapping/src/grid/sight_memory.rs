//! What each kind of sensor saw of a cell since its last change (issue 33: an object that was
//! moved away must leave the map within a pass or two, not after the ten free passes that undo
//! a cell clamped at +4). The lasers and the cameras keep one memory each.
//!
//! A sensor that hit a cell solidly (at least [`SOLID_HITS`] hits, at most one pass in
//! [`SOLID_HITS_PER_PASS`] hits between them) and then sees through it twice in a row proves
//! that what it hit has gone: the cell's evidence is dropped to at most 0 and that memory
//! cleared. Each sensor judges only what it hit itself: a cell only cameras hit is never
//! dropped by a laser (the laser sees through glass and empty cabinets, paper §5.2, which
//! cameras see and the map must keep), and a camera that sees through what only the laser hit
//! (a floor-coloured crate) proves nothing. A porous hedge, which a sensor sometimes hits and
//! sometimes passes, is not solid for it and is never dropped either. Passes within the
//! sensor's proof margin of a beam's end are no proof (range noise: [`PROOF_MARGIN_M`] for a
//! laser, [`CAMERA_PROOF_MARGIN_M`] for a camera), nor, where the occupied cells around draw a
//! line, passes within its pose slack ([`POSE_SLACK_M`], [`CAMERA_POSE_SLACK_M`]) / sin(angle
//! to the line) of the end (a beam grazing a wall crosses its mapped cells by the pose's
//! error, well before it reaches the real wall: at 5° that is 0.57 m for a laser); those leave
//! the memory as it was.
//!
//! A laser's tentative hit (something moved in where the floor was seen free) counts in full
//! when the last laser beam at the cell hit it too: what a laser hits twice in a row without
//! seeing through it in between stays (a pallet put down); a person walking past is seen
//! through by the next scan.
//!
//! One byte per cell: hits (bits 0–3), passes between hits (bits 4–6), and whether the last
//! laser beam at the cell passed it (bit 7). Both counts are halved when one saturates, so
//! their ratio stays.

/// A laser passing a cell closer than this to its beam's end proves nothing, metres (the
/// laser's range noise plus a cell).
pub const PROOF_MARGIN_M: f64 = 0.15;

/// How far a mapped wall may lie from the real one across it, metres (the pose's error and
/// half a cell): a beam crossing the mapped line at angle α reaches the real one within this
/// over sin α.
pub const POSE_SLACK_M: f64 = 0.05;

/// A camera passing a cell closer than this to its beam's end proves nothing, metres: the
/// colour boundary's error at the band's far end (a few pixels at ~5 cm each near 3.8 m).
pub const CAMERA_PROOF_MARGIN_M: f64 = 0.3;

/// [`POSE_SLACK_M`] for a camera robot, whose pose in the map is less sure than the laser
/// robot's (ATE 0.07–0.11 m against 0.04 m on the default fleet).
pub const CAMERA_POSE_SLACK_M: f64 = 0.1;

/// The occupied cells within this many cells (a square) of a cell draw its line.
pub const STRUCTURE_RADIUS_CELLS: i64 = 2;

/// Occupied cells are a line when their spread along it is at least this many times that
/// across it (variances).
pub const LINE_ELONGATION: f64 = 4.0;

/// Laser hits that make a cell solid.
pub const SOLID_HITS: u8 = 3;

/// A solid cell has at most one pass between its hits per this many hits.
pub const SOLID_HITS_PER_PASS: u8 = 6;

const HITS_MAX: u8 = 15;
const PASSES_MAX: u8 = 7;
const PASSED_LAST: u8 = 0x80;

fn parts(memory: u8) -> (u8, u8, bool) {
    (memory & 0x0f, (memory >> 4) & 0x07, memory & PASSED_LAST != 0)
}

fn packed(hits: u8, passes: u8, passed_last: bool) -> u8 {
    hits.min(HITS_MAX) | (passes.min(PASSES_MAX) << 4) | if passed_last { PASSED_LAST } else { 0 }
}

/// A laser hit the cell.
pub fn hit(memory: u8) -> u8 {
    let (mut hits, mut passes, _) = parts(memory);
    if hits == HITS_MAX {
        (hits, passes) = (hits / 2, passes / 2);
    }
    packed(hits + 1, passes, false)
}

/// Whether the last laser beam at the cell hit it (it was hit since its memory started, and
/// not passed since).
pub fn hit_last(memory: u8) -> bool {
    let (hits, _, passed_last) = parts(memory);
    hits > 0 && !passed_last
}

/// A laser passed through the cell: the new memory, and whether this proves the cell changed
/// (its evidence is to be dropped; the memory is then cleared).
pub fn passed(memory: u8) -> (u8, bool) {
    let (mut hits, mut passes, passed_last) = parts(memory);
    // The first pass of this run was counted among the passes between hits.
    let between = passes.saturating_sub(u8::from(passed_last));
    if passed_last && hits >= SOLID_HITS && u16::from(between) * u16::from(SOLID_HITS_PER_PASS) <= u16::from(hits) {
        return (0, true);
    }
    if passes == PASSES_MAX {
        (hits, passes) = (hits / 2, passes / 2);
    }
    (packed(hits, passes + 1, true), false)
}

impl super::OccupancyGrid {
    /// Whether a beam (by a laser: `laser`, else by a camera) in direction `dir` that passes
    /// cell `i` (at (cx, cy)) and goes on `ahead_m` beyond it is evidence about the cell's
    /// memory of that sensor: it must end more than the sensor's proof margin
    /// ([`PROOF_MARGIN_M`], [`CAMERA_PROOF_MARGIN_M`]) beyond it,
    /// and where the occupied cells around draw a line, more than its pose slack
    /// ([`POSE_SLACK_M`], [`CAMERA_POSE_SLACK_M`]) over the sine of
    /// the angle between the beam and the line (a beam grazing a wall crosses its mapped cells
    /// by the pose's error, well before it reaches the real wall; issue 33).
    pub(super) fn proves(&self, i: usize, (cx, cy): (i64, i64), dir: (f64, f64), ahead_m: f64, laser: bool) -> bool {
        let (margin_m, slack_m) = if laser {
            (PROOF_MARGIN_M, POSE_SLACK_M)
        } else {
            (CAMERA_PROOF_MARGIN_M, CAMERA_POSE_SLACK_M)
        };
        if ahead_m <= margin_m {
            return false;
        }
        if self.log_odds.cells[i] < self.config.occupied_threshold {
            return true;
        }
        match self.incidence_sine(cx, cy, dir) {
            Some(sine) => ahead_m * sine > slack_m,
            None => true,
        }
    }

    /// The sine of the angle between direction `dir` and the line the occupied cells around
    /// cell (cx, cy) draw, if they draw one.
    fn incidence_sine(&self, cx: i64, cy: i64, (dir_x, dir_y): (f64, f64)) -> Option<f64> {
        let r = STRUCTURE_RADIUS_CELLS;
        let threshold = self.config.occupied_threshold;
        let mut moments = crate::moments::Moments::default();
        for dy in -r..=r {
            for dx in -r..=r {
                let occupied = self
                    .index(cx + dx, cy + dy)
                    .is_some_and(|i| self.log_odds.cells[i] >= threshold);
                if occupied {
                    moments.add(dx as f64, dy as f64);
                }
            }
        }
        let ((nx, ny), along_var, across_var) = moments.line()?;
        // A blob, not a line: no direction to graze along.
        let line = along_var > 0.0 && across_var * LINE_ELONGATION <= along_var;
        line.then(|| (nx * dir_x + ny * dir_y).abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(events: &str) -> (u8, usize) {
        let mut memory = 0;
        let mut changes = 0;
        for e in events.chars() {
            match e {
                'h' => memory = hit(memory),
                _ => {
                    let (m, changed) = passed(memory);
                    memory = m;
                    changes += usize::from(changed);
                }
            }
        }
        (memory, changes)
    }

    #[test]
    fn a_solid_cell_seen_through_twice_has_changed() {
        assert_eq!(run("hhhhhh.").1, 0, "one pass is no proof");
        assert_eq!(run("hhhhhh..").1, 1, "two in a row are");
        assert_eq!(run("hhhhhh..").0, 0, "and the memory starts again");
        assert_eq!(run("hh..").1, 0, "two hits are not solid");
        assert_eq!(run("hhhhhh.hhhhhh..").1, 1, "one pass in twelve hits is still solid");
        // Saturated counts keep their ratio.
        assert_eq!(run(&format!("{}..", "h".repeat(100))).1, 1);
        // Something put back after it left is solid again after three hits.
        assert_eq!(run("hhhhh..hhh..").1, 2);
    }

    #[test]
    fn a_porous_cell_is_never_dropped() {
        // A hedge that passes a third of the beams, in every order.
        let hedge = "hh.hh.h.hhh..hh.h.hhh.hh..h.hhh.h.hh..".repeat(20);
        assert_eq!(run(&hedge).1, 0);
        // A camera-only face: the laser never hit it.
        assert_eq!(run("..........").1, 0);
    }
}
