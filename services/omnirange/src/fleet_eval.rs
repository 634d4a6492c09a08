//! `omnirange eval fleet`: the fleet run per seed and localisation mode, each judged against the
//! truth, and one table of the figures that matter — per robot ATE, merged F1, free IoU —
//! with their median and worst over the seeds (one seed is chaos) — and per ranger its map's
//! F1 and precision, its competence and its estimated colour gains. `--faithful` also runs every
//! seed with every camera rendered as declared (each `true_colour_response` and `colour_drift`
//! dropped) and gives each ranger's F1 with the changed camera against the faithful one
//! (issue 30).

use crate::fleet_cmd::{run_and_judge, signals};
use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use clap::Args;
use orchestration::summary::Summary;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `omnirange eval fleet`.
#[derive(Debug, Args)]
pub struct FleetEvalArgs {
    /// Scenario file (a fleet scenario).
    pub scenario: PathBuf,
    /// Output folder: `<mode>/seed_<n>/` per run, `fleet_eval.md` and `fleet_eval.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds: a range `1-5` or a list `1,7,9` (each replaces `[run] seed`).
    #[arg(long, default_value = "1-5")]
    pub seeds: String,
    /// Localisation modes: `all` or a list of ground_truth, odometry, scan_matching,
    /// cooperative_scan_matching, pose_graph.
    #[arg(long, default_value = "all")]
    pub localisation: String,
    /// Also run every seed with the cameras faithful (their true responses and drift
    /// dropped) and compare each ranger's map with both.
    #[arg(long)]
    pub faithful: bool,
    /// Override the scenario's `fleet.pacing` in every run: lock_step or real_time.
    #[arg(long, value_parser = crate::fleet_cmd::parse_pacing)]
    pub pacing: Option<config::Pacing>,
    /// Override the scenario's `run.frame_rate_hz` in every run.
    #[arg(long)]
    pub frame_rate_hz: Option<f64>,
}

/// The scenario with every camera rendered as declared: each `true_colour_response` and
/// `colour_drift` line dropped (checked: the result parses and no robot keeps either).
fn faithful_variant(text: &str, origin: &str) -> Result<String> {
    const KEYS: [&str; 2] = ["true_colour_response", "colour_drift"];
    let kept: Vec<&str> = text
        .lines()
        .filter(|line| {
            let key = line.split('=').next().map(str::trim);
            !(line.contains('=') && key.is_some_and(|k| KEYS.contains(&k)))
        })
        .collect();
    let variant = kept.join("\n") + "\n";
    let parsed = world::parse_scenario(&variant, origin).with_context(|| format!("{origin}, faithful"))?;
    if let Some(r) =
        (parsed.robots.iter()).find(|r| r.camera.true_colour_response.is_some() || r.camera.colour_drift.is_some())
    {
        bail!(
            "{origin}: robot {}'s true colour response or drift is not on a line of its own (write it as `key = {{ ... }}` in [robots.camera])",
            r.id
        );
    }
    Ok(variant)
}

const MODES: [&str; 5] = [
    "ground_truth",
    "odometry",
    "scan_matching",
    "cooperative_scan_matching",
    "pose_graph",
];

fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let bad = || format!("--seeds {text}: expected a range like 1-5 or a list like 1,7,9");
    let seeds: Vec<u64> = match text.split_once('-') {
        Some((a, b)) => {
            let (a, b): (u64, u64) = (a.trim().parse().with_context(bad)?, b.trim().parse().with_context(bad)?);
            if a > b || b - a >= 100 {
                bail!("--seeds {text}: need a rising range of at most 100 seeds");
            }
            (a..=b).collect()
        }
        None => text
            .split(',')
            .map(|s| s.trim().parse().with_context(bad))
            .collect::<Result<_>>()?,
    };
    if seeds.is_empty() {
        bail!(bad());
    }
    Ok(seeds)
}

