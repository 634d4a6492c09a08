//! Parsing and validating scenario files, with errors that name file, line and field. The
//! fleet configuration's sections (robot rigs, `[rangefinder]`, `[fleet]`) are checked by
//! `config`; this module checks what only a simulation has: the run, the world, starts and
//! routes.

use crate::geometry::{Vec2, first_self_intersection, signed_area};
use crate::scenario::{LaserBehaviour, MaterialConfig, Scenario, ScenarioRobot};
use config::toml_check::{Check, Checker, ConfigError, Seg, join, parse_checked};
use std::ops::Sub as _;

mod moving;

/// Why a scenario file was rejected (the same errors as a configuration file's).
pub type ScenarioError = ConfigError;

/// Parses and validates a scenario. `origin` names the text in errors (usually its path).
pub fn parse_scenario(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    parse_checked(text, origin, |c, s: &Scenario| WorldChecks(c).scenario(s))
}

/// The checks of a scenario's simulation parts, on top of [`Checker`].
struct WorldChecks<'c, 'a>(&'c Checker<'a>);

impl WorldChecks<'_, '_> {
    fn points(&self, path: &[Seg], points: &[[f64; 2]]) -> Check {
        for (i, p) in points.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) || p[0].abs() > 1e4 || p[1].abs() > 1e4 {
                return self.0.fail(
                    &join(path, &[Seg::Index(i)]),
                    "coordinates must be finite and within ±10 km",
                );
            }
        }
        Ok(())
    }

    fn polygon(&self, path: &[Seg], polygon: &[[f64; 2]]) -> Check {
        self.points(path, polygon)?;
        if polygon.len() < 3 {
            return self.0.fail(
                path,
                format!("a polygon needs at least 3 vertices, got {}", polygon.len()),
            );
        }
        let vertices: Vec<Vec2> = polygon.iter().copied().map(Vec2::from).collect();
        if let Some((i, j)) = first_self_intersection(&vertices) {
            return self
                .0
                .fail(path, format!("polygon is self-intersecting: edge {i} crosses edge {j}"));
        }
        if signed_area(&vertices).abs() < 1e-6 {
            return self.0.fail(path, "polygon has zero area");
        }
        Ok(())
    }

    fn material(&self, path: &[Seg], m: &MaterialConfig) -> Check {
        let at = |k| join(path, &[Seg::Key(k)]);
        self.0
            .finite_in(&at("noise_amplitude"), m.noise_amplitude, 0.0, 1.0, "0..=1")?;
        self.0.positive(&at("noise_scale_m"), m.noise_scale_m)?;
        self.0.finite_in(&at("hue_noise"), m.hue_noise, 0.0, 1.0, "0..=1")
    }

    fn laser_behaviour(&self, path: &[Seg], laser: LaserBehaviour) -> Check {
        if let LaserBehaviour::Porous { pass_probability } = laser {
            let at = join(path, &[Seg::Key("porous"), Seg::Key("pass_probability")]);
            self.0
                .finite_in(&at, pass_probability, 0.0, 1.0, "a probability, 0..=1")?;
        }
        Ok(())
    }

    fn scenario(&self, s: &Scenario) -> Check {
        use Seg::Key;
        let c = self.0;
        c.positive(&[Key("run"), Key("frame_rate_hz")], s.run.frame_rate_hz)?;
        if let Some(d) = s.run.duration_s {
            c.positive(&[Key("run"), Key("duration_s")], d)?;
        }
        self.lighting(s)?;
        self.floor(s)?;
        self.walls(s)?;
        self.objects(s)?;
        self.moving(s)?;
        let rigs: Vec<config::RobotConfig> = s.robots.iter().map(ScenarioRobot::rig).collect();
        config::check_robot_list(c, &rigs)?;
        for (i, robot) in s.robots.iter().enumerate() {
            self.route(&[Key("robots"), Seg::Index(i)], robot)?;
        }
        config::check_rangefinder(c, &s.rangefinder)?;
        config::check_fleet(c, &s.fleet)?;
        self.floor_size(s)
    }

    fn lighting(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        let c = self.0;
        let l = &s.world.lighting;
        let light = |k| [Key("world"), Key("lighting"), Key(k)];
        c.finite_in(&light("ambient"), l.ambient, 0.0, 2.0, "0..=2")?;
        c.finite_in(&light("diffuse"), l.diffuse, 0.0, 2.0, "0..=2")?;
        c.finite_in(
            &light("sun_azimuth_deg"),
            l.sun_azimuth_deg,
            -360.0,
            360.0,
            "-360..=360",
        )?;
        c.finite_in(&light("sun_elevation_deg"), l.sun_elevation_deg, 0.0, 90.0, "0..=90")?;
        for (i, r) in l.dim_regions.iter().enumerate() {
            let base = [Key("world"), Key("lighting"), Key("dim_regions"), Index(i)];
            self.polygon(&join(&base, &[Key("polygon")]), &r.polygon)?;
            c.finite_in(&join(&base, &[Key("factor")]), r.factor, 0.0, 1.0, "0..=1")?;
        }
        Ok(())
    }

    fn floor(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        let floor = [Key("world"), Key("floor")];
        let f = &s.world.floor;
        self.material(&join(&floor, &[Key("material")]), &f.material)?;
        self.0
            .finite_in(&join(&floor, &[Key("texel_m")]), f.texel_m, 0.002, 0.2, "0.002..=0.2 m")?;
        for (i, r) in f.regions.iter().enumerate() {
            let base = join(&floor, &[Key("regions"), Index(i)]);
            self.polygon(&join(&base, &[Key("polygon")]), &r.polygon)?;
            self.material(&join(&base, &[Key("material")]), &r.material)?;
        }
        Ok(())
    }

    fn walls(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        let c = self.0;
        for (i, wall) in s.world.walls.iter().enumerate() {
            let base = [Key("world"), Key("walls"), Index(i)];
            let at = |k| join(&base, &[Key(k)]);
            self.points(&at("points"), &wall.points)?;
            if wall.points.len() < 2 {
                return c.fail(
                    &at("points"),
                    format!("a wall needs at least 2 points, got {}", wall.points.len()),
                );
            }
            for (j, pair) in wall.points.windows(2).enumerate() {
                if Vec2::from(pair[0]).sub(Vec2::from(pair[1])).norm() < 1e-6 {
                    return c.fail(&join(&at("points"), &[Index(j + 1)]), "repeats the previous point");
                }
            }
            c.positive(&at("height_m"), wall.height_m)?;
            if let Some(t) = wall.thickness_m {
                c.finite_in(&at("thickness_m"), t, 1e-3, 5.0, "0.001..=5 m")?;
            }
            self.material(&at("material"), &wall.material)?;
            self.laser_behaviour(&at("laser"), wall.laser)?;
        }
        Ok(())
    }

    fn objects(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        for (i, object) in s.world.objects.iter().enumerate() {
            let base = [Key("world"), Key("objects"), Index(i)];
            let at = |k| join(&base, &[Key(k)]);
            self.polygon(&at("polygon"), &object.polygon)?;
            self.0.positive(&at("height_m"), object.height_m)?;
            self.material(&at("material"), &object.material)?;
            self.laser_behaviour(&at("laser"), object.laser)?;
        }
        Ok(())
    }

    /// A robot's start pose and route at `base` (e.g. `robots[2]`).
    fn route(&self, base: &[Seg], robot: &ScenarioRobot) -> Check {
        use Seg::{Index, Key};
        let c = self.0;
        let at = |keys: &[Seg]| join(base, keys);
        let start = robot.start;
        self.points(&at(&[Key("start")]), &[[start.x_m, start.y_m]])?;
        c.finite_in(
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
            return c.fail(
                &waypoints,
                format!("a route needs at least 2 waypoints, got {}", route.waypoints.len()),
            );
        }
        let first = Vec2::from(route.waypoints[0]);
        if first.sub(Vec2::new(start.x_m, start.y_m)).norm() > 0.01 {
            return c.fail(
                &join(&waypoints, &[Index(0)]),
                format!(
                    "first waypoint ({}, {}) is not the start position ({}, {})",
                    first.x, first.y, start.x_m, start.y_m
                ),
            );
        }
        c.positive(&at(&[Key("route"), Key("speed_m_s")]), route.speed_m_s)?;
        c.positive(&at(&[Key("route"), Key("turn_rate_deg_s")]), route.turn_rate_deg_s)
    }

    fn floor_size(&self, s: &Scenario) -> Check {
        let bounds = crate::scene::world_bounds(s);
        let texels = (bounds.1.x - bounds.0.x) * (bounds.1.y - bounds.0.y) / s.world.floor.texel_m.powi(2);
        if texels > 1.0e8 {
            return self.0.fail(
                &[Seg::Key("world"), Seg::Key("floor"), Seg::Key("texel_m")],
                format!("the world needs {texels:.0} floor texels at this size; use a coarser texel_m (limit 1e8)"),
            );
        }
        Ok(())
    }
}
