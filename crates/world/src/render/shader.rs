//! Shading one ray, or one pixel of sub-sample rays, of a frame: the first wall face or top
//! in its azimuth bin, else the floor texel of its footprint, else the sky.

use super::{FrameRenderer, Interval, PixelLabel, PixelRay, azimuth_turns};
use crate::SimWorld;
use pose::Pose2;

/// The surface of a ray that meets the floor (walls are `2 i`, `2 i + 1`: far below this).
const SURFACE_FLOOR: u32 = u32::MAX - 1;
/// The surface of a ray that meets nothing.
const SURFACE_SKY: u32 = u32::MAX;

/// 2^16 / 4, for [`mean_of`] four samples.
const RECIP_Q16_OF_4: u32 = 16384;

/// The pixel of `count` shaded samples: the mean colour (`recip_q16` is 2^16 / `count`) and
/// the majority label (floor if most samples meet the floor, else the last other label).
#[inline(always)]
fn mean_of(
    samples: impl Iterator<Item = ([u32; 3], PixelLabel)>,
    count: usize,
    recip_q16: u32,
) -> ([u32; 3], PixelLabel) {
    let (mut acc, mut floor_count, mut other) = ([0u32; 3], 0, PixelLabel::Obstacle);
    for (c, l) in samples {
        acc = [acc[0] + c[0], acc[1] + c[1], acc[2] + c[2]];
        if l == PixelLabel::Floor {
            floor_count += 1;
        } else {
            other = l;
        }
    }
    let label = if 2 * floor_count > count {
        PixelLabel::Floor
    } else {
        other
    };
    (acc.map(|c| (c * recip_q16 + 32768) >> 16), label)
}

/// The per-frame state of shading one ray: the camera pose, the world and the frame's cast.
#[derive(Clone, Copy)]
pub(super) struct Shader<'a> {
    h: f32,
    sin_yaw: f32,
    cos_yaw: f32,
    px: f32,
    py: f32,
    yaw_turns: u32,
    shift: u32,
    half_bin: u32,
    sky: [u32; 3],
    floor: &'a crate::floor::FloorRaster,
    max_level: usize,
    tile: &'a crate::noise::NoiseTile,
    intervals: &'a [Interval],
    bin_start: &'a [u32],
}

impl<'a> Shader<'a> {
    pub(super) fn new(renderer: &'a FrameRenderer, world: &'a SimWorld, pose: Pose2) -> Self {
        let shift = 32 - renderer.bins_log2;
        Self {
            h: renderer.camera.viewpoint_height_m as f32,
            sin_yaw: pose.yaw_rad.sin() as f32,
            cos_yaw: pose.yaw_rad.cos() as f32,
            px: pose.x_m as f32,
            py: pose.y_m as f32,
            yaw_turns: azimuth_turns(pose.yaw_rad),
            shift,
            half_bin: 1u32 << (shift - 1),
            sky: world.sky_rgb.map(u32::from),
            floor: &world.floor,
            max_level: world.floor.mips.len() - 1,
            tile: &world.tile,
            intervals: &renderer.intervals,
            bin_start: &renderer.bin_start,
        }
    }

    /// Colour and label of one scene pixel from its sub-pixel rays ([`mean_of`] them).
    #[inline(always)]
    pub(super) fn pixel(self, rays: &[PixelRay], recip_q16: u32) -> ([u32; 3], PixelLabel) {
        mean_of(rays.iter().map(|ray| self.shade(ray)), rays.len(), recip_q16)
    }

    /// A 2×2 pixel (`rays` in row order) shaded adaptively: the diagonal pair (0 and 3) first;
    /// where both meet the same surface the pixel is their mean, else all four are shaded and
    /// combined as [`Shader::pixel`] does.
    #[inline(always)]
    pub(super) fn pixel_adaptive(self, rays: &[PixelRay]) -> ([u32; 3], PixelLabel) {
        let (c0, l0, s0) = self.shade_surface(&rays[0]);
        let (c3, l3, s3) = self.shade_surface(&rays[3]);
        if s0 == s3 {
            return (std::array::from_fn(|i| (c0[i] + c3[i] + 1) >> 1), l0);
        }
        let samples = [(c0, l0), self.shade(&rays[1]), self.shade(&rays[2]), (c3, l3)];
        mean_of(samples.into_iter(), 4, RECIP_Q16_OF_4)
    }

    /// Colour and label of one sub-pixel ray: the first obstacle face or top it meets in its
    /// azimuth bin, else the floor (one texel of the mip level of its footprint), else the sky.
    #[inline(always)]
    fn shade(self, ray: &PixelRay) -> ([u32; 3], PixelLabel) {
        let (rgb, label, _) = self.shade_surface(ray);
        (rgb, label)
    }

    /// Colour, label and surface of one sub-pixel ray: the surface is the wall interval's face
    /// (`2 i`) or top (`2 i + 1`) it meets, [`SURFACE_FLOOR`] or [`SURFACE_SKY`].
    #[inline(always)]
    fn shade_surface(self, ray: &PixelRay) -> ([u32; 3], PixelLabel, u32) {
        let bin = (ray
            .azimuth_turns
            .wrapping_add(self.yaw_turns)
            .wrapping_add(self.half_bin)
            >> self.shift) as usize;
        let h = self.h;
        let first = self.bin_start[bin] as usize;
        for (k, iv) in self.intervals[first..self.bin_start[bin + 1] as usize]
            .iter()
            .enumerate()
        {
            let surface = 2 * (first + k) as u32;
            if iv.s_in_m >= ray.d_floor_m {
                break;
            }
            let z = h - iv.s_in_m * ray.cot_beta;
            if z <= iv.height_m {
                let t = self
                    .tile
                    .at((iv.along_m * iv.texels_per_m) as i64, (z * iv.texels_per_m) as i64);
                let k = 1.0 + iv.texture_amplitude * t;
                return (
                    iv.face_rgb.map(|c| (c * k + 0.5).clamp(0.0, 255.0) as u32),
                    PixelLabel::Obstacle,
                    surface,
                );
            }
            if ray.cot_beta > 0.0 && iv.height_m < h {
                let d_top = (h - iv.height_m) / ray.cot_beta;
                if d_top <= iv.s_out_m {
                    return (iv.top_rgb.map(u32::from), PixelLabel::Obstacle, surface + 1);
                }
            }
        }
        if ray.d_floor_m.is_finite() {
            let (c, s) = (self.cos_yaw, self.sin_yaw);
            let wx = self.px + c * ray.floor_fwd_m - s * ray.floor_left_m;
            let wy = self.py + s * ray.floor_fwd_m + c * ray.floor_left_m;
            let floor = self.floor;
            let level = usize::from(ray.footprint_lod.saturating_sub(floor.lod_offset)).min(self.max_level);
            (
                floor.mips[level].colour_at(wx, wy, floor.outside_rgb).map(u32::from),
                PixelLabel::Floor,
                SURFACE_FLOOR,
            )
        } else {
            (self.sky, PixelLabel::Sky, SURFACE_SKY)
        }
    }
}
