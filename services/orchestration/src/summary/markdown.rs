//! The run summary in Markdown: the header and verdict, one row per robot, then latency,
//! costs, the merged map's figures, faults, plots and files.

use super::Summary;
use fleet::ranger_service::CalibrationSource;
use std::collections::BTreeMap;
use std::fmt::Write as _;

impl Summary {
    /// The summary in Markdown.
    pub fn markdown(&self) -> String {
        let mut o = String::new();
        self.write_header(&mut o);
        self.write_robot_table(&mut o);
        self.write_footer(&mut o);
        o
    }

    /// Title, interruption, run settings and the published = merged verdict.
    fn write_header(&self, o: &mut String) {
        let _ = writeln!(o, "# omnirange run: {} (fleet `{}`)\n", self.world, self.fleet);
        if self.interrupted {
            let missing = if self.missing_reports.is_empty() {
                String::new()
            } else {
                format!(
                    " No report from {} (last status used, or zeros).",
                    self.missing_reports.join(", ")
                )
            };
            let _ = writeln!(
                o,
                "**Interrupted**: the figures cover the run until it was stopped.{missing}\n"
            );
        }
        let _ = writeln!(
            o,
            "Localisation {}, pacing {}; {:.1} s simulated in {:.1} s wall time.\n",
            self.localisation, self.pacing, self.sim_s, self.wall_s
        );
        let verdict = if self.no_scan_lost {
            "no scan lost".to_owned()
        } else {
            format!("{} SCANS LOST", self.scans_lost)
        };
        let extra = match self.unexpected_extra {
            0 => String::new(),
            n => format!(", and {n} unexpected extra (merged on a fleet robot's key but not published by its service)"),
        };
        let _ = writeln!(
            o,
            "Scans published {}, merged {}: **{verdict}**{extra}.\n",
            self.scans_published, self.scans_merged
        );
        if !self.refused_by_reason.is_empty() {
            let list =
                |m: &BTreeMap<String, u64>| m.iter().map(|(k, n)| format!("{k} {n}")).collect::<Vec<_>>().join(", ");
            let _ = writeln!(
                o,
                "Refused by the aggregator: {} (by robot: {}).\n",
                list(&self.refused_by_reason),
                list(&self.refused_by_robot)
            );
        }
        for e in &self.errors {
            let _ = writeln!(o, "**Error**, robot {}: {}\n", e.robot_id, e.message);
        }
    }

    /// One row per robot.
    fn write_robot_table(&self, o: &mut String) {
        let _ = writeln!(
            o,
            "| robot | role | camera | calib. | frames pub. | fps | render ms | used | dropped | rejected | no model yet | scans pub. | merged | hist. versions | updates | latency p50 / p90 / p99 / max ms | ATE m | map F1 |"
        );
        let _ = writeln!(o, "|{}", "---|".repeat(18));
        for r in &self.robots {
            let l = r.latency_ms;
            let calibration = match r.calibration {
                None => format!("v{} (fits)", r.calibration_version),
                Some(CalibrationSource::Published) => format!("published v{}", r.calibration_version),
                Some(c) => format!("{c:?}").to_lowercase(),
            };
            let _ = writeln!(
                o,
                "| {}{} | {} | {} | {calibration} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {} | {} | {}–{} | {} | {:.1} / {:.1} / {:.1} / {:.1} | {} | {} |",
                r.robot_id,
                match (r.restarted, r.external_camera) {
                    (true, _) => " (killed, restarted)",
                    (false, true) => " (external camera)",
                    _ => "",
                },
                r.role,
                r.camera_model_id,
                r.frames_published,
                r.achieved_fps,
                r.render_ms_mean,
                r.frames_used,
                r.frames_dropped,
                r.frames_rejected,
                r.frames_waiting,
                r.scans_published,
                r.scans_merged,
                r.histogram_versions.0,
                r.histogram_versions.1,
                r.histogram_updates,
                l.p50,
                l.p90,
                l.p99,
                l.max,
                r.trajectory.map_or("–".into(), |t| format!("{:.2}", t.ate_rmse_m)),
                r.map.map_or("–".into(), |m| format!("{:.3}", m.occupied_f1)),
            );
        }
    }

