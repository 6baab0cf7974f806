//! The house as parry3d geometry: one cuboid per wall block, door frame and object, plus floor and
//! ceiling slabs, in a parry3d BVH. Ray casts return the hit distance, the surface normal and what
//! was hit.
//!
//! The camera has no pitch, so all rays of one image column share their horizontal direction `h`
//! and differ only in their vertical slope `b` (ray `o + t·(h, b)`). [`Scene::column`] clips that
//! vertical fan against every box's footprint once (the 2-D slab test: `t ∈ [t_in, t_out]` where
//! the ray is over the footprint); a pixel then only intersects the z slab `[z_min, z_max]` with
//! each box of its column, nearest first, and stops at the first box whose `t_in` lies beyond its
//! best hit. Every box is axis-aligned, so this is the exact ray–box intersection, the frame a
//! per-pixel BVH cast gives, for a fraction of the work.

use crate::categories::CATEGORIES;
use crate::house::{House, WALL_HEIGHT};
use parry3d::bounding_volume::Aabb;
use parry3d::math::{Pose, Vec3};
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::Cuboid;

/// What a scene box is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    Floor,
    Ceiling,
    Wall,
    /// A door frame (jamb or lintel) of `House::doors[k]`: label `doorway`.
    Doorway(usize),
    /// Index into `House::objects`.
    Object(usize),
}

#[derive(Debug, Clone)]
pub struct SceneBox {
    pub shape: Cuboid,
    pub pose: Pose,
    pub surface: Surface,
}

pub struct Scene {
    pub boxes: Vec<SceneBox>,
    /// Each box's `[min, max]` corners (every box is axis-aligned).
    bounds: Vec<[[f32; 3]; 2]>,
    bvh: Bvh,
}

/// The boxes one image column's rays pass over, nearest entry first ([`Scene::column`]).
#[derive(Debug, Clone, Default)]
pub struct Column {
    spans: Vec<Span>,
}

#[derive(Debug, Clone, Copy)]
struct Span {
    /// The ray parameter where it enters and leaves the box's footprint.
    t_in: f32,
    t_out: f32,
    /// Outward normal of the face it enters the footprint by.
    normal: [f32; 2],
    z: [f32; 2],
    index: u32,
}

/// One ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub toi: f32,
    pub normal: [f32; 3],
    pub surface: Surface,
}

impl Scene {
    pub fn new(house: &House) -> Self {
        let mut boxes = Vec::new();
        let mut add = |min: [f32; 3], max: [f32; 3], surface: Surface| {
            let half = Vec3::new(
                (max[0] - min[0]) / 2.0,
                (max[1] - min[1]) / 2.0,
                (max[2] - min[2]) / 2.0,
            );
            let c = Vec3::new(
                (max[0] + min[0]) / 2.0,
                (max[1] + min[1]) / 2.0,
                (max[2] + min[2]) / 2.0,
            );
            boxes.push(SceneBox {
                shape: Cuboid::new(half),
                pose: Pose::from_translation(c),
                surface,
            });
        };
        let [w, h] = house.size;
        add([-1.0, -1.0, -0.1], [w + 1.0, h + 1.0, 0.0], Surface::Floor);
        add(
            [-1.0, -1.0, WALL_HEIGHT],
            [w + 1.0, h + 1.0, WALL_HEIGHT + 0.1],
            Surface::Ceiling,
        );
        for b in &house.blocks {
            add(b.min, b.max, b.door.map_or(Surface::Wall, Surface::Doorway));
        }
        for o in &house.objects {
            add(o.min, o.max, Surface::Object(o.id));
        }
        let bvh = Bvh::from_iter(
            BvhBuildStrategy::Binned,
            boxes
                .iter()
                .enumerate()
                .map(|(i, b)| (i, b.shape.aabb(&b.pose))),
        );
        let bounds = boxes
            .iter()
            .map(|b| {
                let a = b.shape.aabb(&b.pose);
                [a.mins.into(), a.maxs.into()]
            })
            .collect();
        Self { boxes, bounds, bvh }
    }

