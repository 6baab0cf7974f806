//! PNG rendering of value maps.

use super::jet;
pub use super::png_file::{write_gray16_png, write_rgb_png, PngError};
use crate::map::{Cell, CellClass, GridSpec, Window, WorldMap};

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
    render_window(pic, pic.map.spec.full_window(), scale)
}

/// [`render_grid`] of the cells in `win` only (e.g. the explored part of a large arena).
pub fn render_window(pic: &GridPicture, win: Window, scale: usize) -> (usize, usize, Vec<u8>) {
    let spec: GridSpec = pic.map.spec;
    let (w, h) = (win.cols() * scale, win.rows() * scale);
    let vmax = pic.values.iter().cloned().fold(0.0f32, f32::max);
    let mut px = vec![0u8; w * h * 3];
    let mut put = |r: usize, c: usize, rgb: [u8; 3], inset: usize| {
        if !win.contains((r, c)) {
            return;
        }
        let (r, c) = (r - win.r0, c - win.c0);
        for y in r * scale + inset..(r + 1) * scale - inset {
            for x in c * scale + inset..(c + 1) * scale - inset {
                px[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
            }
        }
    };
    for r in win.r0..win.r1 {
        for c in win.c0..win.c1 {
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