fn parse_modes(text: &str) -> Result<Vec<&'static str>> {
    if text == "all" {
        return Ok(MODES.to_vec());
    }
    text.split(',')
        .map(|m| {
            MODES
                .iter()
                .find(|&&known| known == m.trim())
                .copied()
                .with_context(|| format!("--localisation {m}: expected all or {}", MODES.join(", ")))
        })
        .collect()
}

/// `value` for `key` in `[section]` of a TOML text: the key's line replaced, or inserted after
/// the section header, or the section appended.
fn set_key(text: &str, section: &str, key: &str, value: &str) -> String {
    let header = format!("[{section}]");
    let mut out = Vec::new();
    let (mut in_section, mut seen_section, mut done) = (false, false, false);
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            if in_section && !done {
                out.push(format!("{key} = {value}"));
                done = true;
            }
            in_section = trimmed.split('#').next().is_some_and(|h| h.trim() == header);
            seen_section |= in_section;
        } else if in_section && !done {
            let name = trimmed.split('=').next().map(str::trim);
            if trimmed.contains('=') && name == Some(key) {
                out.push(format!("{key} = {value}"));
                done = true;
                continue;
            }
        }
        out.push(line.to_owned());
    }
    if in_section && !done {
        out.push(format!("{key} = {value}"));
    } else if !seen_section {
        out.push(String::new());
        out.push(header);
        out.push(format!("{key} = {value}"));
    }
    out.join("\n") + "\n"
}

/// One ranger's figures in one run.
#[derive(Debug, Clone, Serialize)]
struct RangerFigures {
    f1: Option<f64>,
    precision: Option<f64>,
    competence_median: Option<f32>,
    competence_min: Option<f32>,
    scans_untrusted: u64,
    scans: u64,
    gains: Option<[f64; 3]>,
}

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
struct RunFigures {
    mode: String,
    seed: u64,
    /// The cameras as the scenario has them, or faithful (`--faithful`).
    faithful: bool,
    rangers: BTreeMap<String, RangerFigures>,
    merged_f1: Option<f64>,
    free_iou: Option<f64>,
    ate_m: BTreeMap<String, Option<f64>>,
    no_scan_lost: bool,
    /// A world with movers: the merged map against what stands at the end, its ghost cells.
    moving_world: Option<mapping::ghosts::MovingWorldMetrics>,
}

fn figures_of(mode: &str, seed: u64, faithful: bool, s: &Summary) -> RunFigures {
    RunFigures {
        mode: mode.to_owned(),
        seed,
        faithful,
        rangers: (s.robots.iter())
            .filter(|r| r.role == "ranger")
            .map(|r| {
                let figures = RangerFigures {
                    f1: r.map.map(|m| m.occupied_f1),
                    precision: r.map.map(|m| m.occupied_precision),
                    competence_median: r.competence.median(),
                    competence_min: r.competence.min,
                    scans_untrusted: r.competence.scans_untrusted,
                    scans: r.scans_published,
                    gains: r.colour_estimate.map(|e| e.gains),
                };
                (r.robot_id.clone(), figures)
            })
            .collect(),
        merged_f1: s.merged_map.map(|m| m.occupied_f1),
        free_iou: s.merged_map.map(|m| m.free_iou),
        ate_m: s
            .robots
            .iter()
            .map(|r| (r.robot_id.clone(), r.trajectory.map(|t| t.ate_rmse_m)))
            .collect(),
        no_scan_lost: s.no_scan_lost,
        moving_world: s.moving_world.clone(),
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_owned(), |x| format!("{x:.digits$}"))
}