    /// The boxes whose footprint the horizontal ray `origin + t·dir`, `0 ≤ t ≤ max_t`, crosses,
    /// into `out` sorted by entry (see the module doc).
    pub fn column(&self, origin: [f32; 2], dir: [f32; 2], max_t: f32, out: &mut Column) {
        out.spans.clear();
        for (index, [lo, hi]) in self.bounds.iter().enumerate() {
            let (mut t_in, mut t_out) = (f32::NEG_INFINITY, f32::INFINITY);
            let mut normal = [0.0; 2];
            for k in 0..2 {
                if dir[k] == 0.0 {
                    if origin[k] < lo[k] || origin[k] > hi[k] {
                        t_in = f32::INFINITY;
                    }
                    continue;
                }
                let inv = 1.0 / dir[k];
                let (a, b) = ((lo[k] - origin[k]) * inv, (hi[k] - origin[k]) * inv);
                let (near, far) = if a < b { (a, b) } else { (b, a) };
                if near > t_in {
                    t_in = near;
                    normal = [0.0; 2];
                    normal[k] = -dir[k].signum();
                }
                t_out = t_out.min(far);
            }
            if t_in <= t_out && t_out >= 0.0 && t_in <= max_t {
                out.spans.push(Span {
                    t_in,
                    t_out,
                    normal,
                    z: [lo[2], hi[2]],
                    index: index as u32,
                });
            }
        }
        out.spans.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in));
    }

    /// The nearest hit within `max_toi` of the ray `(o_xy, oz) + t·(h, b)` of `column` (made for
    /// `o_xy` and `h`): the same hit as [`Scene::cast`] with that ray.
    pub fn cast_in(&self, column: &Column, oz: f32, b: f32, max_toi: f32) -> Option<Hit> {
        let mut best: Option<(f32, [f32; 3], u32)> = None;
        let mut limit = max_toi;
        for s in &column.spans {
            if s.t_in > limit {
                break;
            }
            let (zn, zf, zn_normal) = if b == 0.0 {
                if oz < s.z[0] || oz > s.z[1] {
                    continue;
                }
                (f32::NEG_INFINITY, f32::INFINITY, 0.0)
            } else {
                let (a, c) = ((s.z[0] - oz) / b, (s.z[1] - oz) / b);
                if a < c {
                    (a, c, -b.signum())
                } else {
                    (c, a, -b.signum())
                }
            };
            let (t_in, normal) = if zn > s.t_in {
                (zn, [0.0, 0.0, zn_normal])
            } else {
                (s.t_in, [s.normal[0], s.normal[1], 0.0])
            };
            let t_out = s.t_out.min(zf);
            if t_in > t_out || t_out < 0.0 {
                continue;
            }
            // A ray starting inside a box hits it at once (a solid cast).
            let (toi, normal) = if t_in < 0.0 {
                (0.0, [0.0; 3])
            } else {
                (t_in, normal)
            };
            if toi < limit || (best.is_none() && toi <= limit) {
                limit = toi;
                best = Some((toi, normal, s.index));
            }
        }
        best.map(|(toi, normal, i)| Hit {
            toi,
            normal,
            surface: self.boxes[i as usize].surface,
        })
    }

    /// The nearest hit of a ray within `max_toi` (in units of `dir`).
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3], max_toi: f32) -> Option<Hit> {
        let ray = Ray::new(Vec3::from(origin), Vec3::from(dir));
        let (leaf, _) = self.bvh.cast_ray(&ray, max_toi, |i, best| {
            let b = &self.boxes[i as usize];
            b.shape.cast_ray(&b.pose, &ray, best, true)
        })?;
        let b = &self.boxes[leaf as usize];
        let hit = b
            .shape
            .cast_ray_and_get_normal(&b.pose, &ray, max_toi, true)?;
        Some(Hit {
            toi: hit.time_of_impact,
            normal: hit.normal.into(),
            surface: b.surface,
        })
    }

    /// Every box's AABB (for tests and the top-down view).
    pub fn aabbs(&self) -> impl Iterator<Item = (Aabb, Surface)> + '_ {
        self.boxes
            .iter()
            .map(|b| (b.shape.aabb(&b.pose), b.surface))
    }
}

