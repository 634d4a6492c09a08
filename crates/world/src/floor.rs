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
    /// Lit colour used outside the raster.
    pub outside_rgb: [u8; 3],
    /// Material index per texel (0 = base, i + 1 = region i).
    pub region: Vec<u8>,
    /// The lit floor at 1, 2, 4 … times the texel size (level 0 is the full resolution,
    /// coarser levels are 2x2 box-filtered), so that a
    /// far-away floor pixel reads one coarse texel instead of aliasing (and missing the cache)
    /// in the fine raster.
    pub mips: Vec<MipLevel>,
    /// floor(log2(texel size in millimetres)): subtracted from a pixel's footprint level.
    pub lod_offset: u8,
}

/// One level of the floor's mip pyramid (row-major RGB8, row y = 0 first).
#[derive(Debug, Clone)]
pub struct MipLevel {
    /// World x of the level's lower-left corner.
    pub origin_x: f32,
    /// World y of the level's lower-left corner.
    pub origin_y: f32,
    /// Texels per metre.
    pub inv_texel_m: f32,
    /// Texels along x.
    pub width: usize,
    /// Texels along y.
    pub height: usize,
    rgb: Vec<u8>,
}

impl MipLevel {
    fn new(origin_x: f32, origin_y: f32, inv_texel_m: f32, width: usize, height: usize) -> Self {
        Self {
            origin_x,
            origin_y,
            inv_texel_m,
            width,
            height,
            rgb: vec![0; width * height * 3],
        }
    }

    #[inline]
    fn index(&self, x: usize, y: usize) -> usize {
        (y * self.width + x) * 3
    }

    /// The texel at (x, y), which must be inside the level.
    #[inline]
    pub fn texel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = self.index(x, y);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    fn set(&mut self, x: usize, y: usize, colour: [u8; 3]) {
        let i = self.index(x, y);
        self.rgb[i..i + 3].copy_from_slice(&colour);
    }

    /// Colour at a world point; `outside` beyond the level.
    #[inline]
    pub fn colour_at(&self, x_m: f32, y_m: f32, outside: [u8; 3]) -> [u8; 3] {
        let tx = (x_m - self.origin_x) * self.inv_texel_m;
        let ty = (y_m - self.origin_y) * self.inv_texel_m;
        if tx >= 0.0 && ty >= 0.0 && tx < self.width as f32 && ty < self.height as f32 {
            self.texel(tx as usize, ty as usize)
        } else {
            outside
        }
    }

    /// The next coarser level (2x2 box filter).
    fn halve(&self) -> Self {
        let (width, height) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let mut next = Self::new(self.origin_x, self.origin_y, self.inv_texel_m / 2.0, width, height);
        for y in 0..height {
            for x in 0..width {
                let mut sum = [0u32; 3];
                let mut n = 0u32;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (sx, sy) = (2 * x + dx, 2 * y + dy);
                    if sx < self.width && sy < self.height {
                        let t = self.texel(sx, sy);
                        for c in 0..3 {
                            sum[c] += u32::from(t[c]);
                        }
                        n += 1;
                    }
                }
                next.set(x, y, sum.map(|v| ((v + n / 2) / n) as u8));
            }
        }
        next
    }
}

/// Levels of the mip pyramid (the coarsest texel is 2^(MIP_LEVELS-1) base texels).
pub const MIP_LEVELS: usize = 10;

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
        let mut level0 = MipLevel::new(origin.x as f32, origin.y as f32, (1.0 / texel_m) as f32, width, height);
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
                level0.set(x, y, colour);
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
        let mut mips = vec![level0];
        while mips.len() < MIP_LEVELS && mips.last().is_some_and(|m| m.width > 1 || m.height > 1) {
            let next = mips.last().map(MipLevel::halve);
            mips.extend(next);
        }
        let lod_offset = (texel_m * 1000.0).log2().floor().max(0.0) as u8;
        Self {
            origin,
            texel_m,
            width,
            height,
            outside_rgb,
            region,
            mips,
            lod_offset,
        }
    }

    /// Lit colour at a world point (full resolution).
    pub fn colour_at(&self, x_m: f64, y_m: f64) -> [u8; 3] {
        self.mips[0].colour_at(x_m as f32, y_m as f32, self.outside_rgb)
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
