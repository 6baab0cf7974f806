//! Ray-cast RGB-D and semantics from a pinhole camera on the robot.
//!
//! Pixel `(u, v)` looks along `forward + left·(-(u - cx)/f) + up·(-(v - cy)/f)` with `cx = W/2`,
//! `cy = H/2`, `f = (W/2) / tan(HFOV/2)`; the camera is `height_m` above the floor at the robot's
//! position and yaw (no pitch, as in Habitat ObjectNav). The forward component of every ray is 1, so
//! the hit parameter is the z-depth. Depth outside `[depth_min, depth_max]` is 0 (no reading).
//! Images: depth (f32 metres), instance ids (object k → k + 1, door frame of door d →
//! objects + d + 1, 0 for walls, floor and ceiling), category ids ([`Frame::category_names`]) and RGB
//! (per-category colour, Lambert shading from a sun and a head lamp, mild per-pixel texture noise).
//! Each column's boxes are found once ([`Scene::column`]); rows render in parallel with rayon;
//! output is identical for any thread count.

use crate::categories::{CATEGORIES, DOORWAY};
use crate::config::CameraSpec;
use crate::house::House;
use crate::scene::{albedo, Column, Scene, Surface};
use rayon::prelude::*;

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f32>,
    pub instance: Vec<u16>,
    pub category: Vec<u16>,
    pub rgb: Vec<u8>,
    /// What the detector model reported for this frame ([`crate::detector`]); `None` when the run
    /// uses ground-truth labels. An agent with detections must not read `instance` or `category`.
    pub detections: Option<Vec<crate::detector::BoxDetection>>,
}

/// Category ids past the object categories.
pub const CAT_DOORWAY: u16 = CATEGORIES.len() as u16 + 1;
pub const CAT_WALL: u16 = CATEGORIES.len() as u16 + 2;
pub const CAT_FLOOR: u16 = CATEGORIES.len() as u16 + 3;
pub const CAT_CEILING: u16 = CATEGORIES.len() as u16 + 4;

impl Frame {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            depth: vec![0.0; width * height],
            instance: vec![0; width * height],
            category: vec![0; width * height],
            rgb: vec![0; width * height * 3],
            detections: None,
        }
    }

    /// Name of category id `k` (0 is "void").
    pub fn category_name(k: u16) -> &'static str {
        match k {
            0 => "void",
            k if (k as usize) <= CATEGORIES.len() => CATEGORIES[k as usize - 1].name,
            k if k == CAT_DOORWAY => DOORWAY,
            k if k == CAT_WALL => "wall",
            k if k == CAT_FLOOR => "floor",
            _ => "ceiling",
        }
    }
}

/// The label of every instance id `k > 0` (index `k - 1`), for the agent's label-image input.
pub fn instance_labels(house: &House) -> Vec<&'static str> {
    house
        .objects
        .iter()
        .map(|o| o.name())
        .chain(house.doors.iter().map(|_| DOORWAY))
        .collect()
}

