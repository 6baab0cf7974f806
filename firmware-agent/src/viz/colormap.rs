//! The jet colour map (matplotlib's `jet`): piecewise-linear blue → cyan → yellow → red.

/// `t` in [0, 1] (clamped; NaN maps to 0) → RGB.
pub fn jet(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let ch = |x: f32| ((1.5 - (4.0 * t - x).abs()).clamp(0.0, 1.0) * 255.0).round() as u8;
    [ch(3.0), ch(2.0), ch(1.0)]
}

#[cfg(test)]
mod tests {
    #[test]
    fn endpoints_match_matplotlib() {
        assert_eq!(super::jet(0.0), [0, 0, 128]);
        assert_eq!(super::jet(0.5), [128, 255, 128]);
        assert_eq!(super::jet(1.0), [128, 0, 0]);
    }
}
