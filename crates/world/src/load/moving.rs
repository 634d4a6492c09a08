//! The checks of a scenario's moving things (issue 33): robot bodies, actors and scheduled
//! changes.

use super::WorldChecks;
use crate::moving::{ActorRoute, ChangeAction, Footprint};
use crate::scenario::{LaserBehaviour, MaterialConfig, Scenario};
use config::toml_check::{Check, Seg, join};

/// The largest footprint dimension, metres (a forklift with its load is ~4 m).
const MAX_FOOTPRINT_M: f64 = 20.0;

impl WorldChecks<'_, '_> {
    /// Every body, actor and change.
    pub(super) fn moving(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        for (i, robot) in s.robots.iter().enumerate() {
            if let Some(body) = &robot.body {
                let base = [Key("robots"), Index(i), Key("body")];
                self.looks(&base, &body.footprint, body.height_m, &body.material, body.laser)?;
            }
        }
        for (i, actor) in s.world.actors.iter().enumerate() {
            let base = [Key("world"), Key("actors"), Index(i)];
            let at = |k| join(&base, &[Key(k)]);
            if actor.name.trim().is_empty() {
                return self.0.fail(&at("name"), "an actor needs a name");
            }
            if s.world.actors[..i].iter().any(|a| a.name == actor.name) {
                return self
                    .0
                    .fail(&at("name"), format!("a second actor named '{}'", actor.name));
            }
            self.looks(&base, &actor.footprint, actor.height_m, &actor.material, actor.laser)?;
            self.actor_route(&at("route"), &actor.route)?;
        }
        self.changes(s)
    }

    fn looks(
        &self,
        base: &[Seg],
        footprint: &Footprint,
        height_m: f64,
        m: &MaterialConfig,
        laser: LaserBehaviour,
    ) -> Check {
        use Seg::Key;
        let at = |k| join(base, &[Key(k)]);
        self.footprint(&at("footprint"), footprint)?;
        self.0.positive(&at("height_m"), height_m)?;
        self.material(&at("material"), m)?;
        self.laser_behaviour(&at("laser"), laser)
    }

    fn footprint(&self, path: &[Seg], footprint: &Footprint) -> Check {
        use Seg::Key;
        let c = self.0;
        let range = "0.01..=20 m";
        match footprint {
            Footprint::Box { length_m, width_m } => {
                let at = |k| join(path, &[Key("box"), Key(k)]);
                c.finite_in(&at("length_m"), *length_m, 0.01, MAX_FOOTPRINT_M, range)?;
                c.finite_in(&at("width_m"), *width_m, 0.01, MAX_FOOTPRINT_M, range)
            }
            Footprint::Circle { radius_m } => c.finite_in(
                &join(path, &[Key("circle"), Key("radius_m")]),
                *radius_m,
                0.01,
                MAX_FOOTPRINT_M / 2.0,
                "0.01..=10 m",
            ),
            Footprint::Polygon { points } => {
                let at = join(path, &[Key("polygon"), Key("points")]);
                self.polygon(&at, points)?;
                if points
                    .iter()
                    .any(|p| p[0].abs() > MAX_FOOTPRINT_M || p[1].abs() > MAX_FOOTPRINT_M)
                {
                    return c.fail(
                        &at,
                        "a footprint's points are in its own frame, within ±20 m of its centre",
                    );
                }
                Ok(())
            }
        }
    }

    fn actor_route(&self, path: &[Seg], route: &ActorRoute) -> Check {
        use Seg::{Index, Key};
        let c = self.0;
        let at = |k| join(path, &[Key(k)]);
        self.points(&at("waypoints"), &route.waypoints)?;
        if route.waypoints.len() < 2 {
            return c.fail(
                &at("waypoints"),
                format!("a route needs at least 2 waypoints, got {}", route.waypoints.len()),
            );
        }
        for (j, pair) in route.waypoints.windows(2).enumerate() {
            if (pair[0][0] - pair[1][0]).hypot(pair[0][1] - pair[1][1]) < 1e-6 {
                return c.fail(&join(&at("waypoints"), &[Index(j + 1)]), "repeats the previous point");
            }
        }
        c.positive(&at("speed_m_s"), route.speed_m_s)?;
        c.finite_in(&at("speed_m_s"), route.speed_m_s, 0.0, 20.0, "at most 20 m/s")?;
        c.positive(&at("turn_rate_deg_s"), route.turn_rate_deg_s)?;
        c.finite_in(&at("start_s"), route.start_s, 0.0, 1e6, "0..=1e6 s")?;
        if let Some(leave) = route.leave_s
            && !(leave.is_finite() && leave > route.start_s)
        {
            return c.fail(
                &at("leave_s"),
                format!("must be finite and after start_s ({} s), got {leave}", route.start_s),
            );
        }
        Ok(())
    }

    fn changes(&self, s: &Scenario) -> Check {
        use Seg::{Index, Key};
        let c = self.0;
        let w = &s.world;
        for (i, change) in w.changes.iter().enumerate() {
            let base = [Key("world"), Key("changes"), Index(i)];
            let at = |k| join(&base, &[Key(k)]);
            c.finite_in(&at("at_s"), change.at_s, 0.0, 1e6, "0..=1e6 s")?;
            let named = w
                .objects
                .iter()
                .filter(|o| o.name.as_deref() == Some(change.object.as_str()))
                .count();
            if named != 1 {
                let why = if named == 0 {
                    "no object has this name"
                } else {
                    "several objects have this name"
                };
                return c.fail(&at("object"), format!("'{}': {why}", change.object));
            }
            match (change.action, change.offset_m) {
                (ChangeAction::Move, None) => return c.fail(&at("offset_m"), "a move needs offset_m = [dx, dy]"),
                (ChangeAction::Move, Some(offset)) => {
                    self.points(&at("offset_m"), &[offset])?;
                    c.finite_in(
                        &at("rotate_deg"),
                        change.rotate_deg,
                        -360.0,
                        360.0,
                        "-360..=360 degrees",
                    )?;
                }
                (_, Some(_)) => return c.fail(&at("offset_m"), "only a move has an offset"),
                (_, None) => {}
            }
        }
        // Each object's changes in time order: it appears only when absent, disappears only when
        // present (an object whose first change is `appear` is absent before it).
        for object in &w.objects {
            let mut changes: Vec<(usize, &crate::moving::ChangeConfig)> = w
                .changes
                .iter()
                .enumerate()
                .filter(|(_, ch)| object.name.as_deref() == Some(ch.object.as_str()))
                .collect();
            changes.sort_by(|a, b| a.1.at_s.total_cmp(&b.1.at_s));
            let mut present = changes.first().is_none_or(|(_, ch)| ch.action != ChangeAction::Appear);
            for (i, change) in changes {
                let action = [Key("world"), Key("changes"), Index(i), Key("action")];
                match change.action {
                    ChangeAction::Appear if present => {
                        return c.fail(
                            &action,
                            format!("'{}' is already there at {} s", change.object, change.at_s),
                        );
                    }
                    ChangeAction::Disappear if !present => {
                        return c.fail(
                            &action,
                            format!("'{}' is not there at {} s", change.object, change.at_s),
                        );
                    }
                    ChangeAction::Appear => present = true,
                    ChangeAction::Disappear => present = false,
                    ChangeAction::Move => {}
                }
            }
        }
        Ok(())
    }
}
