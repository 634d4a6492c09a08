//! `omnirange render`: omnicam frames, bird's-eye views and top-down pictures to PNG.

use crate::draw::TopDown;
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
    #[arg(long, default_value_t = 1)]
    pub frames: u64,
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

/// Runs `omnirange render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let scenario = scenario_file::load(&args.scenario)?;
    let mut sim = Simulation::new(scenario);
    let index = match &args.robot {
        Some(id) => sim.robot_index(id).with_context(|| {
            let ids: Vec<&str> = sim.robots.iter().map(|r| r.config.id.as_str()).collect();
            format!(
                "no robot '{id}' in {} (robots: {})",
                args.scenario.display(),
                ids.join(", ")
            )
        })?,
        None => 0,
    };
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
    let last = first + args.frames - 1;
    if last >= sim.frame_count {
        bail!(
            "frames {first}..={last} are past the end of the run ({} frames, {:.1} s)",
            sim.frame_count,
            sim.frame_count as f64 / fps
        );
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let camera = *sim.robots[index].camera();
    let stride = camera.geometry.packed_stride_bytes();
    let mut frame = vec![0u8; camera.geometry.packed_frame_bytes()];
    let view = BirdsEyeView {
        size_px: args.birdseye_px,
        metres_per_px: args.birdseye_m_per_px,
    };
    let mut birdseye = vec![0u8; view.size_px as usize * view.size_px as usize * 3];
    let progress = if args.frames > 1 {
        let bar = ProgressBar::new(args.frames);
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} frames {elapsed}/{eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let id = sim.robots[index].config.id.clone();
    for k in first..=last {
        sim.render_frame(index, k, &mut frame, stride, None)
            .with_context(|| format!("rendering frame {k} of robot {id}"))?;
        let stem = args.out.join(format!("{id}_{k:05}"));
        let g = camera.geometry;
        save_rgb(&with_suffix(&stem, "omni.png"), g.width_px, g.height_px, &frame)?;
        birds_eye_view(&camera, &frame, stride, view, &mut birdseye)?;
        save_rgb(
            &with_suffix(&stem, "birdseye.png"),
            view.size_px,
            view.size_px,
            &birdseye,
        )?;
        let pose = sim.true_pose(index, k);
        let mut top = TopDown::of_world(&sim.world, args.top_px_per_m);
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
        top.image
            .save(with_suffix(&stem, "top.png"))
            .context("writing top-down picture")?;
        progress.inc(1);
    }
    progress.finish_and_clear();
    tracing::info!(robot_id = %id, first, last, out = %args.out.display(), "rendered");
    Ok(())
}

fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut name = stem.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push("_");
    name.push(suffix);
    stem.with_file_name(name)
}

fn save_rgb(path: &Path, width: u32, height: u32, pixels: &[u8]) -> Result<()> {
    image::save_buffer(path, pixels, width, height, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("writing {}", path.display()))
}
