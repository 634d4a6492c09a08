//! The merged map's changed cells (`map/changes`) gathered into objects (issue 33): a pallet
//! taken away frees a patch of cells over a scan or two, and a client wants "something left
//! from 11.9–13.1 × 10.5–11.5 m, seen at t", not 40 cells. Cells that flipped the same way
//! (arrived, or left) within [`JOIN_CELLS`] of an object's box, while the object is still
//! growing (it grew within [`OPEN_FOR_NS`]), join it; others start a new one. Objects whose
//! boxes come that close merge. What stays bounded: at most [`MAX_OPEN_OBJECTS`] growing at once
//! (the one grown longest ago is closed first), each a box, a count and two times.

use proto::CellChange;

/// A changed cell joins an object whose box it is within this many cells of (0.15 m at 5 cm
/// cells: the gaps a face seen at a slant leaves between its cells).
pub const JOIN_CELLS: i64 = 3;

/// An object that has not grown for this long is settled and closed, ns (a robot that sees a
/// pallet's place has seen all of it it will see in one pass by then).
pub const OPEN_FOR_NS: u64 = 5_000_000_000;

/// Objects growing at once, at most (a map redrawn by a pose-graph correction flips cells
/// along every wall).
pub const MAX_OPEN_OBJECTS: usize = 512;

/// An object of fewer cells is not named (a cell or two flip at a wall's edge as its evidence
/// wavers).
pub const MIN_NAMED_CELLS: u32 = 4;

/// A group of cells that changed state the same way, close together and close in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ChangedObject {
    /// Its number, from 0 in the order objects were started.
    pub id: u64,
    /// Something arrived (its cells went occupied); false: something left (they went free).
    pub occupied: bool,
    /// Cells that flipped in it so far (a cell flipping twice counts twice).
    pub cells: u32,
    /// Its box, the smallest and largest cell column and row.
    pub min_cell: (i64, i64),
    /// See [`ChangedObject::min_cell`].
    pub max_cell: (i64, i64),
    /// When its first cell flipped, ns: the stamp of the latest scan that had reached the
    /// cell's tile before the update that published the flip (the robots' clock).
    pub first_stamp_ns: u64,
    /// When its last cell flipped, ns.
    pub last_stamp_ns: u64,
    /// That scan's frame number (in a simulated fleet, the simulated time of that robot's
    /// view: the evaluation's clock).
    #[serde(default)]
    pub first_frame_seq: u64,
    /// The same when its last cell flipped.
    #[serde(default)]
    pub last_frame_seq: u64,
}

/// When a change was seen: the stamp (the robots' clock) and the frame number of the latest
/// scan that reached its tile.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeenAt {
    /// ns, the robots' clock.
    pub stamp_ns: u64,
    /// The frame number.
    pub frame_seq: u64,
}

impl ChangedObject {
    fn started(id: u64, c: &CellChange, at: SeenAt) -> Self {
        Self {
            id,
            occupied: c.occupied,
            cells: 1,
            min_cell: (c.x_cell, c.y_cell),
            max_cell: (c.x_cell, c.y_cell),
            first_stamp_ns: at.stamp_ns,
            last_stamp_ns: at.stamp_ns,
            first_frame_seq: at.frame_seq,
            last_frame_seq: at.frame_seq,
        }
    }

    /// Whether cell (x, y) lies within [`JOIN_CELLS`] of the box.
    fn near(&self, x: i64, y: i64) -> bool {
        let (j, (x0, y0), (x1, y1)) = (JOIN_CELLS, self.min_cell, self.max_cell);
        x >= x0 - j && x <= x1 + j && y >= y0 - j && y <= y1 + j
    }

    /// Whether the two boxes come within [`JOIN_CELLS`] of each other.
    fn touches(&self, other: &Self) -> bool {
        let j = JOIN_CELLS;
        self.min_cell.0 - j <= other.max_cell.0
            && other.min_cell.0 <= self.max_cell.0 + j
            && self.min_cell.1 - j <= other.max_cell.1
            && other.min_cell.1 <= self.max_cell.1 + j
    }

    fn grow(&mut self, x: i64, y: i64, at: SeenAt) {
        self.cells = self.cells.saturating_add(1);
        self.min_cell = (self.min_cell.0.min(x), self.min_cell.1.min(y));
        self.max_cell = (self.max_cell.0.max(x), self.max_cell.1.max(y));
        self.last_stamp_ns = self.last_stamp_ns.max(at.stamp_ns);
        self.last_frame_seq = self.last_frame_seq.max(at.frame_seq);
    }

