//! Intuition value map `m_i`: 1 on the navigable cells inside the field of view of the direction the
//! multimodal model picked, i.e. bearing within ±HFOV/2 (inclusive) of the view's yaw and distance from
//! the robot at most the depth range. No choice (or `Stop`) gives 0 everywhere.

use super::{mark_bearing, IntuitionCone, Written};
use crate::geom::{Cone, Pose2};
use crate::map::{Cell, GridSpec, Window};

/// The grid cell nearest a robot that stands off the grid (`None` for a non-finite pose); cells
/// within the range of such a robot still lie around that border cell.
fn clamp_cell(spec: &GridSpec, robot: Pose2) -> Option<Cell> {
    if !(robot.x.is_finite() && robot.y.is_finite()) {
        return None;
    }
    let fc = ((robot.x - spec.origin[0]) / spec.resolution).clamp(0.0, spec.cols as f32 - 1.0);
    let fr = ((robot.y - spec.origin[1]) / spec.resolution).clamp(0.0, spec.rows as f32 - 1.0);
    Some((spec.rows - 1 - fr as usize, fc as usize))
}

pub fn compute(
    spec: &GridSpec,
    win: Window,
    robot: Pose2,
    cone: Option<IntuitionCone>,
    nav: &[bool],
    out: &mut [f32],
    written: &mut Written,
) {
    // Only cells within the range can be 1: zero what the last cone wrote, test the square
    // around the robot.
    written.zero(out, spec);
    let Some(cone) = cone else {
        return;
    };
    let r2 = cone.range * cone.range;
    let view = Cone::new(cone.yaw, cone.hfov * 0.5);
    let Some(square) = range_square(spec, win, robot, cone.range) else {
        return;
    };
    written.0 = square;
    mark_bearing(spec, square, robot, nav, out, |dx, dy, d2| {
        (d2 <= r2) & view.contains(dx, dy)
    });
}

/// The cells of `win` in the square that holds every cell within `range` metres of the robot
/// (`None` when it is empty or the pose is not finite).
fn range_square(spec: &GridSpec, win: Window, robot: Pose2, range: f32) -> Option<Window> {
    let reach = (range / spec.resolution).ceil() as usize + 1;
    let (rr, rc) = spec
        .cell_of(robot.x, robot.y)
        .or_else(|| clamp_cell(spec, robot))?;
    let square = Window {
        r0: rr.saturating_sub(reach).max(win.r0),
        c0: rc.saturating_sub(reach).max(win.c0),
        r1: (rr + reach + 1).min(win.r1),
        c1: (rc + reach + 1).min(win.c1),
    };
    (!square.is_empty()).then_some(square)
}

/// Whether the cone of `cone` around `robot` holds a navigable cell of `map` (the test the
/// intuition query makes before it accepts a direction), over the range square only.
pub fn any_navigable(map: &crate::map::WorldMap, robot: Pose2, cone: IntuitionCone) -> bool {
    let spec = map.spec;
    let view = Cone::new(cone.yaw, cone.hfov * 0.5);
    let r2 = cone.range * cone.range;
    let Some(win) = range_square(&spec, map.bounds(), robot, cone.range) else {
        return false;
    };
    for r in win.r0..win.r1 {
        for c in win.c0..win.c1 {
            let [x, y] = spec.center(r, c);
            let (dx, dy) = (x - robot.x, y - robot.y);
            let d2 = dx * dx + dy * dy;
            if d2 >= 1e-12
                && d2 <= r2
                && view.contains(dx, dy)
                && map.is_navigable(spec.index(r, c))
            {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The square around the robot holds every cell in range: same result as testing every cell,
    /// for robots on the grid, near its edge and off it, one cone after another on the same map
    /// (each clears only what the one before wrote).
    #[test]
    fn restricting_to_the_range_square_changes_nothing() {
        let spec = GridSpec {
            rows: 60,
            cols: 80,
            resolution: 0.1,
            origin: [-1.0, -2.0],
        };
        let win = Window {
            r0: 3,
            c0: 5,
            r1: 57,
            c1: 77,
        };
        let nav: Vec<bool> = (0..spec.len()).map(|i| i % 7 != 3).collect();
        // 0 inside the window (a map is 0 outside what it wrote), a marker outside it.
        let mut out = vec![0.5; spec.len()];
        crate::values::fill_window(&mut out, &spec, win, 0.0);
        let mut brute = out.clone();
        let mut written = Written::default();
        for (x, y) in [
            (2.0, 1.0),
            (-0.95, -1.9),
            (6.9, 3.9),
            (-2.0, 1.0),
            (9.0, 5.0),
            (20.0, 20.0),
        ] {
            for yaw in [0.0f32, 1.0, 2.5, -2.0] {
                let robot = Pose2 { x, y, yaw };
                let cone = IntuitionCone {
                    yaw,
                    hfov: 1.38,
                    range: 1.5,
                };
                compute(&spec, win, robot, Some(cone), &nav, &mut out, &mut written);
                let view = Cone::new(yaw, 0.69);
                mark_bearing(&spec, win, robot, &nav, &mut brute, |dx, dy, d2| {
                    (d2 <= 2.25) & view.contains(dx, dy)
                });
                let diff = (0..spec.len()).find(|&i| out[i] != brute[i]);
                assert_eq!(diff, None, "robot ({x}, {y}) yaw {yaw}");
            }
        }
        assert!(out.contains(&0.5), "cells outside the window untouched");
        compute(
            &spec,
            win,
            Pose2::default(),
            None,
            &nav,
            &mut out,
            &mut written,
        );
        assert!(
            (0..spec.len()).all(|i| out[i]
                == if win.contains(spec.cell_of_index(i)) {
                    0.0
                } else {
                    0.5
                }),
            "no cone: all zero again"
        );
    }

    /// `any_navigable` over the range square equals a scan of every cell, for robots on and off the
    /// map and every heading.
    #[test]
    fn any_navigable_equals_a_full_scan() {
        use crate::map::{CellClass, WorldMap};
        let spec = GridSpec {
            rows: 50,
            cols: 60,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut map = WorldMap::new(spec, 4, 4, 8);
        for r in 10..40 {
            for c in 5..55 {
                if (r * 7 + c * 13) % 11 == 0 {
                    map.set_class((r, c), CellClass::Navigable);
                } else if (r + c) % 3 == 0 {
                    map.set_class((r, c), CellClass::Obstacle);
                }
            }
        }
        let mut seen = [false; 2];
        for (x, y) in [(3.0, 2.5), (0.2, 0.2), (-1.0, 2.0), (7.0, 6.0)] {
            for k in 0..12 {
                let yaw = k as f32 * std::f32::consts::TAU / 12.0;
                let cone = IntuitionCone {
                    yaw,
                    hfov: 1.0,
                    range: 1.5,
                };
                let robot = Pose2 { x, y, yaw: 0.0 };
                let view = Cone::new(yaw, 0.5);
                let brute = (0..spec.len()).any(|i| {
                    let (r, c) = spec.cell_of_index(i);
                    let [cx, cy] = spec.center(r, c);
                    let (dx, dy) = (cx - x, cy - y);
                    let d2 = dx * dx + dy * dy;
                    map.is_navigable(i) && (1e-12..=2.25).contains(&d2) && view.contains(dx, dy)
                });
                assert_eq!(
                    any_navigable(&map, robot, cone),
                    brute,
                    "({x}, {y}) yaw {yaw}"
                );
                seen[brute as usize] = true;
            }
        }
        assert_eq!(seen, [true, true], "both outcomes occur");
    }
}
