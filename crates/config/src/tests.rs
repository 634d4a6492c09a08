//! The configuration on its own: the shipped example loads; bad files are rejected with the
//! file, line and field; a scenario's world is not part of it.

use crate::{ConfigError, Role, camera_model_id, camera_of, parse_config};

const EXAMPLE: &str = include_str!("../../../deploy/fleet.toml");

fn error_of(text: &str) -> String {
    match parse_config(text, "robot.toml") {
        Ok(_) => panic!("configuration was accepted"),
        Err(err) => err.to_string(),
    }
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in text") + 1
}

#[test]
fn the_shipped_example_loads_with_every_robot_and_its_rig() {
    let config = parse_config(EXAMPLE, "deploy/fleet.toml").expect("example parses");
    assert_eq!(config.fleet.name, "plant");
    let ids: Vec<&str> = config.robots.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["t1", "r1", "r2"]);
    assert_eq!(config.robot("t1").map(|r| r.role), Some(Role::Trainer));
    let r2 = config.robot("r2").expect("r2");
    assert!(r2.laser.is_none());
    let camera = camera_of(&r2.camera).expect("camera");
    assert_eq!(camera_model_id(&camera), "omni640x480-u800-g170-h600");
    // r1 has the trainer's rig, so it shares the trainer's calibration id.
    let id = |r: &str| camera_model_id(&camera_of(&config.robot(r).expect("robot").camera).expect("camera"));
    assert_eq!(id("r1"), id("t1"));
}

#[test]
fn scanner_parameters_come_from_the_rangefinder_section() {
    let text = EXAMPLE.replace("nonfree_pixels = 20", "nonfree_pixels = 11");
    let config = parse_config(&text, "x").expect("parses");
    let p = config.rangefinder.scanner_params();
    assert_eq!(p.nonfree_run, 11);
    assert_eq!(p.scanlines, 360);
    assert_eq!(p.rejection_m, Some(1.25));
    assert!((p.max_range_m - 3.8).abs() < 1e-12);
}

#[test]
fn a_world_section_is_not_part_of_a_configuration() {
    let text = format!("[world]\nname = \"x\"\n{EXAMPLE}");
    let msg = error_of(&text);
    assert!(msg.starts_with("robot.toml:1:"), "{msg}");
    assert!(msg.contains("unknown field `world`"), "{msg}");
}

#[test]
fn a_trainer_without_a_laser_names_its_role_line() {
    let start = EXAMPLE.find("[robots.laser]").expect("laser section");
    let end = EXAMPLE.find("[robots.odometry]").expect("odometry section");
    let text = format!("{}{}", &EXAMPLE[..start], &EXAMPLE[end..]);
    let msg = error_of(&text);
    assert_eq!(
        msg,
        format!(
            "robot.toml:{}: robots[0].role: a trainer needs a [robots.laser] section",
            line_of(&text, "role = \"trainer\"")
        )
    );
}

#[test]
fn a_bad_camera_value_names_the_field_and_line() {
    let text = EXAMPLE.replace("width_px = 640", "width_px = 8");
    let msg = error_of(&text);
    assert_eq!(
        msg,
        format!(
            "robot.toml:{}: robots[2].camera.width_px: 8: need 16..=8192",
            line_of(&text, "width_px = 8")
        )
    );
}

#[test]
fn duplicate_ids_and_bad_fleet_names_are_rejected() {
    let text = EXAMPLE.replace("id = \"r2\"", "id = \"r1\"");
    assert!(error_of(&text).contains("robots[2].id: duplicate robot id 'r1' (also robots[1])"));
    let text = EXAMPLE.replace("name = \"plant\"", "name = \"two words\"");
    let msg = error_of(&text);
    assert!(msg.contains("fleet.name: 'two words'"), "{msg}");
    assert!(
        msg.starts_with(&format!("robot.toml:{}:", line_of(&text, "two words"))),
        "{msg}"
    );
}

