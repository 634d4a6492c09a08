//! The aggregator's map files: `map.png` (paper style, every robot's path drawn), `map.pgm` +
//! `map.yaml` (ROS map_server), and the same per robot as `map_<id>.*`. Each file is written
//! under a temporary name and renamed, so a reader never sees half a map.

use crate::aggregator_state::AggregatorState;
use crate::status::write_atomic;
use anyhow::{Context, Result};
use image::Rgb;
use mapping::{OccupancyGrid, Pose, to_pgm_yaml};
use std::path::Path;

/// Path colours, one per robot in id order.
const COLOURS: [[u8; 3]; 6] = [
    [220, 40, 40],
    [30, 110, 220],
    [20, 160, 60],
    [200, 120, 0],
    [150, 50, 190],
    [0, 160, 170],
];

fn write_grid(dir: &Path, stem: &str, grid: &OccupancyGrid, paths: &[(Rgb<u8>, &[Pose])]) -> Result<()> {
    let image = grid.render(2, paths);
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding the map PNG")?;
    let files = to_pgm_yaml(grid, &format!("{stem}.pgm"));
    for (name, bytes) in [
        (format!("{stem}.png"), png.as_slice()),
        (format!("{stem}.pgm"), files.pgm.as_slice()),
        (format!("{stem}.yaml"), files.yaml.as_bytes()),
    ] {
        let path = dir.join(&name);
        write_atomic(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Writes the merged map and every robot's map into `dir`.
pub fn write_all(dir: &Path, state: &AggregatorState) -> Result<()> {
    let paths: Vec<(Rgb<u8>, &[Pose])> = state
        .tracks
        .values()
        .enumerate()
        .map(|(i, t)| (Rgb(COLOURS[i % COLOURS.len()]), t.estimate.as_slice()))
        .collect();
    write_grid(dir, "map", &state.merged, &paths)?;
    for ((id, track), path) in state.tracks.iter().zip(&paths) {
        write_grid(dir, &format!("map_{id}"), &track.grid, std::slice::from_ref(path))?;
    }
    Ok(())
}
