//! The spread of points in the plane and its principal directions: what a line of points says
//! (a surface's normal, how elongated it is). No dependency on the rest of the crate.

/// The spread of points in the plane: add them, then ask for the line they draw.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl Moments {
    /// Adds a point.
    pub(crate) fn add(&mut self, x: f64, y: f64) {
        self.n += 1.0;
        (self.sx, self.sy) = (self.sx + x, self.sy + y);
        (self.sxx, self.sxy, self.syy) = (self.sxx + x * x, self.sxy + x * y, self.syy + y * y);
    }

    /// Of at least three points: the unit normal of the line they draw (the weakest principal
    /// direction), the variance along it and across it.
    pub(crate) fn line(&self) -> Option<((f64, f64), f64, f64)> {
        if self.n < 3.0 {
            return None;
        }
        let n = self.n;
        let (mx, my) = (self.sx / n, self.sy / n);
        Some(weak_direction(
            self.sxx / n - mx * mx,
            self.sxy / n - mx * my,
            self.syy / n - my * my,
        ))
    }
}

/// Of the symmetric 2×2 matrix [[a, b], [b, c]]: the unit eigenvector of the smaller
/// eigenvalue, the larger eigenvalue and the smaller.
pub(crate) fn weak_direction(a: f64, b: f64, c: f64) -> ((f64, f64), f64, f64) {
    let mean = (a + c) / 2.0;
    let spread = (((a - c) / 2.0).powi(2) + b * b).sqrt();
    let (strong, weak) = (mean + spread, mean - spread);
    let (vx, vy) = if b.abs() > 1e-12 {
        (weak - c, b)
    } else if a <= c {
        (1.0, 0.0)
    } else {
        (0.0, 1.0)
    };
    let norm = vx.hypot(vy).max(1e-12);
    ((vx / norm, vy / norm), strong, weak)
}
