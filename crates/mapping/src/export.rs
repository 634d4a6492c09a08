//! ROS map_server export: an 8-bit PGM (P5) and its YAML, and a reader for both.

use crate::grid::{CellMap, CellState, OccupancyGrid};
use image::Rgb;
use pose::Pose2;

/// A map as map_server files.
#[derive(Debug, Clone, PartialEq)]
pub struct MapFiles {
    /// The PGM image bytes (P5): 0 occupied, 254 free (and cleared), 205 unknown; first row at
    /// the top (largest y).
    pub pgm: Vec<u8>,
    /// The YAML text.
    pub yaml: String,
}

/// Why map files could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExportError {
    /// The PGM header or size is wrong.
    #[error("PGM: {0}")]
    Pgm(String),
    /// A YAML key is missing or malformed.
    #[error("YAML: {0}")]
    Yaml(String),
}

const OCCUPIED: u8 = 0;
const FREE: u8 = 254;
const UNKNOWN: u8 = 205;

/// The grid as map_server files; the YAML names the image `image_name`. The origin is the world
/// position of the lower-left pixel's corner.
pub fn to_pgm_yaml(grid: &OccupancyGrid, image_name: &str) -> MapFiles {
    let (w, h, ox, oy) = grid.extent();
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for row in (0..h).rev() {
        for col in 0..w {
            pgm.push(match grid.state(col as i64, row as i64) {
                CellState::Occupied => OCCUPIED,
                CellState::Free | CellState::Cleared => FREE,
                CellState::Unknown => UNKNOWN,
            });
        }
    }
    let yaml = format!(
        "image: {image_name}\nresolution: {}\norigin: [{ox}, {oy}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        grid.config.resolution_m
    );
    MapFiles { pgm, yaml }
}

/// A map read back: cell states with row 0 at the bottom, and the geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadMap {
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// World position of the lower-left corner.
    pub origin_m: [f64; 2],
    /// Row-major states, row 0 at the bottom (`Free` for free and cleared).
    pub cells: Vec<CellState>,
}

impl CellMap for ReadMap {
    fn extent(&self) -> (usize, usize, f64, f64) {
        (self.width, self.height, self.origin_m[0], self.origin_m[1])
    }
    fn resolution_m(&self) -> f64 {
        self.resolution_m
    }
    fn state(&self, cx: i64, cy: i64) -> CellState {
        let inside = cx >= 0 && cy >= 0 && (cx as usize) < self.width && (cy as usize) < self.height;
        if inside {
            self.cells[cy as usize * self.width + cx as usize]
        } else {
            CellState::Unknown
        }
    }
}

/// The files of one map as `omnirange` writes it: `<stem>.png` (paper style, `paths` drawn in
/// their colours, `px_per_cell` pixels per cell), `<stem>.pgm` and `<stem>.yaml` (ROS
/// map_server). Names and bytes, for the caller to write.
pub fn map_file_set(
    grid: &OccupancyGrid,
    stem: &str,
    px_per_cell: u32,
    paths: &[(Rgb<u8>, &[Pose2])],
) -> Result<Vec<(String, Vec<u8>)>, image::ImageError> {
    let mut png = Vec::new();
    grid.render(px_per_cell, paths)
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
    let files = to_pgm_yaml(grid, &format!("{stem}.pgm"));
    Ok(vec![
        (format!("{stem}.png"), png),
        (format!("{stem}.pgm"), files.pgm),
        (format!("{stem}.yaml"), files.yaml.into_bytes()),
    ])
}