    /// Latency, the merged map's figures, messages and liveliness, faults, files.
    fn write_footer(&self, o: &mut String) {
        let l = self.latency_ms;
        let _ = writeln!(
            o,
            "\nEnd-to-end latency (frame stamp → scan merged), all scans: p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, max {:.1} ms.\n",
            l.p50, l.p90, l.p99, l.max
        );
        let c = self.merge_cost_ms;
        let _ = writeln!(
            o,
            "Aggregator cost per scan (localise + merge, {}): p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms; p50 / p99 per robot: {}.\n",
            self.localisation,
            c.p50,
            c.p90,
            c.p99,
            c.max,
            self.robots
                .iter()
                .map(|r| format!("{} {:.2} / {:.2}", r.robot_id, r.merge_cost_ms.p50, r.merge_cost_ms.p99))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let estimates: Vec<String> = (self.robots.iter())
            .filter_map(|r| {
                r.colour_estimate.map(|e| {
                    format!(
                        "{} [{:.3}, {:.3}, {:.3}] (+{:.2} nats a pixel, {} pixels)",
                        r.robot_id, e.gains[0], e.gains[1], e.gains[2], e.improvement_nats, e.samples
                    )
                })
            })
            .collect();
        if !estimates.is_empty() {
            let _ = writeln!(
                o,
                "Colour gains each ranger estimated from its own floor (R, G, B; before the declared transfer): {}.\n",
                estimates.join("; ")
            );
        }
        let taught: Vec<String> = (self.robots.iter())
            .filter_map(|r| {
                r.map_teaching.map(|t| {
                    format!(
                        "{} {} frames, {} floor / {} obstacle pixels ({} capped), {} updates ({} refused), {} tiles held",
                        r.robot_id,
                        t.frames_taught,
                        t.floor_pixels,
                        t.obstacle_pixels,
                        t.pixels_capped,
                        t.updates.updates_taken,
                        t.updates.updates_refused,
                        t.tiles_held
                    )
                })
            })
            .collect();
        if !taught.is_empty() {
            let _ = writeln!(
                o,
                "Map teaching (each ranger's own pixels labelled from the fleet's map at its map pose): {}.\n",
                taught.join("; ")
            );
        }
        let competence: Vec<String> = (self.robots.iter())
            .filter(|r| r.competence.scans_known > 0 || r.competence.scans_untrusted > 0)
            .map(|r| {
                let c = &r.competence;
                let f = |v: Option<f32>| v.map_or("—".into(), |v| format!("{v:.2}"));
                format!(
                    "{} median {} lowest {}, {} of {} scans untrusted",
                    r.robot_id,
                    f(c.median()),
                    f(c.min),
                    c.scans_untrusted,
                    r.scans_published
                )
            })
            .collect();
        if !competence.is_empty() {
            let _ = writeln!(
                o,
                "Competence (the share of the floor each ranger just drove over that its model calls free; below the threshold a scan's hits go out untrusted: free space, no walls): {}.\n",
                competence.join("; ")
            );
        }
        o.push_str(&fleet::stages::markdown(
            self.robots.iter().map(|r| (r.robot_id.as_str(), &r.stages)),
            self.aggregator_cpu_s,
            self.wall_s,
        ));
        if self.aggregator_peak_rss_bytes > 0 {
            let _ = writeln!(
                o,
                "Aggregator memory: {:.0} MB resident at the end, {:.0} MB at its peak.\n",
                self.aggregator_rss_bytes as f64 / 1e6,
                self.aggregator_peak_rss_bytes as f64 / 1e6
            );
        }
        if self.robots.iter().any(|r| r.closures.tried > 0) {
            let _ = writeln!(
                o,
                "Pose graph: loop closures kept / tried (refused by the match, by the graph) per robot: {}; the maps were redrawn {} times from the corrected poses.\n",
                self.robots
                    .iter()
                    .map(|r| {
                        let c = r.closures;
                        format!(
                            "{} {} / {} ({}, {})",
                            r.robot_id, c.accepted, c.tried, c.refused_by_match, c.refused_by_graph
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
                self.map_redraws
            );
        }
        if let Some(m) = &self.merged_map {
            let _ = writeln!(
                o,
                "Merged map against the ground truth (within {} cells, region within reach of every path): occupied precision {:.3}, recall {:.3}, **F1 {:.3}**, free IoU {:.3}, coverage {:.3}.\n",
                m.tolerance_cells, m.occupied_precision, m.occupied_recall, m.occupied_f1, m.free_iou, m.coverage
            );
        }
        if let Some(w) = &self.moving_world {
            let (m, g) = (&w.map_at_end, &w.ghosts);
            let _ = writeln!(
                o,
                "Things move in this world: the merged map against what stands at the end ({:.1} s): occupied precision {:.3}, recall {:.3}, **F1 {:.3}**; ghost cells (occupied where something stood but nothing has for {:.0} s) **{} of {} occupied ({:.2} %)**.\n",
                w.end_s,
                m.occupied_precision,
                m.occupied_recall,
                m.occupied_f1,
                g.recent_s,
                g.ghost_cells,
                g.occupied_cells,
                100.0 * g.share
            );
            for c in &w.changes {
                let _ = writeln!(
                    o,
                    "- {} (last change at {:.0} s): {}",
                    c.object,
                    c.last_change_s,
                    c.figures()
                );
            }
            if !w.changes.is_empty() {
                o.push('\n');
            }
        }
        let _ = writeln!(
            o,
            "Undecodable messages at the aggregator: {}. Liveliness: {} joins, {} leaves.\n",
            self.decode_rejected,
            self.joined.len(),
            self.left.len()
        );
        for r in self.restarts.iter().filter(|r| r.service == "aggregator") {
            let _ = writeln!(
                o,
                "Fault injected: the aggregator killed (SIGKILL) at driver frame {} of the first robot, having merged {} scans (its last status); restarted and ready in {:.2} s. It restored {} scans from its snapshot and replayed {} from its log in {} ms; the publishers' caches sent {} again (refused as duplicates).\n",
                r.at_frame,
                r.merged_when_restarted,
                r.restart_s,
                self.aggregator_restored_from_snapshot,
                self.aggregator_replayed,
                self.aggregator_replay_ms,
                self.refused_by_reason.get("duplicate").copied().unwrap_or(0)
            );
        }
        for r in self.restarts.iter().filter(|r| r.service != "aggregator") {
            let _ = writeln!(
                o,
                "Fault injected: {} killed (SIGKILL) at driver frame {} after {} scans; restarted and ready in {:.2} s (the aggregator had merged {} of its scans by then).\n",
                r.service, r.at_frame, r.scans_published_before, r.restart_s, r.merged_when_restarted
            );
        }
        if !self.plots.is_empty() {
            let _ = writeln!(o, "## Plots\n");
            for (file, caption) in &self.plots {
                let _ = writeln!(o, "![{caption}]({file})\n");
            }
        }
        let _ = writeln!(
            o,
            "Files: `map.png`, `map.pgm` + `map.yaml` (merged), `map_<robot>.*` (per robot), `trajectory_<robot>.csv` (estimated poses), `run/` (logs, status and reports of every service)."
        );
    }
}