#[test]
fn a_syntax_error_and_a_missing_robot_list_are_errors_not_panics() {
    assert!(matches!(
        parse_config("[fleet\nname = 1", "x"),
        Err(ConfigError::Syntax { line: 1, .. })
    ));
    assert!(error_of("[fleet]\nname = \"a\"\n").contains("missing field `robots`"));
    assert!(error_of("robots = []\n").contains("robots: need at least one robot"));
}

#[test]
fn the_colour_space_is_chosen_and_checked_with_its_line() {
    let text = EXAMPLE.replace(
        "bins_per_channel = 8",
        "colour_space = \"c1c2c3\"\nbins_per_channel = 8",
    );
    let config = parse_config(&text, "x").expect("parses");
    assert_eq!(config.rangefinder.colour_space, Some(rangefinder::ColourSpace::C1c2c3));
    assert_eq!(config.rangefinder.colour_layout().bins(), 8 * 8 * 8 * 2);
    let text = EXAMPLE.replace("bins_per_channel = 8", "colour_space = \"hsv\"\nbins_per_channel = 128");
    let msg = error_of(&text);
    assert_eq!(
        msg,
        format!(
            "robot.toml:{}: rangefinder.bins_per_channel: 128: need a power of two in 2..=64",
            line_of(&text, "bins_per_channel = 128")
        )
    );
    let text = EXAMPLE.replace("bins_per_channel = 8", "colour_space = \"lab\"\nbins_per_channel = 8");
    let msg = error_of(&text);
    assert!(
        msg.starts_with(&format!("robot.toml:{}:", line_of(&text, "\"lab\""))),
        "{msg}"
    );
    assert!(
        msg.contains("rangefinder.colour_space") && msg.contains("unknown variant `lab`"),
        "{msg}"
    );
}

#[test]
fn the_threshold_is_a_number_or_auto_and_auto_is_the_default() {
    let plain = EXAMPLE
        .lines()
        .filter(|l| !l.starts_with("probability_threshold"))
        .collect::<Vec<_>>()
        .join("\n");
    let config = parse_config(&plain, "x").expect("parses");
    assert!(config.rangefinder.is_auto(), "no probability_threshold: auto");
    assert_eq!(
        config.rangefinder.selection_settings().spaces,
        config.rangefinder.auto_colour_spaces,
        "the listed spaces"
    );
    let text = plain.replace(
        "bins_per_channel = 8",
        "probability_threshold = 0.05\nbins_per_channel = 8",
    );
    let config = parse_config(&text, "x").expect("parses");
    assert_eq!(config.rangefinder.probability_threshold, crate::Threshold::Fixed(0.05));
    assert_eq!(config.rangefinder.theta(), 0.05);
    let text = plain.replace(
        "bins_per_channel = 8",
        "probability_threshold = \"auto\"\ncolour_space = \"hsv\"\nbins_per_channel = 8",
    );
    let config = parse_config(&text, "x").expect("parses");
    assert!(config.rangefinder.is_auto());
    assert_eq!(
        config.rangefinder.selection_settings().spaces,
        vec![rangefinder::ColourSpace::Hsv],
        "a pinned space is the only one searched"
    );
    for (value, needle) in [
        ("\"automatic\"", "a number in 0..=1 or \"auto\""),
        ("1.5", "1.5 is out of range: 0..=1 or \"auto\""),
    ] {
        let text = plain.replace(
            "bins_per_channel = 8",
            &format!("probability_threshold = {value}\nbins_per_channel = 8"),
        );
        let msg = error_of(&text);
        assert!(
            msg.starts_with(&format!("robot.toml:{}:", line_of(&text, "probability_threshold"))),
            "{msg}"
        );
        assert!(
            msg.contains("rangefinder.probability_threshold") && msg.contains(needle),
            "{msg}"
        );
    }
}

