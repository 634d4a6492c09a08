//! The polar scanner (§3.2.1, figure 2b): scanlines from the image centre outward, each pixel
//! classified by the colour histogram, the hit found by the false-positive / false-negative
//! filters, the distance by the range model.

use crate::calibration::RangeModel;
use crate::classifier::FreeSpaceClassifier;
use crate::filters::first_hit_probed;
use crate::scan::{BeamFlag, RangeScan, reject_outliers};
use omnicam::{ImageGeometry, PixelFormat};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// The rangefinder's parameters (paper Table 1 and §3.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScannerParams {
    /// Scanlines (beams) over 360 degrees ("ScanLines", 360).
    pub scanlines: u32,
    /// Non-free pixels that must follow a hit ("Nonfreepixels", 20).
    pub nonfree_run: u32,
    /// Free pixels that break a hit sequence ("Groupedpixels", 2).
    pub grouped_free: u32,
    /// Minimum range, metres: closer hits report this and the `Min` flag.
    pub min_range_m: f64,
    /// Maximum range, metres (3.8): the scanline ends at this distance's radius.
    pub max_range_m: f64,
    /// Outlier rejection distance R, metres ("Rejectiondistance", 1.25); `None` disables it.
    pub rejection_m: Option<f64>,
}

impl Default for ScannerParams {
    fn default() -> Self {
        Self {
            scanlines: 360,
            nonfree_run: 20,
            grouped_free: 2,
            min_range_m: 0.3,
            max_range_m: 3.8,
            rejection_m: Some(1.25),
        }
    }
}

/// Why a scan could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScanError {
    /// The frame buffer does not match the geometry the scanner was built for.
    #[error(
        "frame of {actual} bytes with stride {stride}: the scanner needs {width}x{height} {format:?} ({needed} bytes)"
    )]
    FrameSize {
        /// Pixel format the scanner was built for.
        format: PixelFormat,
        /// Bytes given.
        actual: usize,
        /// Bytes needed.
        needed: usize,
        /// Stride given.
        stride: usize,
        /// Width the scanner was built for.
        width: u32,
        /// Height the scanner was built for.
        height: u32,
    },
    /// Parameters out of range.
    #[error("invalid scanner parameter: {0}")]
    Params(String),
    /// The maximum range's radius does not fit in the frame on some bearing.
    #[error(
        "the scanned radius {radius_px:.1} px (max range) leaves the {width}x{height} frame at bearing {bearing_deg:.1} deg"
    )]
    RadiusOutsideFrame {
        /// The scanned radius.
        radius_px: f64,
        /// First bearing where it leaves the frame.
        bearing_deg: f64,
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
}

/// Precomputed scanlines for one camera geometry, frame stride and pixel format.
#[derive(Debug, Clone)]
pub struct PolarScanner {
    params: ScannerParams,
    geometry: ImageGeometry,
    stride_bytes: usize,
    format: PixelFormat,
    start_radius_px: f64,
    end_radius_px: f64,
    /// Byte offset of every scanline sample, scanline after scanline.
    offsets: Vec<u32>,
    /// Start of each scanline in `offsets` (len = scanlines + 1).
    line_start: Vec<u32>,
    bearings_rad: Vec<f64>,
}

impl PolarScanner {
    /// The calibration scanner: scanlines from just outside the self-mask to the mirror rim
    /// (the range model is not known yet), no outlier rejection.
    pub fn to_rim(geometry: ImageGeometry, stride_bytes: usize, params: ScannerParams) -> Result<Self, ScanError> {
        Self::with_radii(
            geometry,
            stride_bytes,
            ScannerParams {
                rejection_m: None,
                ..params
            },
            geometry.self_mask_radius_px + 2.0,
            geometry.rim_radius_px,
        )
    }

    /// The image geometry it scans.
    pub fn geometry(&self) -> ImageGeometry {
        self.geometry
    }

