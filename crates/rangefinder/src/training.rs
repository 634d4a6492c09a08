//! Training pixels (§3.1.1, figure 1): the omnicam pixels whose floor point lies inside the
//! laser's free space.

use omnicam::{Omnicam, RGB_BYTES_PER_PIXEL};

/// A laser scan as the rangefinder needs it (borrowed).
#[derive(Debug, Clone, Copy)]
pub struct LaserScanView<'a> {
    /// Bearing of beam 0, radians from forward (CCW positive).
    pub angle_min_rad: f64,
    /// Bearing step, radians.
    pub angle_increment_rad: f64,
    /// Range per beam, metres (`max_range_m` where nothing was hit).
    pub ranges_m: &'a [f64],
    /// The laser's maximum range.
    pub max_range_m: f64,
}

impl LaserScanView<'_> {
    /// Bearing of beam `i`, radians from forward (CCW positive).
    pub fn bearing_rad(&self, i: usize) -> f64 {
        self.angle_min_rad + i as f64 * self.angle_increment_rad
    }

    /// The range of the beam nearest `bearing_rad`; `None` outside the field of view.
    pub fn nearest_range(&self, bearing_rad: f64) -> Option<f64> {
        let index = ((bearing_rad - self.angle_min_rad) / self.angle_increment_rad).round();
        (index >= 0.0 && (index as usize) < self.ranges_m.len()).then(|| self.ranges_m[index as usize])
    }

    /// Whether the floor point at (`distance_m`, `bearing_rad`) is free according to the laser
    /// (closer than the nearest beam's range less `margin_m`); `None` outside its field of view.
    pub fn is_free(&self, distance_m: f64, bearing_rad: f64, margin_m: f64) -> Option<bool> {
        let range = self.nearest_range(bearing_rad)?;
        Some(range.is_finite() && distance_m < range - margin_m)
    }

    /// Whether the floor point at (`distance_m`, `bearing_rad`) lies behind the laser's return
    /// on the nearest beam (farther than its range plus `margin_m`, on a beam that hit
    /// something): its pixel shows the obstacle the beam hit (or what is beyond it), not the
    /// floor. `None` outside the field of view.
    pub fn is_behind_return(&self, distance_m: f64, bearing_rad: f64, margin_m: f64) -> Option<bool> {
        let range = self.nearest_range(bearing_rad)?;
        Some(range.is_finite() && range < self.max_range_m && distance_m > range + margin_m)
    }
}

/// Why training pixels could not be collected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainingError {
    /// The frame buffer is too small for the camera.
    #[error("frame of {actual} bytes is smaller than the camera's {needed}")]
    FrameSize {
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// The laser scan has no beams or a non-positive step.
    #[error("laser scan has {beams} beams and step {step_rad} rad")]
    Laser {
        /// Beams.
        beams: usize,
        /// Step.
        step_rad: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct FloorPixel {
    offset: u32,
    distance_m: f32,
    bearing_rad: f32,
}

/// The camera's floor pixels within a training range, precomputed once per camera.
#[derive(Debug, Clone)]
pub struct TrainingPixels {
    pixels: Vec<FloorPixel>,
    needed_bytes: usize,
}

impl TrainingPixels {
    /// Every scene pixel whose ray meets the floor within `max_distance_m` (the camera's
    /// useful range: far floor pixels are few and blurred).
    pub fn new(camera: &Omnicam, stride_bytes: usize, max_distance_m: f64) -> Self {
        let g = camera.geometry;
        let mut pixels = Vec::new();
        for v in 0..g.height_px {
            for u in 0..g.width_px {
                let Some((beta, azimuth)) = camera.ray_of_pixel(f64::from(u) + 0.5, f64::from(v) + 0.5) else {
                    continue;
                };
                if beta >= std::f64::consts::FRAC_PI_2 {
                    continue;
                }
                let d = camera.viewpoint_height_m * beta.tan();
                if d <= max_distance_m {
                    pixels.push(FloorPixel {
                        offset: (v as usize * stride_bytes + u as usize * RGB_BYTES_PER_PIXEL) as u32,
                        distance_m: d as f32,
                        bearing_rad: azimuth as f32,
                    });
                }
            }
        }
        let needed_bytes = g.frame_bytes(stride_bytes);
        Self { pixels, needed_bytes }
    }

    /// Appends to `out` the colours of the frame's pixels inside the laser free space (the
    /// camera and the laser share the robot's centre). Returns how many were added.
    pub fn collect(
        &self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        margin_m: f64,
        out: &mut Vec<[u8; 3]>,
    ) -> Result<usize, TrainingError> {
        self.collect_where(frame, laser, out, |d, b| laser.is_free(d, b, margin_m))
    }

    /// Appends to `out` the colours of the frame's pixels behind the laser's returns (see
    /// [`LaserScanView::is_behind_return`]): the obstacle samples of the two-class rule.
    /// Returns how many were added.
    pub fn collect_obstacles(
        &self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        margin_m: f64,
        out: &mut Vec<[u8; 3]>,
    ) -> Result<usize, TrainingError> {
        self.collect_where(frame, laser, out, |d, b| laser.is_behind_return(d, b, margin_m))
    }

    /// The colours of the candidate pixels whose floor point (distance, bearing) `keep` accepts.
    fn collect_where(
        &self,
        frame: &[u8],
        laser: &LaserScanView<'_>,
        out: &mut Vec<[u8; 3]>,
        keep: impl Fn(f64, f64) -> Option<bool>,
    ) -> Result<usize, TrainingError> {
        if frame.len() < self.needed_bytes {
            return Err(TrainingError::FrameSize {
                actual: frame.len(),
                needed: self.needed_bytes,
            });
        }
        if laser.ranges_m.is_empty() || laser.angle_increment_rad.is_nan() || laser.angle_increment_rad <= 0.0 {
            return Err(TrainingError::Laser {
                beams: laser.ranges_m.len(),
                step_rad: laser.angle_increment_rad,
            });
        }
        let before = out.len();
        for p in &self.pixels {
            if keep(f64::from(p.distance_m), f64::from(p.bearing_rad)) == Some(true) {
                let o = p.offset as usize;
                out.push([frame[o], frame[o + 1], frame[o + 2]]);
            }
        }
        Ok(out.len() - before)
    }

    /// Offsets of the candidate pixels (for tests and pictures).
    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// True if the camera sees no floor within the range.
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }
}
