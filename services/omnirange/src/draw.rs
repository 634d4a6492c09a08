//! Small raster drawing helpers for the top-down pictures (no extra crates).

use image::{Rgb, RgbImage};
use pose::Pose2;
use world::geometry::Vec2;
use world::scenario::LaserBehaviour;
use world::{LaserScan, SimWorld};

/// A top-down view of a world rectangle at a fixed scale; world +y is up in the picture.
#[derive(Debug)]
pub struct TopDown {
    /// The picture.
    pub image: RgbImage,
    /// World point at the picture's lower-left corner.
    pub origin: Vec2,
    /// Pixels per metre.
    pub px_per_m: f64,
}

impl TopDown {
    /// A picture of the world's bounds, with the floor drawn from the baked floor raster.
    pub fn of_world(world: &SimWorld, px_per_m: f64) -> Self {
        let (lo, hi) = world.scene.bounds;
        let width = ((hi.x - lo.x) * px_per_m).ceil().max(1.0) as u32;
        let height = ((hi.y - lo.y) * px_per_m).ceil().max(1.0) as u32;
        let mut image = RgbImage::new(width, height);
        for (col, row, pixel) in image.enumerate_pixels_mut() {
            let x = lo.x + (f64::from(col) + 0.5) / px_per_m;
            let y = lo.y + (f64::from(height - row) - 0.5) / px_per_m;
            let c = world.floor.colour_at(x, y);
            // Wash the floor out so that drawings on top stand out.
            *pixel = Rgb(c.map(|v| (f64::from(v) * 0.5 + 127.0) as u8));
        }
        let mut view = Self {
            image,
            origin: lo,
            px_per_m,
        };
        // What never moves, and the movers where they were last placed (not those taken out).
        let placed = world.scene.placed_movers().map(|(_, o)| o);
        for o in world.scene.static_obstacles().iter().chain(placed) {
            let colour = Rgb(o.material.colour.map(|v| (f64::from(v) * 0.8) as u8));
            if o.closed {
                // Laser-transparent objects are drawn as outlines only.
                if o.laser != LaserBehaviour::Transparent {
                    view.fill_polygon(&o.points, colour);
                }
                let n = o.points.len();
                for i in 0..n {
                    view.line(o.points[i], o.points[(i + 1) % n], 1.5, colour);
                }
            } else {
                for pair in o.points.windows(2) {
                    view.line(pair[0], pair[1], 2.5, colour);
                }
            }
        }
        view
    }

    /// Picture coordinates of a world point.
    pub fn to_px(&self, p: Vec2) -> (f64, f64) {
        (
            (p.x - self.origin.x) * self.px_per_m,
            f64::from(self.image.height()) - (p.y - self.origin.y) * self.px_per_m,
        )
    }

    fn put(&mut self, x: i64, y: i64, colour: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < self.image.width() && (y as u32) < self.image.height() {
            self.image.put_pixel(x as u32, y as u32, colour);
        }
    }

    /// A filled disc of `radius_px` at a world point.
    pub fn disc(&mut self, p: Vec2, radius_px: f64, colour: Rgb<u8>) {
        let (cx, cy) = self.to_px(p);
        let r = radius_px.max(0.5);
        for dy in (-r.ceil() as i64)..=(r.ceil() as i64) {
            for dx in (-r.ceil() as i64)..=(r.ceil() as i64) {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    self.put(cx as i64 + dx, cy as i64 + dy, colour);
                }
            }
        }
    }

    /// A line between world points, `width_px` wide.
    pub fn line(&mut self, a: Vec2, b: Vec2, width_px: f64, colour: Rgb<u8>) {
        let (ax, ay) = self.to_px(a);
        let (bx, by) = self.to_px(b);
        let steps = ((bx - ax).abs().max((by - ay).abs()).ceil() as usize).max(1);
        let r = width_px / 2.0;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = (ax + (bx - ax) * t, ay + (by - ay) * t);
            if r <= 0.75 {
                self.put(x as i64, y as i64, colour);
            } else {
                for dy in (-r.ceil() as i64)..=(r.ceil() as i64) {
                    for dx in (-r.ceil() as i64)..=(r.ceil() as i64) {
                        if ((dx * dx + dy * dy) as f64) <= r * r {
                            self.put(x as i64 + dx, y as i64 + dy, colour);
                        }
                    }
                }
            }
        }
    }

    /// An even-odd filled polygon.
    pub fn fill_polygon(&mut self, points: &[Vec2], colour: Rgb<u8>) {
        let px: Vec<(f64, f64)> = points.iter().map(|&p| self.to_px(p)).collect();
        let (y0, y1) = px.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
        let n = px.len();
        let mut crossings = Vec::new();
        for row in (y0.floor().max(0.0) as i64)..=(y1.ceil().min(f64::from(self.image.height())) as i64) {
            let y = row as f64 + 0.5;
            crossings.clear();
            for i in 0..n {
                let (a, b) = (px[i], px[(i + 1) % n]);
                if (a.1 > y) != (b.1 > y) {
                    crossings.push(a.0 + (y - a.1) * (b.0 - a.0) / (b.1 - a.1));
                }
            }
            crossings.sort_by(f64::total_cmp);
            for pair in crossings.chunks(2) {
                if let [x0, x1] = pair {
                    for x in (x0.round() as i64)..(x1.round() as i64) {
                        self.put(x, row, colour);
                    }
                }
            }
        }
    }

    /// A route polyline.
    pub fn route(&mut self, waypoints: &[[f64; 2]], colour: Rgb<u8>) {
        for pair in waypoints.windows(2) {
            self.line(Vec2::from(pair[0]), Vec2::from(pair[1]), 1.0, colour);
        }
    }

    /// A robot: a disc with a heading tick.
    pub fn robot(&mut self, pose: Pose2, colour: Rgb<u8>) {
        let p = Vec2::of_pose(&pose);
        self.disc(p, 0.25 * self.px_per_m, colour);
        self.line(p, Vec2::in_world(&pose, Vec2::new(0.5, 0.0)), 2.0, Rgb([0, 0, 0]));
    }

    /// A laser scan from `pose`: thin beams and a dot at each return short of maximum range.
    pub fn laser(&mut self, pose: Pose2, scan: &LaserScan) {
        let origin = Vec2::of_pose(&pose);
        for (i, &range) in scan.ranges_m.iter().enumerate() {
            let bearing = scan.bearing_rad(i);
            let end = Vec2::in_world(&pose, Vec2::new(range * bearing.cos(), range * bearing.sin()));
            self.line(origin, end, 0.5, Rgb([255, 170, 170]));
        }
        for (i, &range) in scan.ranges_m.iter().enumerate() {
            if range < scan.max_range_m {
                let bearing = scan.bearing_rad(i);
                let end = Vec2::in_world(&pose, Vec2::new(range * bearing.cos(), range * bearing.sin()));
                self.disc(end, 1.5, Rgb([220, 0, 0]));
            }
        }
    }
}