    fn absorb(&mut self, other: &Self) {
        self.cells = self.cells.saturating_add(other.cells);
        self.min_cell = (
            self.min_cell.0.min(other.min_cell.0),
            self.min_cell.1.min(other.min_cell.1),
        );
        self.max_cell = (
            self.max_cell.0.max(other.max_cell.0),
            self.max_cell.1.max(other.max_cell.1),
        );
        self.first_stamp_ns = self.first_stamp_ns.min(other.first_stamp_ns);
        self.last_stamp_ns = self.last_stamp_ns.max(other.last_stamp_ns);
        self.first_frame_seq = self.first_frame_seq.min(other.first_frame_seq);
        self.last_frame_seq = self.last_frame_seq.max(other.last_frame_seq);
    }

    /// Its box in metres, (x0, y0, x1, y1), for cells of `resolution_m`.
    pub fn box_m(&self, resolution_m: f64) -> (f64, f64, f64, f64) {
        let m = |cell: i64| cell as f64 * resolution_m;
        (
            m(self.min_cell.0),
            m(self.min_cell.1),
            m(self.max_cell.0 + 1),
            m(self.max_cell.1 + 1),
        )
    }
}

/// The objects still growing.
#[derive(Debug, Default)]
pub struct ObjectTracker {
    open: Vec<ChangedObject>,
    next_id: u64,
    /// Objects closed to make room for newer ones before they settled.
    pub closed_early: u64,
}

impl ObjectTracker {
    /// Gathers one update's changed cells (each with when it was seen) into objects; returns
    /// the named objects ([`MIN_NAMED_CELLS`] or more) that grew in it, as they stand now.
    pub fn add(&mut self, cells: &[(CellChange, SeenAt)]) -> Vec<ChangedObject> {
        let now_ns = cells.iter().map(|(_, at)| at.stamp_ns).max().unwrap_or(0);
        self.open
            .retain(|o| now_ns.saturating_sub(o.last_stamp_ns) <= OPEN_FOR_NS);
        let mut grown = Vec::new();
        for (c, at) in cells {
            let at = *at;
            let found = (self.open.iter_mut().enumerate())
                .find(|(_, o)| o.occupied == c.occupied && o.near(c.x_cell, c.y_cell));
            let at = match found {
                Some((i, o)) => {
                    o.grow(c.x_cell, c.y_cell, at);
                    i
                }
                None => {
                    if self.open.len() >= MAX_OPEN_OBJECTS {
                        self.close_oldest(&mut grown);
                    }
                    self.open.push(ChangedObject::started(self.next_id, c, at));
                    self.next_id += 1;
                    self.open.len() - 1
                }
            };
            let id = self.open[at].id;
            if !grown.contains(&id) {
                grown.push(id);
            }
            self.merge_into(at, &mut grown);
        }
        (self.open.iter())
            .filter(|o| grown.contains(&o.id) && o.cells >= MIN_NAMED_CELLS)
            .copied()
            .collect()
    }

    /// Merges every object of the same kind whose box now touches object `at`'s into it.
    fn merge_into(&mut self, mut at: usize, grown: &mut Vec<u64>) {
        loop {
            let target = self.open[at];
            let Some(other) = (0..self.open.len())
                .find(|&i| i != at && self.open[i].occupied == target.occupied && self.open[i].touches(&target))
            else {
                return;
            };
            let absorbed = self.open.swap_remove(other);
            if at == self.open.len() {
                at = other; // the target was the last one and took the removed one's place
            }
            self.open[at].absorb(&absorbed);
            grown.retain(|&id| id != absorbed.id);
            let id = self.open[at].id;
            if !grown.contains(&id) {
                grown.push(id);
            }
        }
    }

    fn close_oldest(&mut self, grown: &mut Vec<u64>) {
        if let Some((i, _)) = (self.open.iter().enumerate()).min_by_key(|(_, o)| o.last_stamp_ns) {
            let closed = self.open.swap_remove(i);
            grown.retain(|&id| id != closed.id);
            self.closed_early += 1;
        }
    }