    /// Scanlines from just outside the self-mask to the radius of `params.max_range_m` under
    /// `model` (or the rim, whichever is nearer).
    pub fn new(
        geometry: ImageGeometry,
        stride_bytes: usize,
        model: &RangeModel,
        params: ScannerParams,
    ) -> Result<Self, ScanError> {
        let end = model.radius_px(params.max_range_m);
        // Scan on past the max-range radius far enough for the filters to confirm a boundary
        // right at the maximum range (hits beyond it still report `Max`).
        let evidence = f64::from(params.nonfree_run + params.grouped_free);
        let scanner = Self::with_radii(
            geometry,
            stride_bytes,
            params,
            geometry.self_mask_radius_px + 2.0,
            end + evidence,
        )?;
        let full = (end.min(geometry.rim_radius_px) - scanner.start_radius_px).floor() as u32 + 1;
        for line in 0..scanner.bearings_rad.len() {
            if scanner.line_start[line + 1] - scanner.line_start[line] < full {
                return Err(ScanError::RadiusOutsideFrame {
                    radius_px: end,
                    bearing_deg: scanner.bearings_rad[line].to_degrees(),
                    width: geometry.width_px,
                    height: geometry.height_px,
                });
            }
        }
        Ok(scanner)
    }

    /// Scanlines over explicit radii (calibration scans to the rim before alpha is known);
    /// scanlines end where the image clips the mirror circle. Frames are RGB8.
    pub fn with_radii(
        geometry: ImageGeometry,
        stride_bytes: usize,
        params: ScannerParams,
        start_radius_px: f64,
        end_radius_px: f64,
    ) -> Result<Self, ScanError> {
        Self::laid_out(
            geometry,
            stride_bytes,
            PixelFormat::Rgb8,
            params,
            start_radius_px,
            end_radius_px,
        )
    }

    /// The same scanlines over frames with rows `stride_bytes` apart in `format`: the pixels
    /// are read in place through the layout (no conversion, no copy).
    pub fn relaid(&self, stride_bytes: usize, format: PixelFormat) -> Result<Self, ScanError> {
        Self::laid_out(
            self.geometry,
            stride_bytes,
            format,
            self.params,
            self.start_radius_px,
            self.end_radius_px,
        )
    }

    /// The pixel format it reads.
    pub fn format(&self) -> PixelFormat {
        self.format
    }

    /// The row stride it reads, bytes.
    pub fn stride_bytes(&self) -> usize {
        self.stride_bytes
    }

