//! Every omnirange message, defined once; the one codec (`encode` / `decode`); the zenoh key
//! expressions; and the camera frame header (see `proto/README.md` for the byte layout).
//!
//! Call sites never name bincode: they call [`encode`] and [`decode`].

pub mod codec;
pub mod frame;
pub mod fuzz;
#[cfg(test)]
mod invalid_field_tests;
pub mod keys;
pub mod messages;
pub mod plausible;
pub mod sensor;
#[cfg(test)]
mod wire_tests;

pub use codec::{DecodeError, EncodeError, MAX_MESSAGE_BYTES, Message, SCHEMA_VERSION, decode, encode};
pub use frame::{
    FrameError, FrameHeader, PIXEL_FORMAT_BGR8, PIXEL_FORMAT_BGRA8, PIXEL_FORMAT_RGB8, PIXEL_FORMAT_RGBA8,
    PIXEL_FORMAT_YUYV, bytes_per_pixel,
};
pub use messages::{
    CameraCalibration, CellChange, ColourSpace, FreeSpaceRuleWire, HistogramUpdate, MAX_CELL_CHANGES_PER_MESSAGE,
    MAX_TILES_PER_MESSAGE, MapChanges, MapSnapshot, MapTile, MapUpdate, Pose2D, PoseCorrection, RangeModelWire,
    RangeScan, SensorKind,
};
pub use sensor::{FrameAck, LaserError, LaserHeader, SimProgress, id_bytes, id_of};
