//! A camera's colour response: how the scene's radiance becomes 8-bit values. Cameras differ
//! in exposure (gain), white balance (a gain per channel) and the gamma of their transfer curve;
//! a histogram learned through one camera is then off through another.
//!
//! `out_c = 255 · min(1, gain · white_balance_c · in_c / 255)^(1 / gamma)` for each channel c,
//! where `in_c` is the radiance in 8-bit units (what a neutral camera, gain 1, white balance
//! [1, 1, 1], gamma 1, records). The neutral response is the default.

use serde::{Deserialize, Serialize};

/// Gain, white balance and gamma of a camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColourResponse {
    /// Overall gain (exposure), > 0.
    pub gain: f64,
    /// Gain per channel (R, G, B), > 0.
    pub white_balance: [f64; 3],
    /// Gamma of the transfer curve, > 0 (1: linear).
    pub gamma: f64,
}

impl Default for ColourResponse {
    fn default() -> Self {
        Self::NEUTRAL
    }
}

impl ColourResponse {
    /// Gain 1, white balance [1, 1, 1], gamma 1.
    pub const NEUTRAL: Self = Self {
        gain: 1.0,
        white_balance: [1.0; 3],
        gamma: 1.0,
    };

    /// Whether this is the neutral response.
    pub fn is_neutral(&self) -> bool {
        *self == Self::NEUTRAL
    }

    /// Whether every parameter is finite and positive.
    pub fn is_valid(&self) -> bool {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        ok(self.gain) && ok(self.gamma) && self.white_balance.iter().all(|&w| ok(w))
    }

    /// The recorded value of radiance `radiance` (8-bit units, may exceed 255) in channel `c`.
    pub fn apply(&self, c: usize, radiance: f64) -> f64 {
        let v = (self.gain * self.white_balance[c] * radiance / 255.0).clamp(0.0, 1.0);
        255.0 * v.powf(1.0 / self.gamma)
    }

    /// The radiance that records as `value` in channel `c` (the inverse of [`Self::apply`]
    /// below saturation).
    pub fn invert(&self, c: usize, value: f64) -> f64 {
        let v = (value / 255.0).clamp(0.0, 1.0).powf(self.gamma);
        255.0 * v / (self.gain * self.white_balance[c])
    }

    /// The colour camera `to` records for a pixel that `self` recorded as `rgb`: the transfer
    /// from this camera's colours to another's.
    pub fn transfer_to(&self, to: &ColourResponse, rgb: [u8; 3]) -> [u8; 3] {
        let mut out = [0u8; 3];
        for c in 0..3 {
            out[c] = to.apply(c, self.invert(c, f64::from(rgb[c]))).round().clamp(0.0, 255.0) as u8;
        }
        out
    }

    /// A table of recorded values per channel for radiance 0..table_len (8-bit units).
    pub fn table(&self, table_len: usize) -> [Vec<u16>; 3] {
        std::array::from_fn(|c| {
            (0..table_len)
                .map(|r| self.apply(c, r as f64).round().clamp(0.0, 255.0) as u16)
                .collect()
        })
    }
}

/// A camera's automatic exposure and white balance drifting over time (the simulator's
/// stand-in for a camera whose colours move during the day): gain and each channel's white
/// balance swing sinusoidally around the camera's response, the channels a third of a period
/// apart (red and blue opposite-ish, as a white balance that wanders warm and cool).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColourDrift {
    /// The gain swings by ± this fraction (0.35: ±35 %), 0..=0.9.
    #[serde(default)]
    pub exposure_amplitude: f64,
    /// Each channel's white balance swings by ± this fraction, 0..=0.9 each.
    #[serde(default)]
    pub white_balance_amplitude: [f64; 3],
    /// One full swing, seconds (> 0).
    pub period_s: f64,
}

impl ColourDrift {
    /// The response at `t_s` seconds into the run, drifting around `base`.
    pub fn at(&self, base: &ColourResponse, t_s: f64) -> ColourResponse {
        let phase = std::f64::consts::TAU * t_s / self.period_s;
        let swing = |amplitude: f64, offset: f64| 1.0 + amplitude * (phase + offset).sin();
        ColourResponse {
            gain: base.gain * swing(self.exposure_amplitude, 0.0),
            white_balance: std::array::from_fn(|c| {
                base.white_balance[c] * swing(self.white_balance_amplitude[c], c as f64 * std::f64::consts::TAU / 3.0)
            }),
            gamma: base.gamma,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drift_swings_around_the_response_within_its_amplitudes() {
        let base = ColourResponse::NEUTRAL;
        let drift = ColourDrift {
            exposure_amplitude: 0.35,
            white_balance_amplitude: [0.2, 0.0, 0.2],
            period_s: 60.0,
        };
        assert_eq!(drift.at(&base, 0.0).gain, 1.0);
        let quarter = drift.at(&base, 15.0);
        assert!((quarter.gain - 1.35).abs() < 1e-9);
        let (mut low, mut high) = (f64::MAX, f64::MIN);
        for k in 0..600 {
            let r = drift.at(&base, k as f64 * 0.1);
            low = low.min(r.gain);
            high = high.max(r.gain);
            assert!(r.white_balance[0] >= 0.8 - 1e-9 && r.white_balance[0] <= 1.2 + 1e-9);
            assert_eq!(r.white_balance[1], 1.0);
            assert!(r.is_valid());
        }
        assert!((low - 0.65).abs() < 1e-3 && (high - 1.35).abs() < 1e-3, "{low} {high}");
    }

    #[test]
    fn the_neutral_response_is_the_identity_and_a_transfer_inverts_a_response() {
        let n = ColourResponse::NEUTRAL;
        for v in [0u8, 1, 77, 128, 254, 255] {
            assert_eq!(n.transfer_to(&n, [v, v, v]), [v, v, v]);
        }
        let warm = ColourResponse {
            gain: 1.2,
            white_balance: [1.1, 1.0, 0.8],
            gamma: 1.4,
        };
        // A colour recorded by the warm camera, taken back to the neutral one and forward again.
        for rgb in [[40u8, 80, 120], [100, 100, 100], [150, 60, 30]] {
            let recorded: [u8; 3] = std::array::from_fn(|c| warm.apply(c, f64::from(rgb[c])).round() as u8);
            let back = warm.transfer_to(&n, recorded);
            for c in 0..3 {
                assert!(
                    (i32::from(back[c]) - i32::from(rgb[c])).abs() <= 2,
                    "{rgb:?} -> {recorded:?} -> {back:?}"
                );
            }
        }
        assert!(!ColourResponse { gamma: 0.0, ..n }.is_valid());
        assert!(
            !ColourResponse {
                white_balance: [1.0, f64::NAN, 1.0],
                ..n
            }
            .is_valid()
        );
    }
}
