//! Fault injection for `omnirange run` (issue 13): which service to SIGKILL and when.
//! `--chaos-kill TARGET@N` kills one service once N frames were published; `--chaos
//! random:K[:SEED]` kills K services of any kind at random moments of the route. A target is
//! `aggregator`, a robot id (its trainer or ranger) or `sim-<robot>` (its simulator driver).

use crate::error::{Result, usage};
use proto::fuzz::Rng;
use std::path::Path;
use world::Scenario;

/// When a kill happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// Once the target's robot (the aggregator: the fleet's first robot) has published this
    /// many frames.
    Frames(u64),
    /// Once the fleet's first robot has driven this fraction of its route's frames.
    Fraction(f64),
}

/// One planned kill.
#[derive(Debug, Clone, PartialEq)]
pub struct ChaosKill {
    /// `aggregator`, a robot id or `sim-<robot>`.
    pub target: String,
    /// When.
    pub trigger: Trigger,
}

/// Parses `TARGET@N`.
pub fn parse_kill(spec: &str) -> Result<ChaosKill> {
    let (target, frame) = spec
        .split_once('@')
        .ok_or_else(|| usage!("--chaos-kill {spec}: expected TARGET@FRAME"))?;
    let frame = frame
        .parse()
        .map_err(|_| usage!("--chaos-kill {spec}: '{frame}' is not a frame number"))?;
    Ok(ChaosKill {
        target: target.to_owned(),
        trigger: Trigger::Frames(frame),
    })
}

/// Every service a kill may hit: the aggregator, each robot's trainer or ranger, each simulator
/// driver (none for an external camera).
pub fn targets(scenario: &Scenario, external: &[String]) -> Vec<String> {
    let mut out = vec!["aggregator".to_owned()];
    out.extend(scenario.robots.iter().map(|r| r.id.clone()));
    out.extend(
        scenario
            .robots
            .iter()
            .filter(|r| !external.contains(&r.id))
            .map(|r| format!("sim-{}", r.id)),
    );
    out
}

/// `random:K[:SEED]`: K kills of random targets at random moments between 10 % and 80 % of the
/// first robot's route.
pub fn random_plan(spec: &str, scenario: &Scenario, external: &[String]) -> Result<Vec<ChaosKill>> {
    let rest = spec
        .strip_prefix("random:")
        .ok_or_else(|| usage!("--chaos {spec}: expected random:K or random:K:SEED"))?;
    let (k, seed) = match rest.split_once(':') {
        Some((k, seed)) => (k, seed.parse::<u64>().map_err(|_| usage!("--chaos {spec}: bad seed"))?),
        None => (rest, 1),
    };
    let k: usize = k.parse().map_err(|_| usage!("--chaos {spec}: '{k}' is not a count"))?;
    if k == 0 || k > 100 {
        return Err(usage!("--chaos {spec}: need 1..=100 kills"));
    }
    let all = targets(scenario, external);
    let mut rng = Rng::new(seed);
    let mut plan: Vec<ChaosKill> = (0..k)
        .map(|_| ChaosKill {
            target: all[rng.below(all.len())].clone(),
            trigger: Trigger::Fraction(0.1 + 0.7 * (rng.next_u64() % 10_000) as f64 / 10_000.0),
        })
        .collect();
    plan.sort_by(|a, b| fraction(a).total_cmp(&fraction(b)));
    Ok(plan)
}

fn fraction(kill: &ChaosKill) -> f64 {
    match kill.trigger {
        Trigger::Fraction(f) => f,
        Trigger::Frames(_) => 0.0,
    }
}

/// The service a target names: `aggregator`, `trainer-<id>` / `ranger-<id>`, or `sim-<id>`;
/// an error naming the choices if the fleet has none.
pub fn service_of(scenario: &Scenario, external: &[String], target: &str) -> Result<String> {
    if target == "aggregator" {
        return Ok("aggregator".into());
    }
    let (robot, sim) = match target.strip_prefix("sim-") {
        Some(robot) => (robot, true),
        None => (target, false),
    };
    match scenario.robots.iter().find(|r| r.id == robot) {
        Some(r) if sim && external.contains(&r.id) => Err(usage!(
            "chaos target {target}: robot {robot}'s camera is external, it has no simulator driver"
        )),
        Some(_) if sim => Ok(format!("sim-{robot}")),
        Some(r) => Ok(fleet::robot_service(r.role, robot)),
        None => Err(usage!(
            "chaos target {target}: no such service in this fleet (aggregator or a robot: {}; sim-<robot> for a driver)",
            scenario
                .robots
                .iter()
                .map(|r| r.id.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )),
    }
}

/// The frames counted for `kill` if it is due now, else `None`.
pub fn due(kill: &ChaosKill, run_dir: &Path, scenario: &Scenario) -> Option<u64> {
    let first = scenario.robots.first().map_or("", |r| r.id.as_str());
    let status = |robot: &str| -> Option<fleet::sim::SimReport> {
        fleet::files::read_json(&run_dir.join(format!("sim-{robot}.status.json"))).ok()
    };
    match kill.trigger {
        Trigger::Frames(n) => {
            let robot = match kill.target.as_str() {
                "aggregator" => first,
                t => t.strip_prefix("sim-").unwrap_or(t),
            };
            let frames = status(robot).map_or(0, |s| s.frames_published);
            (frames >= n).then_some(frames)
        }
        Trigger::Fraction(f) => {
            let s = status(first)?;
            (s.frames_published as f64 >= f * s.frame_count as f64).then_some(s.frames_published)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_and_targets_name_what_they_kill() {
        let scenario = world::parse_scenario(include_str!("../../../tests/data/small_fleet.toml"), "small_fleet.toml")
            .expect("scenario");
        let none: &[String] = &[];
        assert_eq!(service_of(&scenario, none, "aggregator").expect("ok"), "aggregator");
        assert_eq!(service_of(&scenario, none, "t1").expect("ok"), "trainer-t1");
        assert_eq!(service_of(&scenario, none, "r2").expect("ok"), "ranger-r2");
        assert_eq!(service_of(&scenario, none, "sim-r1").expect("ok"), "sim-r1");
        assert!(service_of(&scenario, &["r1".to_owned()], "sim-r1").is_err());
        let e = service_of(&scenario, none, "r9").expect_err("no r9").to_string();
        assert!(e.contains("t1, r1, r2"), "{e}");
        let plan = random_plan("random:5:7", &scenario, none).expect("plan");
        assert_eq!(plan.len(), 5);
        assert_eq!(
            plan,
            random_plan("random:5:7", &scenario, none).expect("plan"),
            "seeded"
        );
        assert!(plan.windows(2).all(|w| fraction(&w[0]) <= fraction(&w[1])));
        for k in &plan {
            assert!(service_of(&scenario, none, &k.target).is_ok(), "{k:?}");
            assert!((0.1..=0.8).contains(&fraction(k)));
        }
        assert!(random_plan("random:0", &scenario, none).is_err());
        assert!(random_plan("sometimes", &scenario, none).is_err());
        assert_eq!(
            parse_kill("r2@40").expect("ok"),
            ChaosKill {
                target: "r2".into(),
                trigger: Trigger::Frames(40)
            }
        );
        assert!(parse_kill("r2").is_err() && parse_kill("r2@x").is_err());
    }
}
