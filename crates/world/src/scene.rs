//! The compiled 2.5-D scene: obstacles as extruded segments in a uniform grid, and the ray cast
//! that the renderer, the laser and the ground-truth ranges share.

use crate::geometry::{Vec2, ray_segment, signed_area};
use crate::scenario::{LaserBehaviour, MaterialConfig, Rgb, Scenario, WorldConfig};
use std::ops::{Add as _, Sub as _};

/// An extruded obstacle (a wall polyline or a closed object).
#[derive(Debug, Clone)]
pub struct Obstacle {
    /// Name for pictures (`walls[3]` when the file gives none).
    pub name: String,
    /// Height above the floor, metres.
    pub height_m: f64,
    /// Closed polygon (an object) or open polyline (a wall).
    pub closed: bool,
    /// Vertices (counter-clockwise for closed obstacles).
    pub points: Vec<Vec2>,
    /// Face material.
    pub material: MaterialConfig,
    /// Top face colour.
    pub top_colour: Rgb,
    /// Laser behaviour.
    pub laser: LaserBehaviour,
}

/// One edge of an obstacle.
#[derive(Debug, Clone, Copy)]
pub struct Segment {
    /// Start point.
    pub a: Vec2,
    /// End point.
    pub b: Vec2,
    /// Index into [`Scene::obstacles`].
    pub obstacle: u32,
    /// Unit normal; outward for closed obstacles.
    pub normal: Vec2,
    /// Distance of `a` along the obstacle's outline, metres (texture coordinate).
    pub along_start_m: f64,
}

/// A mover's obstacle in the scene.
#[derive(Debug, Clone)]
pub(crate) struct SceneMover {
    /// Its index in [`Scene::obstacles`].
    pub(crate) obstacle: u32,
    /// Its outline in its own frame, counter-clockwise.
    pub(crate) local: Vec<Vec2>,
    /// Its edges in [`Scene::segments`].
    pub(crate) segments: std::ops::Range<usize>,
    /// Placed (false: absent, or the viewer's own body).
    pub(crate) active: bool,
}

/// A ray crossing an obstacle edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance from the ray origin, metres.
    pub s_m: f64,
    /// Index into [`Scene::segments`].
    pub segment: u32,
    /// Index into [`Scene::obstacles`].
    pub obstacle: u32,
    /// True where the ray enters the obstacle (always true for open walls).
    pub entering: bool,
    /// Texture coordinate along the outline, metres.
    pub along_m: f64,
}

/// Reusable per-caller scratch space of [`Scene::cast`] (no allocation per ray).
#[derive(Debug, Clone, Default)]
pub struct CastScratch {
    stamps: Vec<u32>,
    epoch: u32,
}

/// Obstacles and their spatial index.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Every obstacle, walls first, then objects, in file order.
    pub obstacles: Vec<Obstacle>,
    /// Every edge.
    pub segments: Vec<Segment>,
    /// Lower-left and upper-right corners of everything in the scenario, with a margin.
    pub bounds: (Vec2, Vec2),
    grid: Grid,
    /// Obstacles before this index never move (in the grid); after it, one per mover.
    pub(crate) static_obstacles: usize,
    /// The moving obstacles (`crate::movers`): robot bodies, actors, changed objects.
    pub(crate) movers: Vec<SceneMover>,
}

#[derive(Debug, Clone)]
struct Grid {
    origin: Vec2,
    cell_m: f64,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    items: Vec<u32>,
}

const GRID_CELL_M: f64 = 1.0;
const BOUNDS_MARGIN_M: f64 = 2.0;

