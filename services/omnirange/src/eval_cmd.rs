//! `omnirange eval accuracy`: the paper's accuracy experiment with its tables and figures.

use crate::output::{save_png, write_atomic};
use crate::scenario_file;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use eval::accuracy::laser_view;
use eval::figures::{accuracy_figures, figure1};
use eval::report::{markdown, paper_figures};
use fleet::files::write_file_set;
use omnicam::BirdsEyeView;
use std::path::{Path, PathBuf};
use world::Simulation;

/// The experiments.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Rangefinder accuracy against the laser and the ground truth (paper §4.2, Tables 1-4,
    /// figures 9-10): report.md, report.json and PNGs in --out.
    Accuracy(AccuracyArgs),
    /// Map building (paper §4.3): {omnicam, laser} x {ground truth, scan matching + INS}: four
    /// maps (PNG, PGM + YAML) and their metrics against the ground truth in --out.
    Mapping(MappingArgs),
    /// The fleet run per seed and localisation mode, judged against the truth: per robot ATE,
    /// merged F1 and free IoU with median and worst over the seeds (fleet_eval.md / .json).
    Fleet(crate::fleet_eval::FleetEvalArgs),
}

/// Arguments of `omnirange eval mapping`.
#[derive(Debug, Args)]
pub struct MappingArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Trainer robot id (default: the first trainer).
    #[arg(long)]
    pub robot: Option<String>,
    /// Pixels per map cell in the PNGs.
    #[arg(long, default_value_t = 2)]
    pub px_per_cell: u32,
}

/// Arguments of `omnirange eval accuracy`. Parameter flags override the scenario's
/// `[rangefinder]` section (whose defaults are the paper's Table 1).
#[derive(Debug, Args)]
pub struct AccuracyArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Trainer robot id (default: the first trainer).
    #[arg(long)]
    pub robot: Option<String>,
    /// Histogram probability threshold theta.
    #[arg(long, value_parser = parse_theta)]
    pub theta: Option<config::Threshold>,
    /// Histogram bins per colour axis (power of two).
    #[arg(long)]
    pub bins: Option<u32>,
    /// Free-space rule: one_class (the paper's, P >= theta) or two_class (against an obstacle
    /// histogram).
    #[arg(long, value_parser = parse_decision)]
    pub decision: Option<config::Decision>,
    /// Protocol: paper (train on the first frames, then test; the default) or online (every
    /// frame scanned with the model learned from the frames before it).
    #[arg(long, value_parser = parse_protocol)]
    pub protocol: Option<config::Protocol>,
    /// Forgetting (online protocol): the histogram's half-life in frames (0: never forget).
    #[arg(long)]
    pub half_life_frames: Option<f64>,
    /// Automatic parameters (the default unless the scenario fixes θ): choose colour space, rule,
    /// theta, N and K on held-back training frames (the same as --theta auto; --colour-space pins
    /// the space searched).
    #[arg(long)]
    pub auto: bool,
    /// Self-supervision: after the training segment the robot also learns from the floor it
    /// drove over (the rangers' rule; see rangefinder::self_supervision).
    #[arg(long)]
    pub self_supervised: bool,
    /// Self-supervision: learn a footprint pixel only if the model accepts it with theta (or
    /// the prior odds) times this (0: every footprint pixel).
    #[arg(long)]
    pub accept_factor: Option<f64>,
    /// Colour space of the histogram: rgb (the paper's), chromaticity, hsv or c1c2c3.
    #[arg(long, value_parser = parse_colour_space)]
    pub colour_space: Option<rangefinder::ColourSpace>,
    /// Non-free pixels that confirm a hit (N).
    #[arg(long)]
    pub nonfree: Option<u32>,
    /// Free pixels that break a hit sequence (K).
    #[arg(long)]
    pub grouped: Option<u32>,
    /// Outlier rejection distance R, metres.
    #[arg(long)]
    pub rejection: Option<f64>,
    /// Fraction of the frames used for training and calibration.
    #[arg(long)]
    pub training_fraction: Option<f64>,
}

