//! Is a run's map every scan drawn at its final pose? Draws one robot's scans (its outbox,
//! `state/outbox-<robot>.log`) at the poses of its `trajectory_<robot>.csv` into a fresh grid
//! and writes `<robot>_redrawn.pgm/.yaml` beside them, to compare with the aggregator's
//! `map_<robot>.pgm` (cell by cell: the count of cells that differ is printed).
//!
//! `cargo run --release -p service_cores --example redraw_check -- <out dir> <robot>`

#![allow(clippy::print_stdout)] // an example: printing its finding is its job

use mapping::{CellState, GridConfig, OccupancyGrid, from_pgm_yaml, parse_trajectory_csv};
use proto::RangeScan;
use std::collections::BTreeMap;
use std::error::Error;
use std::path::Path;

/// Outbox file header: magic and a count.
const OUTBOX_HEADER_BYTES: usize = 16;
/// Record header: length u32 and checksum u64.
const RECORD_HEADER_BYTES: usize = 12;

fn scans_of(path: &Path) -> Result<Vec<RangeScan>, Box<dyn Error>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut at = OUTBOX_HEADER_BYTES;
    let mut scans = Vec::new();
    while at + RECORD_HEADER_BYTES <= bytes.len() {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into()?) as usize;
        let body = &bytes[at + RECORD_HEADER_BYTES..(at + RECORD_HEADER_BYTES + len).min(bytes.len())];
        if let Ok(scan) = proto::decode::<RangeScan>(body) {
            scans.push(scan);
        }
        at += RECORD_HEADER_BYTES + len;
    }
    Ok(scans)
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, dir, robot] = args.as_slice() else {
        return Err("usage: redraw_check <out dir> <robot>".into());
    };
    let dir = Path::new(dir);
    let by_stamp: BTreeMap<u64, RangeScan> = scans_of(&dir.join(format!("state/outbox-{robot}.log")))?
        .into_iter()
        .map(|s| (s.stamp_ns, s))
        .collect();
    let csv = std::fs::read_to_string(dir.join(format!("trajectory_{robot}.csv")))?;
    let rows = parse_trajectory_csv(&csv)?;
    let mut grid = OccupancyGrid::new(GridConfig::default());
    let mut missing = 0;
    for row in &rows {
        match by_stamp.get(&row.stamp_ns) {
            Some(scan) => {
                grid.insert(&row.pose, &service_cores::aggregator::scan_data(scan).beams);
            }
            None => missing += 1,
        }
    }
    let files = mapping::to_pgm_yaml(&grid, &format!("{robot}_redrawn.pgm"));
    std::fs::write(dir.join(format!("{robot}_redrawn.pgm")), &files.pgm)?;
    std::fs::write(dir.join(format!("{robot}_redrawn.yaml")), &files.yaml)?;
    let read = |stem: &str| -> Result<mapping::ReadMap, Box<dyn Error>> {
        let files = mapping::MapFiles {
            pgm: std::fs::read(dir.join(format!("{stem}.pgm")))?,
            yaml: std::fs::read_to_string(dir.join(format!("{stem}.yaml")))?,
        };
        Ok(from_pgm_yaml(&files)?)
    };
    let (written, redrawn) = (read(&format!("map_{robot}"))?, read(&format!("{robot}_redrawn"))?);
    let same_shape = (written.width, written.height) == (redrawn.width, redrawn.height);
    let differ = if same_shape {
        (written.cells.iter().zip(&redrawn.cells))
            .filter(|(a, b)| a != b)
            .count()
    } else {
        usize::MAX
    };
    let occupied = |m: &mapping::ReadMap| m.cells.iter().filter(|&&c| c == CellState::Occupied).count();
    println!(
        "{robot}: {} poses, {missing} without a scan; cells differing {differ} (occupied written {}, redrawn {})",
        rows.len(),
        occupied(&written),
        occupied(&redrawn)
    );
    Ok(())
}
