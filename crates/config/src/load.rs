//! Validation of the configuration: each section's checks, callable with the path a section
//! has in its file (`robots[2]` in a configuration or a scenario alike).

use crate::rig::camera_of;
use crate::schema::{CameraConfig, Config, FleetConfig, RangefinderConfig, RobotConfig, Role};
use crate::threshold::Threshold;
use crate::toml_check::{Check, Checker, ConfigError, Seg, join, parse_checked};
use omnicam::{CameraModel, MirrorModel};

/// Parses and validates a fleet configuration (no world). `origin` names the text in errors
/// (usually its path).
pub fn parse_config(text: &str, origin: &str) -> Result<Config, ConfigError> {
    parse_checked(text, origin, check_config)
}

/// Every check of a configuration.
pub fn check_config(c: &Checker<'_>, config: &Config) -> Check {
    check_robot_list(c, &config.robots)?;
    check_rangefinder(c, &config.rangefinder)?;
    check_fleet(c, &config.fleet)
}

/// At least one robot, unique ids, and every robot's rig (`robots[i]` at `robots[i]`).
pub fn check_robot_list(c: &Checker<'_>, robots: &[RobotConfig]) -> Check {
    use Seg::{Index, Key};
    if robots.is_empty() {
        return c.fail(&[Key("robots")], "need at least one robot");
    }
    for (i, robot) in robots.iter().enumerate() {
        check_robot(c, &[Key("robots"), Index(i)], robot)?;
        if let Some(j) = robots[..i].iter().position(|r| r.id == robot.id) {
            return c.fail(
                &[Key("robots"), Index(i), Key("id")],
                format!("duplicate robot id '{}' (also robots[{j}])", robot.id),
            );
        }
    }
    Ok(())
}

/// One robot's rig at `base` (e.g. `robots[2]`).
pub fn check_robot(c: &Checker<'_>, base: &[Seg], robot: &RobotConfig) -> Check {
    use Seg::Key;
    c.id(&join(base, &[Key("id")]), &robot.id)?;
    check_camera(c, &join(base, &[Key("camera")]), &robot.camera)?;
    match (robot.role, &robot.laser) {
        (Role::Ranger, Some(_)) => {
            return c.fail(
                &join(base, &[Key("laser")]),
                "a ranger is camera-only: remove the laser or make the robot a trainer",
            );
        }
        (Role::Trainer, None) => {
            return c.fail(&join(base, &[Key("role")]), "a trainer needs a [robots.laser] section");
        }
        (Role::Trainer, Some(laser)) => {
            let l = |k| join(base, &[Key("laser"), Key(k)]);
            c.finite_in(&l("fov_deg"), laser.fov_deg, 1.0, 360.0, "1..=360 degrees")?;
            if laser.beams < 2 || laser.beams > 10_000 {
                return c.fail(&l("beams"), format!("{} beams: need 2..=10000", laser.beams));
            }
            c.positive(&l("max_range_m"), laser.max_range_m)?;
            c.positive(&l("mount_height_m"), laser.mount_height_m)?;
            c.finite_in(
                &l("range_noise_sigma_m"),
                laser.range_noise_sigma_m,
                0.0,
                1.0,
                "0..=1 m",
            )?;
        }
        (Role::Ranger, None) => {}
    }
    let o = &robot.odometry;
    let od = |k| join(base, &[Key("odometry"), Key(k)]);
    let unit = |k, v| c.finite_in(&od(k), v, 0.0, 1.0, "0..=1");
    unit("translation_sigma_m_per_sqrt_m", o.translation_sigma_m_per_sqrt_m)?;
    unit("heading_sigma_rad_per_sqrt_m", o.heading_sigma_rad_per_sqrt_m)?;
    unit("rotation_sigma_rad_per_sqrt_rad", o.rotation_sigma_rad_per_sqrt_rad)?;
    c.finite_in(
        &od("heading_bias_rad_per_m"),
        o.heading_bias_rad_per_m,
        -1.0,
        1.0,
        "-1..=1",
    )
}

