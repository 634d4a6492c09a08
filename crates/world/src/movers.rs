//! What moves in the world (issue 33), placed in time: robot bodies follow their robots' true
//! motion, actors their routes, changed objects their schedules. Each mover is one obstacle of
//! the [`Scene`] after the static ones, outside its grid; [`Scene::cast`] tests the movers'
//! edges on every ray, so cameras, lasers and ground-truth ranges all see them.
//!
//! Every driver computes every mover from the scenario alone (the robots' routes are known), so
//! a fleet's drivers, each a process of its own, agree on where everything stands at a
//! simulated time without talking to each other.

use crate::geometry::{Vec2, signed_area};
use crate::looks::{LaserBehaviour, MaterialConfig, Rgb};
use crate::motion::Trajectory;
use crate::moving::{ChangeAction, ChangeConfig, changes_of};
use crate::scenario::Scenario;
use crate::scene::{Obstacle, RayHit, Scene, SceneMover, push_edges};
use pose::Pose2;

/// How one mover moves.
#[derive(Debug, Clone)]
pub enum Timeline {
    /// Robot `robot`'s body, on its true trajectory.
    Body {
        /// Index in the scenario's robot list.
        robot: usize,
    },
    /// An actor on its route.
    Actor {
        /// The route's motion (closed when it loops).
        trajectory: Trajectory,
        /// Round again at the end.
        loops: bool,
        /// Present from, seconds.
        start_s: f64,
        /// Gone from, seconds.
        leave_s: Option<f64>,
    },
    /// A changed object: its pose (`None`: absent) before the first change, then from each
    /// change's time on.
    Object {
        /// Before the first change.
        initial: Option<Pose2>,
        /// (time, pose from then on), in time order.
        changes: Vec<(f64, Option<Pose2>)>,
    },
}

impl Timeline {
    /// Its pose at `t_s` (`None`: absent), `robot_pose` giving a robot's true pose then.
    pub fn pose_at(&self, t_s: f64, robot_pose: impl Fn(usize) -> Pose2) -> Option<Pose2> {
        match self {
            Self::Body { robot } => Some(robot_pose(*robot)),
            Self::Actor {
                trajectory,
                loops,
                start_s,
                leave_s,
            } => {
                if t_s < *start_s || leave_s.is_some_and(|l| t_s >= l) {
                    return None;
                }
                let d = trajectory.duration_s();
                let t = t_s - start_s;
                Some(trajectory.pose_at(if *loops && d > 0.0 { t.rem_euclid(d) } else { t }))
            }
            Self::Object { initial, changes } => changes
                .iter()
                .rev()
                .find(|(at, _)| *at <= t_s)
                .map_or(*initial, |(_, pose)| *pose),
        }
    }
}

/// A mover: its name and timeline (its obstacle is in the scene).
#[derive(Debug, Clone)]
pub struct Mover {
    /// `robots[i].body`'s robot id, an actor's or an object's name.
    pub name: String,
    /// How it moves.
    pub timeline: Timeline,
}

/// What an obstacle looks like.
pub(crate) struct Looks<'a> {
    pub height_m: f64,
    pub material: &'a MaterialConfig,
    pub top_colour: Option<Rgb>,
    pub laser: LaserBehaviour,
}

impl Scene {
    /// Adds a mover's obstacle: `outline` in its own frame, placed at `pose` (`None`: absent).
    pub(crate) fn add_mover(&mut self, name: &str, outline: &[[f64; 2]], looks: &Looks, pose: Option<Pose2>) {
        let mut local: Vec<Vec2> = outline.iter().copied().map(Vec2::from).collect();
        if signed_area(&local) < 0.0 {
            local.reverse();
        }
        let index = self.obstacles.len() as u32;
        let obstacle = Obstacle {
            name: name.to_owned(),
            height_m: looks.height_m,
            closed: true,
            points: local.clone(),
            material: looks.material.clone(),
            top_colour: looks.top_colour.unwrap_or(looks.material.colour),
            laser: looks.laser,
        };
        let first = self.segments.len();
        push_edges(&obstacle, index, &mut self.segments);
        self.obstacles.push(obstacle);
        self.movers.push(SceneMover {
            obstacle: index,
            local,
            segments: first..self.segments.len(),
            active: false,
        });
        self.place_mover(self.movers.len() - 1, pose);
    }

