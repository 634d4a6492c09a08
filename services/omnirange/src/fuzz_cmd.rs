//! `omnirange fuzz`: the seeded fuzz run of everything that reads outside bytes (issue 13, item
//! 7): the codec (every message kind), the frame and laser header checks (`proto::fuzz`), the
//! configuration and scenario loaders under mutated TOML, and (issue 29) the consumers: the
//! aggregator and a ranger with valid but extreme messages (`service_cores::fuzz`) and every
//! on-disk parser (`fleet::fuzz_files`). A panic is the failure.

use anyhow::Result;
use clap::Args;
use proto::fuzz::{FuzzCounts, Rng, fuzz_codec, fuzz_headers, mutate};

/// The wire test vectors: valid encodings of every message kind, the mutation seeds.
const VECTORS: [&[u8]; 6] = [
    include_bytes!("../../../proto/testdata/camera_calibration_lookup.bin"),
    include_bytes!("../../../proto/testdata/histogram_update_full.bin"),
    include_bytes!("../../../proto/testdata/map_snapshot.bin"),
    include_bytes!("../../../proto/testdata/map_update.bin"),
    include_bytes!("../../../proto/testdata/range_scan_real_camera.bin"),
    include_bytes!("../../../proto/testdata/range_scan_simulated.bin"),
];

/// Arguments of `omnirange fuzz`.
#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Inputs per target (codec, headers, configuration).
    #[arg(long, default_value_t = 1_000_000)]
    pub inputs: u64,
    /// Seed of the run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Mutated fleet configurations and scenarios through their loaders.
pub fn fuzz_config(seed: u64, inputs: u64) -> FuzzCounts {
    let texts = [
        include_str!("../../../deploy/fleet.toml"),
        include_str!("../../../deploy/robot-r1.toml"),
        include_str!("../../../tests/data/small_fleet.toml"),
    ];
    let mut rng = Rng::new(seed);
    let mut counts = FuzzCounts::default();
    for i in 0..inputs {
        let text = texts[rng.below(texts.len())];
        let bytes = mutate(&mut rng, text.as_bytes());
        let text = String::from_utf8_lossy(&bytes);
        let ok = if i % 2 == 0 {
            config::parse_config(&text, "fuzz.toml").is_ok()
        } else {
            world::parse_scenario(&text, "fuzz.toml").is_ok()
        };
        counts.inputs += 1;
        if ok {
            counts.accepted += 1;
        } else {
            counts.refused += 1;
        }
    }
    counts
}

/// Runs every target and prints what it tried.
pub fn run(args: &FuzzArgs) -> Result<()> {
    let seeds: Vec<Vec<u8>> = VECTORS.iter().map(|v| v.to_vec()).collect();
    let started = std::time::Instant::now();
    let rows = [
        ("codec (every message kind)", fuzz_codec(args.seed, args.inputs, &seeds)),
        ("frame + laser header checks", fuzz_headers(args.seed, args.inputs)),
        (
            "fleet configuration + scenario loaders",
            fuzz_config(args.seed, args.inputs),
        ),
        (
            "aggregator: valid but extreme scans (map bounded by the area)",
            service_cores::fuzz::fuzz_aggregator(args.seed, args.inputs),
        ),
        (
            "ranger: histograms, calibrations, frame headers and payloads",
            service_cores::fuzz::fuzz_ranger(args.seed, args.inputs),
        ),
        (
            "files: scan log / outbox records, merges.csv, trainer state, aggregator snapshots",
            fleet::fuzz_files::fuzz_files(args.seed, args.inputs),
        ),
    ];
    eprintln!("| target | inputs | accepted | refused |\n|---|---|---|---|");
    for (name, c) in rows {
        eprintln!("| {name} | {} | {} | {} |", c.inputs, c.accepted, c.refused);
    }
    eprintln!("no panic; seed {}, {:.1} s", args.seed, started.elapsed().as_secs_f64());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutated_configurations_and_scenarios_never_panic_their_loaders() {
        let counts = fuzz_config(3, 600);
        assert_eq!(counts.inputs, 600);
        assert!(counts.refused > 300, "most mutations are refused: {counts:?}");
    }

    #[test]
    fn the_vectors_embedded_for_fuzzing_decode() {
        let seeds: Vec<Vec<u8>> = VECTORS.iter().map(|v| v.to_vec()).collect();
        let counts = fuzz_codec(4, 3_000, &seeds);
        assert_eq!(counts.inputs, 3_000);
        assert!(counts.accepted > 0 && counts.refused > 2_000, "{counts:?}");
    }
}
