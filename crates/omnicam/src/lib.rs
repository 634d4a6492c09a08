//! Catadioptric omnidirectional camera models and image geometry.
//!
//! Conventions (used everywhere in omnirange):
//! - The camera looks down at a mirror; its effective viewpoint is `viewpoint_height_m` above a
//!   flat floor. `beta_rad` is the angle of a ray from the nadir: a floor point at horizontal
//!   distance `d` has `beta = atan(d / h)`; `beta > pi/2` is above the horizon.
//! - Robot frame: x forward, y left, z up; `azimuth_rad` is counter-clockwise from forward.
//! - Image: `u` to the right, `v` down. Forward is up in the image (smaller `v`), left is left
//!   (smaller `u`), unless the geometry is flipped left-right (as a raw mirror image is).
//!
//! This crate is pure: no I/O, no middleware. Frames are plain `&[u8]` buffers with a stride:
//! RGB8 here; the scanner also reads the layouts of [`PixelFormat`] in place.

mod birdseye;
mod camera;
mod geometry;
mod model;
pub mod pixel;
mod response;

pub use birdseye::{BirdsEyeError, BirdsEyeView, birds_eye_view};
pub use camera::{CameraError, Omnicam};
pub use geometry::{ImageGeometry, PixelPolar};
pub use model::{CameraModel, EquiangularModel, MirrorModel, UnifiedModel};
pub use pixel::PixelFormat;
pub use response::{ColourDrift, ColourResponse};

/// Bytes per pixel of the RGB8 frames used throughout omnirange.
pub const RGB_BYTES_PER_PIXEL: usize = 3;