    /// Places mover `index` at `pose` (`None`: takes it out of the world).
    pub(crate) fn place_mover(&mut self, index: usize, pose: Option<Pose2>) {
        let m = &mut self.movers[index];
        m.active = pose.is_some();
        let Some(pose) = pose else {
            return;
        };
        let obstacle = &mut self.obstacles[m.obstacle as usize];
        obstacle.points.clear();
        obstacle
            .points
            .extend(m.local.iter().map(|p| Vec2::in_world(&pose, *p)));
        let mut edges = Vec::with_capacity(m.segments.len());
        push_edges(obstacle, m.obstacle, &mut edges);
        self.segments[m.segments.clone()].copy_from_slice(&edges);
    }

    /// Mover `index`'s outline placed at `pose`, world metres.
    pub(crate) fn mover_outline(&self, index: usize, pose: &Pose2) -> Vec<Vec2> {
        self.movers[index]
            .local
            .iter()
            .map(|p| Vec2::in_world(pose, *p))
            .collect()
    }

    /// Appends the crossings of the ray with every placed mover's edges.
    pub(crate) fn mover_hits(&self, origin: Vec2, dir: Vec2, max_s_m: f64, hits: &mut Vec<RayHit>) {
        for m in self.movers.iter().filter(|m| m.active) {
            for index in m.segments.clone() {
                let seg = &self.segments[index];
                if let Some((s, u)) = crate::geometry::ray_segment(origin, dir, seg.a, seg.b)
                    && s <= max_s_m
                {
                    let length = (seg.b.x - seg.a.x).hypot(seg.b.y - seg.a.y);
                    hits.push(RayHit {
                        s_m: s,
                        segment: index as u32,
                        obstacle: seg.obstacle,
                        entering: seg.normal.dot(dir) < 0.0,
                        along_m: seg.along_start_m + u * length,
                    });
                }
            }
        }
    }

    /// The obstacles that never move (walls, objects no change names).
    pub fn static_obstacles(&self) -> &[Obstacle] {
        &self.obstacles[..self.static_obstacles]
    }

    /// The movers' obstacles placed now, with their mover index.
    pub fn placed_movers(&self) -> impl Iterator<Item = (usize, &Obstacle)> {
        self.movers
            .iter()
            .enumerate()
            .filter(|(_, m)| m.active)
            .map(|(i, m)| (i, &self.obstacles[m.obstacle as usize]))
    }
}

/// An outline of the truth: closed (a polygon) or a wall's polyline, world metres.
pub type TruthOutline = (bool, Vec<Vec2>);

/// A changed object's places (`SimWorld::changed_objects_at`).
#[derive(Debug, Clone)]
pub struct ChangedObject {
    /// Its name.
    pub name: String,
    /// Its last change, seconds.
    pub last_change_s: f64,
    /// Its outline before its first change (`None`: absent).
    pub before: Option<Vec<Vec2>>,
    /// Its outline at the time asked (`None`: absent).
    pub at: Option<Vec<Vec2>>,
}

impl crate::SimWorld {
    /// What stands for good: the static obstacles (walls, objects no change names).
    pub fn static_outlines(&self) -> Vec<TruthOutline> {
        self.scene
            .static_obstacles()
            .iter()
            .map(|o| (o.closed, o.points.clone()))
            .collect()
    }

    /// What stands at `t_s` as the map should keep it: the static obstacles and the changed
    /// objects where they stand then (no actors, no robot bodies: they pass).
    pub fn outlines_standing_at(&self, t_s: f64) -> Vec<TruthOutline> {
        let mut outlines = self.static_outlines();
        for (i, mover) in self.movers.iter().enumerate() {
            if let Timeline::Object { .. } = mover.timeline
                && let Some(pose) = mover.timeline.pose_at(t_s, |_| Pose2::default())
            {
                outlines.push((true, self.scene.mover_outline(i, &pose)));
            }
        }
        outlines
    }

    /// Every changed object: its name, its last change's time, its outline before its first
    /// change (`None`: absent then) and at `t_s` (`None`: absent then).
    pub fn changed_objects_at(&self, t_s: f64) -> Vec<ChangedObject> {
        self.movers
            .iter()
            .enumerate()
            .filter_map(|(i, m)| {
                let Timeline::Object { initial, changes } = &m.timeline else {
                    return None;
                };
                let outline = |pose: Option<Pose2>| pose.map(|p| self.scene.mover_outline(i, &p));
                Some(ChangedObject {
                    name: m.name.clone(),
                    last_change_s: changes.last().map_or(0.0, |(at, _)| *at),
                    before: outline(*initial),
                    at: outline(m.timeline.pose_at(t_s, |_| Pose2::default())),
                })
            })
            .collect()
    }

