//! The floor, baked once into a lit colour raster so that a floor pixel costs one lookup.

use crate::geometry::{Vec2, point_in_polygon};
use crate::noise::{derive_seed, mix64};
use crate::scenario::{FloorConfig, LightingConfig, MaterialConfig};

/// The lit floor colour on a regular grid of texels.
#[derive(Debug, Clone)]
pub struct FloorRaster {
    /// World position of the lower-left corner of texel (0, 0).
    pub origin: Vec2,
    /// Texel size, metres.
    pub texel_m: f64,
    /// Texels along x.
    pub width: usize,
    /// Texels along y.
    pub height: usize,
    /// RGB8 texels, row y = 0 first.
    pub rgb: Vec<u8>,
    /// Lit colour used outside the raster.
    pub outside_rgb: [u8; 3],
    /// Material index per texel (0 = base, i + 1 = region i): the renderer's true labels.
    pub region: Vec<u8>,
}

/// Light on a horizontal surface.
pub fn floor_light(lighting: &LightingConfig) -> f64 {
    lighting.ambient + lighting.diffuse * lighting.sun_elevation_deg.to_radians().sin()
}

/// Hash-lattice value noise in about [-1, 1] at lattice coordinates.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let lattice = |i: i64, j: i64| {
        let h = mix64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9) ^ (j as u64).wrapping_mul(0x85EB_CA6B_C2B2_AE35));
        (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let (i, j) = (x0 as i64, y0 as i64);
    let top = lattice(i, j) * (1.0 - sx) + lattice(i + 1, j) * sx;
    let bottom = lattice(i, j + 1) * (1.0 - sx) + lattice(i + 1, j + 1) * sx;
    top * (1.0 - sy) + bottom * sy
}

/// Colour of a material at a world point, lit by `light`.
pub fn material_colour(seed: u64, m: &MaterialConfig, p: Vec2, light: f64) -> [u8; 3] {
    let brightness = if m.noise_amplitude > 0.0 {
        let coarse = value_noise(seed, p.x / m.noise_scale_m, p.y / m.noise_scale_m);
        let fine = value_noise(seed ^ 0xF1, 3.0 * p.x / m.noise_scale_m, 3.0 * p.y / m.noise_scale_m);
        1.0 + m.noise_amplitude * (0.7 * coarse + 0.3 * fine)
    } else {
        1.0
    };
    let mut out = [0u8; 3];
    for (c, value) in out.iter_mut().enumerate() {
        let speckle = if m.hue_noise > 0.0 {
            let h = mix64(
                seed ^ ((p.x * 1e4) as i64 as u64).wrapping_mul(31)
                    ^ ((p.y * 1e4) as i64 as u64).wrapping_mul(0x2545_F491)
                    ^ c as u64,
            );
            m.hue_noise * ((h >> 11) as f64 / (1u64 << 52) as f64 - 1.0)
        } else {
            0.0
        };
        *value = (f64::from(m.colour[c]) * light * (brightness + speckle))
            .clamp(0.0, 255.0)
            .round() as u8;
    }
    out
}

impl FloorRaster {
    /// Bakes the floor of a validated world over `bounds`.
    pub fn bake(floor: &FloorConfig, lighting: &LightingConfig, bounds: (Vec2, Vec2), seed: u64) -> Self {
        let texel_m = floor.texel_m;
        let width = (((bounds.1.x - bounds.0.x) / texel_m).ceil() as usize).max(1);
        let height = (((bounds.1.y - bounds.0.y) / texel_m).ceil() as usize).max(1);
        let light = floor_light(lighting);
        let origin = bounds.0;
        let centre = |x: usize, y: usize| {
            Vec2::new(
                origin.x + (x as f64 + 0.5) * texel_m,
                origin.y + (y as f64 + 0.5) * texel_m,
            )
        };
        let mut region = vec![0u8; width * height];
        for (r, reg) in floor.regions.iter().enumerate() {
            let polygon: Vec<Vec2> = reg.polygon.iter().copied().map(Vec2::from).collect();
            for_texels_in(&polygon, origin, texel_m, width, height, |x, y| {
                if point_in_polygon(centre(x, y), &polygon) {
                    region[y * width + x] = (r + 1).min(255) as u8;
                }
            });
        }
        let mut dim = vec![1.0f32; width * height];
        for d in &lighting.dim_regions {
            let polygon: Vec<Vec2> = d.polygon.iter().copied().map(Vec2::from).collect();
            for_texels_in(&polygon, origin, texel_m, width, height, |x, y| {
                if point_in_polygon(centre(x, y), &polygon) {
                    dim[y * width + x] *= d.factor as f32;
                }
            });
        }
        let material_seed = |i: usize| derive_seed(seed, &[0xF100, i as u64]);
        let mut rgb = vec![0u8; width * height * 3];
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let r = region[i] as usize;
                let material = if r == 0 {
                    &floor.material
                } else {
                    &floor.regions[r - 1].material
                };
                let colour = material_colour(material_seed(r), material, centre(x, y), light * f64::from(dim[i]));
                rgb[i * 3..i * 3 + 3].copy_from_slice(&colour);
            }
        }
        let outside_rgb = material_colour(
            material_seed(0),
            &MaterialConfig {
                noise_amplitude: 0.0,
                hue_noise: 0.0,
                ..floor.material.clone()
            },
            Vec2::default(),
            light,
        );
        Self {
            origin,
            texel_m,
            width,
            height,
            rgb,
            outside_rgb,
            region,
        }
    }

    /// Lit colour at a world point.
    #[inline]
    pub fn colour_at(&self, x_m: f64, y_m: f64) -> [u8; 3] {
        let tx = ((x_m - self.origin.x) / self.texel_m) as isize;
        let ty = ((y_m - self.origin.y) / self.texel_m) as isize;
        if x_m < self.origin.x || y_m < self.origin.y || tx as usize >= self.width || ty as usize >= self.height {
            return self.outside_rgb;
        }
        let i = (ty as usize * self.width + tx as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

fn for_texels_in(
    polygon: &[Vec2],
    origin: Vec2,
    texel_m: f64,
    width: usize,
    height: usize,
    mut f: impl FnMut(usize, usize),
) {
    let (mut lo, mut hi) = (
        Vec2::new(f64::INFINITY, f64::INFINITY),
        Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in polygon {
        lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let to_index = |v: f64, o: f64, n: usize| (((v - o) / texel_m).floor().max(0.0) as usize).min(n.saturating_sub(1));
    let (x0, x1) = (to_index(lo.x, origin.x, width), to_index(hi.x, origin.x, width));
    let (y0, y1) = (to_index(lo.y, origin.y, height), to_index(hi.y, origin.y, height));
    for y in y0..=y1 {
        for x in x0..=x1 {
            f(x, y);
        }
    }
}