#[inline]
fn hash(a: u32, b: u32, c: u32) -> u32 {
    let mut h =
        a.wrapping_mul(0x9E37_79B1) ^ b.wrapping_mul(0x85EB_CA77) ^ c.wrapping_mul(0xC2B2_AE3D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h
}

/// Renders the view from robot pose `(x, y, yaw)` into `frame`. `noise_seed` varies the noise
/// between frames while keeping each frame reproducible.
pub fn render(
    scene: &Scene,
    house: &House,
    cam: &CameraSpec,
    pose: [f32; 3],
    noise_seed: u32,
    frame: &mut Frame,
) {
    let (w, h) = (cam.width, cam.height);
    if frame.width != w || frame.height != h {
        *frame = Frame::new(w, h);
    }
    let f = cam.focal();
    let cx = w as f32 / 2.0;
    let [px, py, yaw] = pose;
    let (fwd, left) = ([yaw.cos(), yaw.sin()], [-yaw.sin(), yaw.cos()]);
    // Each column's boxes, in lists kept per calling thread and reused: after the first frame of
    // a size they allocate only when a column meets more boxes than before.
    COLUMNS.with(|cell| {
        let mut fresh = Vec::new();
        let mut kept = cell.try_borrow_mut();
        let columns = match kept.as_deref_mut() {
            Ok(c) => c,
            // Re-entered on this thread (a render inside a rayon task): its own buffers.
            Err(_) => &mut fresh,
        };
        columns.resize_with(w, Column::default);
        columns.par_iter_mut().enumerate().for_each(|(u, col)| {
            let a = -(u as f32 - cx) / f;
            let dir = [fwd[0] + left[0] * a, fwd[1] + left[1] * a];
            scene.column([px, py], dir, FAR_M, col);
        });
        shade_rows(scene, house, cam, pose, noise_seed, columns, frame);
    });
}

/// How far a ray looks, metres (farther than any house).
const FAR_M: f32 = 40.0;

thread_local! {
    static COLUMNS: std::cell::RefCell<Vec<Column>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Every pixel of `frame` from the column lists of [`render`].
fn shade_rows(
    scene: &Scene,
    house: &House,
    cam: &CameraSpec,
    pose: [f32; 3],
    noise_seed: u32,
    columns: &[Column],
    frame: &mut Frame,
) {
    let (w, h) = (cam.width, cam.height);
    let f = cam.focal();
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let (c, s) = (pose[2].cos(), pose[2].sin());
    let (fwd, left) = ([c, s], [-s, c]);
    let sun = {
        let l = [0.3f32, 0.2, 0.93];
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        [l[0] / n, l[1] / n, l[2] / n]
    };
    let n_obj = house.objects.len() as u16;
    frame
        .depth
        .par_chunks_mut(w)
        .zip(frame.instance.par_chunks_mut(w))
        .zip(frame.category.par_chunks_mut(w))
        .zip(frame.rgb.par_chunks_mut(3 * w))
        .enumerate()
        .for_each(|(v, (((depth, inst), cat), rgb))| {
            let b = -(v as f32 - cy) / f;
            for u in 0..w {
                let a = -(u as f32 - cx) / f;
                let dir = [fwd[0] + left[0] * a, fwd[1] + left[1] * a, b];
                let Some(hit) = scene.cast_in(&columns[u], cam.height_m, b, FAR_M) else {
                    depth[u] = 0.0;
                    inst[u] = 0;
                    cat[u] = 0;
                    rgb[3 * u..3 * u + 3].copy_from_slice(&[0, 0, 0]);
                    continue;
                };
                let mut z = hit.toi;
                if cam.depth_noise_std_m > 0.0 {
                    let h1 = hash(u as u32, v as u32, noise_seed) as f32 / u32::MAX as f32;
                    let h2 = hash(v as u32, u as u32, noise_seed ^ 0xABCD) as f32 / u32::MAX as f32;
                    let g = (-2.0 * h1.max(1e-7).ln()).sqrt() * (std::f32::consts::TAU * h2).cos();
                    z += g * cam.depth_noise_std_m * z * z / cam.depth_max_m;
                }
                depth[u] = if z >= cam.depth_min_m && z <= cam.depth_max_m {
                    z
                } else {
                    0.0
                };
                let (i, k) = match hit.surface {
                    Surface::Object(o) => (o as u16 + 1, house.objects[o].category as u16 + 1),
                    Surface::Doorway(d) => (n_obj + d as u16 + 1, CAT_DOORWAY),
                    Surface::Wall => (0, CAT_WALL),
                    Surface::Floor => (0, CAT_FLOOR),
                    Surface::Ceiling => (0, CAT_CEILING),
                };
                inst[u] = i;
                cat[u] = k;
                let n = hit.normal;
                let dn = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
                let lamp = ((n[0] * dir[0] + n[1] * dir[1] + n[2] * dir[2]) / dn).abs();
                let sun_l = (n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]).max(0.0);
                let shade = 0.3 + 0.35 * sun_l + 0.35 * lamp;
                let base = albedo(hit.surface, house);
                let noise = if cam.rgb_noise > 0 {
                    (hash(u as u32, v as u32, i as u32 * 31 + k as u32)
                        % (2 * cam.rgb_noise as u32 + 1)) as f32
                        - cam.rgb_noise as f32
                } else {
                    0.0
                };
                for ch in 0..3 {
                    rgb[3 * u + ch] = (base[ch] as f32 * shade + noise).clamp(0.0, 255.0) as u8;
                }
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;

    #[test]
    fn depth_is_z_depth_and_labels_match_geometry() {
        let cfg = SimConfig::default();
        let house = House::generate(3, &cfg.house, cfg.robot.radius_m);
        let scene = Scene::new(&house);
        let mut cam = cfg.camera;
        cam.width = 64;
        cam.height = 48;
        let room = &house.rooms[0];
        let [x, y] = room.center();
        let mut frame = Frame::new(64, 48);
        render(&scene, &house, &cam, [x, y, 0.0], 0, &mut frame);
        // The centre pixel looks straight ahead: its depth equals the distance along +x to the first
        // box, which a direct cast must reproduce.
        let hit = scene
            .cast([x, y, cam.height_m], [1.0, 0.0, 0.0], 100.0)
            .unwrap();
        let d = frame.depth[24 * 64 + 32];
        if hit.toi <= cam.depth_max_m && hit.toi >= cam.depth_min_m {
            assert!((d - hit.toi).abs() < 1e-4, "{d} vs {}", hit.toi);
        } else {
            assert_eq!(d, 0.0);
        }
        // The floor and the walls or ceiling are in view, and every label is a known name.
        let names: Vec<&str> = frame
            .category
            .iter()
            .map(|&k| Frame::category_name(k))
            .collect();
        assert!(names.contains(&"floor"), "{names:?}");
        assert!(names.contains(&"wall") || names.contains(&"ceiling"));
        assert!(frame
            .depth
            .iter()
            .all(|d| *d == 0.0 || (*d >= cam.depth_min_m && *d <= cam.depth_max_m)));
        // Same input, same output, whatever the thread count.
        let mut again = Frame::new(64, 48);
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| render(&scene, &house, &cam, [x, y, 0.0], 0, &mut again));
        assert_eq!(frame, again);
    }
}