/// Reads map_server files written by [`to_pgm_yaml`] (or any P5 map with the usual thresholds).
pub fn from_pgm_yaml(files: &MapFiles) -> Result<ReadMap, ExportError> {
    let value = |key: &str| {
        files
            .yaml
            .lines()
            .find_map(|l| l.strip_prefix(&format!("{key}:")).map(str::trim))
            .ok_or_else(|| ExportError::Yaml(format!("missing `{key}`")))
    };
    let resolution_m: f64 = value("resolution")?
        .parse()
        .map_err(|_| ExportError::Yaml("bad `resolution`".into()))?;
    let origin: Vec<f64> = value("origin")?
        .trim_matches(|c| c == '[' || c == ']')
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| ExportError::Yaml("bad `origin`".into()))?;
    if origin.len() != 3 {
        return Err(ExportError::Yaml(format!(
            "`origin` has {} values, need 3",
            origin.len()
        )));
    }
    let mut fields = Vec::new();
    let mut pos = 0;
    let bytes = &files.pgm;
    while fields.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(ExportError::Pgm("truncated header".into()));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1;
    if fields[0] != "P5" || fields[3] != "255" {
        return Err(ExportError::Pgm(format!(
            "not an 8-bit P5 file ({} / {})",
            fields[0], fields[3]
        )));
    }
    let parse = |s: &str| {
        s.parse::<usize>()
            .map_err(|_| ExportError::Pgm(format!("bad size `{s}`")))
    };
    let (width, height) = (parse(&fields[1])?, parse(&fields[2])?);
    let pixels = bytes.get(pos..).unwrap_or_default();
    if pixels.len() != width * height {
        return Err(ExportError::Pgm(format!(
            "{} pixel bytes for {width}x{height}",
            pixels.len()
        )));
    }
    let mut cells = vec![CellState::Unknown; width * height];
    for (i, &p) in pixels.iter().enumerate() {
        let (row_from_top, col) = (i / width, i % width);
        let occupancy = (255.0 - f64::from(p)) / 255.0;
        cells[(height - 1 - row_from_top) * width + col] = if occupancy > 0.65 {
            CellState::Occupied
        } else if occupancy < 0.196 {
            CellState::Free
        } else {
            CellState::Unknown
        };
    }
    Ok(ReadMap {
        width,
        height,
        resolution_m,
        origin_m: [origin[0], origin[1]],
        cells,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Beam, BeamKind, GridConfig};
    use pose::Pose2;

    /// The pixel of a P5 `pgm` that map_server puts at world (x, y): its YAML origin is the
    /// lower-left corner of the lower-left pixel, rows run from the top (largest y) down.
    fn map_server_pixel(files: &MapFiles, x_m: f64, y_m: f64) -> u8 {
        let text = String::from_utf8_lossy(&files.pgm[..20]).to_string();
        let mut header = text.split_ascii_whitespace();
        assert_eq!(header.next(), Some("P5"));
        let w: usize = header.next().and_then(|v| v.parse().ok()).expect("width");
        let h: usize = header.next().and_then(|v| v.parse().ok()).expect("height");
        let body = &files.pgm[files.pgm.len() - w * h..];
        let value = |key: &str| -> String {
            let line = files.yaml.lines().find(|l| l.starts_with(key)).expect("yaml key");
            line[key.len() + 1..].trim().to_owned()
        };
        let resolution: f64 = value("resolution").parse().expect("resolution");
        let origin: Vec<f64> = value("origin")
            .trim_matches(['[', ']'])
            .split(',')
            .map(|v| v.trim().parse().expect("origin number"))
            .collect();
        let col = ((x_m - origin[0]) / resolution).floor() as usize;
        let row_from_bottom = ((y_m - origin[1]) / resolution).floor() as usize;
        body[(h - 1 - row_from_bottom) * w + col]
    }

    #[test]
    fn the_pgm_follows_the_map_server_convention_first_row_largest_y_origin_lower_left() {
        // A robot at the world origin; one beam east to a wall at x = 1 m, one north to a wall
        // at y = 0.6 m. What a map_server reader sees at those world points is the fixture.
        let mut grid = OccupancyGrid::new(GridConfig::default());
        let beam = |bearing_rad: f64, range_m: f64| Beam {
            bearing_rad,
            range_m,
            kind: BeamKind::Hit,
            laser: false,
        };
        grid.insert(
            &Pose2::new(0.0, 0.0, 0.0),
            &[beam(0.0, 1.0), beam(std::f64::consts::FRAC_PI_2, 0.6)],
        );
        let files = to_pgm_yaml(&grid, "map.pgm");
        assert_eq!(map_server_pixel(&files, 1.01, 0.01), 0, "the east wall is occupied");
        // 0.6 m lies on a cell edge: rounding puts the end in the 0.55..0.60 row.
        assert_eq!(map_server_pixel(&files, 0.01, 0.58), 0, "the north wall is occupied");
        assert_eq!(map_server_pixel(&files, 0.01, -0.58), 205, "not mirrored to the south");
        assert_eq!(map_server_pixel(&files, 0.5, 0.01), 254, "free on the way east");
        assert_eq!(map_server_pixel(&files, 0.01, 0.3), 254, "free on the way north");
        assert_eq!(map_server_pixel(&files, 0.6, 0.45), 205, "unknown between the beams");
        assert!(files.yaml.contains("negate: 0"), "{}", files.yaml);
    }

    #[test]
    fn pgm_yaml_round_trip() {
        let mut grid = OccupancyGrid::new(GridConfig::default());
        let beams: Vec<Beam> = (0..90)
            .map(|i| Beam {
                bearing_rad: f64::from(i) * 0.07,
                range_m: 2.0 + 0.01 * f64::from(i),
                kind: if i % 3 == 0 { BeamKind::Max } else { BeamKind::Hit },
                laser: false,
            })
            .collect();
        grid.insert(&Pose2::new(1.0, -2.0, 0.3), &beams);
        let files = to_pgm_yaml(&grid, "map.pgm");
        let read = from_pgm_yaml(&files).expect("read back");
        let (w, h, ox, oy) = grid.extent();
        assert_eq!((read.width, read.height), (w, h));
        assert_eq!(read.origin_m, [ox, oy]);
        assert_eq!(read.resolution_m, 0.05);
        for cy in 0..h {
            for cx in 0..w {
                let expected = match grid.state(cx as i64, cy as i64) {
                    CellState::Cleared => CellState::Free,
                    s => s,
                };
                assert_eq!(read.cells[cy * w + cx], expected, "cell ({cx}, {cy})");
            }
        }
        assert!(read.cells.contains(&CellState::Occupied) && read.cells.contains(&CellState::Free));
        let broken = MapFiles {
            pgm: files.pgm[..20].to_vec(),
            yaml: files.yaml.clone(),
        };
        assert!(matches!(from_pgm_yaml(&broken), Err(ExportError::Pgm(_))));
    }
}