/// A camera section at `base` (e.g. `robots[2].camera`).
pub fn check_camera(c: &Checker<'_>, base: &[Seg], cam: &CameraConfig) -> Check {
    let at = |k| join(base, &[Seg::Key(k)]);
    c.count_in(&at("width_px"), cam.width_px, 16, 8192)?;
    c.count_in(&at("height_px"), cam.height_px, 16, 8192)?;
    c.positive(&at("viewpoint_height_m"), cam.viewpoint_height_m)?;
    c.finite_in(&at("rim_beta_deg"), cam.rim_beta_deg, 10.0, 170.0, "10..=170 degrees")?;
    c.finite_in(&at("pixel_noise_sigma"), cam.pixel_noise_sigma, 0.0, 64.0, "0..=64")?;
    let declared = Some(cam.colour_response);
    for (key, response) in [
        ("colour_response", &declared),
        ("true_colour_response", &cam.true_colour_response),
    ] {
        let Some(response) = response else { continue };
        let r = |k| join(base, &[Seg::Key(key), Seg::Key(k)]);
        c.finite_in(&r("gain"), response.gain, 0.05, 20.0, "0.05..=20")?;
        c.finite_in(&r("gamma"), response.gamma, 0.2, 5.0, "0.2..=5")?;
        for w in response.white_balance {
            c.finite_in(&r("white_balance"), w, 0.05, 20.0, "0.05..=20 per channel")?;
        }
    }
    if let Some(drift) = &cam.colour_drift {
        let d = |k| join(base, &[Seg::Key("colour_drift"), Seg::Key(k)]);
        c.finite_in(&d("exposure_amplitude"), drift.exposure_amplitude, 0.0, 0.9, "0..=0.9")?;
        for a in drift.white_balance_amplitude {
            c.finite_in(&d("white_balance_amplitude"), a, 0.0, 0.9, "0..=0.9 per channel")?;
        }
        c.finite_in(&d("period_s"), drift.period_s, 1.0, 1e6, "1..=1e6 seconds")?;
    }
    c.count_in(&at("supersampling"), cam.supersampling, 1, 4)?;
    if cam.adaptive_supersampling && cam.supersampling != 2 {
        return c.fail(
            &at("adaptive_supersampling"),
            format!("works with supersampling = 2 only (here {})", cam.supersampling),
        );
    }
    c.power_of_two_in(&at("azimuth_bins"), cam.azimuth_bins, 256, 16384)?;
    let model_ok = match cam.model {
        CameraModel::Unified(m) => m.xi > 0.0 && m.xi <= 1.0 && m.gamma_px > 0.0 && m.gamma_px.is_finite(),
        CameraModel::Equiangular(m) => m.alpha_px_per_rad > 0.0 && m.alpha_px_per_rad.is_finite(),
    };
    if !model_ok {
        return c.fail(
            &at("model"),
            "need 0 < xi <= 1 and gamma_px > 0, or alpha_px_per_rad > 0",
        );
    }
    if cam.model.radius_px(cam.rim_beta_deg.to_radians()).is_none() {
        return c.fail(
            &at("rim_beta_deg"),
            format!("{} degrees is behind the mirror for this model", cam.rim_beta_deg),
        );
    }
    match camera_of(cam) {
        Ok(_) => Ok(()),
        Err(err) => c.fail(&at("model"), err.to_string()),
    }
}

/// The `[fleet]` section.
pub fn check_fleet(c: &Checker<'_>, f: &FleetConfig) -> Check {
    let at = |k| [Seg::Key("fleet"), Seg::Key(k)];
    if !crate::toml_check::is_id(&f.name) {
        return c.fail(
            &at("name"),
            format!("'{}': need 1-64 letters, digits, '_' or '-'", f.name),
        );
    }
    c.finite_in(
        &at("map_write_period_s"),
        f.map_write_period_s,
        0.1,
        3600.0,
        "0.1..=3600 s",
    )?;
    c.finite_in(
        &at("map_update_period_s"),
        f.map_update_period_s,
        0.05,
        3600.0,
        "0.05..=3600 s",
    )?;
    c.finite_in(
        &at("area_half_extent_m"),
        f.area_half_extent_m,
        1.0,
        MAX_AREA_HALF_EXTENT_M,
        "1..=1000000 m",
    )?;
    c.finite_in(&at("max_speed_m_s"), f.max_speed_m_s, 0.01, 100.0, "0.01..=100 m/s")?;
    c.finite_in(&at("max_step_m"), f.max_step_m, 0.0, 100.0, "0..=100 m")?;
    c.finite_in(&at("max_clock_skew_s"), f.max_clock_skew_s, 0.0, 3600.0, "0..=3600 s")?;
    if !(10..=1_000_000).contains(&f.compact_every_scans) {
        return c.fail(
            &at("compact_every_scans"),
            format!("{}: need 10..=1000000 scans", f.compact_every_scans),
        );
    }
    for (key, value) in [
        ("full_histogram_every", f.full_histogram_every),
        ("warmup_frames", f.warmup_frames),
        ("calibration_frames", f.calibration_frames),
    ] {
        if value == 0 {
            return c.fail(&at(key), "0: need at least 1");
        }
    }
    if f.provisional_frames != 0 && f.provisional_frames < 4 {
        return c.fail(
            &at("provisional_frames"),
            format!(
                "{}: need 0 (off) or at least 4 (the selection's minimum)",
                f.provisional_frames
            ),
        );
    }
    Ok(())
}

