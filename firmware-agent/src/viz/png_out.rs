//! PNG output: RGB8 pictures and 16-bit grey images, through the `png` crate.

use super::jet;
use crate::map::{Cell, CellClass, GridSpec, WorldMap};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum PngError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode {path}: {source}")]
    Encode {
        path: String,
        #[source]
        source: png::EncodingError,
    },
}

fn write_png(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), PngError> {
    let p = path.display().to_string();
    let file = std::fs::File::create(path).map_err(|source| PngError::Io {
        path: p.clone(),
        source,
    })?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(depth);
    let mut wr = enc.write_header().map_err(|source| PngError::Encode {
        path: p.clone(),
        source,
    })?;
    wr.write_image_data(data)
        .map_err(|source| PngError::Encode { path: p, source })
}

pub fn write_rgb_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), PngError> {
    write_png(path, w, h, png::ColorType::Rgb, png::BitDepth::Eight, rgb)
}

/// 16-bit grey, values as given (e.g. depth in millimetres).
pub fn write_gray16_png(path: &Path, w: usize, h: usize, values: &[u16]) -> Result<(), PngError> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        path,
        w,
        h,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    )
}

/// A value map drawn over the map classes: navigable cells in jet colours (value / max), obstacles
/// dark grey, unknown black; the path white, the robot green, the waypoint magenta.
pub struct GridPicture<'a> {
    pub map: &'a WorldMap,
    pub values: &'a [f32],
    pub robot: Option<Cell>,
    pub waypoint: Option<Cell>,
    pub path: &'a [Cell],
}

/// Renders a picture to RGB8 with `scale` pixels per cell; returns (width, height, pixels).
pub fn render_grid(pic: &GridPicture, scale: usize) -> (usize, usize, Vec<u8>) {
    let spec: GridSpec = pic.map.spec;
    let (w, h) = (spec.cols * scale, spec.rows * scale);
    let vmax = pic.values.iter().cloned().fold(0.0f32, f32::max);
    let mut px = vec![0u8; w * h * 3];
    let mut put = |r: usize, c: usize, rgb: [u8; 3], inset: usize| {
        for y in r * scale + inset..(r + 1) * scale - inset {
            for x in c * scale + inset..(c + 1) * scale - inset {
                px[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
            }
        }
    };
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let i = spec.index(r, c);
            let rgb = match pic.map.class(i) {
                CellClass::Unknown => [0, 0, 0],
                CellClass::Obstacle => [70, 70, 70],
                CellClass::Navigable => jet(if vmax > 0.0 {
                    pic.values[i] / vmax
                } else {
                    0.0
                }),
            };
            put(r, c, rgb, 0);
        }
    }
    let inset = scale / 3;
    for &(r, c) in pic.path {
        put(r, c, [255, 255, 255], inset);
    }
    if let Some((r, c)) = pic.waypoint {
        put(r, c, [255, 0, 255], scale / 5);
    }
    if let Some((r, c)) = pic.robot {
        put(r, c, [0, 255, 0], scale / 5);
    }
    (w, h, px)
}
