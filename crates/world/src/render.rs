//! The omnicam renderer: per-camera ray tables, one 2-D wall cast per azimuth bin per frame,
//! then one pass over the pixels writing into a caller-provided buffer.

use crate::SimWorld;
use crate::geometry::{Vec2, point_in_polygon};
use crate::noise::{GAUSSIAN_TABLE_LEN, GaussianTable, Rng, derive_seed};
use crate::scene::{CastScratch, RayHit};
use omnicam::{MirrorModel, Omnicam};
use pose::Pose2;
use std::f64::consts::{FRAC_PI_2, TAU};
use std::ops::Add as _;

mod rows;
mod shader;
pub use rows::RENDER_THREADS;
use rows::{Rows, render_threads};
use shader::Shader;

/// The true class of a rendered pixel (what a perfect free-space classifier would say).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PixelLabel {
    /// Outside the mirror rim.
    Outside = 0,
    /// The robot itself (self-mask).
    SelfMask = 1,
    /// Floor: free space.
    Floor = 2,
    /// A wall or object face or top.
    Obstacle = 3,
    /// Sky or ceiling (above every obstacle).
    Sky = 4,
}

/// Why a frame could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// The output buffer or stride does not fit the camera's frame.
    #[error(
        "frame buffer of {actual} bytes with stride {stride} cannot hold a {width}x{height} RGB8 frame ({needed} bytes needed, stride >= {min_stride})"
    )]
    FrameSize {
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
        /// Stride given.
        stride: usize,
        /// Smallest valid stride.
        min_stride: usize,
        /// Camera width.
        width: u32,
        /// Camera height.
        height: u32,
    },
    /// The label buffer is not one byte per pixel.
    #[error("label buffer has {actual} bytes, need {needed} (one per pixel)")]
    LabelSize {
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// The pose is not finite.
    #[error("pose ({x_m}, {y_m}, {yaw_rad}) is not finite")]
    Pose {
        /// x.
        x_m: f64,
        /// y.
        y_m: f64,
        /// yaw.
        yaw_rad: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct PixelRay {
    /// Floor distance of the ray (infinite above the horizon), metres.
    d_floor_m: f32,
    /// cot(beta): the ray drops this many metres per metre of horizontal distance.
    cot_beta: f32,
    /// Robot-frame floor point (forward, left) of the ray, metres (0 above the horizon).
    floor_fwd_m: f32,
    floor_left_m: f32,
    /// Robot-frame azimuth as a fraction of a turn in 2^32 units.
    azimuth_turns: u32,
    /// floor(log2(floor footprint of the sample in millimetres)): picks the floor mip level.
    footprint_lod: u8,
}

#[derive(Debug, Clone, Copy)]
struct Interval {
    s_in_m: f32,
    s_out_m: f32,
    height_m: f32,
    along_m: f32,
    face_rgb: [f32; 3],
    top_rgb: [u8; 3],
    texture_amplitude: f32,
    texels_per_m: f32,
}

const KIND_OUTSIDE: u8 = 0;
const KIND_MASK: u8 = 1;
const KIND_SCENE: u8 = 2;
const OUTSIDE_RGB: [u8; 3] = [0, 0, 0];
const MASK_RGB: [u8; 3] = [28, 28, 32];

/// Settings of a renderer (from the scenario's camera section).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Samples per pixel along each axis (1 = off).
    pub supersampling: u32,
    /// With 2×2: the diagonal pair first, the other pair only at edges (see
    /// `config::CameraConfig::adaptive_supersampling`).
    pub adaptive: bool,
    /// Azimuth bins of the per-frame wall cast (a power of two).
    pub azimuth_bins: u32,
    /// Gaussian pixel noise, 8-bit levels.
    pub pixel_noise_sigma: f64,
    /// The camera's colour response (applied to the radiance before the pixel noise).
    pub colour_response: omnicam::ColourResponse,
}

/// Radiance values (8-bit units) the response table covers; brighter saturates.
const RESPONSE_TABLE_LEN: usize = 1024;

/// Renders frames of one camera. Holds the camera's ray table and per-frame scratch space, so
/// that rendering a frame allocates nothing.
#[derive(Debug, Clone)]
pub struct FrameRenderer {
    camera: Omnicam,
    settings: RenderSettings,
    bins_log2: u32,
    kinds: Vec<u8>,
    rays: Vec<PixelRay>,
    /// Index in `rays` of each row's first ray.
    row_ray_start: Vec<u32>,
    max_cast_m: f64,
    max_rise_per_m: f64,
    /// Pixel noise in 8-bit levels (a scaled Gaussian table); empty without noise.
    noise_levels: Vec<i16>,
    /// The colour response per channel by radiance; `None` for the neutral response.
    response: Option<[Vec<u16>; 3]>,
    bin_start: Vec<u32>,
    intervals: Vec<Interval>,
    hits: Vec<RayHit>,
    cast_scratch: CastScratch,
}

fn azimuth_turns(azimuth_rad: f64) -> u32 {
    ((azimuth_rad / TAU).rem_euclid(1.0) * 4_294_967_296.0) as u64 as u32
}

impl FrameRenderer {
    /// Builds the ray table of a camera. `noise_seed` fixes the pixel-noise table.
    pub fn new(camera: Omnicam, settings: RenderSettings, noise_seed: u64) -> Self {
        let g = camera.geometry;
        let ss = settings.supersampling.max(1);
        let h = camera.viewpoint_height_m;
        let mut kinds = Vec::with_capacity(g.pixel_count());
        let mut rays = Vec::new();
        let mut row_ray_start = Vec::with_capacity(g.height_px as usize);
        let rim_beta = camera.model.beta_rad(g.rim_radius_px).unwrap_or(FRAC_PI_2);
        for v in 0..g.height_px {
            row_ray_start.push(rays.len() as u32);
            for u in 0..g.width_px {
                let centre = g.image_to_polar(f64::from(u) + 0.5, f64::from(v) + 0.5);
                let kind = if centre.radius_px > g.rim_radius_px {
                    KIND_OUTSIDE
                } else if centre.radius_px < g.self_mask_radius_px {
                    KIND_MASK
                } else {
                    KIND_SCENE
                };
                kinds.push(kind);
                if kind != KIND_SCENE {
                    continue;
                }
                for j in 0..ss {
                    for i in 0..ss {
                        let su = f64::from(u) + (f64::from(i) + 0.5) / f64::from(ss);
                        let sv = f64::from(v) + (f64::from(j) + 0.5) / f64::from(ss);
                        let polar = g.image_to_polar(su, sv);
                        let radius = polar.radius_px.clamp(g.self_mask_radius_px, g.rim_radius_px);
                        let beta = camera.model.beta_rad(radius).unwrap_or(rim_beta);
                        let footprint_m = floor_footprint_m(&camera, radius, 1.0 / f64::from(ss));
                        rays.push(pixel_ray(beta, polar.azimuth_rad, h, footprint_m));
                    }
                }
            }
        }
        let max_cast_m = if rim_beta < FRAC_PI_2 {
            h * rim_beta.tan() + 0.01
        } else {
            f64::INFINITY
        };
        let max_rise_per_m = if rim_beta > FRAC_PI_2 {
            (rim_beta - FRAC_PI_2).tan()
        } else {
            0.0
        };
        Self {
            camera,
            settings,
            bins_log2: settings.azimuth_bins.max(2).trailing_zeros(),
            kinds,
            rays,
            row_ray_start,
            max_cast_m,
            max_rise_per_m,
            noise_levels: noise_levels(settings.pixel_noise_sigma, noise_seed),
            response: (!settings.colour_response.is_neutral())
                .then(|| settings.colour_response.table(RESPONSE_TABLE_LEN)),
            bin_start: Vec::new(),
            intervals: Vec::new(),
            hits: Vec::new(),
            cast_scratch: CastScratch::default(),
        }
    }

    /// Renders through `response` from the next frame on (a camera whose exposure or white
    /// balance moved); the table is made again only when it changes.
    pub fn set_colour_response(&mut self, response: omnicam::ColourResponse) {
        if response != self.settings.colour_response {
            self.settings.colour_response = response;
            self.response = (!response.is_neutral()).then(|| response.table(RESPONSE_TABLE_LEN));
        }
    }

    /// The camera this renderer draws.
    pub fn camera(&self) -> &Omnicam {
        &self.camera
    }

    /// Bytes of one tightly packed frame.
    pub fn frame_bytes(&self) -> usize {
        self.camera.geometry.packed_frame_bytes()
    }

    /// Checks the output buffers and the pose before rendering.
    fn check_inputs(
        &self,
        pose: Pose2,
        frame: &[u8],
        stride_bytes: usize,
        labels: Option<&[u8]>,
    ) -> Result<(), RenderError> {
        let g = self.camera.geometry;
        let (width, height) = (g.width_px as usize, g.height_px as usize);
        let min_stride = g.packed_stride_bytes();
        let needed = stride_bytes.saturating_mul(height - 1) + min_stride;
        if stride_bytes < min_stride || frame.len() < needed {
            return Err(RenderError::FrameSize {
                actual: frame.len(),
                needed,
                stride: stride_bytes,
                min_stride,
                width: g.width_px,
                height: g.height_px,
            });
        }
        if let Some(l) = labels
            && l.len() != width * height
        {
            return Err(RenderError::LabelSize {
                actual: l.len(),
                needed: width * height,
            });
        }
        if !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite()) {
            return Err(RenderError::Pose {
                x_m: pose.x_m,
                y_m: pose.y_m,
                yaw_rad: pose.yaw_rad,
            });
        }
        Ok(())
    }

    /// Renders the view from `pose` into `frame` (RGB8 rows of `stride_bytes`), and the true
    /// pixel classes into `labels` if given. `frame_seed` fixes the pixel noise of this frame.
    /// The rows are shared out among up to [`RENDER_THREADS`] threads; every pixel is computed
    /// the same whichever thread draws it, so the frame does not depend on the thread count.
    pub fn render(
        &mut self,
        world: &SimWorld,
        pose: Pose2,
        frame_seed: u64,
        frame: &mut [u8],
        stride_bytes: usize,
        labels: Option<&mut [u8]>,
    ) -> Result<(), RenderError> {
        self.render_with_threads(world, pose, frame_seed, frame, stride_bytes, labels, render_threads())
    }

    #[allow(clippy::too_many_arguments)] // `render` and the thread count
    fn render_with_threads(
        &mut self,
        world: &SimWorld,
        pose: Pose2,
        frame_seed: u64,
        frame: &mut [u8],
        stride_bytes: usize,
        labels: Option<&mut [u8]>,
        threads: usize,
    ) -> Result<(), RenderError> {
        self.check_inputs(pose, frame, stride_bytes, labels.as_deref())?;
        self.cast_bins(world, pose);
        let g = self.camera.geometry;
        let (width, height) = (g.width_px as usize, g.height_px as usize);
        // Each row's noise offset, drawn in row order (the same frame for any thread count).
        let mut rng = Rng::new(frame_seed);
        let noise_offsets: Vec<usize> = (0..height).map(|_| rng.next_u64() as usize).collect();
        let rows = Rows {
            renderer: self,
            shader: Shader::new(self, world, pose),
            noise_offsets: &noise_offsets,
            stride_bytes,
            width,
        };
        let threads = threads.clamp(1, height.max(1));
        let per_thread = height.div_ceil(threads);
        std::thread::scope(|scope| {
            let (mut frame_rest, mut labels_rest) = (&mut frame[..], labels);
            for first in (0..height).step_by(per_thread) {
                let n = per_thread.min(height - first);
                let (chunk, rest) = if first + n < height {
                    frame_rest.split_at_mut(n * stride_bytes)
                } else {
                    (std::mem::take(&mut frame_rest), &mut [][..])
                };
                frame_rest = rest;
                let label_chunk = labels_rest.take().map(|l| {
                    let (chunk, rest) = l.split_at_mut(n * width);
                    labels_rest = Some(rest);
                    chunk
                });
                let rows = &rows;
                if first + n < height {
                    scope.spawn(move || rows.draw(first..first + n, chunk, label_chunk));
                } else {
                    rows.draw(first..first + n, chunk, label_chunk);
                }
            }
        });
        Ok(())
    }

    /// One 2-D cast per azimuth bin from the camera position: the obstacle intervals every pixel
    /// of that bin tests, in order of distance.
    fn cast_bins(&mut self, world: &SimWorld, pose: Pose2) {
        let bins = 1usize << self.bins_log2;
        let origin = Vec2::of_pose(&pose);
        let h = self.camera.viewpoint_height_m;
        let rise = self.max_rise_per_m;
        self.bin_start.clear();
        self.intervals.clear();
        let scene = &world.scene;
        for bin in 0..bins {
            self.bin_start.push(self.intervals.len() as u32);
            let dir = Vec2::from_angle(bin as f64 * TAU / bins as f64);
            // An obstacle taller than every ray reaching it hides everything behind it.
            scene.cast(
                origin,
                dir,
                self.max_cast_m,
                &mut self.cast_scratch,
                &mut self.hits,
                |hit| scene.obstacles[hit.obstacle as usize].height_m >= h + hit.s_m * rise && hit.entering,
            );
            for (k, hit) in self.hits.iter().enumerate() {
                if !hit.entering {
                    continue;
                }
                let obstacle = &scene.obstacles[hit.obstacle as usize];
                let s_out = if obstacle.closed {
                    self.hits[k + 1..]
                        .iter()
                        .find(|x| x.obstacle == hit.obstacle && !x.entering)
                        .map_or(f64::INFINITY, |x| x.s_m)
                } else {
                    hit.s_m
                };
                let point = origin.add(dir.scale(hit.s_m));
                let dim = world.dim_factor(point);
                let mut normal = scene.segments[hit.segment as usize].normal;
                if normal.dot(dir) > 0.0 {
                    normal = normal.scale(-1.0);
                }
                let lambert = normal.dot(world.sun_horizontal).max(0.0);
                let face_light = (world.lighting.ambient + world.lighting.diffuse * lambert) * dim;
                let top_light = world.floor_light * dim;
                let m = &obstacle.material;
                self.intervals.push(Interval {
                    s_in_m: hit.s_m as f32,
                    s_out_m: s_out as f32,
                    height_m: obstacle.height_m as f32,
                    along_m: hit.along_m as f32,
                    face_rgb: m.colour.map(|c| (f64::from(c) * face_light) as f32),
                    top_rgb: obstacle
                        .top_colour
                        .map(|c| (f64::from(c) * top_light).round().clamp(0.0, 255.0) as u8),
                    texture_amplitude: m.noise_amplitude as f32,
                    texels_per_m: crate::noise::NoiseTile::texels_per_m(m.noise_scale_m) as f32,
                });
            }
        }
        self.bin_start.push(self.intervals.len() as u32);
    }
}

