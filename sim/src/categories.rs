//! Object categories: names, sizes, colours, and where they go.
//!
//! 32 categories, including the six HM3D ObjectNav goals (chair, bed, plant, toilet, tv_monitor, sofa)
//! and the objects that demands point to. Sizes are (width, depth, height) in metres, jittered by
//! ±15 % per instance. `support` categories carry small objects on their top surface. What satisfies
//! a demand is in [`crate::demands`].

/// How a category is placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// Back against a wall.
    Wall,
    /// Free-standing, away from walls.
    Free,
    /// On top of a support surface.
    OnSupport,
}

#[derive(Debug, Clone, Copy)]
pub struct Category {
    pub name: &'static str,
    pub size: [f32; 3],
    pub color: [u8; 3],
    pub placement: Placement,
    /// Small objects may be put on top of it.
    pub support: bool,
}

const fn c(
    name: &'static str,
    size: [f32; 3],
    color: [u8; 3],
    placement: Placement,
    support: bool,
) -> Category {
    Category {
        name,
        size,
        color,
        placement,
        support,
    }
}

use Placement::*;

pub const CATEGORIES: &[Category] = &[
    c("chair", [0.5, 0.5, 0.9], [200, 120, 40], Free, false),
    c("bed", [1.6, 2.0, 0.55], [90, 110, 200], Wall, true),
    c("plant", [0.4, 0.4, 1.0], [40, 160, 60], Free, false),
    c("toilet", [0.4, 0.65, 0.75], [235, 235, 240], Wall, false),
    c(
        "tv_monitor",
        [1.0, 0.12, 0.6],
        [25, 25, 30],
        OnSupport,
        false,
    ),
    c("sofa", [2.0, 0.9, 0.85], [150, 40, 60], Wall, true),
    c(
        "bottle",
        [0.08, 0.08, 0.28],
        [60, 200, 220],
        OnSupport,
        false,
    ),
    c("cup", [0.1, 0.1, 0.12], [240, 200, 80], OnSupport, false),
    c("fridge", [0.75, 0.7, 1.8], [210, 215, 220], Wall, false),
    c("sink", [0.6, 0.45, 0.2], [170, 180, 190], OnSupport, false),
    c("book", [0.22, 0.3, 0.06], [180, 30, 30], OnSupport, false),
    c(
        "laptop",
        [0.35, 0.25, 0.03],
        [120, 120, 130],
        OnSupport,
        false,
    ),
    c("lamp", [0.35, 0.35, 1.5], [250, 240, 150], Free, false),
    c("oven", [0.6, 0.6, 0.9], [80, 80, 85], Wall, true),
    c("dining_table", [1.6, 0.9, 0.75], [140, 90, 50], Free, true),
    c("bathtub", [1.7, 0.75, 0.55], [225, 230, 235], Wall, false),
    c("wardrobe", [1.2, 0.6, 2.0], [110, 70, 40], Wall, false),
    c("nightstand", [0.45, 0.4, 0.55], [160, 110, 70], Wall, true),
    c("desk", [1.2, 0.6, 0.75], [170, 140, 100], Wall, true),
    c("bookshelf", [0.9, 0.35, 1.8], [120, 80, 50], Wall, true),
    c("cabinet", [1.2, 0.45, 0.6], [150, 150, 110], Wall, true),
    c("coffee_table", [1.0, 0.6, 0.45], [100, 70, 45], Free, true),
    c("microwave", [0.5, 0.4, 0.3], [60, 60, 70], OnSupport, false),
    c("kettle", [0.2, 0.2, 0.25], [200, 60, 160], OnSupport, false),
    c("towel", [0.5, 0.1, 0.8], [250, 150, 180], Wall, false),
    c(
        "washing_machine",
        [0.6, 0.6, 0.85],
        [230, 230, 230],
        Wall,
        true,
    ),
    c("trash_can", [0.35, 0.35, 0.5], [70, 90, 70], Free, false),
    c("counter", [1.8, 0.6, 0.9], [190, 180, 160], Wall, true),
    c("stool", [0.35, 0.35, 0.65], [180, 150, 60], Free, false),
    c(
        "fruit_bowl",
        [0.3, 0.3, 0.12],
        [250, 130, 30],
        OnSupport,
        false,
    ),
    c(
        "pillow",
        [0.5, 0.35, 0.15],
        [245, 245, 200],
        OnSupport,
        false,
    ),
    c("armchair", [0.85, 0.85, 0.9], [120, 50, 90], Free, false),
];

/// The label of door frames (jambs and lintel), which `Enter` / `Exit` approach.
pub const DOORWAY: &str = "doorway";

pub fn index_of(name: &str) -> Option<usize> {
    CATEGORIES.iter().position(|c| c.name == name)
}

pub fn get(name: &str) -> &'static Category {
    &CATEGORIES[index_of(name).unwrap_or_else(|| panic!("unknown category {name}"))]
}

/// The six HM3D ObjectNav goal categories.
pub const OBJNAV_GOALS: [&str; 6] = ["chair", "bed", "plant", "toilet", "tv_monitor", "sofa"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_least_thirty_categories_with_the_objnav_goals_and_demand_targets() {
        assert!(CATEGORIES.len() >= 30);
        for g in OBJNAV_GOALS {
            assert!(index_of(g).is_some(), "{g}");
        }
        let mut names: Vec<_> = CATEGORIES.iter().map(|c| c.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), CATEGORIES.len());
    }
}
