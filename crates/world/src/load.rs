//! Parsing and validating scenario files, with errors that name file, line and field.

use crate::geometry::{Vec2, first_self_intersection, signed_area};
use crate::scenario::{LaserBehaviour, MaterialConfig, Role, Scenario};
use omnicam::{CameraModel, ImageGeometry, MirrorModel, Omnicam};
use std::fmt::Write as _;
use std::ops::Sub as _;
use toml::de::{DeTable, DeValue};

/// Why a scenario file was rejected. Every variant names the file (`origin`) and the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The text is not valid TOML.
    #[error("{origin}:{line}: {message}")]
    Syntax {
        /// File name (or other origin) as given by the caller.
        origin: String,
        /// 1-based line.
        line: usize,
        /// What the TOML parser said.
        message: String,
    },
    /// The TOML does not fit the scenario schema (unknown or missing field, wrong type).
    #[error("{origin}:{line}: {path}: {message}")]
    Schema {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Field path, e.g. `robots[1].route.waypoints[3]`.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A value has the right type but is not acceptable (negative height, bad polygon …).
    #[error("{origin}:{line}: {path}: {message}")]
    Invalid {
        /// File name.
        origin: String,
        /// 1-based line.
        line: usize,
        /// Field path.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// One step of a field path.
#[derive(Debug, Clone)]
enum Seg {
    Key(&'static str),
    Index(usize),
}

/// 1-64 letters, digits, `_` or `-` (usable in zenoh keys and iceoryx2 service names).
fn is_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

fn path_string(path: &[Seg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Seg::Index(i) => {
                let _ = write!(out, "[{i}]");
            }
        }
    }
    out
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

/// Parses and validates a scenario. `origin` names the text in errors (usually its path).
pub fn parse_scenario(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    let spans = DeTable::parse(text).map_err(|err| ScenarioError::Syntax {
        origin: origin.to_owned(),
        line: err.span().map_or(1, |s| line_of(text, s.start)),
        message: err.message().trim().to_owned(),
    })?;
    let deserializer = toml::de::Deserializer::parse(text).map_err(|err| ScenarioError::Syntax {
        origin: origin.to_owned(),
        line: err.span().map_or(1, |s| line_of(text, s.start)),
        message: err.message().trim().to_owned(),
    })?;
    let scenario: Scenario = serde_path_to_error::deserialize(deserializer).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        ScenarioError::Schema {
            origin: origin.to_owned(),
            line: inner.span().map_or(1, |s| line_of(text, s.start)),
            path,
            message: inner.message().trim().to_owned(),
        }
    })?;
    let checker = Checker {
        text,
        origin,
        root: spans.get_ref(),
    };
    checker.scenario(&scenario)?;
    Ok(scenario)
}

struct Checker<'a> {
    text: &'a str,
    origin: &'a str,
    root: &'a DeTable<'a>,
}

type Check = Result<(), ScenarioError>;