    fn laid_out(
        geometry: ImageGeometry,
        stride_bytes: usize,
        format: PixelFormat,
        params: ScannerParams,
        start_radius_px: f64,
        end_radius_px: f64,
    ) -> Result<Self, ScanError> {
        if params.scanlines == 0 || params.scanlines > 100_000 {
            return Err(ScanError::Params(format!(
                "scanlines = {} (need 1..=100000)",
                params.scanlines
            )));
        }
        if !(params.min_range_m >= 0.0 && params.max_range_m > params.min_range_m) {
            return Err(ScanError::Params(format!(
                "min_range_m = {}, max_range_m = {}",
                params.min_range_m, params.max_range_m
            )));
        }
        if stride_bytes < format.row_bytes(geometry.width_px) {
            return Err(ScanError::Params(format!(
                "stride {stride_bytes} is shorter than a {format:?} row of {} pixels",
                geometry.width_px
            )));
        }
        if format == PixelFormat::Yuyv && geometry.width_px % 2 == 1 {
            return Err(ScanError::Params(format!(
                "YUYV needs an even width, not {}",
                geometry.width_px
            )));
        }
        let end = end_radius_px.min(geometry.rim_radius_px);
        if end.is_nan() || end <= start_radius_px {
            return Err(ScanError::Params(format!(
                "scanline radii {start_radius_px:.1}..{end:.1} px are empty"
            )));
        }
        let (w, h) = (f64::from(geometry.width_px), f64::from(geometry.height_px));
        let mut offsets = Vec::new();
        let mut line_start = Vec::with_capacity(params.scanlines as usize + 1);
        let mut bearings_rad = Vec::with_capacity(params.scanlines as usize);
        for i in 0..params.scanlines {
            let bearing = f64::from(i) * TAU / f64::from(params.scanlines);
            let bearing = if bearing > std::f64::consts::PI {
                bearing - TAU
            } else {
                bearing
            };
            bearings_rad.push(bearing);
            line_start.push(offsets.len() as u32);
            let mut r = start_radius_px;
            while r <= end {
                let [u, v] = geometry.polar_to_image(r, bearing);
                if u < 0.0 || v < 0.0 || u >= w || v >= h {
                    break; // the mirror circle is clipped by the image here
                }
                offsets.push(format.offset(u as usize, v as usize, stride_bytes));
                r += 1.0;
            }
        }
        line_start.push(offsets.len() as u32);
        Ok(Self {
            params,
            geometry,
            stride_bytes,
            format,
            start_radius_px,
            end_radius_px,
            offsets,
            line_start,
            bearings_rad,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ScannerParams {
        &self.params
    }

    /// Robot-frame bearing of each scanline, radians.
    pub fn bearings_rad(&self) -> &[f64] {
        &self.bearings_rad
    }

    /// Hit radius (pixels) per scanline, or `None`: the filters only, no range model.
    pub fn hit_radii(
        &self,
        frame: &[u8],
        classifier: &FreeSpaceClassifier,
        out: &mut Vec<Option<f64>>,
    ) -> Result<(), ScanError> {
        self.check_frame(frame)?;
        out.clear();
        // One monomorphised loop per layout, so the format is not matched per pixel: one
        // closure type per format (a closure capturing the format would be one type for all).
        macro_rules! rgb_free {
            ($format:expr) => {
                |f: &[u8], o| {
                    let (r, g, b) = $format.rgb(f, o);
                    classifier.is_free(r, g, b)
                }
            };
        }
        match self.format {
            PixelFormat::Rgb8 => self.hits_in(frame, out, rgb_free!(PixelFormat::Rgb8)),
            PixelFormat::Bgr8 => self.hits_in(frame, out, rgb_free!(PixelFormat::Bgr8)),
            PixelFormat::Rgba8 => self.hits_in(frame, out, rgb_free!(PixelFormat::Rgba8)),
            PixelFormat::Bgra8 => self.hits_in(frame, out, rgb_free!(PixelFormat::Bgra8)),
            PixelFormat::Yuyv => {
                // Looked up by (Y, U, V): the same decision as on the converted RGB.
                let table = classifier.yuv_table();
                self.hits_in(frame, out, |f, o| {
                    let (y, u, v) = omnicam::pixel::yuyv_sample(f, o);
                    table.is_free(y, u, v)
                })
            }
        }
        Ok(())
    }

    fn hits_in(&self, frame: &[u8], out: &mut Vec<Option<f64>>, free_at: impl Fn(&[u8], u32) -> bool) {
        let (n, k) = (self.params.nonfree_run as usize, self.params.grouped_free as usize);
        for line in 0..self.bearings_rad.len() {
            let offsets = &self.offsets[self.line_start[line] as usize..self.line_start[line + 1] as usize];
            let is_free = |i: usize| free_at(frame, offsets[i]);
            // The sample at index i lies at radius start + i; a boundary between samples i-1 and
            // i is on average half a step before sample i. Probing: most samples of a line are
            // never looked at (`first_hit_probed`, the same hit as `first_hit`).
            let hit = first_hit_probed(offsets.len(), n, k, is_free);
            out.push(hit.map(|i| self.start_radius_px + i as f64 - 0.5));
        }
    }

    /// A full scan: hits, distances by `model`, min/max flags, then outlier rejection.
    pub fn scan(
        &self,
        frame: &[u8],
        classifier: &FreeSpaceClassifier,
        model: &RangeModel,
        radii: &mut Vec<Option<f64>>,
        out: &mut RangeScan,
    ) -> Result<(), ScanError> {
        self.hit_radii(frame, classifier, radii)?;
        let p = &self.params;
        out.bearing_rad.clear();
        out.bearing_rad.extend_from_slice(&self.bearings_rad);
        out.range_m.clear();
        out.flag.clear();
        out.hit_radius_px.clear();
        for radius in radii.iter() {
            let (range, flag) = match radius {
                None => (p.max_range_m, BeamFlag::Max),
                Some(r) if *r <= self.start_radius_px => (p.min_range_m, BeamFlag::Min),
                Some(r) => {
                    let d = model.distance_m(*r);
                    if d < p.min_range_m {
                        (p.min_range_m, BeamFlag::Min)
                    } else if d > p.max_range_m {
                        (p.max_range_m, BeamFlag::Max)
                    } else {
                        (d, BeamFlag::Hit)
                    }
                }
            };
            out.range_m.push(range);
            out.flag.push(flag);
            out.hit_radius_px.push(radius.unwrap_or(f64::NAN));
        }
        if let Some(r) = p.rejection_m {
            reject_outliers(out, r);
        }
        Ok(())
    }

    fn check_frame(&self, frame: &[u8]) -> Result<(), ScanError> {
        let g = &self.geometry;
        let needed = self.format.frame_bytes(g.width_px, g.height_px, self.stride_bytes);
        if frame.len() < needed {
            return Err(ScanError::FrameSize {
                format: self.format,
                actual: frame.len(),
                needed,
                stride: self.stride_bytes,
                width: g.width_px,
                height: g.height_px,
            });
        }
        Ok(())
    }
}