    /// Objects growing now.
    pub fn open_objects(&self) -> usize {
        self.open.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(x: i64, y: i64, occupied: bool) -> CellChange {
        CellChange {
            x_cell: x,
            y_cell: y,
            occupied,
        }
    }

    /// The outline of a box of cells, `occupied` or not.
    fn outline(x0: i64, y0: i64, x1: i64, y1: i64, occupied: bool) -> Vec<CellChange> {
        let mut out = Vec::new();
        for x in x0..=x1 {
            out.extend([cell(x, y0, occupied), cell(x, y1, occupied)]);
        }
        for y in y0 + 1..y1 {
            out.extend([cell(x0, y, occupied), cell(x1, y, occupied)]);
        }
        out
    }

    const S: u64 = 1_000_000_000;

    /// Every cell of `cells` seen `at`.
    fn seen(cells: &[CellChange], at: SeenAt) -> Vec<(CellChange, SeenAt)> {
        cells.iter().map(|c| (*c, at)).collect()
    }

    /// Seen at `stamp_ns`, frame 2 per second.
    fn at(stamp_ns: u64) -> SeenAt {
        SeenAt {
            stamp_ns,
            frame_seq: 2 * stamp_ns / S,
        }
    }

    #[test]
    fn a_pallet_moved_is_one_object_that_left_and_one_that_arrived() {
        let mut tracker = ObjectTracker::default();
        // It left: its west face in one update, the rest in the next (a gap of two cells at a
        // slant); it arrived 4 m south, its faces over three updates.
        let old = outline(238, 210, 262, 230, false);
        let (west, rest): (Vec<CellChange>, Vec<CellChange>) = old.iter().partition(|c| c.x_cell == 238);
        let rest: Vec<CellChange> = rest.into_iter().filter(|c| c.y_cell % 3 != 0).collect();
        assert_eq!(tracker.add(&seen(&west, at(30 * S))).len(), 1);
        let named = tracker.add(&seen(&rest, at(31 * S)));
        assert_eq!(named.len(), 1, "{named:?}");
        let left = named[0];
        assert!(!left.occupied);
        assert_eq!((left.min_cell, left.max_cell), ((238, 210), (262, 230)));
        assert_eq!((left.first_stamp_ns, left.last_stamp_ns), (30 * S, 31 * S));
        assert_eq!((left.first_frame_seq, left.last_frame_seq), (60, 62));
        let new = outline(238, 130, 262, 150, true);
        for (k, part) in new.chunks(new.len() / 3 + 1).enumerate() {
            let named = tracker.add(&seen(part, at((32 + k as u64) * S)));
            assert!(named.iter().all(|o| o.occupied && o.id != left.id), "{named:?}");
        }
        let arrived = tracker.add(&seen(&[cell(250, 130, true)], at(36 * S)));
        assert_eq!(arrived.len(), 1);
        assert_eq!((arrived[0].min_cell, arrived[0].max_cell), ((238, 130), (262, 150)));
        assert_eq!(arrived[0].first_stamp_ns, 32 * S);
        let (x0, y0, x1, y1) = arrived[0].box_m(0.05);
        assert!(
            (x0 - 11.9).abs() < 1e-9
                && (y0 - 6.5).abs() < 1e-9
                && (x1 - 13.15).abs() < 1e-9
                && (y1 - 7.55).abs() < 1e-9
        );
    }

    #[test]
    fn stray_cells_are_not_named_and_a_settled_object_is_closed() {
        let mut tracker = ObjectTracker::default();
        assert!(
            tracker
                .add(&seen(&[cell(0, 0, true), cell(1, 0, true)], at(S)))
                .is_empty()
        );
        // Two more 25 s later: the first two settled, so these start a new object of two.
        assert!(
            tracker
                .add(&seen(&[cell(2, 0, true), cell(3, 0, true)], at(26 * S)))
                .is_empty()
        );
        assert_eq!(tracker.open_objects(), 1);
        // Cells that left next to ones that arrived are another object.
        assert!(tracker.add(&seen(&[cell(4, 0, false)], at(27 * S))).is_empty());
        assert_eq!(tracker.open_objects(), 2);
    }

    #[test]
    fn a_flood_of_scattered_cells_keeps_the_tracker_bounded() {
        let mut tracker = ObjectTracker::default();
        let scattered: Vec<_> = (0..5_000).map(|k| cell(k * 10, (k % 7) * 10, k % 2 == 0)).collect();
        tracker.add(&seen(&scattered, at(S)));
        assert!(tracker.open_objects() <= MAX_OPEN_OBJECTS);
        assert_eq!(tracker.closed_early, 5_000 - MAX_OPEN_OBJECTS as u64);
    }
}
