//! Colour features: how a pixel's RGB8 colour falls into a histogram bin. Each space is a bin
//! layout of `bins_per_channel` bins on its colour axes (and a coarse axis for brightness where
//! it keeps one):
//!
//! | space | axes | bins |
//! |---|---|---|
//! | `rgb` | R, G, B (the paper's) | b³ |
//! | `chromaticity` | r = R/(R+G+B), g = G/(R+G+B), brightness max(R,G,B) in 4 levels | b² · 4 |
//! | `hsv` | hue, saturation, value in 4 levels | b² · 4 |
//! | `c1c2c3` | c1 = atan(R / max(G,B)), c2, c3 likewise (Gevers & Smeulders), and a dark flag | b³ · 2 |
//!
//! `c1c2c3` is the illumination-invariant space: for matte surfaces under white light each
//! angle depends on the surface's reflectance only, not on the light's intensity, its direction
//! or the surface's orientation (a dimmer bay, a shaded face: same bin), unlike normalised
//! chromaticity it needs no division by a sum that noise dominates in dark pixels, and it keeps
//! three axes (two of them independent). Pixels darker than [`DARK_MAX`] in every channel have no
//! reliable chromaticity: they get a bin of their own (the dark flag), so a black obstacle never
//! shares the floor's bins.

use serde::{Deserialize, Serialize};

/// Pixels whose brightest channel is below this count as dark (chromaticity undefined).
pub const DARK_MAX: u8 = 24;

/// Levels of the coarse brightness axis (`chromaticity`, `hsv`).
pub const BRIGHTNESS_LEVELS: u32 = 4;

/// The colour space of a histogram's bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColourSpace {
    /// R, G, B (the paper's).
    #[default]
    Rgb,
    /// Normalised chromaticity (r, g) and a coarse brightness axis.
    Chromaticity,
    /// Hue, saturation and a coarse value axis.
    Hsv,
    /// The illumination-invariant angles c1, c2, c3 and a dark flag.
    C1c2c3,
}

impl ColourSpace {
    /// Every space, in documentation order.
    pub const ALL: [ColourSpace; 4] = [Self::Rgb, Self::Chromaticity, Self::Hsv, Self::C1c2c3];

    /// Its name in configuration files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rgb => "rgb",
            Self::Chromaticity => "chromaticity",
            Self::Hsv => "hsv",
            Self::C1c2c3 => "c1c2c3",
        }
    }
}

/// A histogram's bin layout: a colour space and the bins on each of its colour axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ColourLayout {
    /// The colour space.
    pub space: ColourSpace,
    /// Bins per colour axis (a power of two, 2..=256).
    pub bins_per_channel: u32,
}

#[inline]
fn axis(value: f32, bins: u32) -> u32 {
    ((value * bins as f32) as u32).min(bins - 1)
}

impl ColourLayout {
    /// The paper's layout: RGB with `bins_per_channel` bins per channel.
    pub fn rgb(bins_per_channel: u32) -> Self {
        Self {
            space: ColourSpace::Rgb,
            bins_per_channel,
        }
    }

    /// Number of bins.
    pub fn bins(&self) -> usize {
        let b = self.bins_per_channel as usize;
        match self.space {
            ColourSpace::Rgb => b * b * b,
            ColourSpace::Chromaticity | ColourSpace::Hsv => b * b * BRIGHTNESS_LEVELS as usize,
            ColourSpace::C1c2c3 => b * b * b * 2,
        }
    }

    /// The bin of a colour.
    #[inline]
    pub fn bin(&self, rgb: [u8; 3]) -> usize {
        let b = self.bins_per_channel;
        let k = b.trailing_zeros();
        let [r, g, bl] = rgb;
        let max = r.max(g).max(bl);
        let brightness = || axis(f32::from(max) / 256.0, BRIGHTNESS_LEVELS);
        let index = match self.space {
            ColourSpace::Rgb => {
                let shift = 8 - k;
                let [r, g, bl] = rgb.map(|c| u32::from(c) >> shift);
                (r << (2 * k)) | (g << k) | bl
            }
            ColourSpace::Chromaticity => {
                let sum = u32::from(r) + u32::from(g) + u32::from(bl);
                let (rn, gn) = if sum == 0 {
                    (1.0 / 3.0, 1.0 / 3.0)
                } else {
                    (f32::from(r) / sum as f32, f32::from(g) / sum as f32)
                };
                (axis(rn, b) * b + axis(gn, b)) * BRIGHTNESS_LEVELS + brightness()
            }
            ColourSpace::Hsv => {
                let (hue, saturation) = hue_saturation(rgb);
                (axis(hue, b) * b + axis(saturation, b)) * BRIGHTNESS_LEVELS + brightness()
            }
            ColourSpace::C1c2c3 => {
                let [c1, c2, c3] = c1c2c3(rgb);
                let angles = (axis(c1, b) << (2 * k)) | (axis(c2, b) << k) | axis(c3, b);
                angles * 2 + u32::from(max < DARK_MAX)
            }
        };
        index as usize
    }
}

