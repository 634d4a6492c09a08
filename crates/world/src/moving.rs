//! The scenario file's moving things (issue 33): robot bodies (`[robots.body]`), actors
//! (`[[world.actors]]`: people, forklifts, carts on routes) and scheduled changes
//! (`[[world.changes]]`: an object appears, disappears or moves at a time). Validated in
//! `crate::load`; placed in time by [`crate::movers`].

use crate::looks::{LaserBehaviour, MaterialConfig, Rgb};
use serde::Deserialize;

/// A footprint in the mover's own frame (x forward, y left, centred on its reference point).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Footprint {
    /// A rectangle `length_m` along x by `width_m` along y.
    Box {
        /// Along x, metres.
        length_m: f64,
        /// Along y, metres.
        width_m: f64,
    },
    /// A circle (drawn as a 12-gon).
    Circle {
        /// Radius, metres.
        radius_m: f64,
    },
    /// Any simple polygon, metres in the mover's frame.
    Polygon {
        /// At least 3 vertices.
        points: Vec<[f64; 2]>,
    },
}

/// The changes of the object named `name`, in the file's order (none for an unnamed object).
pub fn changes_of<'w>(changes: &'w [ChangeConfig], name: Option<&'w str>) -> impl Iterator<Item = &'w ChangeConfig> {
    changes.iter().filter(move |c| name == Some(c.object.as_str()))
}

/// Sides of the polygon a circle is drawn as.
pub const CIRCLE_SIDES: usize = 12;

impl Footprint {
    /// The outline, counter-clockwise, in the mover's frame.
    pub fn outline(&self) -> Vec<[f64; 2]> {
        match self {
            Self::Box { length_m, width_m } => {
                let (x, y) = (length_m / 2.0, width_m / 2.0);
                vec![[-x, -y], [x, -y], [x, y], [-x, y]]
            }
            Self::Circle { radius_m } => (0..CIRCLE_SIDES)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / CIRCLE_SIDES as f64;
                    [radius_m * a.cos(), radius_m * a.sin()]
                })
                .collect(),
            Self::Polygon { points } => points.clone(),
        }
    }
}

/// A robot's body: what the other robots' cameras and lasers see of it. A robot without one is
/// invisible to the others (every scenario before issue 33).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyConfig {
    /// Its footprint, centred on the robot's reference point, x along its heading.
    pub footprint: Footprint,
    /// Height above the floor, metres (below the other cameras' mirrors, as a real rig's body).
    pub height_m: f64,
    /// Side material.
    pub material: MaterialConfig,
    /// Top colour; default: the side colour.
    #[serde(default)]
    pub top_colour: Option<Rgb>,
    /// Laser behaviour.
    #[serde(default)]
    pub laser: LaserBehaviour,
}

/// A moving actor: a person, a forklift, a cart.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorConfig {
    /// Name (pictures, errors, `map/changes`).
    pub name: String,
    /// Its footprint, centred on its route, x along its heading.
    pub footprint: Footprint,
    /// Height above the floor, metres.
    pub height_m: f64,
    /// Side material.
    pub material: MaterialConfig,
    /// Top colour; default: the side colour.
    #[serde(default)]
    pub top_colour: Option<Rgb>,
    /// Laser behaviour.
    #[serde(default)]
    pub laser: LaserBehaviour,
    /// Its route.
    pub route: ActorRoute,
}

/// An actor's route: waypoints walked in order at a constant speed, turning on the spot.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorRoute {
    /// Waypoints, metres; at least 2.
    pub waypoints: Vec<[f64; 2]>,
    /// Speed, m/s, > 0.
    pub speed_m_s: f64,
    /// Turning rate on the spot, degrees/s, > 0.
    #[serde(default = "default_actor_turn_rate")]
    pub turn_rate_deg_s: f64,
    /// Walk back to the first waypoint and round again, for ever (default: stop at the last
    /// one and stand there).
    #[serde(default, rename = "loop")]
    pub loops: bool,
    /// Appears at its first waypoint at this time, seconds (absent before).
    #[serde(default)]
    pub start_s: f64,
    /// Leaves the world at this time, seconds (default: never).
    #[serde(default)]
    pub leave_s: Option<f64>,
}

fn default_actor_turn_rate() -> f64 {
    180.0
}

/// A scheduled change of a named object.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChangeConfig {
    /// When, seconds of simulated time.
    pub at_s: f64,
    /// The object's name (`[[world.objects]] name`).
    pub object: String,
    /// What happens.
    pub action: ChangeAction,
    /// `move`: the translation from where it stands, metres.
    #[serde(default)]
    pub offset_m: Option<[f64; 2]>,
    /// `move`: the rotation about its centre, degrees (default 0).
    #[serde(default)]
    pub rotate_deg: f64,
}

/// What a change does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChangeAction {
    /// The object appears (an object whose first change appears is absent before it).
    Appear,
    /// The object disappears (a door opens, a pallet is taken away).
    Disappear,
    /// The object moves by `offset_m` and `rotate_deg`.
    Move,
}
