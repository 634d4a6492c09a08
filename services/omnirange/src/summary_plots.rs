//! The run summary's plots: latency per stage (CDF), scans merged per robot over time, the
//! colour-model version of each robot's scans over time (from the aggregator's
//! `run/merges.csv`, `fleet::merge_log`) and, where the truth is known, each robot's position
//! error over time (from the evaluation). Each is a PNG beside `summary.md`, which links it.

use anyhow::{Context, Result};
use eval::fleet_run::RunEvaluation;
use eval::plot::{Labels, LegendAt, Series, XAxis, cdf, lines};
use fleet::merge_log::{MERGES_CSV, MergeRow, read_merges};
use orchestration::summary::Summary;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// At most this many points per CDF line.
const CDF_POINTS: usize = 400;

/// Every merge row in `run_dirs` (the aggregator's host has the file; the others have none).
fn merges_of(run_dirs: &[PathBuf]) -> Result<Vec<MergeRow>> {
    let mut rows = Vec::new();
    for dir in run_dirs {
        let path = dir.join(MERGES_CSV);
        if path.exists() {
            let (mut found, skipped) = read_merges(&path)?;
            if skipped > 0 {
                tracing::warn!(path = %path.display(), skipped, "merges.csv: torn or malformed lines skipped");
            }
            rows.append(&mut found);
        }
    }
    rows.sort_by_key(|r| r.merged_ns);
    Ok(rows)
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// `later - earlier` in ms where both are known and in order.
fn stage_ms(earlier: u64, later: u64) -> Option<f64> {
    (earlier > 0 && later >= earlier).then(|| ms(later - earlier))
}

/// The CDF of each stage over every scan that carries its timing.
fn stage_series(rows: &[MergeRow]) -> Vec<Series> {
    type Stage = (&'static str, fn(&MergeRow) -> Option<f64>);
    let stages: [Stage; 5] = [
        ("capture → frame received (render + shared memory)", |r| {
            stage_ms(r.stamp_ns, r.received_ns)
        }),
        ("frame received → scan published (scan + outbox)", |r| {
            stage_ms(r.received_ns, r.published_ns)
        }),
        ("scan published → merged (zenoh + aggregator)", |r| {
            stage_ms(r.published_ns, r.merged_ns)
        }),
        ("frame received → merged", |r| stage_ms(r.received_ns, r.merged_ns)),
        ("aggregator's localise + merge", |r| Some(ms(r.merge_cost_ns))),
    ];
    stages
        .iter()
        .filter_map(|(name, of)| {
            let samples: Vec<f64> = rows.iter().filter_map(of).collect();
            (!samples.is_empty()).then(|| Series {
                name: format!("{name}, p99 {:.2} ms", quantile(&samples, 0.99)),
                points: cdf(samples, CDF_POINTS),
            })
        })
        .collect()
}

fn quantile(samples: &[f64], q: f64) -> f64 {
    let mut sorted = samples.to_vec();
    sorted.sort_unstable_by(f64::total_cmp);
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Per robot, one point per merged scan: (seconds since `t0_ns`, `value`).
fn per_robot(rows: &[MergeRow], t0_ns: u64, value: impl Fn(&MergeRow, usize) -> f64) -> Vec<Series> {
    let mut by_robot: BTreeMap<&str, Vec<(f64, f64)>> = BTreeMap::new();
    for r in rows {
        let points = by_robot.entry(r.robot_id.as_str()).or_default();
        let s = r.merged_ns.saturating_sub(t0_ns) as f64 / 1e9;
        points.push((s, value(r, points.len() + 1)));
    }
    by_robot
        .into_iter()
        .map(|(id, points)| Series {
            name: id.to_owned(),
            points,
        })
        .collect()
}

fn save(out_dir: &Path, file: &str, image: &image::RgbImage) -> Result<()> {
    let path = out_dir.join(file);
    image.save(&path).with_context(|| format!("writing {}", path.display()))
}

/// Draws the plots into `out_dir` and lists them in the summary. Without `merges.csv` (an
/// aggregator from before it, or one that could not write it) only the position-error plot is
/// drawn.
pub fn draw(
    summary: &mut Summary,
    run_dirs: &[PathBuf],
    out_dir: &Path,
    evaluation: Option<&RunEvaluation>,
) -> Result<()> {
    let rows = merges_of(run_dirs)?;
    let mut plots: Vec<(String, String, image::RgbImage)> = Vec::new();
    if let Some(first) = rows.first() {
        let t0 = first.merged_ns;
        let title = format!("Latency per stage, every robot ({} merged scans)", rows.len());
        let image = lines(
            Labels {
                title: &title,
                x: "latency (ms, log scale)",
                y: "fraction of scans at or below",
            },
            &stage_series(&rows),
            XAxis::Log,
            Some(0.0..1.02),
            LegendAt::LowerRight,
        )?;
        plots.push(("latency_stages.png".into(), "Latency per stage (CDF)".into(), image));
        let image = lines(
            Labels {
                title: "Scans merged per robot over time",
                x: "time since the first merge (s)",
                y: "scans merged",
            },
            &per_robot(&rows, t0, |_, n| n as f64),
            XAxis::Linear,
            None,
            LegendAt::UpperLeft,
        )?;
        plots.push((
            "merged_over_time.png".into(),
            "Scans merged per robot over time".into(),
            image,
        ));
        let image = lines(
            Labels {
                title: "Colour-model (histogram) version of each robot's merged scans",
                x: "time since the first merge (s)",
                y: "histogram version",
            },
            &per_robot(&rows, t0, |r, _| r.histogram_version as f64),
            XAxis::Linear,
            None,
            LegendAt::UpperLeft,
        )?;
        plots.push((
            "histogram_versions.png".into(),
            "Histogram version of the merged scans over time".into(),
            image,
        ));
    } else {
        tracing::warn!("no merges.csv in the run folder: the summary has no latency or merge plots");
    }
    if let Some(e) = evaluation.filter(|e| !e.robots.is_empty()) {
        let t0 = e
            .robots
            .values()
            .filter_map(|r| r.position_error_m.first().map(|p| p.0))
            .min()
            .unwrap_or(0);
        let series: Vec<Series> = e
            .robots
            .iter()
            .map(|(id, r)| Series {
                name: format!("{id} (ATE {:.2} m)", r.trajectory.ate_rmse_m),
                points: r
                    .position_error_m
                    .iter()
                    .map(|&(stamp, err)| (stamp.saturating_sub(t0) as f64 / 1e9, err))
                    .collect(),
            })
            .collect();
        let title = format!(
            "Position error of the aggregator's poses against the truth ({})",
            summary.localisation
        );
        let image = lines(
            Labels {
                title: &title,
                x: "time since the first frame (s)",
                y: "position error (m)",
            },
            &series,
            XAxis::Linear,
            None,
            LegendAt::UpperLeft,
        )?;
        plots.push((
            "position_error.png".into(),
            "Position error per robot over time".into(),
            image,
        ));
    }
    if let Some(plot) = competence_plot(summary)? {
        plots.push(plot);
    }
    summary.plots.clear();
    for (file, caption, image) in plots {
        save(out_dir, &file, &image)?;
        summary.plots.push((file, caption));
    }
    Ok(())
}

/// Each ranger's competence over time (from its report), with the threshold's effect in the
/// legend.
fn competence_plot(summary: &Summary) -> Result<Option<(String, String, image::RgbImage)>> {
    let traced: Vec<_> = (summary.robots.iter())
        .filter(|r| !r.competence.points.is_empty())
        .collect();
    let Some(t0) = traced
        .iter()
        .filter_map(|r| r.competence.points.first().map(|p| p.0))
        .min()
    else {
        return Ok(None);
    };
    let series: Vec<Series> = traced
        .iter()
        .map(|r| Series {
            name: format!(
                "{} ({} of {} scans untrusted)",
                r.robot_id, r.competence.scans_untrusted, r.scans_published
            ),
            points: (r.competence.points.iter())
                .map(|&(stamp, c)| (stamp.saturating_sub(t0) as f64 / 1e9, f64::from(c)))
                .collect(),
        })
        .collect();
    let image = lines(
        Labels {
            title: "Competence: share of the floor just driven over that the model calls free",
            x: "time since the first frame (s)",
            y: "competence",
        },
        &series,
        XAxis::Linear,
        Some(0.0..1.02),
        LegendAt::LowerRight,
    )?;
    Ok(Some((
        "competence.png".into(),
        "Competence per ranger over time".into(),
        image,
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(robot: &str, seq: u64, version: u64) -> MergeRow {
        let stamp = 1_000_000_000_000 + seq * 100_000_000;
        MergeRow {
            robot_id: robot.into(),
            frame_seq: seq,
            stamp_ns: stamp,
            received_ns: stamp + 8_000_000,
            published_ns: stamp + 8_300_000,
            merged_ns: stamp + 11_000_000,
            histogram_version: version,
            merge_cost_ns: 900_000,
            arrived_ns: stamp + 9_000_000,
        }
    }

    #[test]
    fn stages_come_from_the_rows_and_untimed_rows_are_left_out_of_the_robot_stages() {
        let mut rows: Vec<MergeRow> = (0..100).map(|i| row("r1", i, 1 + i / 50)).collect();
        let mut untimed = row("t1", 0, 1);
        (untimed.received_ns, untimed.published_ns) = (0, 0);
        rows.push(untimed);
        let series = stage_series(&rows);
        assert_eq!(series.len(), 5);
        // capture → received: 8 ms for every timed row, and the untimed one is not there.
        assert_eq!(series[0].points.len(), 100);
        assert!(series[0].points.iter().all(|p| (p.0 - 8.0).abs() < 1e-9));
        assert!(series[0].name.contains("p99 8.00 ms"), "{}", series[0].name);
        // published → merged: 2.7 ms; the merge cost has every row.
        assert!(series[2].points.iter().all(|p| (p.0 - 2.7).abs() < 1e-9));
        assert_eq!(series[4].points.len(), 101);
        let merged = per_robot(&rows, rows[0].merged_ns, |_, n| n as f64);
        assert_eq!(merged.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["r1", "t1"]);
        assert_eq!(merged[0].points.last().map(|p| p.1), Some(100.0));
        let versions = per_robot(&rows, rows[0].merged_ns, |r, _| r.histogram_version as f64);
        assert_eq!(versions[0].points[49].1, 1.0);
        assert_eq!(versions[0].points[50].1, 2.0);
    }
}