    /// Every actor's and robot body's outline at `t_s` (`robot_pose`: a robot's true pose).
    pub fn passing_outlines_at(&self, t_s: f64, robot_pose: impl Fn(usize) -> Pose2) -> Vec<TruthOutline> {
        self.movers
            .iter()
            .enumerate()
            .filter(|(_, m)| !matches!(m.timeline, Timeline::Object { .. }))
            .filter_map(|(i, m)| {
                let pose = m.timeline.pose_at(t_s, &robot_pose)?;
                Some((true, self.scene.mover_outline(i, &pose)))
            })
            .collect()
    }
}

/// Every mover of a validated scenario, in order: robot bodies (robot order), actors, then
/// changed objects (file order); each added to `scene` at its place at time 0.
pub(crate) fn build(s: &Scenario, scene: &mut Scene, robot_start: impl Fn(usize) -> Pose2) -> Vec<Mover> {
    let mut movers = Vec::new();
    let mut add = |scene: &mut Scene, name: String, outline: Vec<[f64; 2]>, looks: Looks, timeline: Timeline| {
        let pose = timeline.pose_at(0.0, &robot_start);
        scene.add_mover(&name, &outline, &looks, pose);
        movers.push(Mover { name, timeline });
    };
    for (i, robot) in s.robots.iter().enumerate() {
        let Some(body) = &robot.body else { continue };
        let looks = Looks {
            height_m: body.height_m,
            material: &body.material,
            top_colour: body.top_colour,
            laser: body.laser,
        };
        add(
            scene,
            robot.id.clone(),
            body.footprint.outline(),
            looks,
            Timeline::Body { robot: i },
        );
    }
    for actor in &s.world.actors {
        let r = &actor.route;
        let mut waypoints: Vec<Vec2> = r.waypoints.iter().copied().map(Vec2::from).collect();
        if r.loops && waypoints.first().map(|p| (p.x, p.y)) != waypoints.last().map(|p| (p.x, p.y)) {
            waypoints.push(waypoints[0]);
        }
        let first_leg = Vec2::new(waypoints[1].x - waypoints[0].x, waypoints[1].y - waypoints[0].y);
        let trajectory = Trajectory::new(
            first_leg.y.atan2(first_leg.x),
            &waypoints,
            r.speed_m_s,
            r.turn_rate_deg_s.to_radians(),
        );
        let looks = Looks {
            height_m: actor.height_m,
            material: &actor.material,
            top_colour: actor.top_colour,
            laser: actor.laser,
        };
        let timeline = Timeline::Actor {
            trajectory,
            loops: r.loops,
            start_s: r.start_s,
            leave_s: r.leave_s,
        };
        add(scene, actor.name.clone(), actor.footprint.outline(), looks, timeline);
    }
    for object in &s.world.objects {
        let mut changes: Vec<&ChangeConfig> = changes_of(&s.world.changes, object.name.as_deref()).collect();
        if changes.is_empty() {
            continue;
        }
        changes.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let centre = centroid(&object.polygon);
        let outline: Vec<[f64; 2]> = object
            .polygon
            .iter()
            .map(|p| [p[0] - centre.x, p[1] - centre.y])
            .collect();
        let start = Pose2::new(centre.x, centre.y, 0.0);
        let initial = (changes[0].action != ChangeAction::Appear).then_some(start);
        let (mut at, mut present) = (start, initial.is_some());
        let mut timeline = Vec::new();
        for c in changes {
            match c.action {
                ChangeAction::Appear => present = true,
                ChangeAction::Disappear => present = false,
                ChangeAction::Move => {
                    let [dx, dy] = c.offset_m.unwrap_or([0.0, 0.0]);
                    at = Pose2::new(at.x_m + dx, at.y_m + dy, at.yaw_rad + c.rotate_deg.to_radians());
                }
            }
            timeline.push((c.at_s, present.then_some(at)));
        }
        let looks = Looks {
            height_m: object.height_m,
            material: &object.material,
            top_colour: object.top_colour,
            laser: object.laser,
        };
        let name = object.name.clone().unwrap_or_default();
        add(
            scene,
            name,
            outline,
            looks,
            Timeline::Object {
                initial,
                changes: timeline,
            },
        );
    }
    movers
}

/// The area centroid of a simple polygon.
pub fn centroid(polygon: &[[f64; 2]]) -> Vec2 {
    let n = polygon.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (polygon[i], polygon[(i + 1) % n]);
        let cross = p[0] * q[1] - q[0] * p[1];
        a += cross;
        cx += (p[0] + q[0]) * cross;
        cy += (p[1] + q[1]) * cross;
    }
    if a.abs() < 1e-12 {
        let k = n.max(1) as f64;
        return Vec2::new(
            polygon.iter().map(|p| p[0]).sum::<f64>() / k,
            polygon.iter().map(|p| p[1]).sum::<f64>() / k,
        );
    }
    Vec2::new(cx / (3.0 * a), cy / (3.0 * a))
}