/// Hue (0..1, a turn) and saturation (0..1) of HSV; grey has hue 0.
fn hue_saturation([r, g, b]: [u8; 3]) -> (f32, f32) {
    let (r, g, b) = (f32::from(r), f32::from(g), f32::from(b));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let chroma = max - min;
    if chroma <= 0.0 {
        return (0.0, 0.0);
    }
    let sector = if max == r {
        ((g - b) / chroma).rem_euclid(6.0)
    } else if max == g {
        (b - r) / chroma + 2.0
    } else {
        (r - g) / chroma + 4.0
    };
    (sector / 6.0, chroma / max)
}

/// The c1c2c3 angles, each scaled from 0..π/2 to 0..1 (black: 0.5 each).
fn c1c2c3([r, g, b]: [u8; 3]) -> [f32; 3] {
    let (r, g, b) = (f32::from(r), f32::from(g), f32::from(b));
    let angle = |c: f32, other: f32| {
        if c == 0.0 && other == 0.0 {
            0.5
        } else {
            c.atan2(other) / std::f32::consts::FRAC_PI_2
        }
    };
    [angle(r, g.max(b)), angle(g, r.max(b)), angle(b, r.max(g))]
}

/// A colour transfer per channel: `t[c][v]` is the value channel `c` of another camera
/// records where this one records `v`.
pub type ChannelTransfer = [[u8; 256]; 3];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_space_puts_every_colour_in_a_bin_of_its_layout() {
        for space in ColourSpace::ALL {
            for bins_per_channel in [2, 8, 32] {
                let layout = ColourLayout {
                    space,
                    bins_per_channel,
                };
                let mut seen = vec![false; layout.bins()];
                for r in (0..=255u8).step_by(5) {
                    for g in (0..=255u8).step_by(5) {
                        for b in (0..=255u8).step_by(5) {
                            seen[layout.bin([r, g, b])] = true;
                        }
                    }
                }
                assert!(seen.iter().filter(|&&s| s).count() > 1, "{space:?}/{bins_per_channel}");
            }
        }
    }

    #[test]
    fn a_dimmer_light_keeps_the_invariant_bins_and_moves_the_rgb_bin() {
        // Concrete at full light and at 0.75 of it (a dim bay).
        let lit = [128u8, 127, 123];
        let dim = lit.map(|c| (f32::from(c) * 0.75).round() as u8);
        let c1 = ColourLayout {
            space: ColourSpace::C1c2c3,
            bins_per_channel: 8,
        };
        assert_eq!(c1.bin(lit), c1.bin(dim));
        assert_ne!(ColourLayout::rgb(8).bin(lit), ColourLayout::rgb(8).bin(dim));
        // A saturated orange and the grey floor never share an invariant bin; black is its own.
        assert_ne!(c1.bin([230, 110, 20]), c1.bin(lit));
        assert_ne!(c1.bin([10, 10, 10]), c1.bin([200, 200, 200]));
    }

    #[test]
    fn hue_and_saturation_follow_the_hsv_definition() {
        let (h, s) = hue_saturation([255, 0, 0]);
        assert!(h.abs() < 1e-6 && (s - 1.0).abs() < 1e-6);
        let (h, _) = hue_saturation([0, 255, 0]);
        assert!((h - 1.0 / 3.0).abs() < 1e-6);
        let (h, _) = hue_saturation([0, 0, 255]);
        assert!((h - 2.0 / 3.0).abs() < 1e-6);
        assert_eq!(hue_saturation([7, 7, 7]), (0.0, 0.0));
    }
}
