//! What changed in the merged map (issue 33, `proto::MapChanges`): the cells of the tiles
//! published in a map update whose state flipped between free and occupied since the last
//! update. A cell first mapped (unknown before) or fading to unknown is no change: something
//! arrived where the floor was free, or left where it stood. Memory: one byte per cell of every
//! tile ever published, bounded by the map's area.

use crate::change_objects::SeenAt;
use mapping::GridConfig;
use proto::{CellChange, MapTile};
use std::collections::HashMap;

const UNKNOWN: u8 = 0;
const FREE: u8 = 1;
const OCCUPIED: u8 = 2;

/// The last published state of every cell.
#[derive(Debug, Default)]
pub struct ChangeTracker {
    states: HashMap<(i64, i64), Vec<u8>>,
    /// Cells that flipped so far.
    pub cells_changed: u64,
}

impl ChangeTracker {
    /// The cells of `tiles` (log-odds in 1/16) whose state flipped between free and occupied
    /// since they were last given here, by `config`'s thresholds, each with when its tile was
    /// last reached (`seen`, one per tile).
    pub fn changes(&mut self, tiles: &[MapTile], seen: &[SeenAt], config: &GridConfig) -> Vec<(CellChange, SeenAt)> {
        let state_of = |q4: i8| {
            let l = f32::from(q4) / 16.0;
            if l >= config.occupied_threshold {
                OCCUPIED
            } else if l <= config.free_threshold {
                FREE
            } else {
                UNKNOWN
            }
        };
        let mut changed = Vec::new();
        for (t, &at) in tiles.iter().zip(seen) {
            let n = t.log_odds_q4.len();
            let before = self
                .states
                .entry((t.x0_cell, t.y0_cell))
                .or_insert_with(|| vec![UNKNOWN; n]);
            if before.len() != n {
                *before = vec![UNKNOWN; n];
            }
            for (i, (&q4, was)) in t.log_odds_q4.iter().zip(before.iter_mut()).enumerate() {
                let now = state_of(q4);
                if now != UNKNOWN && *was != UNKNOWN && now != *was {
                    let width = t.width.max(1) as usize;
                    let change = CellChange {
                        x_cell: t.x0_cell + (i % width) as i64,
                        y_cell: t.y0_cell + (i / width) as i64,
                        occupied: now == OCCUPIED,
                    };
                    changed.push((change, at));
                }
                if now != UNKNOWN {
                    *was = now;
                }
            }
        }
        self.cells_changed += changed.len() as u64;
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile(cells: Vec<i8>) -> MapTile {
        MapTile {
            x0_cell: 64,
            y0_cell: -64,
            width: 2,
            height: 2,
            log_odds_q4: cells,
        }
    }

    #[test]
    fn only_flips_between_free_and_occupied_are_changes_and_each_once() {
        let config = GridConfig::default();
        let mut tracker = ChangeTracker::default();
        let mut changes = |tiles: &[MapTile]| -> Vec<CellChange> {
            let seen = vec![SeenAt::default(); tiles.len()];
            tracker
                .changes(tiles, &seen, &config)
                .into_iter()
                .map(|(c, _)| c)
                .collect()
        };
        // Occupied, free, unknown, free: first mapped, no change.
        assert!(changes(&[tile(vec![64, -48, 0, -48])]).is_empty());
        // The occupied cell left, the last free cell got something, the unknown one was mapped.
        let changed = changes(&[tile(vec![-48, -48, 64, 40])]);
        assert_eq!(
            changed,
            vec![
                CellChange {
                    x_cell: 64,
                    y_cell: -64,
                    occupied: false
                },
                CellChange {
                    x_cell: 65,
                    y_cell: -63,
                    occupied: true
                },
            ]
        );
        // Fading to unknown and back is no change; the same state again is none either.
        assert!(changes(&[tile(vec![0, -48, 64, 40])]).is_empty());
        assert!(changes(&[tile(vec![-48, -48, 64, 40])]).is_empty());
        assert_eq!(tracker.cells_changed, 2);
    }
}