/// The pixel-noise table in 8-bit levels, or empty when `sigma` is 0.
fn noise_levels(sigma: f64, seed: u64) -> Vec<i16> {
    if sigma <= 0.0 {
        return Vec::new();
    }
    let table = GaussianTable::new(seed);
    (0..GAUSSIAN_TABLE_LEN)
        .map(|i| (sigma * f64::from(table.at(i))).round() as i16)
        .collect()
}

/// Floor footprint (metres) of a sample `step_px` wide at image radius `radius_px`: the
/// geometric mean of its radial and tangential extent on the floor.
fn floor_footprint_m(camera: &Omnicam, radius_px: f64, step_px: f64) -> f64 {
    let (Some(d0), Some(d1)) = (
        camera.floor_distance_m(radius_px),
        camera.floor_distance_m(radius_px + step_px),
    ) else {
        return f64::INFINITY;
    };
    let radial = (d1 - d0).abs();
    let tangential = d0 * step_px / radius_px.max(1.0);
    (radial * tangential).sqrt()
}

fn pixel_ray(beta: f64, azimuth_rad: f64, h: f64, footprint_m: f64) -> PixelRay {
    let (sin_az, cos_az) = azimuth_rad.sin_cos();
    let below = beta < FRAC_PI_2 - 1e-9;
    let d_floor = if below { h * beta.tan() } else { f64::INFINITY };
    PixelRay {
        d_floor_m: d_floor as f32,
        cot_beta: (beta.cos() / beta.sin().max(1e-12)) as f32,
        floor_fwd_m: if below { (d_floor * cos_az) as f32 } else { 0.0 },
        floor_left_m: if below { (d_floor * sin_az) as f32 } else { 0.0 },
        azimuth_turns: azimuth_turns(azimuth_rad),
        footprint_lod: (footprint_m * 1000.0).max(1.0).log2().floor().min(255.0) as u8,
    }
}

impl SimWorld {
    /// Light factor of the dim regions at a point (1 outside every region).
    pub fn dim_factor(&self, p: Vec2) -> f64 {
        self.dim_regions
            .iter()
            .filter(|(polygon, _)| point_in_polygon(p, polygon))
            .map(|(_, f)| *f)
            .product()
    }
}

/// Per-frame seed of the pixel noise of one robot's camera.
pub fn frame_noise_seed(seed: u64, robot_index: usize, frame: u64) -> u64 {
    derive_seed(seed, &[0xCA3, robot_index as u64, frame])
}