/// Colour of a surface before shading.
pub fn albedo(s: Surface, house: &House) -> [u8; 3] {
    match s {
        Surface::Floor => [150, 120, 90],
        Surface::Ceiling => [245, 245, 245],
        Surface::Wall => [225, 215, 195],
        Surface::Doorway(_) => [95, 65, 40],
        Surface::Object(i) => CATEGORIES[house.objects[i].category].color,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;

    /// The column cast gives the BVH cast's hit for every ray of a camera fan, from many poses of
    /// standard and hard houses: same box and surface, same distance, same normal.
    #[test]
    fn column_cast_matches_the_bvh_cast() {
        let cfg = SimConfig::default();
        let (mut rays, mut same) = (0usize, 0usize);
        for (seed, spec) in [(3, cfg.house), (11, cfg.hard_house)] {
            let house = House::generate(seed, &spec, cfg.robot.radius_m);
            let scene = Scene::new(&house);
            let mut col = Column::default();
            for (k, room) in house.rooms.iter().enumerate() {
                let [x, y] = room.center();
                for j in 0..6 {
                    let yaw = (k * 6 + j) as f32 * 0.77;
                    for a in -12..=12 {
                        let a = a as f32 * 0.07;
                        let h = [yaw.cos() - yaw.sin() * a, yaw.sin() + yaw.cos() * a];
                        scene.column([x, y], h, 40.0, &mut col);
                        for bi in -10..=10 {
                            let b = bi as f32 * 0.06;
                            let o = [x, y, 0.88];
                            let want = scene.cast(o, [h[0], h[1], b], 40.0);
                            let got = scene.cast_in(&col, o[2], b, 40.0);
                            rays += 1;
                            match (want, got) {
                                (None, None) => same += 1,
                                (Some(w), Some(g)) => {
                                    assert!((w.toi - g.toi).abs() < 1e-4, "{w:?} vs {g:?}");
                                    if w.surface == g.surface && w.normal == g.normal {
                                        same += 1;
                                    }
                                }
                                (w, g) => panic!("{w:?} vs {g:?} at ({x}, {y}) dir {h:?} {b}"),
                            }
                        }
                    }
                }
            }
        }
        // Only rays through an edge shared by two boxes (a tie) may name the other box.
        assert!(same as f64 >= 0.999 * rays as f64, "{same} of {rays}");
    }

    #[test]
    fn a_ray_pointing_up_or_level_is_handled() {
        let cfg = SimConfig::default();
        let house = House::generate(3, &cfg.house, cfg.robot.radius_m);
        let scene = Scene::new(&house);
        let [x, y] = house.rooms[0].center();
        let mut col = Column::default();
        scene.column([x, y], [1.0, 0.0], 40.0, &mut col);
        let up = scene.cast_in(&col, 0.88, 100.0, 40.0).unwrap();
        assert_eq!(up.surface, Surface::Ceiling);
        assert_eq!(up.normal, [0.0, 0.0, -1.0]);
        let level = scene.cast_in(&col, 0.88, 0.0, 40.0).unwrap();
        let want = scene.cast([x, y, 0.88], [1.0, 0.0, 0.0], 40.0).unwrap();
        assert!((level.toi - want.toi).abs() < 1e-4 && level.surface == want.surface);
        assert_eq!(scene.cast_in(&col, 0.88, 0.0, 0.01), None, "beyond max_toi");
    }
}
