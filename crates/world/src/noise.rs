//! Deterministic randomness: a small counter-based generator, Gaussian samples and a tileable
//! value-noise texture. No global state: every stream is derived from (seed, stream ids).

/// SplitMix64 finaliser: a good 64-bit mixing function.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives an independent stream seed from a base seed and stream identifiers.
pub fn derive_seed(seed: u64, ids: &[u64]) -> u64 {
    ids.iter().fold(mix64(seed), |acc, &id| {
        mix64(acc ^ mix64(id.wrapping_add(0x5851_F42D_4C95_7F2D)))
    })
}

/// A tiny deterministic generator (SplitMix64 sequence).
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator for the given stream seed.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal sample (Box-Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Side of the square texture tile in texels.
pub const TILE_SIZE: usize = 256;
const LATTICE: usize = 32;
const TEXELS_PER_LATTICE: usize = TILE_SIZE / LATTICE;

/// A tileable two-octave value-noise texture with values in about [-1, 1]. One lattice cell
/// spans `TEXELS_PER_LATTICE` texels; materials scale it so that one lattice cell is their
/// `noise_scale_m`.
#[derive(Debug, Clone)]
pub struct NoiseTile {
    texels: Vec<f32>,
}

impl NoiseTile {
    /// Builds the tile for a seed.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(derive_seed(seed, &[0x7E11]));
        let coarse: Vec<f32> = (0..LATTICE * LATTICE)
            .map(|_| (rng.uniform() * 2.0 - 1.0) as f32)
            .collect();
        let fine: Vec<f32> = (0..TILE_SIZE * TILE_SIZE)
            .map(|_| (rng.uniform() * 2.0 - 1.0) as f32)
            .collect();
        let smooth = |t: f32| t * t * (3.0 - 2.0 * t);
        let mut texels = vec![0.0f32; TILE_SIZE * TILE_SIZE];
        for y in 0..TILE_SIZE {
            for x in 0..TILE_SIZE {
                let (cx, cy) = (x / TEXELS_PER_LATTICE, y / TEXELS_PER_LATTICE);
                let fx = smooth((x % TEXELS_PER_LATTICE) as f32 / TEXELS_PER_LATTICE as f32);
                let fy = smooth((y % TEXELS_PER_LATTICE) as f32 / TEXELS_PER_LATTICE as f32);
                let at = |i: usize, j: usize| coarse[(j % LATTICE) * LATTICE + (i % LATTICE)];
                let top = at(cx, cy) * (1.0 - fx) + at(cx + 1, cy) * fx;
                let bottom = at(cx, cy + 1) * (1.0 - fx) + at(cx + 1, cy + 1) * fx;
                let low = top * (1.0 - fy) + bottom * fy;
                texels[y * TILE_SIZE + x] = 0.7 * low + 0.3 * fine[y * TILE_SIZE + x];
            }
        }
        Self { texels }
    }

    /// Texture value at texel coordinates (wrapping).
    #[inline]
    pub fn at(&self, x: i64, y: i64) -> f32 {
        let mask = (TILE_SIZE - 1) as i64;
        self.texels[((y & mask) as usize) * TILE_SIZE + (x & mask) as usize]
    }

    /// Texture value at a point in metres for a material whose lattice cell is `scale_m`.
    #[inline]
    pub fn at_metres(&self, x_m: f64, y_m: f64, scale_m: f64) -> f32 {
        let k = TEXELS_PER_LATTICE as f64 / scale_m;
        self.at((x_m * k).floor() as i64, (y_m * k).floor() as i64)
    }

    /// Texels per metre for a material of lattice cell `scale_m`.
    pub fn texels_per_m(scale_m: f64) -> f64 {
        TEXELS_PER_LATTICE as f64 / scale_m
    }
}

/// A table of standard-normal samples for per-pixel sensor noise: drawing a fresh Gaussian for
/// every channel of a megapixel frame would cost more than rendering it, so each image row
/// reads the table from a random offset instead.
#[derive(Debug, Clone)]
pub struct GaussianTable {
    samples: Vec<f32>,
}

/// Length of the Gaussian table (a power of two).
pub const GAUSSIAN_TABLE_LEN: usize = 1 << 16;

impl GaussianTable {
    /// A table for a seed.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::new(derive_seed(seed, &[0x6A55]));
        Self {
            samples: (0..GAUSSIAN_TABLE_LEN).map(|_| rng.gaussian() as f32).collect(),
        }
    }

    /// The sample at an index (wrapping).
    #[inline]
    pub fn at(&self, index: usize) -> f32 {
        self.samples[index & (GAUSSIAN_TABLE_LEN - 1)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_has_unit_variance() {
        let mut rng = Rng::new(3);
        let n = 20_000;
        let samples: Vec<f64> = (0..n).map(|_| rng.gaussian()).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a: Vec<u64> = (0..4).map(|i| derive_seed(1, &[i])).collect();
        let b: Vec<u64> = (0..4).map(|i| derive_seed(1, &[i])).collect();
        assert_eq!(a, b);
        assert_ne!(derive_seed(1, &[0]), derive_seed(2, &[0]));
        assert_ne!(a[0], a[1]);
    }

    #[test]
    fn tile_wraps_and_is_bounded() {
        let tile = NoiseTile::new(9);
        assert_eq!(tile.at(-1, 5), tile.at(TILE_SIZE as i64 - 1, 5));
        for y in 0..TILE_SIZE as i64 {
            for x in 0..TILE_SIZE as i64 {
                assert!(tile.at(x, y).abs() <= 1.0);
            }
        }
    }
}