/// Bounding box of every wall, object, floor region and route of a scenario, plus a margin.
pub fn world_bounds(s: &Scenario) -> (Vec2, Vec2) {
    let w = &s.world;
    let points = w
        .walls
        .iter()
        .flat_map(|x| x.points.iter())
        .chain(w.objects.iter().flat_map(|x| x.polygon.iter()))
        .chain(w.floor.regions.iter().flat_map(|x| x.polygon.iter()))
        .chain(s.robots.iter().flat_map(|r| r.route.waypoints.iter()))
        .chain(w.actors.iter().flat_map(|a| a.route.waypoints.iter()));
    // Where moved objects end up: each offset moves the whole outline.
    let moved: Vec<[f64; 2]> = w
        .objects
        .iter()
        .flat_map(|o| {
            let mut offset = [0.0, 0.0];
            crate::moving::changes_of(&w.changes, o.name.as_deref())
                .filter_map(|c| c.offset_m)
                .flat_map(move |[dx, dy]| {
                    offset = [offset[0] + dx, offset[1] + dy];
                    o.polygon.iter().map(move |p| [p[0] + offset[0], p[1] + offset[1]])
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let points = points.chain(moved.iter());
    let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points {
        lo = Vec2::new(lo.x.min(p[0]), lo.y.min(p[1]));
        hi = Vec2::new(hi.x.max(p[0]), hi.y.max(p[1]));
    }
    if !lo.x.is_finite() {
        return (
            Vec2::new(-BOUNDS_MARGIN_M, -BOUNDS_MARGIN_M),
            Vec2::new(BOUNDS_MARGIN_M, BOUNDS_MARGIN_M),
        );
    }
    let m = Vec2::new(BOUNDS_MARGIN_M, BOUNDS_MARGIN_M);
    (lo.sub(m), hi.add(m))
}

impl Scene {
    /// Compiles the obstacles of a validated world.
    pub fn build(world: &WorldConfig, bounds: (Vec2, Vec2)) -> Self {
        let mut obstacles = Vec::new();
        for (i, wall) in world.walls.iter().enumerate() {
            let name = wall.name.clone().unwrap_or_else(|| format!("walls[{i}]"));
            let points: Vec<Vec2> = wall.points.iter().copied().map(Vec2::from).collect();
            let pieces = match wall.thickness_m {
                None => vec![(false, points)],
                Some(t) => points
                    .windows(2)
                    .map(|p| (true, thick_segment(p[0], p[1], t)))
                    .collect(),
            };
            for (closed, points) in pieces {
                obstacles.push(Obstacle {
                    name: name.clone(),
                    height_m: wall.height_m,
                    closed,
                    points,
                    material: wall.material.clone(),
                    top_colour: wall.material.colour,
                    laser: wall.laser,
                });
            }
        }
        for (i, object) in world.objects.iter().enumerate() {
            // An object that a scheduled change moves is a mover (`crate::movers`).
            if crate::moving::changes_of(&world.changes, object.name.as_deref())
                .next()
                .is_some()
            {
                continue;
            }
            let mut points: Vec<Vec2> = object.polygon.iter().copied().map(Vec2::from).collect();
            if signed_area(&points) < 0.0 {
                points.reverse();
            }
            obstacles.push(Obstacle {
                name: object.name.clone().unwrap_or_else(|| format!("objects[{i}]")),
                height_m: object.height_m,
                closed: true,
                points,
                material: object.material.clone(),
                top_colour: object.top_colour.unwrap_or(object.material.colour),
                laser: object.laser,
            });
        }
        let mut segments = Vec::new();
        for (index, obstacle) in obstacles.iter().enumerate() {
            push_edges(obstacle, index as u32, &mut segments);
        }
        let grid = Grid::build(&segments, bounds);
        Self {
            static_obstacles: obstacles.len(),
            obstacles,
            segments,
            bounds,
            grid,
            movers: Vec::new(),
        }
    }

    /// Casts the ray `origin + s * dir` (`dir` a unit vector) up to `max_s_m`, appending every
    /// edge crossing to `hits` in order of distance, until `blocks` returns true for one (that
    /// hit is the last appended). `hits` is cleared first.
    pub fn cast(
        &self,
        origin: Vec2,
        dir: Vec2,
        max_s_m: f64,
        scratch: &mut CastScratch,
        hits: &mut Vec<RayHit>,
        mut blocks: impl FnMut(&RayHit) -> bool,
    ) {
        hits.clear();
        scratch.next_epoch(self.segments.len());
        let Some((t_start, t_end)) = self.grid.clip(origin, dir) else {
            return;
        };
        let t_end = t_end.min(max_s_m);
        if t_start > t_end {
            return;
        }
        // The movers' crossings first (few, not in the grid): the walk below sorts them in with
        // each cell's and takes those within the cell, as it does with its own.
        self.mover_hits(origin, dir, max_s_m, hits);
        let mut walk = GridWalk::new(&self.grid, origin, dir, t_start);
        let mut done = 0;
        loop {
            self.collect_hits(walk.cell(), origin, dir, max_s_m, scratch, hits);
            let cell_exit = walk.t_max_x.min(walk.t_max_y);
            hits[done..].sort_unstable_by(|a, b| a.s_m.total_cmp(&b.s_m));
            while done < hits.len() && hits[done].s_m <= cell_exit {
                if blocks(&hits[done]) {
                    hits.truncate(done + 1);
                    return;
                }
                done += 1;
            }
            if cell_exit > t_end || !walk.step() {
                break;
            }
        }
        while done < hits.len() {
            if blocks(&hits[done]) {
                hits.truncate(done + 1);
                return;
            }
            done += 1;
        }
    }

    /// Adds the crossings of the ray with the segments of grid cell `cell` not seen yet in this
    /// cast.
    fn collect_hits(
        &self,
        cell: usize,
        origin: Vec2,
        dir: Vec2,
        max_s_m: f64,
        scratch: &mut CastScratch,
        hits: &mut Vec<RayHit>,
    ) {
        let g = &self.grid;
        for &seg_index in &g.items[g.cell_start[cell] as usize..g.cell_start[cell + 1] as usize] {
            let stamp = &mut scratch.stamps[seg_index as usize];
            if *stamp == scratch.epoch {
                continue;
            }
            *stamp = scratch.epoch;
            let seg = &self.segments[seg_index as usize];
            if let Some((s, u)) = ray_segment(origin, dir, seg.a, seg.b)
                && s <= max_s_m
            {
                let obstacle = &self.obstacles[seg.obstacle as usize];
                hits.push(RayHit {
                    s_m: s,
                    segment: seg_index,
                    obstacle: seg.obstacle,
                    entering: !obstacle.closed || seg.normal.dot(dir) < 0.0,
                    along_m: seg.along_start_m + u * seg.b.sub(seg.a).norm(),
                });
            }
        }
    }
}

/// Appends the edges of `obstacle` (index `index`) to `segments`.
pub(crate) fn push_edges(obstacle: &Obstacle, index: u32, segments: &mut Vec<Segment>) {
    let n = obstacle.points.len();
    let edges = if obstacle.closed { n } else { n - 1 };
    let mut along = 0.0;
    for e in 0..edges {
        let (a, b) = (obstacle.points[e], obstacle.points[(e + 1) % n]);
        let d = b.sub(a);
        let length = d.norm();
        // For a counter-clockwise polygon the outward normal is the edge turned clockwise.
        let normal = Vec2::new(d.y / length, -d.x / length);
        segments.push(Segment {
            a,
            b,
            obstacle: index,
            normal,
            along_start_m: along,
        });
        along += length;
    }
}

impl CastScratch {
    /// A new cast over `segments` segments: every segment unseen (the stamps reset only when the
    /// epoch wraps or the scene changed).
    fn next_epoch(&mut self, segments: usize) {
        if self.stamps.len() != segments {
            self.stamps = vec![0; segments];
            self.epoch = 0;
        }
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamps.fill(0);
            self.epoch = 1;
        }
    }
}

/// A ray's walk through the grid cells it crosses (Amanatides–Woo).
struct GridWalk<'g> {
    grid: &'g Grid,
    ix: isize,
    iy: isize,
    step_x: isize,
    step_y: isize,
    t_max_x: f64,
    t_max_y: f64,
    t_delta_x: f64,
    t_delta_y: f64,
}

impl<'g> GridWalk<'g> {
    /// The walk from the cell the ray enters at `t_start`.
    fn new(g: &'g Grid, origin: Vec2, dir: Vec2, t_start: f64) -> Self {
        let start = origin.add(dir.scale(t_start + 1e-9));
        let ix = (((start.x - g.origin.x) / g.cell_m).floor() as isize).clamp(0, g.nx as isize - 1);
        let iy = (((start.y - g.origin.y) / g.cell_m).floor() as isize).clamp(0, g.ny as isize - 1);
        let (step_x, step_y) = (if dir.x > 0.0 { 1 } else { -1 }, if dir.y > 0.0 { 1 } else { -1 });
        let next_boundary = |i: isize, step: isize, o: f64, p: f64, d: f64| {
            if d == 0.0 {
                f64::INFINITY
            } else {
                let edge = o + (i + isize::from(step > 0)) as f64 * g.cell_m;
                (edge - p) / d
            }
        };
        let delta = |d: f64| if d == 0.0 { f64::INFINITY } else { g.cell_m / d.abs() };
        Self {
            grid: g,
            ix,
            iy,
            step_x,
            step_y,
            t_max_x: next_boundary(ix, step_x, g.origin.x, origin.x, dir.x),
            t_max_y: next_boundary(iy, step_y, g.origin.y, origin.y, dir.y),
            t_delta_x: delta(dir.x),
            t_delta_y: delta(dir.y),
        }
    }

    /// Index of the current cell.
    fn cell(&self) -> usize {
        self.iy as usize * self.grid.nx + self.ix as usize
    }

    /// Moves to the next cell; `false` once the ray leaves the grid.
    fn step(&mut self) -> bool {
        if self.t_max_x < self.t_max_y {
            self.ix += self.step_x;
            self.t_max_x += self.t_delta_x;
        } else {
            self.iy += self.step_y;
            self.t_max_y += self.t_delta_y;
        }
        let g = self.grid;
        self.ix >= 0 && self.iy >= 0 && self.ix < g.nx as isize && self.iy < g.ny as isize
    }
}

impl Grid {
    fn build(segments: &[Segment], bounds: (Vec2, Vec2)) -> Self {
        let cell_m = GRID_CELL_M;
        let origin = bounds.0;
        let nx = (((bounds.1.x - bounds.0.x) / cell_m).ceil() as usize).max(1);
        let ny = (((bounds.1.y - bounds.0.y) / cell_m).ceil() as usize).max(1);
        let mut per_cell: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (index, seg) in segments.iter().enumerate() {
            let cell_of =
                |v: f64, o: f64, n: usize| (((v - o) / cell_m).floor() as isize).clamp(0, n as isize - 1) as usize;
            let (x0, x1) = (
                cell_of(seg.a.x.min(seg.b.x), origin.x, nx),
                cell_of(seg.a.x.max(seg.b.x), origin.x, nx),
            );
            let (y0, y1) = (
                cell_of(seg.a.y.min(seg.b.y), origin.y, ny),
                cell_of(seg.a.y.max(seg.b.y), origin.y, ny),
            );
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    let lo = Vec2::new(origin.x + cx as f64 * cell_m, origin.y + cy as f64 * cell_m);
                    let hi = lo.add(Vec2::new(cell_m, cell_m));
                    if segment_touches_box(seg.a, seg.b, lo, hi) {
                        per_cell[cy * nx + cx].push(index as u32);
                    }
                }
            }
        }
        let mut cell_start = Vec::with_capacity(nx * ny + 1);
        let mut items = Vec::new();
        for cell in &per_cell {
            cell_start.push(items.len() as u32);
            items.extend_from_slice(cell);
        }
        cell_start.push(items.len() as u32);
        Self {
            origin,
            cell_m,
            nx,
            ny,
            cell_start,
            items,
        }
    }

    /// Parameter range of the ray inside the grid box.
    fn clip(&self, origin: Vec2, dir: Vec2) -> Option<(f64, f64)> {
        let hi = self
            .origin
            .add(Vec2::new(self.nx as f64 * self.cell_m, self.ny as f64 * self.cell_m));
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for (o, d, lo, hi) in [
            (origin.x, dir.x, self.origin.x, hi.x),
            (origin.y, dir.y, self.origin.y, hi.y),
        ] {
            if d == 0.0 {
                if o < lo || o > hi {
                    return None;
                }
            } else {
                let (a, b) = ((lo - o) / d, (hi - o) / d);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        (t0 <= t1).then_some((t0, t1))
    }
}

/// The counter-clockwise box of a thick segment, extended by half the thickness at both ends so
/// that consecutive segments of a polyline overlap at their joints.
fn thick_segment(a: Vec2, b: Vec2, thickness_m: f64) -> Vec<Vec2> {
    let d = b.sub(a);
    let along = d.scale(0.5 * thickness_m / d.norm());
    let side = Vec2::new(-along.y, along.x);
    let (a, b) = (a.sub(along), b.add(along));
    vec![a.sub(side), b.sub(side), b.add(side), a.add(side)]
}

/// Liang-Barsky: does segment a-b touch the axis-aligned box [lo, hi]?
fn segment_touches_box(a: Vec2, b: Vec2, lo: Vec2, hi: Vec2) -> bool {
    let d = b.sub(a);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-d.x, a.x - lo.x),
        (d.x, hi.x - a.x),
        (-d.y, a.y - lo.y),
        (d.y, hi.y - a.y),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return false;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    t0 <= t1
}