fn parse_theta(text: &str) -> Result<config::Threshold, String> {
    match text {
        "auto" => Ok(config::Threshold::Auto),
        number => match number.parse::<f64>() {
            Ok(theta) if (0.0..=1.0).contains(&theta) => Ok(config::Threshold::Fixed(theta)),
            _ => Err(format!("'{number}': expected a number in 0..=1 or auto")),
        },
    }
}

fn parse_protocol(text: &str) -> Result<config::Protocol, String> {
    match text {
        "paper" => Ok(config::Protocol::Paper),
        "online" => Ok(config::Protocol::Online),
        other => Err(format!("'{other}': expected paper or online")),
    }
}

fn parse_decision(text: &str) -> Result<config::Decision, String> {
    match text {
        "one_class" => Ok(config::Decision::OneClass),
        "two_class" => Ok(config::Decision::TwoClass),
        other => Err(format!("'{other}': expected one_class or two_class")),
    }
}

fn parse_colour_space(text: &str) -> Result<rangefinder::ColourSpace, String> {
    rangefinder::ColourSpace::ALL
        .into_iter()
        .find(|s| s.name() == text)
        .ok_or_else(|| format!("'{text}': expected rgb, chromaticity, hsv or c1c2c3"))
}

/// Runs `omnirange eval …`.
pub fn run(command: &EvalCommand) -> Result<()> {
    match command {
        EvalCommand::Accuracy(args) => accuracy(args),
        EvalCommand::Mapping(args) => mapping(args),
        EvalCommand::Fleet(args) => crate::fleet_eval::run(args),
    }
}

