//! PNG output through the `png` crate: RGB8 pictures and 16-bit grey images.

use std::path::Path;

#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {message}")]
pub struct PngError {
    pub path: String,
    pub message: String,
}

fn write(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), PngError> {
    let err = |m: String| PngError {
        path: path.display().to_string(),
        message: m,
    };
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut wr = enc.write_header().map_err(|e| err(e.to_string()))?;
    wr.write_image_data(data).map_err(|e| err(e.to_string()))?;
    wr.finish().map_err(|e| err(e.to_string()))
}

pub fn write_rgb_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), PngError> {
    write(path, w, h, png::ColorType::Rgb, png::BitDepth::Eight, rgb)
}

/// 16-bit grey, values as given (e.g. depth in millimetres).
pub fn write_gray16_png(path: &Path, w: usize, h: usize, values: &[u16]) -> Result<(), PngError> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    write(
        path,
        w,
        h,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}