/// The table: a row per run (the cameras as given), then median and worst per mode.
fn markdown(scenario: &str, runs: &[RunFigures]) -> String {
    let runs: Vec<&RunFigures> = runs.iter().filter(|r| !r.faithful).collect();
    let robots: Vec<String> = runs
        .iter()
        .flat_map(|r| r.ate_m.keys().cloned())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let mut out = format!("# Fleet evaluation: {scenario}\n\n");
    let head: String = robots.iter().map(|r| format!(" ATE {r} m |")).collect();
    let _ = writeln!(out, "| mode | seed | merged F1 | free IoU |{head} no scan lost |");
    let _ = writeln!(out, "|---|---|---|---|{}---|", "---|".repeat(robots.len()));
    for r in &runs {
        let ates: String = robots
            .iter()
            .map(|id| format!(" {} |", cell(r.ate_m.get(id).copied().flatten(), 3)))
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} |{ates} {} |",
            r.mode,
            r.seed,
            cell(r.merged_f1, 3),
            cell(r.free_iou, 3),
            r.no_scan_lost
        );
    }
    let _ = writeln!(out, "\n## Median and worst over the seeds\n");
    let _ = writeln!(out, "| mode | runs | merged F1 median | worst |{head}");
    let _ = writeln!(out, "|---|---|---|---|{}", "---|".repeat(robots.len()));
    let modes: Vec<&str> = MODES
        .iter()
        .copied()
        .filter(|m| runs.iter().any(|r| r.mode == *m))
        .collect();
    for mode in modes {
        let of_mode: Vec<&RunFigures> = runs.iter().copied().filter(|r| r.mode == mode).collect();
        let f1: Vec<f64> = of_mode.iter().filter_map(|r| r.merged_f1).collect();
        let worst_f1 = f1.iter().copied().min_by(f64::total_cmp);
        let ates: String = robots
            .iter()
            .map(|id| {
                let v: Vec<f64> = of_mode
                    .iter()
                    .filter_map(|r| r.ate_m.get(id).copied().flatten())
                    .collect();
                let worst = v.iter().copied().max_by(f64::total_cmp);
                format!(" {} (worst {}) |", cell(median(v), 3), cell(worst, 3))
            })
            .collect();
        let _ = writeln!(
            out,
            "| {mode} | {} | {} | {} |{ates}",
            of_mode.len(),
            cell(median(f1), 3),
            cell(worst_f1, 3)
        );
    }
    out + &moving_markdown(&runs)
}

