//! How the CLI writes its files: whole or not at all (`fleet::files::write_atomic`), PNGs
//! encoded in memory first.

use anyhow::{Context, Result};
use image::RgbImage;
use std::path::Path;

/// Writes a file whole or not at all.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    fleet::files::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Writes an image as PNG.
pub fn save_png(path: &Path, image: &RgbImage) -> Result<()> {
    let mut bytes = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .with_context(|| format!("encoding {}", path.display()))?;
    write_atomic(path, &bytes)
}

/// Writes tightly packed RGB8 pixels as a PNG.
pub fn save_rgb(path: &Path, width: u32, height: u32, pixels: &[u8]) -> Result<()> {
    let image = RgbImage::from_raw(width, height, pixels.to_vec())
        .with_context(|| format!("{} bytes are not a {width}x{height} RGB image", pixels.len()))?;
    save_png(path, &image)
}