/// The `[rangefinder]` section.
pub fn check_rangefinder(c: &Checker<'_>, r: &RangefinderConfig) -> Check {
    let at = |k| [Seg::Key("rangefinder"), Seg::Key(k)];
    c.count_in(&at("scanlines"), r.scanlines, 1, 100_000)?;
    c.count_in(&at("nonfree_pixels"), r.nonfree_pixels, 1, 1000)?;
    c.count_in(&at("grouped_pixels"), r.grouped_pixels, 1, 1000)?;
    if let Threshold::Fixed(theta) = r.probability_threshold {
        c.finite_in(&at("probability_threshold"), theta, 0.0, 1.0, "0..=1 or \"auto\"")?;
    }
    c.positive(&at("rejection_distance_m"), r.rejection_distance_m)?;
    c.finite_in(
        &at("obstacle_prior_ratio"),
        r.obstacle_prior_ratio,
        1e-3,
        1e3,
        "1e-3..=1e3",
    )?;
    c.finite_in(
        &at("half_life_frames"),
        r.half_life_frames,
        0.0,
        1e6,
        "0 (never forget) ..=1e6 frames",
    )?;
    // "auto" without a pinned space tries every space: the tightest limit holds.
    c.finite_in(
        &at("self_supervision_max_share"),
        r.self_supervision_max_share,
        0.0,
        0.9,
        "0..=0.9",
    )?;
    c.finite_in(
        &at("self_supervision_min_age_m"),
        r.self_supervision_min_age_m,
        0.0,
        10.0,
        "0..=10 m",
    )?;
    c.finite_in(
        &at("self_supervision_half_life_frames"),
        r.self_supervision_half_life_frames,
        0.0,
        1e6,
        "0 (never forget) ..=1e6 frames",
    )?;
    c.finite_in(
        &at("self_supervision_accept_factor"),
        r.self_supervision_accept_factor,
        0.0,
        1.0,
        "0 (every footprint pixel) ..=1",
    )?;
    c.finite_in(
        &at("competence_threshold"),
        r.competence_threshold,
        0.0,
        1.0,
        "0 (never) ..=1 (a share of the footprint)",
    )?;
    c.finite_in(
        &at("map_teaching_settled_m"),
        r.map_teaching_settled_m,
        0.0,
        1000.0,
        "0..=1000 m",
    )?;
    c.finite_in(
        &at("map_teaching_place_cap_pixels"),
        r.map_teaching_place_cap_pixels,
        1.0,
        1e7,
        "1..=1e7 pixels",
    )?;
    c.finite_in(
        &at("map_teaching_every_m"),
        r.map_teaching_every_m,
        0.01,
        100.0,
        "0.01..=100 m",
    )?;
    if r.auto_colour_spaces.is_empty() {
        return c.fail(&at("auto_colour_spaces"), "need at least one colour space");
    }
    if r.auto_light_factors.is_empty() {
        return c.fail(&at("auto_light_factors"), "need at least one factor (1.0: as recorded)");
    }
    for &f in &r.auto_light_factors {
        c.finite_in(&at("auto_light_factors"), f, 0.1, 10.0, "0.1..=10 each")?;
    }
    c.finite_in(&at("footprint_radius_m"), r.footprint_radius_m, 0.01, 2.0, "0.01..=2 m")?;
    let max_bins = match (r.colour_space, r.probability_threshold) {
        (Some(rangefinder::ColourSpace::Rgb), _) | (None, Threshold::Fixed(_)) => 256,
        _ => rangefinder::histogram::MAX_FEATURE_BINS,
    };
    c.power_of_two_in(&at("bins_per_channel"), r.bins_per_channel, 2, max_bins)?;
    c.positive(&at("max_range_m"), r.max_range_m)?;
    c.finite_in(&at("min_range_m"), r.min_range_m, 0.0, r.max_range_m, "0..max_range_m")?;
    c.finite_in(&at("training_margin_m"), r.training_margin_m, 0.0, 2.0, "0..=2 m")?;
    c.finite_in(&at("training_fraction"), r.training_fraction, 0.01, 1.0, "0.01..=1")
}

/// No fleet area is larger: the wire's hard pose bound (`proto::plausible::MAX_POSE_ABS_M`).
const MAX_AREA_HALF_EXTENT_M: f64 = 1.0e6;
