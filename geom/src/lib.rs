//! Planar geometry shared by the agent and the simulator, the leaf everything imports (parry's
//! `math` role): [`Pose2`], [`Cone`], [`wrap_angle`]. One definition, so that the agent and the
//! simulator cannot disagree on an angle.

/// A planar pose in the map frame (REP-103: x forward/east, y left/north, yaw counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

/// A cone on the floor with its apex at the robot: bearings within `half` (inclusive, with a
/// 1e-5 rad slack for cells exactly on the edge) of `centre`. Tested with dot products, not
/// `atan2`: for `half ≤ π/2` a vector `v` is inside iff `v·u ≥ 0` and `(v·u)² ≥ cos²(half)·|v|²`;
/// for a wider cone iff `v·u ≥ 0` or `(v·u)² ≤ cos²(half)·|v|²`.
#[derive(Debug, Clone, Copy)]
pub struct Cone {
    ux: f32,
    uy: f32,
    cos_half: f32,
}

impl Cone {
    #[inline]
    pub fn new(centre: f32, half: f32) -> Self {
        Self {
            ux: centre.cos(),
            uy: centre.sin(),
            cos_half: (half + 1e-5).min(std::f32::consts::PI).cos(),
        }
    }

    /// Whether the offset `(dx, dy)` from the apex is inside.
    #[inline]
    pub fn contains(&self, dx: f32, dy: f32) -> bool {
        let dot = dx * self.ux + dy * self.uy;
        let k = self.cos_half * self.cos_half * (dx * dx + dy * dy);
        // Both forms evaluated, no branch: this runs per cell inside vectorised row loops.
        let narrow = (dot >= 0.0) & (dot * dot >= k);
        let wide = (dot >= 0.0) | (dot * dot <= k);
        if self.cos_half >= 0.0 {
            narrow
        } else {
            wide
        }
    }
}

/// Wraps an angle to (-π, π].
#[inline]
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    #[test]
    fn wraps_into_the_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-6);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-5);
        assert!((wrap_angle(0.5 + 4.0 * PI) - 0.5).abs() < 1e-5);
        assert!((wrap_angle(-0.5 - 2.0 * PI) + 0.5).abs() < 1e-5);
    }

    #[test]
    fn narrow_and_wide_cones_match_atan2() {
        for (centre, half) in [(0.3f32, 0.4f32), (PI / 2.0, 1.2), (-2.0, 2.5), (1.0, PI)] {
            let c = Cone::new(centre, half);
            for k in 0..72 {
                let a = k as f32 * 5f32.to_radians() + 0.01;
                let inside = wrap_angle(a - centre).abs() <= half;
                assert_eq!(c.contains(a.cos(), a.sin()), inside, "{centre} {half} {a}");
            }
        }
    }
}
