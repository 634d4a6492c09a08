//! Seeded fuzzing of everything that reads bytes from outside (issue 13, item 7): the codec for
//! every message kind and the frame and laser header checks, under generated and mutated inputs.
//! Pure and deterministic (a seed gives the same inputs), so a CI-sized run is a unit test and
//! `omnirange fuzz --inputs 1000000` the long one. A panic is the failure; every input must end
//! in a value or a typed error.

use crate::{
    CameraCalibration, FrameHeader, HistogramUpdate, LaserHeader, MapSnapshot, MapUpdate, Message, PoseCorrection,
    RangeScan, decode,
};

/// A small, fast, seeded generator (SplitMix64).
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A number in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// A value that is often an edge case (0, 1, the type's maximum, a power of two, near
    /// a size limit), otherwise random.
    pub fn edgy_u64(&mut self) -> u64 {
        const EDGES: [u64; 10] = [0, 1, 2, 3, 250, 251, 65_535, 1 << 32, u64::MAX, 32 * 1024 * 1024 + 1];
        match self.below(3) {
            0 => EDGES[self.below(EDGES.len())],
            1 => 1 << self.below(64),
            _ => self.next_u64(),
        }
    }
}

/// Applies 1–4 random mutations to `input`: bit flips, random bytes, insertions, deletions,
/// truncation, duplicated runs, and huge varint lengths (bincode's 253 + u64 form) spliced in.
pub fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut out = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(out.len() + 1);
        match rng.below(7) {
            0 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] ^= 1 << rng.below(8);
            }
            1 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] = rng.next_u64() as u8;
            }
            2 => {
                let n = 1 + rng.below(8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                out.splice(at..at, bytes);
            }
            3 if !out.is_empty() => {
                let end = (at + 1 + rng.below(16)).min(out.len());
                out.drain(at.min(out.len())..end);
            }
            4 => out.truncate(at),
            5 if !out.is_empty() => {
                let start = rng.below(out.len());
                let end = (start + 1 + rng.below(32)).min(out.len());
                let run = out[start..end].to_vec();
                out.splice(at..at, run);
            }
            _ => {
                let mut huge = vec![253];
                huge.extend_from_slice(&rng.edgy_u64().to_le_bytes());
                out.splice(at..at, huge);
            }
        }
    }
    out
}

/// What a fuzz run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuzzCounts {
    /// Inputs tried.
    pub inputs: u64,
    /// Decoded (or checked) without error.
    pub accepted: u64,
    /// Refused with a typed error.
    pub refused: u64,
}

impl FuzzCounts {
    /// Counts one input: accepted or refused.
    pub fn add(&mut self, ok: bool) {
        self.inputs += 1;
        if ok {
            self.accepted += 1;
        } else {
            self.refused += 1;
        }
    }
}

fn decode_as_every_kind(bytes: &[u8], counts: &mut FuzzCounts) {
    fn one<M: Message>(bytes: &[u8]) -> bool {
        decode::<M>(bytes).is_ok()
    }
    let ok = one::<HistogramUpdate>(bytes)
        | one::<CameraCalibration>(bytes)
        | one::<RangeScan>(bytes)
        | one::<MapUpdate>(bytes)
        | one::<MapSnapshot>(bytes)
        | one::<PoseCorrection>(bytes)
        | one::<crate::MapChanges>(bytes);
    counts.add(ok);
}

/// Decodes `inputs` mutations of the `seeds` (valid encodings) as every message kind, plus
/// random byte strings behind a valid envelope.
pub fn fuzz_codec(seed: u64, inputs: u64, seeds: &[Vec<u8>]) -> FuzzCounts {
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    for i in 0..inputs {
        let bytes = if seeds.is_empty() || i % 8 == 7 {
            let mut b = vec![
                b'O',
                b'M',
                b'N',
                b'R',
                crate::SCHEMA_VERSION as u8,
                0,
                1 + rng.below(5) as u8,
                0,
            ];
            b.extend((0..rng.below(64)).map(|_| rng.next_u64() as u8));
            b
        } else {
            let pick = rng.below(seeds.len());
            mutate(&mut rng, &seeds[pick])
        };
        decode_as_every_kind(&bytes, &mut counts);
    }
    counts
}