impl Checker<'_> {
    /// Line of the deepest element of `path` present in the document.
    fn line(&self, path: &[Seg]) -> usize {
        let mut span = 0..0;
        let mut table: Option<&DeTable<'_>> = Some(self.root);
        let mut value: Option<&DeValue<'_>> = None;
        for seg in path {
            let next = match (seg, table, value) {
                (Seg::Key(k), Some(t), _) => t.get(*k),
                (Seg::Index(i), _, Some(DeValue::Array(a))) => a.get(*i),
                _ => None,
            };
            let Some(next) = next else { break };
            span = next.span();
            value = Some(next.get_ref());
            table = next.get_ref().as_table();
        }
        line_of(self.text, span.start)
    }

    fn fail(&self, path: &[Seg], message: impl Into<String>) -> Check {
        Err(ScenarioError::Invalid {
            origin: self.origin.to_owned(),
            line: self.line(path),
            path: path_string(path),
            message: message.into(),
        })
    }

    fn finite_in(&self, path: &[Seg], value: f64, lo: f64, hi: f64, what: &str) -> Check {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            self.fail(path, format!("{value} is out of range: {what}"))
        }
    }

    fn positive(&self, path: &[Seg], value: f64) -> Check {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            self.fail(path, format!("{value} must be a finite number > 0"))
        }
    }

    fn points(&self, path: &[Seg], points: &[[f64; 2]]) -> Check {
        for (i, p) in points.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) || p[0].abs() > 1e4 || p[1].abs() > 1e4 {
                return self.fail(
                    &[path, &[Seg::Index(i)]].concat(),
                    "coordinates must be finite and within ±10 km",
                );
            }
        }
        Ok(())
    }

    fn polygon(&self, path: &[Seg], polygon: &[[f64; 2]]) -> Check {
        self.points(path, polygon)?;
        if polygon.len() < 3 {
            return self.fail(
                path,
                format!("a polygon needs at least 3 vertices, got {}", polygon.len()),
            );
        }
        let vertices: Vec<Vec2> = polygon.iter().copied().map(Vec2::from).collect();
        if let Some((i, j)) = first_self_intersection(&vertices) {
            return self.fail(path, format!("polygon is self-intersecting: edge {i} crosses edge {j}"));
        }
        if signed_area(&vertices).abs() < 1e-6 {
            return self.fail(path, "polygon has zero area");
        }
        Ok(())
    }

    fn material(&self, path: &[Seg], m: &MaterialConfig) -> Check {
        let at = |k| [path, &[Seg::Key(k)]].concat();
        self.finite_in(&at("noise_amplitude"), m.noise_amplitude, 0.0, 1.0, "0..=1")?;
        self.positive(&at("noise_scale_m"), m.noise_scale_m)?;
        self.finite_in(&at("hue_noise"), m.hue_noise, 0.0, 1.0, "0..=1")
    }

    fn laser_behaviour(&self, path: &[Seg], laser: LaserBehaviour) -> Check {
        if let LaserBehaviour::Porous { pass_probability } = laser {
            let at = [path, &[Seg::Key("porous"), Seg::Key("pass_probability")]].concat();
            self.finite_in(&at, pass_probability, 0.0, 1.0, "a probability, 0..=1")?;
        }
        Ok(())
    }

    fn scenario(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        self.positive(&[Key("run"), Key("frame_rate_hz")], s.run.frame_rate_hz)?;
        if let Some(d) = s.run.duration_s {
            self.positive(&[Key("run"), Key("duration_s")], d)?;
        }
        let w = &s.world;
        let l = &w.lighting;
        let light = |k| [Key("world"), Key("lighting"), Key(k)];
        self.finite_in(&light("ambient"), l.ambient, 0.0, 2.0, "0..=2")?;
        self.finite_in(&light("diffuse"), l.diffuse, 0.0, 2.0, "0..=2")?;
        self.finite_in(
            &light("sun_azimuth_deg"),
            l.sun_azimuth_deg,
            -360.0,
            360.0,
            "-360..=360",
        )?;
        self.finite_in(&light("sun_elevation_deg"), l.sun_elevation_deg, 0.0, 90.0, "0..=90")?;
        for (i, r) in l.dim_regions.iter().enumerate() {
            let base = [Key("world"), Key("lighting"), Key("dim_regions"), Index(i)];
            self.polygon(&[&base[..], &[Key("polygon")]].concat(), &r.polygon)?;
            self.finite_in(&[&base[..], &[Key("factor")]].concat(), r.factor, 0.0, 1.0, "0..=1")?;
        }
        let floor = [Key("world"), Key("floor")];
        self.material(&[&floor[..], &[Key("material")]].concat(), &w.floor.material)?;
        self.finite_in(
            &[&floor[..], &[Key("texel_m")]].concat(),
            w.floor.texel_m,
            0.002,
            0.2,
            "0.002..=0.2 m",
        )?;
        for (i, r) in w.floor.regions.iter().enumerate() {
            let base = [Key("world"), Key("floor"), Key("regions"), Index(i)];
            self.polygon(&[&base[..], &[Key("polygon")]].concat(), &r.polygon)?;
            self.material(&[&base[..], &[Key("material")]].concat(), &r.material)?;
        }
        for (i, wall) in w.walls.iter().enumerate() {
            let base = [Key("world"), Key("walls"), Index(i)];
            let at = |k| [&base[..], &[Key(k)]].concat();
            self.points(&at("points"), &wall.points)?;
            if wall.points.len() < 2 {
                return self.fail(
                    &at("points"),
                    format!("a wall needs at least 2 points, got {}", wall.points.len()),
                );
            }
            for (j, pair) in wall.points.windows(2).enumerate() {
                if Vec2::from(pair[0]).sub(Vec2::from(pair[1])).norm() < 1e-6 {
                    return self.fail(
                        &[&at("points")[..], &[Index(j + 1)]].concat(),
                        "repeats the previous point",
                    );
                }
            }
            self.positive(&at("height_m"), wall.height_m)?;
            if let Some(t) = wall.thickness_m {
                self.finite_in(&at("thickness_m"), t, 1e-3, 5.0, "0.001..=5 m")?;
            }
            self.material(&at("material"), &wall.material)?;
            self.laser_behaviour(&at("laser"), wall.laser)?;
        }
        for (i, object) in w.objects.iter().enumerate() {
            let base = [Key("world"), Key("objects"), Index(i)];
            let at = |k| [&base[..], &[Key(k)]].concat();
            self.polygon(&at("polygon"), &object.polygon)?;
            self.positive(&at("height_m"), object.height_m)?;
            self.material(&at("material"), &object.material)?;
            self.laser_behaviour(&at("laser"), object.laser)?;
        }
        if s.robots.is_empty() {
            return self.fail(&[Key("robots")], "a scenario needs at least one robot");
        }
        for (i, robot) in s.robots.iter().enumerate() {
            self.robot(s, i)?;
            if let Some(j) = s.robots[..i].iter().position(|r| r.id == robot.id) {
                return self.fail(
                    &[Key("robots"), Index(i), Key("id")],
                    format!("duplicate robot id '{}' (also robots[{j}])", robot.id),
                );
            }
        }
        self.rangefinder(&s.rangefinder)?;
        self.fleet(&s.fleet)?;
        self.floor_size(s)
    }

    fn fleet(&self, f: &crate::scenario::FleetConfig) -> Check {
        let at = |k| [Seg::Key("fleet"), Seg::Key(k)];
        if !is_id(&f.name) {
            return self.fail(
                &at("name"),
                format!("'{}': need 1-64 letters, digits, '_' or '-'", f.name),
            );
        }
        self.finite_in(
            &at("map_write_period_s"),
            f.map_write_period_s,
            0.1,
            3600.0,
            "0.1..=3600 s",
        )?;
        self.finite_in(
            &at("map_update_period_s"),
            f.map_update_period_s,
            0.05,
            3600.0,
            "0.05..=3600 s",
        )?;
        if f.full_histogram_every == 0 {
            return self.fail(&at("full_histogram_every"), "0: need at least 1");
        }
        if f.warmup_frames == 0 {
            return self.fail(&at("warmup_frames"), "0: need at least 1");
        }
        if f.calibration_frames == 0 {
            return self.fail(&at("calibration_frames"), "0: need at least 1");
        }
        Ok(())
    }

    fn rangefinder(&self, r: &crate::scenario::RangefinderConfig) -> Check {
        let at = |k| [Seg::Key("rangefinder"), Seg::Key(k)];
        if !(1..=100_000).contains(&r.scanlines) {
            return self.fail(&at("scanlines"), format!("{}: need 1..=100000", r.scanlines));
        }
        if !(1..=1000).contains(&r.nonfree_pixels) {
            return self.fail(&at("nonfree_pixels"), format!("{}: need 1..=1000", r.nonfree_pixels));
        }
        if !(1..=1000).contains(&r.grouped_pixels) {
            return self.fail(&at("grouped_pixels"), format!("{}: need 1..=1000", r.grouped_pixels));
        }
        self.finite_in(&at("probability_threshold"), r.probability_threshold, 0.0, 1.0, "0..=1")?;
        self.positive(&at("rejection_distance_m"), r.rejection_distance_m)?;
        if !r.bins_per_channel.is_power_of_two() || !(2..=256).contains(&r.bins_per_channel) {
            return self.fail(
                &at("bins_per_channel"),
                format!("{}: need a power of two in 2..=256", r.bins_per_channel),
            );
        }
        self.positive(&at("max_range_m"), r.max_range_m)?;
        self.finite_in(&at("min_range_m"), r.min_range_m, 0.0, r.max_range_m, "0..max_range_m")?;
        self.finite_in(&at("training_margin_m"), r.training_margin_m, 0.0, 2.0, "0..=2 m")?;
        self.finite_in(&at("training_fraction"), r.training_fraction, 0.01, 1.0, "0.01..=1")
    }

    fn robot(&self, s: &Scenario, i: usize) -> Check {
        use Seg::{Index, Key};
        let robot = &s.robots[i];
        let base = [Key("robots"), Index(i)];
        let at = |keys: &[Seg]| [&base[..], keys].concat();
        if !is_id(&robot.id) {
            return self.fail(
                &at(&[Key("id")]),
                format!("'{}' is not a valid id: 1-64 letters, digits, '_' or '-'", robot.id),
            );
        }
        let start = robot.start;
        self.points(&at(&[Key("start")]), &[[start.x_m, start.y_m]])?;
        self.finite_in(
            &at(&[Key("start"), Key("yaw_deg")]),
            start.yaw_deg,
            -720.0,
            720.0,
            "-720..=720 degrees",
        )?;
        let route = &robot.route;
        let waypoints = at(&[Key("route"), Key("waypoints")]);
        self.points(&waypoints, &route.waypoints)?;
        if route.waypoints.len() < 2 {
            return self.fail(
                &waypoints,
                format!("a route needs at least 2 waypoints, got {}", route.waypoints.len()),
            );
        }
        let first = Vec2::from(route.waypoints[0]);
        if first.sub(Vec2::new(start.x_m, start.y_m)).norm() > 0.01 {
            return self.fail(
                &[&waypoints[..], &[Index(0)]].concat(),
                format!(
                    "first waypoint ({}, {}) is not the start position ({}, {})",
                    first.x, first.y, start.x_m, start.y_m
                ),
            );
        }
        self.positive(&at(&[Key("route"), Key("speed_m_s")]), route.speed_m_s)?;
        self.positive(&at(&[Key("route"), Key("turn_rate_deg_s")]), route.turn_rate_deg_s)?;
        self.camera(&base, robot)?;
        match (robot.role, &robot.laser) {
            (Role::Ranger, Some(_)) => {
                return self.fail(
                    &at(&[Key("laser")]),
                    "a ranger is camera-only: remove the laser or make the robot a trainer",
                );
            }
            (Role::Trainer, None) => {
                return self.fail(&at(&[Key("role")]), "a trainer needs a [robots.laser] section");
            }
            (Role::Trainer, Some(laser)) => {
                let l = |k| at(&[Key("laser"), Key(k)]);
                self.finite_in(&l("fov_deg"), laser.fov_deg, 1.0, 360.0, "1..=360 degrees")?;
                if laser.beams < 2 || laser.beams > 10_000 {
                    return self.fail(&l("beams"), format!("{} beams: need 2..=10000", laser.beams));
                }
                self.positive(&l("max_range_m"), laser.max_range_m)?;
                self.positive(&l("mount_height_m"), laser.mount_height_m)?;
                self.finite_in(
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
        let od = |k| at(&[Key("odometry"), Key(k)]);
        self.finite_in(
            &od("translation_sigma_m_per_sqrt_m"),
            o.translation_sigma_m_per_sqrt_m,
            0.0,
            1.0,
            "0..=1",
        )?;
        self.finite_in(
            &od("heading_sigma_rad_per_sqrt_m"),
            o.heading_sigma_rad_per_sqrt_m,
            0.0,
            1.0,
            "0..=1",
        )?;
        self.finite_in(
            &od("rotation_sigma_rad_per_sqrt_rad"),
            o.rotation_sigma_rad_per_sqrt_rad,
            0.0,
            1.0,
            "0..=1",
        )?;
        self.finite_in(
            &od("heading_bias_rad_per_m"),
            o.heading_bias_rad_per_m,
            -1.0,
            1.0,
            "-1..=1",
        )
    }

    fn camera(&self, base: &[Seg], robot: &crate::scenario::RobotConfig) -> Check {
        use Seg::Key;
        let c = &robot.camera;
        let at = |k| [base, &[Key("camera"), Key(k)]].concat();
        if !(16..=8192).contains(&c.width_px) {
            return self.fail(&at("width_px"), format!("{}: need 16..=8192", c.width_px));
        }
        if !(16..=8192).contains(&c.height_px) {
            return self.fail(&at("height_px"), format!("{}: need 16..=8192", c.height_px));
        }
        self.positive(&at("viewpoint_height_m"), c.viewpoint_height_m)?;
        self.finite_in(&at("rim_beta_deg"), c.rim_beta_deg, 10.0, 170.0, "10..=170 degrees")?;
        self.finite_in(&at("pixel_noise_sigma"), c.pixel_noise_sigma, 0.0, 64.0, "0..=64")?;
        if !(1..=4).contains(&c.supersampling) {
            return self.fail(&at("supersampling"), format!("{}: need 1..=4", c.supersampling));
        }
        if !c.azimuth_bins.is_power_of_two() || !(256..=16384).contains(&c.azimuth_bins) {
            return self.fail(
                &at("azimuth_bins"),
                format!("{}: need a power of two in 256..=16384", c.azimuth_bins),
            );
        }
        let model_ok = match c.model {
            CameraModel::Unified(m) => m.xi > 0.0 && m.xi <= 1.0 && m.gamma_px > 0.0 && m.gamma_px.is_finite(),
            CameraModel::Equiangular(m) => m.alpha_px_per_rad > 0.0 && m.alpha_px_per_rad.is_finite(),
        };
        if !model_ok {
            return self.fail(
                &at("model"),
                "need 0 < xi <= 1 and gamma_px > 0, or alpha_px_per_rad > 0",
            );
        }
        if c.model.radius_px(c.rim_beta_deg.to_radians()).is_none() {
            return self.fail(
                &at("rim_beta_deg"),
                format!("{} degrees is behind the mirror for this model", c.rim_beta_deg),
            );
        }
        match camera_of(c) {
            Ok(_) => Ok(()),
            Err(err) => self.fail(&at("model"), err.to_string()),
        }
    }

    fn floor_size(&self, s: &Scenario) -> Check {
        let bounds = crate::scene::world_bounds(s);
        let texels = (bounds.1.x - bounds.0.x) * (bounds.1.y - bounds.0.y) / s.world.floor.texel_m.powi(2);
        if texels > 1.0e8 {
            return self.fail(
                &[Seg::Key("world"), Seg::Key("floor"), Seg::Key("texel_m")],
                format!("the world needs {texels:.0} floor texels at this size; use a coarser texel_m (limit 1e8)"),
            );
        }
        Ok(())
    }
}

/// Builds the [`Omnicam`] a camera section describes.
pub fn camera_of(c: &crate::scenario::CameraConfig) -> Result<Omnicam, omnicam::CameraError> {
    let rim = c.model.radius_px(c.rim_beta_deg.to_radians()).unwrap_or(f64::NAN);
    let geometry = ImageGeometry {
        width_px: c.width_px,
        height_px: c.height_px,
        centre_px: c
            .centre_px
            .unwrap_or([f64::from(c.width_px) / 2.0, f64::from(c.height_px) / 2.0]),
        rim_radius_px: rim,
        self_mask_radius_px: c.self_mask_radius_px,
        flip_lr: c.flip_lr,
    };
    Omnicam::new(c.model, geometry, c.viewpoint_height_m)
}