#[test]
fn a_cameras_colour_response_is_read_and_checked_with_its_line() {
    let text = EXAMPLE.replacen(
        "[robots.camera]",
        "[robots.camera]\ncolour_response = { gain = 1.2, white_balance = [1.1, 1.0, 0.9], gamma = 1.3 }",
        1,
    );
    let config = parse_config(&text, "x").expect("parses");
    let r = config.robots[0].camera.colour_response;
    assert_eq!((r.gain, r.white_balance, r.gamma), (1.2, [1.1, 1.0, 0.9], 1.3));
    assert!(
        config.robots[1].camera.colour_response.is_neutral(),
        "neutral by default"
    );
    let text = EXAMPLE.replacen(
        "[robots.camera]",
        "[robots.camera]\ncolour_response = { gamma = 0.0 }",
        1,
    );
    let msg = error_of(&text);
    assert!(
        msg.starts_with(&format!("robot.toml:{}:", line_of(&text, "gamma = 0.0"))),
        "{msg}"
    );
    assert!(
        msg.contains("colour_response.gamma") && msg.contains("0.2..=5"),
        "{msg}"
    );
}

#[test]
fn adaptive_supersampling_needs_two_by_two() {
    let text = EXAMPLE.replace("width_px = 640", "width_px = 640\nadaptive_supersampling = true");
    let msg = error_of(&text);
    assert!(
        msg.contains("robots[2].camera.adaptive_supersampling: works with supersampling = 2 only (here 1)"),
        "{msg}"
    );
    let text = EXAMPLE.replace(
        "width_px = 640",
        "width_px = 640\nadaptive_supersampling = true\nsupersampling = 2",
    );
    parse_config(&text, "x").expect("2x2 adaptive is accepted");
}

#[test]
fn a_compaction_period_outside_its_range_is_rejected_by_name() {
    let text = EXAMPLE.replace("name = \"plant\"", "name = \"plant\"\ncompact_every_scans = 5");
    let msg = error_of(&text);
    assert!(
        msg.contains("fleet.compact_every_scans: 5: need 10..=1000000 scans"),
        "{msg}"
    );
    let text = EXAMPLE.replace("name = \"plant\"", "name = \"plant\"\ncompact_every_scans = 500");
    let config = parse_config(&text, "x").expect("in range");
    assert_eq!(config.fleet.compact_every_scans, 500);
}

#[test]
fn a_true_colour_response_and_a_drift_are_checked_with_their_lines() {
    for (extra, needle, want) in [
        (
            "true_colour_response = { gain = 50.0 }",
            "gain = 50.0",
            "true_colour_response.gain",
        ),
        (
            "colour_drift = { exposure_amplitude = 1.5, period_s = 60.0 }",
            "exposure_amplitude = 1.5",
            "colour_drift.exposure_amplitude",
        ),
        (
            "colour_drift = { white_balance_amplitude = [0.1, f64nan, 0.1], period_s = 60.0 }",
            "f64nan",
            "colour_drift.white_balance_amplitude",
        ),
        (
            "colour_drift = { exposure_amplitude = 0.2, period_s = 0.0 }",
            "period_s = 0.0",
            "colour_drift.period_s",
        ),
    ] {
        let extra = extra.replace("f64nan", "nan");
        let needle = needle.replace("f64nan", "nan");
        let text = EXAMPLE.replacen("[robots.camera]", &format!("[robots.camera]\n{extra}"), 1);
        let msg = error_of(&text);
        assert!(msg.contains(want), "{extra}: {msg}");
        assert!(
            msg.starts_with(&format!("robot.toml:{}:", line_of(&text, &needle))),
            "{extra}: {msg}"
        );
    }
    let text = EXAMPLE.replacen(
        "[robots.camera]",
        "[robots.camera]\ntrue_colour_response = { white_balance = [1.25, 1.0, 0.75] }\ncolour_drift = { exposure_amplitude = 0.35, period_s = 120.0 }",
        1,
    );
    let config = parse_config(&text, "x").expect("parses");
    let camera = &config.robots[0].camera;
    assert!(camera.colour_response.is_neutral());
    assert_eq!(
        camera.true_colour_response.map(|r| r.white_balance),
        Some([1.25, 1.0, 0.75])
    );
    assert_eq!(camera.colour_drift.map(|d| d.exposure_amplitude), Some(0.35));
}