/// Checks `inputs` generated frame and laser headers (edge-case sizes, strides, formats,
/// beams) against generated payload lengths and camera sizes.
pub fn fuzz_headers(seed: u64, inputs: u64) -> FuzzCounts {
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    for _ in 0..inputs {
        let small = |rng: &mut Rng| match rng.below(3) {
            0 => rng.edgy_u64() as u32,
            _ => rng.below(4096) as u32,
        };
        let mut frame = FrameHeader::rgb8("r1", rng.next_u64(), rng.next_u64(), small(&mut rng), small(&mut rng));
        frame.stride_bytes = small(&mut rng);
        frame.pixel_format = rng.below(8) as u32;
        let payload_len = match rng.below(3) {
            0 => rng.edgy_u64() as usize,
            1 => (frame.stride_bytes as usize).saturating_mul(frame.height_px as usize),
            _ => rng.below(1 << 22),
        };
        let (w, h) = if rng.below(2) == 0 {
            (frame.width_px, frame.height_px)
        } else {
            (small(&mut rng), small(&mut rng))
        };
        counts.add(frame.check(payload_len, w, h).is_ok());
        let laser = LaserHeader {
            robot_id: crate::id_bytes("t1"),
            seq: rng.next_u64(),
            stamp_ns: rng.next_u64(),
            angle_min_rad: f64::from_bits(rng.next_u64()),
            angle_increment_rad: f64::from_bits(rng.next_u64()),
            max_range_m: f64::from_bits(rng.next_u64()),
            beams: small(&mut rng),
            reserved: rng.next_u64() as u32,
            odometry_pose: [0.0; 3],
            ground_truth_pose: [f64::NAN; 3],
        };
        counts.add(laser.check(rng.below(8192)).is_ok());
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vectors() -> Vec<Vec<u8>> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata");
        let mut out: Vec<Vec<u8>> = std::fs::read_dir(&dir)
            .expect("testdata")
            .flatten()
            .filter(|e| e.path().extension().is_some_and(|x| x == "bin"))
            .map(|e| std::fs::read(e.path()).expect("vector"))
            .collect();
        out.sort();
        out
    }

    #[test]
    fn mutated_messages_never_panic_and_the_valid_ones_decode() {
        let seeds = vectors();
        assert!(seeds.len() >= 6);
        let mut unmutated = FuzzCounts::default();
        for s in &seeds {
            decode_as_every_kind(s, &mut unmutated);
        }
        assert_eq!(
            unmutated.accepted,
            seeds.len() as u64,
            "every vector decodes as its kind"
        );
        let counts = fuzz_codec(1, 20_000, &seeds);
        assert_eq!(counts.inputs, 20_000);
        assert!(counts.refused > 15_000, "most mutations are refused: {counts:?}");
        assert!(
            counts.accepted > 0,
            "some mutations (a flipped float bit) still decode: {counts:?}"
        );
    }

    #[test]
    fn a_huge_length_prefix_is_refused_without_allocating_it() {
        // A RangeScan whose bearing count claims 2^61 f32s: the 32 MiB limit refuses it.
        let mut bytes = vec![b'O', b'M', b'N', b'R', crate::SCHEMA_VERSION as u8, 0, 3, 0];
        bytes.extend_from_slice(&[2, b'r', b'1', 0, 0, 0, 253]);
        bytes.extend_from_slice(&(1u64 << 61).to_le_bytes());
        let e = decode::<RangeScan>(&bytes).expect_err("refused");
        assert!(
            matches!(
                e,
                crate::DecodeError::Malformed { .. } | crate::DecodeError::Truncated(_)
            ),
            "{e:?}"
        );
    }

    #[test]
    fn generated_headers_never_panic_the_checks() {
        let counts = fuzz_headers(2, 20_000);
        assert_eq!(counts.inputs, 40_000);
        assert!(counts.accepted > 0 && counts.refused > 0, "{counts:?}");
    }

    #[test]
    fn the_same_seed_gives_the_same_run() {
        let seeds = vectors();
        assert_eq!(fuzz_codec(7, 2_000, &seeds), fuzz_codec(7, 2_000, &seeds));
    }
}
