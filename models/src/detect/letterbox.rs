//! Letterbox: an image scaled to fit an `S x S` network input with its aspect ratio kept, centred,
//! the rest grey (114, as the YOLO models were trained), pixels as `[0, 1]` floats in CHW order.
//!
//! With scale `s = min(S / w, S / h)` and padding `(px, py) = ((S − round(w·s)) / 2, (S −
//! round(h·s)) / 2)`, an input pixel `(x, y)` maps to `(x·s + px, y·s + py)`;
//! [`Letterbox::to_image`] inverts it for boxes.

use super::DetectError;

/// Where the image went inside the network input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f32,
    pub pad: [f32; 2],
    pub size: usize,
    /// The original image's size.
    pub image: [usize; 2],
}

impl Letterbox {
    /// A box `[x0, y0, x1, y1]` in network pixels back in image pixels, clipped to the image.
    pub fn to_image(&self, b: [f32; 4]) -> [f32; 4] {
        let [w, h] = self.image.map(|v| v as f32);
        let x = |v: f32| ((v - self.pad[0]) / self.scale).clamp(0.0, w);
        let y = |v: f32| ((v - self.pad[1]) / self.scale).clamp(0.0, h);
        [x(b[0]), y(b[1]), x(b[2]), y(b[3])]
    }
}

/// `rgb` (`w x h x 3`, row-major) letterboxed into `size x size`, as CHW floats in [0, 1].
pub fn letterbox(
    rgb: &[u8],
    w: usize,
    h: usize,
    size: usize,
) -> Result<(Vec<f32>, Letterbox), DetectError> {
    if w == 0 || h == 0 || rgb.len() != w * h * 3 {
        return Err(DetectError::Input(format!(
            "{} bytes are not a {w} x {h} RGB image",
            rgb.len()
        )));
    }
    let scale = (size as f32 / w as f32).min(size as f32 / h as f32);
    let (nw, nh) = (
        ((w as f32 * scale).round() as usize).clamp(1, size),
        ((h as f32 * scale).round() as usize).clamp(1, size),
    );
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
        .ok_or_else(|| DetectError::Input("image buffer".into()))?;
    let resized = if (nw, nh) == (w, h) {
        img
    } else {
        image::imageops::resize(&img, nw as u32, nh as u32, image::imageops::Triangle)
    };
    let (px, py) = ((size - nw) / 2, (size - nh) / 2);
    let mut out = vec![114.0 / 255.0; 3 * size * size];
    for (y, row) in resized.rows().enumerate() {
        for (x, p) in row.enumerate() {
            let i = (y + py) * size + x + px;
            for c in 0..3 {
                out[c * size * size + i] = p[c] as f32 / 255.0;
            }
        }
    }
    Ok((
        out,
        Letterbox {
            scale,
            pad: [px as f32, py as f32],
            size,
            image: [w, h],
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wide_image_is_centred_with_grey_bars_and_boxes_map_back() {
        // 8 x 4, all white, into 8 x 8: scale 1, 2 rows of grey above and below.
        let (t, lb) = letterbox(&[255; 8 * 4 * 3], 8, 4, 8).unwrap();
        assert_eq!(lb.pad, [0.0, 2.0]);
        assert_eq!(lb.scale, 1.0);
        assert!((t[0] - 114.0 / 255.0).abs() < 1e-6, "top bar is grey");
        assert_eq!(t[2 * 8], 1.0, "the image starts on row 2");
        assert_eq!(lb.to_image([1.0, 3.0, 5.0, 10.0]), [1.0, 1.0, 5.0, 4.0]);
        // 16 x 8 into 8 x 8: halved.
        let (_, lb) = letterbox(&[0; 16 * 8 * 3], 16, 8, 8).unwrap();
        assert_eq!((lb.scale, lb.pad), (0.5, [0.0, 2.0]));
        assert_eq!(lb.to_image([2.0, 4.0, 4.0, 6.0]), [4.0, 4.0, 8.0, 8.0]);
        assert!(letterbox(&[0; 5], 2, 2, 8).is_err());
    }
}
