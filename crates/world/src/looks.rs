//! What an obstacle or a floor looks like to the simulator's cameras and laser: colours,
//! materials and laser behaviour (shared by the static world and what moves in it).

use serde::Deserialize;

/// An 8-bit RGB colour.
pub type Rgb = [u8; 3];

/// A surface material: base colour with multiplicative procedural noise.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialConfig {
    /// Base colour.
    pub colour: Rgb,
    /// Relative brightness variation of the texture, 0..=1.
    #[serde(default)]
    pub noise_amplitude: f64,
    /// Size of one texture blob, metres, > 0.
    #[serde(default = "default_noise_scale_m")]
    pub noise_scale_m: f64,
    /// Independent per-channel variation, 0..=1 (colour speckle, e.g. grass blades).
    #[serde(default)]
    pub hue_noise: f64,
}

fn default_noise_scale_m() -> f64 {
    0.25
}

/// How a laser beam treats an obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum LaserBehaviour {
    /// Stops every beam.
    #[default]
    Opaque,
    /// Seen by the camera, invisible to the laser (an empty cabinet, glass).
    Transparent,
    /// Each beam passes with a probability (small holes in a hedge).
    Porous {
        /// Probability that one beam passes, 0..=1.
        pass_probability: f64,
    },
}
