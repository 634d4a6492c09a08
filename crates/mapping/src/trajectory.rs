//! A robot's estimated trajectory as the aggregator writes it beside its maps
//! (`trajectory_<id>.csv`): one row per merged scan, `frame_seq,stamp_ns,x_m,y_m,yaw_rad`, the
//! numbers written so that they read back exactly. The evaluation after a simulated run pairs
//! each row with the simulator's true pose of that frame.

use pose::Pose2;
use std::fmt::Write as _;

/// The header line of a trajectory file.
pub const TRAJECTORY_CSV_HEADER: &str = "frame_seq,stamp_ns,x_m,y_m,yaw_rad";

/// One estimated pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRow {
    /// The camera (or laser) frame the scan came from.
    pub frame_seq: u64,
    /// Its stamp, nanoseconds.
    pub stamp_ns: u64,
    /// The pose the scan was merged at.
    pub pose: Pose2,
}

/// Why a trajectory file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The first line is not [`TRAJECTORY_CSV_HEADER`].
    #[error("line 1: expected the header `{TRAJECTORY_CSV_HEADER}`")]
    Header,
    /// A row does not have five numbers of the right kinds.
    #[error("line {line}: {message}")]
    Row {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// The file text of a trajectory.
pub fn trajectory_csv(rows: impl IntoIterator<Item = TrajectoryRow>) -> String {
    format!("{TRAJECTORY_CSV_HEADER}\n{}", trajectory_csv_rows(rows))
}

/// The rows' lines without the header (to append to a file [`trajectory_csv`] began).
pub fn trajectory_csv_rows(rows: impl IntoIterator<Item = TrajectoryRow>) -> String {
    let mut out = String::new();
    for r in rows {
        let p = r.pose;
        let _ = writeln!(out, "{},{},{},{},{}", r.frame_seq, r.stamp_ns, p.x_m, p.y_m, p.yaw_rad);
    }
    out
}

/// Reads a trajectory written by [`trajectory_csv`].
pub fn parse_trajectory_csv(text: &str) -> Result<Vec<TrajectoryRow>, TrajectoryError> {
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some(TRAJECTORY_CSV_HEADER) {
        return Err(TrajectoryError::Header);
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |message: String| TrajectoryError::Row { line: i + 2, message };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let [seq, stamp, x, y, yaw] = fields[..] else {
            return Err(bad(format!("{} fields, need 5", fields.len())));
        };
        let int = |s: &str| s.parse::<u64>().map_err(|e| bad(format!("'{s}': {e}")));
        let real = |s: &str| match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) => Err(bad(format!("'{s}': {v} is not finite"))),
            Err(e) => Err(bad(format!("'{s}': {e}"))),
        };
        rows.push(TrajectoryRow {
            frame_seq: int(seq)?,
            stamp_ns: int(stamp)?,
            pose: Pose2::new(real(x)?, real(y)?, real(yaw)?),
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trajectory_reads_back_exactly_and_bad_rows_name_their_line() {
        let rows = vec![
            TrajectoryRow {
                frame_seq: 3,
                stamp_ns: 1_765_000_000_123_456_789,
                pose: Pose2::new(0.1 + 0.2, -17.000000000000004, std::f64::consts::PI),
            },
            TrajectoryRow {
                frame_seq: 4,
                stamp_ns: 0,
                pose: Pose2::new(1e-300, 2.5, -1.0 / 3.0),
            },
        ];
        let text = trajectory_csv(rows.clone());
        assert_eq!(parse_trajectory_csv(&text), Ok(rows));
        assert_eq!(parse_trajectory_csv("x\n"), Err(TrajectoryError::Header));
        let bad = format!("{TRAJECTORY_CSV_HEADER}\n1,2,3,4,5\n1,2,NaN,4,5\n");
        assert!(
            matches!(parse_trajectory_csv(&bad), Err(TrajectoryError::Row { line: 3, .. })),
            "{:?}",
            parse_trajectory_csv(&bad)
        );
        let short = format!("{TRAJECTORY_CSV_HEADER}\n1,2,3\n");
        assert!(matches!(
            parse_trajectory_csv(&short),
            Err(TrajectoryError::Row { line: 2, .. })
        ));
    }
}
