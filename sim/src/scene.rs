//! The house as parry3d geometry: one cuboid per wall block, door frame and object, plus floor and
//! ceiling slabs, in a parry3d BVH. Ray casts return the hit distance, the surface normal and what
//! was hit.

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
    bvh: Bvh,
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
        Self { boxes, bvh }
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
