//! Top-down pictures of a house: rooms tinted by type, walls, door frames, furniture in its category
//! colour, and optional overlays (trajectory, start, end, goal instances or point).

use crate::categories::CATEGORIES;
use crate::house::{House, FREE, WALL};

pub struct Overlay<'a> {
    pub path: &'a [[f32; 2]],
    pub goals: &'a [usize],
    pub goal_point: Option<[f32; 2]>,
    /// Extra points (the agent's chosen waypoints), drawn orange.
    pub marks: &'a [[f32; 2]],
}

/// RGB picture at `scale` pixels per 0.05 m cell; returns (width, height, pixels). North (+y) is up.
pub fn render_topdown(
    house: &House,
    scale: usize,
    overlay: Option<&Overlay>,
) -> (usize, usize, Vec<u8>) {
    let g = house.grid;
    let (w, h) = (g.cols * scale, g.rows * scale);
    let mut px = vec![255u8; w * h * 3];
    let put = |px: &mut Vec<u8>, x: isize, y: isize, rgb: [u8; 3]| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            let i = (y as usize * w + x as usize) * 3;
            px[i..i + 3].copy_from_slice(&rgb);
        }
    };
    let to_px = |x: f32, y: f32| -> (isize, isize) {
        let fx = (x - g.origin[0]) / g.res * scale as f32;
        let fy = (y - g.origin[1]) / g.res * scale as f32;
        (fx as isize, h as isize - 1 - fy as isize)
    };
    for r in 0..g.rows {
        for c in 0..g.cols {
            let i = g.index(r, c);
            let rgb = match house.cells[i] {
                FREE => match house.room_of[i] {
                    u8::MAX => [240, 240, 240],
                    k => house.rooms[k as usize].kind.tint(),
                },
                WALL => [60, 60, 60],
                _ => [255, 255, 255],
            };
            for dy in 0..scale {
                for dx in 0..scale {
                    put(
                        &mut px,
                        (c * scale + dx) as isize,
                        (h - 1 - (r * scale + dy)) as isize,
                        rgb,
                    );
                }
            }
        }
    }
    let fill =
        |px: &mut Vec<u8>, min: [f32; 2], max: [f32; 2], rgb: [u8; 3], outline: Option<[u8; 3]>| {
            let (x0, y1) = to_px(min[0], min[1]);
            let (x1, y0) = to_px(max[0], max[1]);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let edge = x == x0 || x == x1 || y == y0 || y == y1;
                    put(
                        px,
                        x,
                        y,
                        if edge {
                            outline.unwrap_or([20, 20, 20])
                        } else {
                            rgb
                        },
                    );
                }
            }
        };
    for b in house.blocks.iter().filter(|b| b.doorway && b.min[2] == 0.0) {
        fill(
            &mut px,
            [b.min[0], b.min[1]],
            [b.max[0], b.max[1]],
            [140, 90, 40],
            Some([140, 90, 40]),
        );
    }
    for o in &house.objects {
        let goal = overlay.is_some_and(|ov| ov.goals.contains(&o.id));
        fill(
            &mut px,
            [o.min[0], o.min[1]],
            [o.max[0], o.max[1]],
            CATEGORIES[o.category].color,
            goal.then_some([230, 0, 0]),
        );
    }
    if let Some(ov) = overlay {
        let disc = |px: &mut Vec<u8>, p: [f32; 2], rgb: [u8; 3], rad: isize| {
            let (cx, cy) = to_px(p[0], p[1]);
            for dy in -rad..=rad {
                for dx in -rad..=rad {
                    if dx * dx + dy * dy <= rad * rad {
                        put(px, cx + dx, cy + dy, rgb);
                    }
                }
            }
        };
        for seg in ov.path.windows(2) {
            let n = ((seg[1][0] - seg[0][0]).hypot(seg[1][1] - seg[0][1])
                / (g.res / scale as f32 * 0.5))
                .ceil()
                .max(1.0) as usize;
            for k in 0..=n {
                let t = k as f32 / n as f32;
                let p = [
                    seg[0][0] + (seg[1][0] - seg[0][0]) * t,
                    seg[0][1] + (seg[1][1] - seg[0][1]) * t,
                ];
                disc(&mut px, p, [30, 30, 200], (scale / 2) as isize);
            }
        }
        for &m in ov.marks {
            disc(&mut px, m, [255, 140, 0], 2 * scale as isize);
        }
        if let Some(p) = ov.goal_point {
            disc(&mut px, p, [230, 0, 0], 3 * scale as isize);
        }
        if let Some(&s) = ov.path.first() {
            disc(&mut px, s, [0, 170, 0], 3 * scale as isize);
        }
        if let Some(&e) = ov.path.last() {
            disc(&mut px, e, [0, 60, 255], 2 * scale as isize);
        }
    }
    (w, h, px)
}