/// Runs in a world with movers: the merged map against the truth at the end and its ghost
/// cells (nothing when no run had movers).
fn moving_markdown(runs: &[&RunFigures]) -> String {
    let moving: Vec<(&RunFigures, &mapping::ghosts::MovingWorldMetrics)> = runs
        .iter()
        .filter_map(|r| r.moving_world.as_ref().map(|m| (*r, m)))
        .collect();
    if moving.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\n## A world that moves\n\n| mode | seed | merged F1 against the end | ghost cells of occupied | ghost share | changed objects: old place still occupied / new place found |\n|---|---|---|---|---|---|\n",
    );
    for (r, m) in &moving {
        let g = &m.ghosts;
        let share = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{:.0} %", 100.0 * v));
        let changes: Vec<String> = (m.changes.iter())
            .map(|c| {
                format!(
                    "{} {} / {}",
                    c.object,
                    share(c.old_place_still_occupied),
                    share(c.new_place_found)
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {} of {} | {:.2} % | {} |",
            r.mode,
            r.seed,
            m.map_at_end.occupied_f1,
            g.ghost_cells,
            g.occupied_cells,
            100.0 * g.share,
            changes.join(", ")
        );
    }
    let changed: Vec<String> = (moving.iter())
        .flat_map(|(r, m)| {
            (m.changes.iter()).map(|c| format!("| {} | {} | {} | {} |", r.mode, r.seed, c.object, c.figures()))
        })
        .collect();
    if !changed.is_empty() {
        out.push_str(
            "\nChanged objects, seen after their change by some robot's mapping sensor (line of sight from the true poses, in at least two frames):\n\n| mode | seed | object | figures |\n|---|---|---|---|\n",
        );
        out.push_str(&(changed.join("\n") + "\n"));
    }
    out
}

/// Per ranger and run: its map, competence and gains, and with `--faithful` its F1 against
/// the same ranger with a faithful camera; then the median and worst difference per ranger.
fn rangers_markdown(runs: &[RunFigures]) -> String {
    let mut out = String::from("\n## Rangers\n\n");
    let _ = writeln!(
        out,
        "| mode | seed | ranger | F1 | precision | F1 faithful | Δ F1 | competence median / lowest | untrusted scans | gains R, G, B |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    let mut deltas: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for r in runs.iter().filter(|r| !r.faithful) {
        let twin = runs.iter().find(|t| t.faithful && t.mode == r.mode && t.seed == r.seed);
        for (id, f) in &r.rangers {
            let faithful_f1 = twin.and_then(|t| t.rangers.get(id)).and_then(|t| t.f1);
            let delta = f.f1.zip(faithful_f1).map(|(a, b)| a - b);
            if let Some(d) = delta {
                deltas.entry((r.mode.clone(), id.clone())).or_default().push(d);
            }
            let c = |v: Option<f32>| cell(v.map(f64::from), 2);
            let gains = f
                .gains
                .map_or("–".to_owned(), |g| format!("{:.3}, {:.3}, {:.3}", g[0], g[1], g[2]));
            let _ = writeln!(
                out,
                "| {} | {} | {id} | {} | {} | {} | {} | {} / {} | {} of {} | {gains} |",
                r.mode,
                r.seed,
                cell(f.f1, 3),
                cell(f.precision, 3),
                cell(faithful_f1, 3),
                delta.map_or("–".to_owned(), |d| format!("{d:+.3}")),
                c(f.competence_median),
                c(f.competence_min),
                f.scans_untrusted,
                f.scans
            );
        }
    }
    if !deltas.is_empty() {
        let _ = writeln!(
            out,
            "\nΔ F1 (changed camera − faithful) per ranger, median and worst over the seeds:\n"
        );
        for ((mode, id), d) in deltas {
            let worst = d.iter().copied().min_by(f64::total_cmp);
            let _ = writeln!(
                out,
                "- {mode} {id}: median {} worst {} ({} seeds)",
                cell(median(d.clone()), 3),
                cell(worst, 3),
                d.len()
            );
        }
    }
    out
}

/// `omnirange eval fleet`.
pub fn run(args: &FleetEvalArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read scenario {}", args.scenario.display()))?;
    let seeds = parse_seeds(&args.seeds)?;
    let modes = parse_modes(&args.localisation)?;
    let origin = args.scenario.display().to_string();
    let stop = signals()?;
    let exe = std::env::current_exe().context("locating the omnirange executable")?;
    let faithful_text = if args.faithful {
        Some(faithful_variant(&text, &origin)?)
    } else {
        None
    };
    let variants: Vec<(bool, &str)> = std::iter::once((false, text.as_str()))
        .chain(faithful_text.as_deref().map(|t| (true, t)))
        .collect();
    let mut jobs = Vec::new();
    for &mode in &modes {
        for &seed in &seeds {
            jobs.extend(variants.iter().map(|&(faithful, text)| (mode, seed, faithful, text)));
        }
    }
    let mut runs = Vec::new();
    for (mode, seed, faithful, text) in jobs {
        let variant = set_key(
            &set_key(text, "run", "seed", &seed.to_string()),
            "fleet",
            "localisation",
            &format!("\"{mode}\""),
        );
        world::parse_scenario(&variant, &origin).with_context(|| format!("{origin} with seed {seed}, {mode}"))?;
        let base = if faithful {
            args.out.join("faithful")
        } else {
            args.out.clone()
        };
        let out_dir = base.join(mode).join(format!("seed_{seed}"));
        tracing::info!(mode, seed, out = %out_dir.display(), "fleet run");
        let options = orchestration::supervisor::RunOptions {
            scenario_text: variant,
            scenario_origin: format!(
                "{origin} (seed {seed}, {mode}{})",
                if faithful { ", faithful" } else { "" }
            ),
            out_dir,
            exe: exe.clone(),
            chaos: Vec::new(),
            pacing: args.pacing,
            frame_rate_hz: args.frame_rate_hz.map(crate::fleet_cmd::check_rate).transpose()?,
            progress: false,
            ready_timeout: Duration::from_secs(120),
            join: orchestration::join::JoinOptions::default(),
            secure: false,
            record: None,
            foxglove: None,
        };
        let summary = run_and_judge(&options, &stop)?;
        if summary.interrupted {
            bail!("interrupted during seed {seed}, {mode}");
        }
        runs.push(figures_of(mode, seed, faithful, &summary));
        let report = markdown(&origin, &runs) + &rangers_markdown(&runs);
        write_atomic(&args.out.join("fleet_eval.md"), report.as_bytes())?;
    }
    write_atomic(
        &args.out.join("fleet_eval.json"),
        serde_json::to_string_pretty(&runs)?.as_bytes(),
    )?;
    eprintln!("{}{}", markdown(&origin, &runs), rangers_markdown(&runs));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_faithful_variant_drops_every_true_response_and_drift_and_refuses_one_it_cannot() {
        let text = include_str!("../../../scenarios/fleet_undeclared_cameras.toml");
        let changed = world::parse_scenario(text, "undeclared").expect("scenario");
        assert!(changed.robots.iter().any(|r| r.camera.true_colour_response.is_some()));
        assert!(changed.robots.iter().any(|r| r.camera.colour_drift.is_some()));
        let faithful = faithful_variant(text, "undeclared").expect("faithful");
        let parsed = world::parse_scenario(&faithful, "faithful").expect("parses");
        assert_eq!(parsed.robots.len(), changed.robots.len());
        for (a, b) in parsed.robots.iter().zip(&changed.robots) {
            assert!(a.camera.true_colour_response.is_none() && a.camera.colour_drift.is_none());
            assert_eq!(
                a.camera.colour_response, b.camera.colour_response,
                "the declared response stays"
            );
        }
        let hidden = text.replacen(
            "true_colour_response = { white_balance = [1.25, 1.0, 0.75] }",
            "true_colour_response.white_balance = [1.25, 1.0, 0.75]",
            1,
        );
        assert_ne!(hidden, text);
        let err = faithful_variant(&hidden, "hidden").expect_err("a dotted key is not a line of its own");
        assert!(format!("{err:#}").contains("r1"), "{err:#}");
    }

    #[test]
    fn a_key_is_replaced_inserted_or_its_section_appended() {
        let text = "[run] # the run\nseed = 3\nframe_rate_hz = 2.0\n\n[fleet]\nname = \"a\"\n";
        let t = set_key(text, "run", "seed", "9");
        assert!(t.contains("seed = 9") && !t.contains("seed = 3"), "{t}");
        let t = set_key(text, "fleet", "localisation", "\"odometry\"");
        assert!(t.contains("name = \"a\"\nlocalisation = \"odometry\""), "{t}");
        let t = set_key("[run]\nseed = 1\n", "fleet", "localisation", "\"odometry\"");
        assert!(t.ends_with("[fleet]\nlocalisation = \"odometry\"\n"), "{t}");
        let t = set_key("[run]\nseed = 1\n[world]\nseed_like = 2\n", "world", "seed", "5");
        assert!(t.contains("seed_like = 2") && t.contains("seed = 5"), "{t}");
    }

    #[test]
    fn seeds_and_modes_parse_and_bad_ones_say_why() {
        assert_eq!(parse_seeds("1-3").expect("range"), vec![1, 2, 3]);
        assert_eq!(parse_seeds("4,9").expect("list"), vec![4, 9]);
        assert!(parse_seeds("5-1").is_err());
        assert!(format!("{:#}", parse_seeds("x").unwrap_err()).contains("--seeds x"));
        assert_eq!(parse_modes("all").expect("all").len(), MODES.len());
        assert!(format!("{:#}", parse_modes("gps").unwrap_err()).contains("--localisation gps"));
    }
}
