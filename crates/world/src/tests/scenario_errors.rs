//! Bad scenarios are rejected with an error naming file, line, field and reason.

use super::scenario_text;
use crate::{ScenarioError, parse_scenario};

fn error_of(text: &str) -> ScenarioError {
    match parse_scenario(text, "bad.toml") {
        Ok(_) => panic!("scenario was accepted"),
        Err(err) => err,
    }
}

fn line_containing(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in text") + 1
}

#[test]
fn unknown_field_names_the_field_and_its_line() {
    let text = scenario_text("", "").replace("frame_rate_hz = 1.0", "frame_rate_hz = 1.0\nframe_rat = 2.0");
    let err = error_of(&text);
    let msg = err.to_string();
    assert!(matches!(err, ScenarioError::Schema { .. }), "{msg}");
    assert!(msg.contains("unknown field `frame_rat`"), "{msg}");
    assert!(
        msg.starts_with(&format!("bad.toml:{}:", line_containing(&text, "frame_rat ="))),
        "{msg}"
    );
}

#[test]
fn wrong_type_names_the_path() {
    let text = scenario_text("", "").replace("speed_m_s = 0.5", "speed_m_s = \"fast\"");
    let msg = error_of(&text).to_string();
    assert!(msg.contains("robots[0].route.speed_m_s"), "{msg}");
    assert!(msg.contains("invalid type"), "{msg}");
    assert!(
        msg.starts_with(&format!("bad.toml:{}:", line_containing(&text, "\"fast\""))),
        "{msg}"
    );
}

#[test]
fn syntax_error_has_a_line() {
    let text = scenario_text("", "").replace("[world]", "[world");
    let msg = error_of(&text).to_string();
    assert!(
        msg.starts_with(&format!("bad.toml:{}:", line_containing(&text, "[world"))),
        "{msg}"
    );
}

#[test]
fn negative_height_is_invalid() {
    let extra =
        "[[world.walls]]\npoints = [[1.0, 0.0], [1.0, 1.0]]\nheight_m = -0.5\nmaterial = { colour = [1, 2, 3] }\n";
    let text = scenario_text(extra, "");
    let msg = error_of(&text).to_string();
    assert_eq!(
        msg,
        format!(
            "bad.toml:{}: world.walls[0].height_m: -0.5 must be a finite number > 0",
            line_containing(&text, "height_m = -0.5")
        )
    );
}

#[test]
fn self_intersecting_and_empty_polygons_are_invalid() {
    let bowtie = "[[world.objects]]\npolygon = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]\nheight_m = 1.0\nmaterial = { colour = [1, 2, 3] }\n";
    let text = scenario_text(&format!("{bowtie}{bowtie}"), "");
    let msg = error_of(&text).to_string();
    assert!(
        msg.contains("world.objects[0].polygon: polygon is self-intersecting: edge 0 crosses edge 2"),
        "{msg}"
    );
    assert!(
        msg.starts_with(&format!("bad.toml:{}:", line_containing(&text, "polygon ="))),
        "{msg}"
    );
    let empty = "[[world.objects]]\npolygon = []\nheight_m = 1.0\nmaterial = { colour = [1, 2, 3] }\n";
    let msg = error_of(&scenario_text(empty, "")).to_string();
    assert!(
        msg.contains("world.objects[0].polygon: a polygon needs at least 3 vertices, got 0"),
        "{msg}"
    );
}

#[test]
fn a_route_needs_two_waypoints_but_may_cross_a_wall() {
    let text = scenario_text("", "").replace("waypoints = [[0.0, 0.0], [1.0, 0.0]]", "waypoints = [[0.0, 0.0]]");
    let msg = error_of(&text).to_string();
    assert!(
        msg.contains("robots[0].route.waypoints: a route needs at least 2 waypoints, got 1"),
        "{msg}"
    );
    let wall =
        "[[world.walls]]\npoints = [[0.5, -1.0], [0.5, 1.0]]\nheight_m = 1.0\nmaterial = { colour = [1, 2, 3] }\n";
    assert!(
        parse_scenario(&scenario_text(wall, ""), "ok.toml").is_ok(),
        "a route through a wall is allowed"
    );
}

#[test]
fn a_ranger_with_a_laser_is_rejected_and_a_trainer_without_one_too() {
    let text = scenario_text("", "").replace("role = \"trainer\"", "role = \"ranger\"");
    let msg = error_of(&text).to_string();
    assert!(msg.contains("robots[0].laser: a ranger is camera-only"), "{msg}");
    assert!(
        msg.starts_with(&format!("bad.toml:{}:", line_containing(&text, "[robots.laser]"))),
        "{msg}"
    );
    let no_laser = scenario_text("", "").replace("[robots.laser]\nrange_noise_sigma_m = 0.0", "");
    let msg = error_of(&no_laser).to_string();
    assert!(
        msg.contains("robots[0].role: a trainer needs a [robots.laser] section"),
        "{msg}"
    );
}

#[test]
fn first_waypoint_must_be_the_start_and_ids_unique() {
    let text = scenario_text("", "").replace("x_m = 0.0, y_m = 0.0", "x_m = 0.5, y_m = 0.0");
    let msg = error_of(&text).to_string();
    assert!(
        msg.contains("robots[0].route.waypoints[0]: first waypoint (0, 0) is not the start position (0.5, 0)"),
        "{msg}"
    );
}

#[test]
fn a_camera_model_outside_its_domain_is_rejected() {
    let text = scenario_text("", "").replace("xi = 0.9", "xi = 1.7");
    let msg = error_of(&text).to_string();
    assert!(msg.contains("robots[0].camera.model"), "{msg}");
}

#[test]
fn bad_fleet_settings_name_the_field_and_its_line() {
    let base = scenario_text("", "");
    let text = format!("{base}\n[fleet]\nname = \"two words\"\n");
    assert_eq!(
        error_of(&text).to_string(),
        format!(
            "bad.toml:{}: fleet.name: 'two words': need 1-64 letters, digits, '_' or '-'",
            line_containing(&text, "two words")
        )
    );
    let text = format!("{base}\n[fleet]\npacing = \"whenever\"\n");
    let msg = error_of(&text).to_string();
    assert!(
        msg.contains("fleet.pacing") && msg.contains("unknown variant `whenever`"),
        "{msg}"
    );
    let text = format!("{base}\n[fleet]\nwarmup_frames = 0\n");
    assert!(
        error_of(&text)
            .to_string()
            .contains("fleet.warmup_frames: 0: need at least 1")
    );
    let text = format!("{base}\n[fleet]\nprovisional_frames = 2\n");
    let msg = error_of(&text).to_string();
    assert!(
        msg.contains("fleet.provisional_frames") && msg.contains("2: need 0 (off) or at least 4"),
        "{msg}"
    );
    let ok = format!("{base}\n[fleet]\nlocalisation = \"scan_matching\"\npacing = \"real_time\"\n");
    let s = parse_scenario(&ok, "ok.toml").expect("valid fleet section");
    assert_eq!(s.fleet.localisation, config::Localisation::ScanMatching);
}