fn mapping(args: &MappingArgs) -> Result<()> {
    use eval::map_building::{Sensor, mapping_markdown, run_mapping};
    let scenario = scenario_file::load(&args.scenario)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    tracing::info!(scenario = %args.scenario.display(), "mapping experiment");
    let report = run_mapping(scenario, args.robot.as_deref()).context("mapping experiment")?;
    for run in &report.runs {
        let name = format!(
            "map_{}_{}",
            if run.sensor == Sensor::Omnicam {
                "omnicam"
            } else {
                "laser"
            },
            run.localisation.file_name()
        );
        let trajectories = [
            (image::Rgb([0, 170, 0]), report.truth.as_slice()),
            (image::Rgb([220, 0, 0]), run.estimate.as_slice()),
        ];
        let files = mapping::map_file_set(&run.grid, &name, args.px_per_cell, &trajectories)
            .with_context(|| format!("encoding {name}"))?;
        write_file_set(&args.out, &files)?;
        tracing::info!(map = %name, f1 = run.map.occupied_f1, ate_rmse_m = run.trajectory.ate_rmse_m, "map written");
    }
    write_atomic(&args.out.join("report.md"), mapping_markdown(&report).as_bytes())?;
    write_atomic(
        &args.out.join("report.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    Ok(())
}

fn accuracy(args: &AccuracyArgs) -> Result<()> {
    let mut scenario = scenario_file::load(&args.scenario)?;
    let c = &mut scenario.rangefinder;
    if let Some(v) = args.theta {
        c.probability_threshold = v;
    }
    if let Some(v) = args.bins {
        c.bins_per_channel = v;
    }
    if let Some(v) = args.colour_space {
        c.colour_space = Some(v);
    }
    if let Some(v) = args.decision {
        c.decision = v;
    }
    if args.auto {
        c.probability_threshold = config::Threshold::Auto;
    }
    if let Some(v) = args.protocol {
        c.protocol = v;
    }
    // The trainer's own rangefinder: self-supervision only when asked (the fleet's rangers
    // have it on by default).
    c.self_supervised = args.self_supervised;
    if let Some(v) = args.accept_factor {
        if !(0.0..=1.0).contains(&v) {
            bail!("--accept-factor {v}: need 0..=1");
        }
        c.self_supervision_accept_factor = v;
    }
    if let Some(v) = args.half_life_frames {
        if !(v.is_finite() && v >= 0.0) {
            bail!("--half-life-frames {v}: need a number of frames >= 0 (0: never forget)");
        }
        c.half_life_frames = v;
    }
    if let Some(v) = args.nonfree {
        c.nonfree_pixels = v;
    }
    if let Some(v) = args.grouped {
        c.grouped_pixels = v;
    }
    if let Some(v) = args.rejection {
        c.rejection_distance_m = v;
    }
    if let Some(v) = args.training_fraction {
        c.training_fraction = v;
    }
    if !(c.training_fraction > 0.0 && c.training_fraction < 1.0) {
        bail!(
            "--training-fraction {}: need a fraction strictly between 0 and 1",
            c.training_fraction
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    tracing::info!(scenario = %args.scenario.display(), "accuracy experiment");
    let figure1_inputs = scenario.clone();
    let report = eval::run_accuracy(scenario, args.robot.as_deref()).context("accuracy experiment")?;
    write_atomic(&args.out.join("report.md"), markdown(&report).as_bytes())?;
    let json = serde_json::json!({ "report": &report, "paper": paper_figures(&report.world).map(|p| serde_json::json!({
        "theta": p.theta, "le_minus_1m": p.le_minus_1m, "ge_1m": p.ge_1m, "ge_2_5m_pct": p.ge_2_5m_pct,
        "skewness_differences": p.skewness_differences, "skewness_laser": p.skewness_laser,
        "measurements": p.measurements, "mean_abs_m": p.mean_abs_m, "mean_abs_pct": p.mean_abs_pct })) });
    write_atomic(
        &args.out.join("report.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    for (name, image) in accuracy_figures(&report)? {
        save_png(&args.out.join(name), &image)?;
    }
    let mut sim = Simulation::new(figure1_inputs);
    let index = sim.robot_index(&report.robot).context("trainer vanished")?;
    write_figure1(
        &mut sim,
        index,
        report.training_frames / 2,
        report.params.training_margin_m,
        &args.out,
        "fig1",
    )?;
    write_figure2(&mut sim, index, &report, &args.out)?;
    let s = &report.eq6.vs_laser;
    let l = &report.lookup.vs_laser;
    tracing::info!(
        world = %report.world,
        eq6_mean_abs_m = s.mean_abs_m,
        lookup_mean_abs_m = l.mean_abs_m,
        measurements = s.measurements,
        out = %args.out.display(),
        "accuracy report written"
    );
    Ok(())
}

/// Writes figure 1 (three images) for robot `index`'s frame `k` as `<prefix>_a_birdseye_fov.png` …
pub fn write_figure1(
    sim: &mut Simulation,
    index: usize,
    k: u64,
    margin_m: f64,
    out: &Path,
    prefix: &str,
) -> Result<()> {
    let camera = *sim.robots[index].camera();
    let stride = camera.geometry.packed_stride_bytes();
    let mut frame = vec![0u8; camera.geometry.packed_frame_bytes()];
    sim.render_frame(index, k, &mut frame, stride, None)?;
    let scan = sim
        .laser_scan(index, k)
        .context("figure 1 needs a robot with a laser (a trainer)")?;
    let view = BirdsEyeView {
        size_px: 400,
        metres_per_px: 0.02,
    };
    let fig = figure1(&camera, &frame, stride, &laser_view(&scan), margin_m, view)?;
    save_png(&out.join(format!("{prefix}_a_birdseye_fov.png")), &fig.birdseye_fov)?;
    save_png(&out.join(format!("{prefix}_b_laser_free.png")), &fig.laser_free)?;
    save_png(&out.join(format!("{prefix}_c_training.png")), &fig.combined)
}

/// Figure 2b for the evaluated frame with the largest mean error.
fn write_figure2(sim: &mut Simulation, index: usize, report: &eval::AccuracyReport, out: &Path) -> Result<()> {
    let camera = *sim.robots[index].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let k = report.worst_frame;
    sim.render_frame(index, k, &mut frame, stride, None)?;
    let laser = sim.laser_scan(index, k).context("figure 2 needs the trainer's laser")?;
    let model = rangefinder::RangeModel::Lookup(report.trained_lookup.clone());
    let scanner = rangefinder::PolarScanner::new(g, stride, &model, report.params.scanner_params())?;
    let (mut radii, mut scan) = (Vec::new(), rangefinder::RangeScan::default());
    scanner.scan(&frame, &report.trained_classifier, &model, &mut radii, &mut scan)?;
    save_png(
        &out.join("fig2_scanlines_worst_frame.png"),
        &eval::figures::figure2(&camera, &frame, &scan, &laser_view(&laser), &model),
    )
}
