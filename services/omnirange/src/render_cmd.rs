//! `omnirange render`: omnicam frames, bird's-eye views and top-down pictures to PNG.

use crate::draw::TopDown;
use crate::output::{save_png, save_rgb};
use crate::scenario_file;
use anyhow::{Context, Result, bail};
use clap::Args;
use image::Rgb;
use indicatif::{ProgressBar, ProgressStyle};
use omnicam::{BirdsEyeView, birds_eye_view};
use std::path::{Path, PathBuf};
use world::Simulation;

/// Arguments of `omnirange render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Robot id (default: the first robot of the scenario).
    #[arg(long)]
    pub robot: Option<String>,
    /// Start at this simulated time, seconds.
    #[arg(long, conflicts_with = "frame")]
    pub at: Option<f64>,
    /// Start at this frame number.
    #[arg(long)]
    pub frame: Option<u64>,
    /// Number of frames to render.
    #[arg(long, default_value_t = 1, conflicts_with = "all_frames")]
    pub frames: u64,
    /// Render every frame of the run from the first one asked for.
    #[arg(long)]
    pub all_frames: bool,
    /// Only the omnicam frames (`<robot>_<frame>_omni.png`), e.g. to feed a camera publisher
    /// (clients/python/examples/publish_frames.py); `<robot>_poses.csv` is written either way.
    #[arg(long)]
    pub camera_only: bool,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Bird's-eye view scale, metres per pixel.
    #[arg(long, default_value_t = 0.02)]
    pub birdseye_m_per_px: f64,
    /// Bird's-eye view size, pixels.
    #[arg(long, default_value_t = 400)]
    pub birdseye_px: u32,
    /// Top-down picture scale, pixels per metre.
    #[arg(long, default_value_t = 25.0)]
    pub top_px_per_m: f64,
    /// Also write the three training images of the paper's figure 1 (bird's-eye view cut to
    /// the laser's field of view, laser free space, their combination); trainers only.
    #[arg(long)]
    pub training_images: bool,
}

/// The robot to render: `--robot`, or the first.
fn robot_index(args: &RenderArgs, sim: &Simulation) -> Result<usize> {
    let Some(id) = &args.robot else { return Ok(0) };
    sim.robot_index(id).with_context(|| {
        let ids: Vec<&str> = sim.robots.iter().map(|r| r.config.id.as_str()).collect();
        format!(
            "no robot '{id}' in {} (robots: {})",
            args.scenario.display(),
            ids.join(", ")
        )
    })
}

/// The first and last frame to render.
fn frame_range(args: &RenderArgs, sim: &Simulation) -> Result<(u64, u64)> {
    let fps = sim.scenario.run.frame_rate_hz;
    let first = match (args.at, args.frame) {
        (Some(t), _) if !(t.is_finite() && t >= 0.0) => bail!("--at {t}: need a time >= 0"),
        (Some(t), _) => (t * fps).round() as u64,
        (None, Some(k)) => k,
        (None, None) => 0,
    };
    if args.frames == 0 {
        bail!("--frames 0: nothing to render");
    }
    if args.all_frames && first < sim.frame_count {
        return Ok((first, sim.frame_count - 1));
    }
    let last = first + args.frames - 1;
    if last >= sim.frame_count {
        bail!(
            "frames {first}..={last} are past the end of the run ({} frames, {:.1} s)",
            sim.frame_count,
            sim.frame_count as f64 / fps
        );
    }
    Ok((first, last))
}

/// The top-down picture of frame `k`: the world, every route, the robot and its laser.
fn top_picture(sim: &mut Simulation, index: usize, k: u64, px_per_m: f64) -> TopDown {
    let pose = sim.true_pose(index, k);
    let mut top = TopDown::of_world(&sim.world, px_per_m);
    if let Some(scan) = sim.laser_scan(index, k) {
        top.laser(pose, &scan);
    }
    for (j, robot) in sim.robots.iter().enumerate() {
        let colour = if j == index {
            Rgb([30, 60, 220])
        } else {
            Rgb([120, 120, 200])
        };
        top.route(&robot.config.route.waypoints, colour);
    }
    top.robot(pose, Rgb([30, 60, 220]));
    top
}

fn progress_bar(frames: u64) -> ProgressBar {
    if frames <= 1 {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(frames);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}/{eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Runs `omnirange render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let scenario = scenario_file::load(&args.scenario)?;
    let margin_m = scenario.rangefinder.training_margin_m;
    let mut sim = Simulation::new(scenario);
    let index = robot_index(args, &sim)?;
    let (first, last) = frame_range(args, &sim)?;
    if args.training_images && sim.robots[index].laser.is_none() {
        bail!("--training-images needs a trainer (a robot with a laser)");
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let camera = *sim.robots[index].camera();
    let g = camera.geometry;
    let stride = g.packed_stride_bytes();
    let mut frame = vec![0u8; g.packed_frame_bytes()];
    let view = BirdsEyeView {
        size_px: args.birdseye_px,
        metres_per_px: args.birdseye_m_per_px,
    };
    let mut birdseye = vec![0u8; view.size_px as usize * view.size_px as usize * omnicam::RGB_BYTES_PER_PIXEL];
    let progress = progress_bar(last - first + 1);
    let id = sim.robots[index].config.id.clone();
    let mut poses = String::from(POSES_CSV_HEADER);
    for k in first..=last {
        sim.render_frame(index, k, &mut frame, stride, None)
            .with_context(|| format!("rendering frame {k} of robot {id}"))?;
        let stem = args.out.join(format!("{id}_{k:05}"));
        save_rgb(&with_suffix(&stem, "omni.png"), g.width_px, g.height_px, &frame)?;
        poses.push_str(&pose_row(&sim, index, k));
        if args.camera_only {
            progress.inc(1);
            continue;
        }
        birds_eye_view(&camera, &frame, stride, view, &mut birdseye)?;
        save_rgb(
            &with_suffix(&stem, "birdseye.png"),
            view.size_px,
            view.size_px,
            &birdseye,
        )?;
        let top = top_picture(&mut sim, index, k, args.top_px_per_m);
        save_png(&with_suffix(&stem, "top.png"), &top.image)?;
        if args.training_images {
            crate::eval_cmd::write_figure1(&mut sim, index, k, margin_m, &args.out, &format!("{id}_{k:05}_fig1"))?;
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    let poses_path = args.out.join(format!("{id}_poses.csv"));
    std::fs::write(&poses_path, poses).with_context(|| format!("writing {}", poses_path.display()))?;
    tracing::info!(robot_id = %id, first, last, out = %args.out.display(), "rendered");
    Ok(())
}

/// The columns of `<robot>_poses.csv`: one row per rendered frame.
const POSES_CSV_HEADER: &str =
    "seq,odometry_x_m,odometry_y_m,odometry_yaw_rad,ground_truth_x_m,ground_truth_y_m,ground_truth_yaw_rad\n";

/// Frame `k`'s row of `<robot>_poses.csv` (the poses a frame header carries).
fn pose_row(sim: &Simulation, index: usize, k: u64) -> String {
    let odo = sim.robots[index].odometry[k as usize];
    let truth = sim.true_pose(index, k);
    format!(
        "{k},{},{},{},{},{},{}\n",
        odo.x_m, odo.y_m, odo.yaw_rad, truth.x_m, truth.y_m, truth.yaw_rad
    )
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut name = stem.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push("_");
    name.push(suffix);
    stem.with_file_name(name)
}
