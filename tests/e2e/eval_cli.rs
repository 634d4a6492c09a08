//! `omnirange eval accuracy` end to end on a small scenario.

use super::{omnirange, scratch_dir};

#[test]
fn accuracy_experiment_writes_reports_and_figures_deterministically() {
    let runs: Vec<crate::Scratch> = (0..2).map(|i| scratch_dir(&format!("accuracy{i}"))).collect();
    for out in &runs {
        let out_arg = out.to_string_lossy().into_owned();
        let result = omnirange(&["eval", "accuracy", "tests/data/small_room.toml", "--out", &out_arg]);
        assert!(
            result.status.success(),
            "eval failed: {}",
            String::from_utf8_lossy(&result.stderr)
        );
    }
    let json: Vec<String> = runs
        .iter()
        .map(|d| std::fs::read_to_string(d.join("report.json")).expect("report.json"))
        .collect();
    assert_eq!(json[0], json[1], "same seed, different report");
    let report: serde_json::Value = serde_json::from_str(&json[0]).expect("json");
    let lookup = &report["report"]["lookup"]["vs_truth"];
    let measurements = lookup["measurements"].as_u64().expect("measurements");
    let mean_abs_m = lookup["mean_abs_m"].as_f64().expect("mean");
    assert!(measurements > 500, "{measurements} measurements");
    // A real bound: the calibrated rangefinder in a plain room is within 10 cm on average.
    assert!(
        mean_abs_m < 0.10,
        "lookup table mean |error| {mean_abs_m} m against ground truth"
    );
    assert_eq!(
        report["report"]["params"]["bins_per_channel"], 16,
        "scenario parameters are used"
    );
    let md = std::fs::read_to_string(runs[0].join("report.md")).expect("report.md");
    assert!(md.contains("Table 1") && md.contains("Tables 2–4"), "{md}");
    for png in [
        "fig9_histogram_eq6.png",
        "fig10_difference_vs_distance_lookup.png",
        "fig1_c_training.png",
        "fig2_scanlines_worst_frame.png",
    ] {
        let image = image::open(runs[0].join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(image.width() > 100, "{png}");
    }
    for out in &runs {
        let _ = std::fs::remove_dir_all(out);
    }
}

#[test]
fn accuracy_rejects_bad_overrides_with_a_clear_error() {
    let out = scratch_dir("accuracy-bad");
    let out_arg = out.to_string_lossy().into_owned();
    let result = omnirange(&[
        "eval",
        "accuracy",
        "tests/data/small_room.toml",
        "--theta",
        "1.5",
        "--out",
        &out_arg,
    ]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        !result.status.success() && stderr.contains("'1.5' for '--theta") && stderr.contains("0..=1 or auto"),
        "{stderr}"
    );
    let result = omnirange(&[
        "eval",
        "accuracy",
        "tests/data/small_room.toml",
        "--bins",
        "12",
        "--out",
        &out_arg,
    ]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        !result.status.success() && stderr.contains("12 bins per channel"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn mapping_experiment_writes_six_maps_that_match_the_room() {
    let out = scratch_dir("mapping");
    let out_arg = out.to_string_lossy().into_owned();
    let result = omnirange(&["eval", "mapping", "tests/data/small_room.toml", "--out", &out_arg]);
    assert!(
        result.status.success(),
        "eval mapping failed: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report.json")).expect("json");
    let runs = report["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 8);
    for run in runs {
        let f1 = run["map"]["occupied_f1"].as_f64().expect("f1");
        // A plain room mapped with a good rangefinder: most true walls are in every map.
        assert!(f1 > 0.8, "{}/{}: F1 {f1}", run["sensor"], run["localisation"]);
    }
    for sensor in ["omnicam", "laser"] {
        for mode in [
            "ground_truth",
            "scan_matching",
            "fused_scan_matching",
            "graph_scan_matching",
        ] {
            let name = format!("map_{sensor}_{mode}");
            let files = mapping::MapFiles {
                pgm: std::fs::read(out.join(format!("{name}.pgm"))).expect("pgm"),
                yaml: std::fs::read_to_string(out.join(format!("{name}.yaml"))).expect("yaml"),
            };
            let map = mapping::from_pgm_yaml(&files).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(map.cells.contains(&mapping::CellState::Occupied), "{name}");
            assert!(image::open(out.join(format!("{name}.png"))).is_ok(), "{name}.png");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_fleet_harness_runs_every_seed_and_mode_and_tabulates_them() {
    let out = scratch_dir("fleet_eval");
    let out_arg = out.to_string_lossy().into_owned();
    let result = omnirange(&[
        "eval",
        "fleet",
        "tests/data/small_fleet.toml",
        "--seeds",
        "1-2",
        "--localisation",
        "ground_truth,odometry",
        "--out",
        &out_arg,
    ]);
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let runs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fleet_eval.json")).expect("json")).expect("parses");
    let runs = runs.as_array().expect("a run per seed and mode");
    assert_eq!(runs.len(), 4);
    let seeds: Vec<(String, u64)> = runs
        .iter()
        .map(|r| {
            (
                r["mode"].as_str().expect("mode").to_owned(),
                r["seed"].as_u64().expect("seed"),
            )
        })
        .collect();
    assert_eq!(
        seeds,
        [
            ("ground_truth", 1),
            ("ground_truth", 2),
            ("odometry", 1),
            ("odometry", 2)
        ]
        .map(|(m, s)| (m.to_owned(), s))
    );
    let ates = |r: &serde_json::Value| -> Vec<f64> {
        r["ate_m"]
            .as_object()
            .expect("per robot")
            .values()
            .map(|v| v.as_f64().expect("an ATE"))
            .collect()
    };
    for r in runs {
        assert_eq!(r["no_scan_lost"], true, "{r}");
        assert!(r["merged_f1"].as_f64().expect("F1") > 0.5, "{r}");
        let a = ates(r);
        assert_eq!(a.len(), 3, "every robot: {r}");
        if r["mode"] == "ground_truth" {
            assert!(a.iter().all(|&x| x < 1e-9), "placed at the truth: {r}");
        } else {
            // Odometry drifts: the seeds differ and some robot is off its true path.
            assert!(a.iter().any(|&x| x > 0.005), "{r}");
        }
    }
    assert_ne!(ates(&runs[2]), ates(&runs[3]), "another seed, another drift");
    let md = std::fs::read_to_string(out.join("fleet_eval.md")).expect("md");
    assert!(
        md.contains("## Median and worst over the seeds") && md.contains("| odometry | 2 |"),
        "{md}"
    );
    assert!(out.join("odometry/seed_2/map.png").exists());
    let _ = std::fs::remove_dir_all(&out);
}
