//! `probability_threshold`: a number θ in 0..=1 (the paper's one-class rule with that θ) or
//! `"auto"` (the trainer chooses the colour space, the rule, θ, N and K by agreement with its own
//! laser on held-back frames; the default).

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The paper's θ for the factory (Table 1): what a fixed-θ configuration without a number means.
pub const TABLE_1_THETA: f64 = 0.075;

/// `probability_threshold`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Threshold {
    /// Chosen by the trainer (the default).
    #[default]
    Auto,
    /// A fixed θ.
    Fixed(f64),
}

impl Serialize for Threshold {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Threshold::Auto => s.serialize_str("auto"),
            Threshold::Fixed(theta) => s.serialize_f64(*theta),
        }
    }
}

struct ThresholdVisitor;

impl Visitor<'_> for ThresholdVisitor {
    type Value = Threshold;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a number in 0..=1 or \"auto\"")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Threshold, E> {
        Ok(Threshold::Fixed(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Threshold, E> {
        Ok(Threshold::Fixed(v as f64))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Threshold, E> {
        Ok(Threshold::Fixed(v as f64))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Threshold, E> {
        if v == "auto" {
            Ok(Threshold::Auto)
        } else {
            Err(E::invalid_value(de::Unexpected::Str(v), &self))
        }
    }
}

impl<'de> Deserialize<'de> for Threshold {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(ThresholdVisitor)
    }
}
