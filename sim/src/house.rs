//! Procedural houses from a seed.
//!
//! 1. A rectangular footprint is split (binary space partition, longer side first) into 5-7 rooms no
//!    narrower than `min_room_m`. The largest room is the living room, the next the kitchen, the
//!    smallest the bathroom, then a bedroom; the rest are bedrooms, offices, dining rooms or hallways.
//! 2. Rooms sharing at least 1.3 m of wall are adjacent; a random spanning tree of the adjacency
//!    graph (plus a third of the other edges) gets 0.9 m doors, so every room is reachable.
//! 3. Walls (0.1 m thick, 2.5 m high) are rasterised at 0.05 m along every room edge, doors are cut
//!    out, and each door gets two jambs and a lintel labelled `doorway`.
//! 4. Furniture follows room-type priors (bed and wardrobe in bedrooms, toilet in bathrooms, sofa and
//!    tv in living rooms, fridge / counter / oven in kitchens ...), against a wall or free-standing,
//!    never in front of a door, and is only kept if every room stays reachable for the robot. Small
//!    objects (cups, bottles, books, laptops, the sink, the tv ...) go on top of support furniture.
//!
//! Same seed and config → the same house, bit for bit (ChaCha8 streams from the seed).

use crate::categories::{self, Placement, CATEGORIES};
use crate::config::HouseSpec;
use crate::navgrid::{Grid2, NavGrid};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const RES: f32 = 0.05;
pub const WALL_HEIGHT: f32 = 2.5;
pub const WALL_HALF: f32 = 0.05;
pub const DOOR_WIDTH: f32 = 0.9;
pub const DOOR_HEIGHT: f32 = 2.0;
/// Robot height used to decide which objects block the floor.
const MARGIN: f32 = 0.3;

/// Categories added as distractors in harder houses: look-alikes of the ObjectNav goals and of
/// common demand targets (a second sofa-like seat, another screen, more chairs and plants).
const DISTRACTORS: &[&str] = &[
    "chair",
    "armchair",
    "stool",
    "sofa",
    "bed",
    "plant",
    "tv_monitor",
    "laptop",
    "cabinet",
    "wardrobe",
    "desk",
    "trash_can",
    "lamp",
    "bottle",
    "cup",
];

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomType {
    LivingRoom,
    Kitchen,
    Bedroom,
    Bathroom,
    DiningRoom,
    Office,
    Hallway,
}

impl RoomType {
    pub fn name(self) -> &'static str {
        match self {
            RoomType::LivingRoom => "living room",
            RoomType::Kitchen => "kitchen",
            RoomType::Bedroom => "bedroom",
            RoomType::Bathroom => "bathroom",
            RoomType::DiningRoom => "dining room",
            RoomType::Office => "office",
            RoomType::Hallway => "hallway",
        }
    }

    pub fn tint(self) -> [u8; 3] {
        match self {
            RoomType::LivingRoom => [236, 226, 200],
            RoomType::Kitchen => [214, 232, 214],
            RoomType::Bedroom => [212, 220, 240],
            RoomType::Bathroom => [210, 236, 240],
            RoomType::DiningRoom => [240, 220, 206],
            RoomType::Office => [228, 220, 236],
            RoomType::Hallway => [226, 226, 226],
        }
    }

    /// Whether `category` is among this room type's usual furniture and objects.
    pub fn usually_has(self, category: &str) -> bool {
        let (floor, small) = self.priors();
        floor.iter().chain(small).any(|&(c, _, _)| c == category)
    }

    /// `(category, min, max)` furniture on the floor, then `(category, min, max)` small objects on
    /// the room's supports.
    fn priors(self) -> (Priors, Priors) {
        match self {
            RoomType::LivingRoom => (
                &[
                    ("sofa", 1, 1),
                    ("cabinet", 1, 1),
                    ("coffee_table", 0, 1),
                    ("armchair", 0, 1),
                    ("plant", 1, 2),
                    ("lamp", 0, 1),
                    ("bookshelf", 0, 1),
                ],
                &[
                    ("tv_monitor", 1, 1),
                    ("cup", 0, 1),
                    ("book", 0, 2),
                    ("pillow", 0, 1),
                ],
            ),
            RoomType::Kitchen => (
                &[
                    ("fridge", 1, 1),
                    ("counter", 1, 2),
                    ("oven", 0, 1),
                    ("trash_can", 0, 1),
                    ("stool", 0, 1),
                    ("washing_machine", 0, 1),
                ],
                &[
                    ("sink", 1, 1),
                    ("microwave", 0, 1),
                    ("kettle", 0, 1),
                    ("bottle", 0, 2),
                    ("cup", 0, 1),
                    ("fruit_bowl", 0, 1),
                ],
            ),
            RoomType::Bedroom => (
                &[
                    ("bed", 1, 1),
                    ("nightstand", 1, 2),
                    ("wardrobe", 0, 1),
                    ("desk", 0, 1),
                    ("chair", 0, 1),
                    ("plant", 0, 1),
                    ("lamp", 0, 1),
                ],
                &[
                    ("pillow", 1, 2),
                    ("book", 0, 1),
                    ("cup", 0, 1),
                    ("laptop", 0, 1),
                ],
            ),
            RoomType::Bathroom => (
                &[
                    ("toilet", 1, 1),
                    ("cabinet", 1, 1),
                    ("bathtub", 0, 1),
                    ("towel", 0, 1),
                    ("trash_can", 0, 1),
                    ("washing_machine", 0, 1),
                ],
                &[("sink", 1, 1), ("bottle", 0, 1)],
            ),
            RoomType::DiningRoom => (
                &[
                    ("dining_table", 1, 1),
                    ("chair", 2, 4),
                    ("cabinet", 0, 1),
                    ("plant", 0, 1),
                ],
                &[("fruit_bowl", 0, 1), ("bottle", 0, 1), ("cup", 0, 2)],
            ),
            RoomType::Office => (
                &[
                    ("desk", 1, 1),
                    ("chair", 1, 1),
                    ("bookshelf", 1, 1),
                    ("plant", 0, 1),
                    ("lamp", 0, 1),
                ],
                &[
                    ("laptop", 1, 1),
                    ("tv_monitor", 0, 1),
                    ("book", 1, 2),
                    ("cup", 0, 1),
                ],
            ),
            RoomType::Hallway => (
                &[("plant", 0, 1), ("cabinet", 0, 1), ("lamp", 0, 1)],
                &[("book", 0, 1)],
            ),
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Room {
    pub id: usize,
    pub kind: RoomType,
    pub min: [f32; 2],
    pub max: [f32; 2],
}

impl Room {
    pub fn center(&self) -> [f32; 2] {
        [
            (self.min[0] + self.max[0]) / 2.0,
            (self.min[1] + self.max[1]) / 2.0,
        ]
    }
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x > self.min[0] && x < self.max[0] && y > self.min[1] && y < self.max[1]
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Door {
    pub rooms: (usize, usize),
    pub center: [f32; 2],
    /// The wall runs along x (door passes along y) when true.
    pub along_x: bool,
}

/// An object: a box `[min, max]`, a category, and the room it is in.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Object {
    pub id: usize,
    pub category: usize,
    pub room: usize,
    pub min: [f32; 3],
    pub max: [f32; 3],
    /// Index of the object it stands on.
    pub on: Option<usize>,
}

impl Object {
    pub fn name(&self) -> &'static str {
        CATEGORIES[self.category].name
    }
    /// Distance in the floor plane from `(x, y)` to the box footprint.
    pub fn distance_2d(&self, x: f32, y: f32) -> f32 {
        let dx = (self.min[0] - x).max(x - self.max[0]).max(0.0);
        let dy = (self.min[1] - y).max(y - self.max[1]).max(0.0);
        dx.hypot(dy)
    }
    pub fn center(&self) -> [f32; 2] {
        [
            (self.min[0] + self.max[0]) / 2.0,
            (self.min[1] + self.max[1]) / 2.0,
        ]
    }
}

/// `(category, min count, max count)` per room type.
type Priors = &'static [(&'static str, usize, usize)];

/// Cell classes of the house raster.
pub const FREE: u8 = 0;
pub const WALL: u8 = 1;
pub const FURNITURE: u8 = 2;
pub const OUTSIDE: u8 = 3;

/// A structural box (walls, door frames): `[min, max]` and whether it is a door frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Block {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub doorway: bool,
    /// The door a door frame belongs to.
    pub door: Option<usize>,
}

#[derive(Debug, Clone)]
pub struct House {
    pub seed: u64,
    pub size: [f32; 2],
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
    pub objects: Vec<Object>,
    pub blocks: Vec<Block>,
    /// Raster of the plan (`FREE`, `WALL`, `FURNITURE`, `OUTSIDE`).
    pub grid: Grid2,
    pub cells: Vec<u8>,
    /// Room index per cell (`u8::MAX` for walls, doors and outside).
    pub room_of: Vec<u8>,
    pub nav: NavGrid,
}

fn snap(x: f32) -> f32 {
    (x / RES).round() * RES
}

impl House {
    /// Generates the house for `seed`; `robot_radius` sizes the reachability checks.
    pub fn generate(seed: u64, spec: &HouseSpec, robot_radius: f32) -> House {
        let mut rng = ChaCha8Rng::seed_from_u64(crate::derive_seed(seed, 0x484f555345));
        let w = snap(rng.random_range(spec.min_size_m[0]..=spec.max_size_m[0]));
        let h = snap(rng.random_range(spec.min_size_m[1]..=spec.max_size_m[1]));
        let target = rng.random_range(spec.rooms[0]..=spec.rooms[1]);
        let rects = split(&mut rng, [0.0, 0.0, w, h], target, spec.min_room_m);
        let rooms = assign_types(&mut rng, rects);
        let doors = place_doors(&mut rng, &rooms);
        let margin = 0.2;
        let grid = Grid2 {
            res: RES,
            origin: [-margin, -margin],
            rows: ((h + 2.0 * margin) / RES).round() as usize,
            cols: ((w + 2.0 * margin) / RES).round() as usize,
        };
        let mut house = House {
            seed,
            size: [w, h],
            rooms,
            doors,
            objects: Vec::new(),
            blocks: Vec::new(),
            grid,
            cells: vec![OUTSIDE; grid.len()],
            room_of: vec![u8::MAX; grid.len()],
            nav: NavGrid {
                grid,
                free: vec![false; grid.len()],
                blocked: vec![true; grid.len()],
                radius: robot_radius,
            },
        };
        house.rasterise_structure();
        house.furnish(&mut rng, spec, robot_radius);
        house.nav = NavGrid::from_blocked(
            grid,
            &house.cells.iter().map(|&c| c != FREE).collect::<Vec<_>>(),
            robot_radius,
        );
        house
    }

    fn rasterise_structure(&mut self) {
        let g = self.grid;
        for (k, room) in self.rooms.iter().enumerate() {
            for r in 0..g.rows {
                for c in 0..g.cols {
                    let [x, y] = g.center(r, c);
                    let inside = x > room.min[0] - WALL_HALF
                        && x < room.max[0] + WALL_HALF
                        && y > room.min[1] - WALL_HALF
                        && y < room.max[1] + WALL_HALF;
                    if !inside {
                        continue;
                    }
                    let i = g.index(r, c);
                    let on_edge = (x - room.min[0]).abs() < WALL_HALF
                        || (x - room.max[0]).abs() < WALL_HALF
                        || (y - room.min[1]).abs() < WALL_HALF
                        || (y - room.max[1]).abs() < WALL_HALF;
                    if on_edge {
                        self.cells[i] = WALL;
                        self.room_of[i] = u8::MAX;
                    } else if self.cells[i] != WALL {
                        self.cells[i] = FREE;
                        self.room_of[i] = k as u8;
                    }
                }
            }
        }
        // Door gaps, then the jambs (0.1 m each side) and lintel, labelled doorway.
        for (di, d) in self.doors.iter().enumerate() {
            let half = DOOR_WIDTH / 2.0;
            for r in 0..g.rows {
                for c in 0..g.cols {
                    let [x, y] = g.center(r, c);
                    let (along, across) = if d.along_x {
                        (x - d.center[0], y - d.center[1])
                    } else {
                        (y - d.center[1], x - d.center[0])
                    };
                    if along.abs() < half && across.abs() < WALL_HALF + 1e-4 {
                        let i = g.index(r, c);
                        self.cells[i] = FREE;
                    }
                }
            }
            let t = WALL_HALF;
            let (cx, cy) = (d.center[0], d.center[1]);
            let jamb = |a0: f32, a1: f32| -> Block {
                if d.along_x {
                    Block {
                        min: [cx + a0, cy - t, 0.0],
                        max: [cx + a1, cy + t, WALL_HEIGHT],
                        doorway: true,
                        door: Some(di),
                    }
                } else {
                    Block {
                        min: [cx - t, cy + a0, 0.0],
                        max: [cx + t, cy + a1, WALL_HEIGHT],
                        doorway: true,
                        door: Some(di),
                    }
                }
            };
            self.blocks.push(jamb(-half - 0.1, -half));
            self.blocks.push(jamb(half, half + 0.1));
            let mut lintel = jamb(-half, half);
            lintel.min[2] = DOOR_HEIGHT;
            self.blocks.push(lintel);
        }
        // Remaining wall cells become boxes: horizontal runs merged, then stacked runs merged. Cells
        // under a door jamb are left to the jamb block.
        let in_jamb = |x: f32, y: f32, blocks: &[Block]| {
            blocks.iter().any(|b| {
                b.doorway
                    && b.min[2] == 0.0
                    && x > b.min[0]
                    && x < b.max[0]
                    && y > b.min[1]
                    && y < b.max[1]
            })
        };
        let mut runs: Vec<(usize, usize, usize, usize)> = Vec::new(); // (r0, r1, c0, c1) inclusive rows, exclusive c1
        let mut open: Vec<(usize, usize, usize, usize)> = Vec::new();
        for r in 0..g.rows {
            let mut row_runs = Vec::new();
            let mut c = 0;
            while c < g.cols {
                let wall = |c: usize| {
                    let [x, y] = g.center(r, c);
                    self.cells[g.index(r, c)] == WALL && !in_jamb(x, y, &self.blocks)
                };
                if wall(c) {
                    let c0 = c;
                    while c < g.cols && wall(c) {
                        c += 1;
                    }
                    row_runs.push((c0, c));
                } else {
                    c += 1;
                }
            }
            let mut next_open = Vec::new();
            for (c0, c1) in row_runs {
                if let Some(pos) = open.iter().position(|o| o.2 == c0 && o.3 == c1) {
                    let mut o = open.swap_remove(pos);
                    o.1 = r;
                    next_open.push(o);
                } else {
                    next_open.push((r, r, c0, c1));
                }
            }
            runs.append(&mut open);
            open = next_open;
        }
        runs.append(&mut open);
        for (r0, r1, c0, c1) in runs {
            let x0 = g.origin[0] + c0 as f32 * RES;
            let x1 = g.origin[0] + c1 as f32 * RES;
            let y0 = g.origin[1] + r0 as f32 * RES;
            let y1 = g.origin[1] + (r1 + 1) as f32 * RES;
            self.blocks.push(Block {
                min: [x0, y0, 0.0],
                max: [x1, y1, WALL_HEIGHT],
                doorway: false,
                door: None,
            });
        }
        // Door jambs are walls for navigation.
        let jambs: Vec<Block> = self
            .blocks
            .iter()
            .filter(|b| b.doorway && b.min[2] == 0.0)
            .copied()
            .collect();
        for b in jambs {
            self.mark_box(b.min, b.max, WALL);
        }
    }

    fn mark_box(&mut self, min: [f32; 3], max: [f32; 3], class: u8) {
        let g = self.grid;
        let c0 = (((min[0] - g.origin[0]) / g.res).floor().max(0.0) as usize).min(g.cols);
        let c1 = (((max[0] - g.origin[0]) / g.res).ceil().max(0.0) as usize).min(g.cols);
        let r0 = (((min[1] - g.origin[1]) / g.res).floor().max(0.0) as usize).min(g.rows);
        let r1 = (((max[1] - g.origin[1]) / g.res).ceil().max(0.0) as usize).min(g.rows);
        for r in r0..r1 {
            for c in c0..c1 {
                let [x, y] = g.center(r, c);
                if x > min[0] && x < max[0] && y > min[1] && y < max[1] {
                    self.cells[g.index(r, c)] = class;
                }
            }
        }
    }

    /// Whether a footprint (with clearance) is free of furniture and walls and clear of doors.
    fn footprint_ok(&self, room: &Room, min: [f32; 2], max: [f32; 2], clearance: f32) -> bool {
        if min[0] < room.min[0] + WALL_HALF
            || min[1] < room.min[1] + WALL_HALF
            || max[0] > room.max[0] - WALL_HALF
            || max[1] > room.max[1] - WALL_HALF
        {
            return false;
        }
        for o in self.objects.iter().filter(|o| o.on.is_none()) {
            if min[0] < o.max[0] + clearance
                && max[0] > o.min[0] - clearance
                && min[1] < o.max[1] + clearance
                && max[1] > o.min[1] - clearance
            {
                return false;
            }
        }
        // Keep 1.0 m in front of and behind every door free.
        for d in &self.doors {
            let (hx, hy) = if d.along_x {
                (DOOR_WIDTH / 2.0 + 0.25, 1.0)
            } else {
                (1.0, DOOR_WIDTH / 2.0 + 0.25)
            };
            if min[0] < d.center[0] + hx
                && max[0] > d.center[0] - hx
                && min[1] < d.center[1] + hy
                && max[1] > d.center[1] - hy
            {
                return false;
            }
        }
        true
    }

    /// Every room has a free cell reachable from the first room's.
    fn all_rooms_reachable(&self, radius: f32) -> bool {
        let blocked: Vec<bool> = self.cells.iter().map(|&c| c != FREE).collect();
        let nav = NavGrid::from_blocked(self.grid, &blocked, radius);
        let Some(seed) = (0..self.grid.len()).find(|&i| nav.free[i] && self.room_of[i] == 0) else {
            return false;
        };
        let d = nav.geodesic([seed]);
        (0..self.rooms.len()).all(|k| {
            (0..self.grid.len()).any(|i| self.room_of[i] as usize == k && d[i].is_finite())
        })
    }

    /// Furniture by the room types' priors; then, for harder houses ([`HouseSpec::misplaced_p`],
    /// [`HouseSpec::distractors`]), objects moved to a room where they do not usually stand and extra
    /// instances of look-alike categories. Neither draws a random number when it is off, so the
    /// standard houses are unchanged.
    fn furnish(&mut self, rng: &mut ChaCha8Rng, spec: &HouseSpec, radius: f32) {
        let n_rooms = self.rooms.len();
        for k in 0..n_rooms {
            let room = self.rooms[k].clone();
            let (floor, small) = room.kind.priors();
            for &(name, lo, hi) in floor {
                let n = rng.random_range(lo..=hi);
                for _ in 0..n {
                    let target = self.misplaced_room(rng, spec, k);
                    self.place_floor(rng, &target, name, radius);
                }
            }
            for &(name, lo, hi) in small {
                let n = rng.random_range(lo..=hi);
                for _ in 0..n {
                    let target = self.misplaced_room(rng, spec, k);
                    self.place_small(rng, &target, name);
                }
            }
        }
        if spec.distractors[1] > 0 {
            let n = rng.random_range(spec.distractors[0]..=spec.distractors[1]);
            for _ in 0..n {
                let name = DISTRACTORS[rng.random_range(0..DISTRACTORS.len())];
                let room = self.rooms[rng.random_range(0..n_rooms)].clone();
                if categories::get(name).placement == Placement::OnSupport {
                    self.place_small(rng, &room, name);
                } else {
                    self.place_floor(rng, &room, name, radius);
                }
            }
        }
    }

    /// Room `k`, or with probability `misplaced_p` another room of the house.
    fn misplaced_room(&self, rng: &mut ChaCha8Rng, spec: &HouseSpec, k: usize) -> Room {
        if spec.misplaced_p > 0.0 && self.rooms.len() > 1 && rng.random::<f32>() < spec.misplaced_p
        {
            let other = (k + rng.random_range(1..self.rooms.len())) % self.rooms.len();
            return self.rooms[other].clone();
        }
        self.rooms[k].clone()
    }

    fn jittered(rng: &mut ChaCha8Rng, name: &str) -> [f32; 3] {
        let s = categories::get(name).size;
        s.map(|v| snap((v * rng.random_range(0.85..1.15)).max(0.05)))
    }

    fn place_floor(&mut self, rng: &mut ChaCha8Rng, room: &Room, name: &'static str, radius: f32) {
        let cat = categories::get(name);
        let size = Self::jittered(rng, name);
        for _ in 0..60 {
            let (min, max) = match cat.placement {
                Placement::Wall => {
                    let side = rng.random_range(0..4);
                    // Depth points away from the wall: swap width and depth on vertical walls.
                    let (wx, wy) = if side < 2 {
                        (size[0], size[1])
                    } else {
                        (size[1], size[0])
                    };
                    let gap = WALL_HALF + 0.02;
                    let fx = |lo: f32, hi: f32, len: f32, rng: &mut ChaCha8Rng| {
                        if hi - lo <= len {
                            None
                        } else {
                            Some(snap(rng.random_range(lo..hi - len)))
                        }
                    };
                    let (x0, y0) = match side {
                        0 => (
                            fx(room.min[0] + gap, room.max[0] - gap, wx, rng),
                            Some(room.min[1] + gap),
                        ),
                        1 => (
                            fx(room.min[0] + gap, room.max[0] - gap, wx, rng),
                            Some(room.max[1] - gap - wy),
                        ),
                        2 => (
                            Some(room.min[0] + gap),
                            fx(room.min[1] + gap, room.max[1] - gap, wy, rng),
                        ),
                        _ => (
                            Some(room.max[0] - gap - wx),
                            fx(room.min[1] + gap, room.max[1] - gap, wy, rng),
                        ),
                    };
                    let (Some(x0), Some(y0)) = (x0, y0) else {
                        continue;
                    };
                    ([x0, y0], [x0 + wx, y0 + wy])
                }
                _ => {
                    let m = 0.5;
                    let (lx, ly) = (room.min[0] + m, room.min[1] + m);
                    let (hx, hy) = (room.max[0] - m - size[0], room.max[1] - m - size[1]);
                    if hx <= lx || hy <= ly {
                        return;
                    }
                    let x0 = snap(rng.random_range(lx..hx));
                    let y0 = snap(rng.random_range(ly..hy));
                    ([x0, y0], [x0 + size[0], y0 + size[1]])
                }
            };
            let clearance = if cat.placement == Placement::Free {
                MARGIN
            } else {
                0.05
            };
            if !self.footprint_ok(room, min, max, clearance) {
                continue;
            }
            let id = self.objects.len();
            let obj = Object {
                id,
                category: categories::index_of(name).expect("known category"),
                room: room.id,
                min: [min[0], min[1], 0.0],
                max: [max[0], max[1], size[2]],
                on: None,
            };
            let saved = self.cells.clone();
            self.mark_box(obj.min, obj.max, FURNITURE);
            if self.all_rooms_reachable(radius) {
                self.objects.push(obj);
                return;
            }
            self.cells = saved;
        }
    }

    fn place_small(&mut self, rng: &mut ChaCha8Rng, room: &Room, name: &'static str) {
        let size = Self::jittered(rng, name);
        let supports: Vec<usize> = self
            .objects
            .iter()
            .filter(|o| o.room == room.id && o.on.is_none() && CATEGORIES[o.category].support)
            .map(|o| o.id)
            .collect();
        for _ in 0..30 {
            if supports.is_empty() {
                return;
            }
            let s = self.objects[supports[rng.random_range(0..supports.len())]].clone();
            let (sw, sd) = (s.max[0] - s.min[0], s.max[1] - s.min[1]);
            let (w, d) = if sw >= sd {
                (size[0], size[1])
            } else {
                (size[1], size[0])
            };
            if w > sw - 0.02 || d > sd - 0.02 {
                continue;
            }
            let x0 = rng.random_range(s.min[0] + 0.01..s.max[0] - w - 0.01 + 1e-4);
            let y0 = rng.random_range(s.min[1] + 0.01..s.max[1] - d - 0.01 + 1e-4);
            let (min, max) = ([x0, y0, s.max[2]], [x0 + w, y0 + d, s.max[2] + size[2]]);
            let overlaps = self.objects.iter().any(|o| {
                o.on == Some(s.id)
                    && min[0] < o.max[0]
                    && max[0] > o.min[0]
                    && min[1] < o.max[1]
                    && max[1] > o.min[1]
            });
            if overlaps {
                continue;
            }
            let id = self.objects.len();
            self.objects.push(Object {
                id,
                category: categories::index_of(name).expect("known category"),
                room: room.id,
                min,
                max,
                on: Some(s.id),
            });
            return;
        }
    }

    /// The room containing `(x, y)`, if any.
    pub fn room_at(&self, x: f32, y: f32) -> Option<usize> {
        self.grid
            .index_of(x, y)
            .and_then(|i| match self.room_of[i] {
                u8::MAX => None,
                k => Some(k as usize),
            })
    }

    /// Objects of a category.
    pub fn instances_of<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Object> + 'a {
        self.objects.iter().filter(move |o| o.name() == name)
    }
}

/// Binary space partition of `[x0, y0, x1, y1]` into `target` rooms (fewer if the rooms would get
/// narrower than `min`).
fn split(rng: &mut ChaCha8Rng, rect: [f32; 4], target: usize, min: f32) -> Vec<[f32; 4]> {
    let mut rects = vec![rect];
    while rects.len() < target {
        // Split the largest rectangle that can be split.
        let mut order: Vec<usize> = (0..rects.len()).collect();
        order.sort_by(|&a, &b| area(&rects[b]).total_cmp(&area(&rects[a])));
        let Some(&k) = order.iter().find(|&&k| {
            let r = rects[k];
            (r[2] - r[0]) >= 2.0 * min || (r[3] - r[1]) >= 2.0 * min
        }) else {
            break;
        };
        let r = rects.swap_remove(k);
        let (w, h) = (r[2] - r[0], r[3] - r[1]);
        let along_x = if w >= 2.0 * min && h >= 2.0 * min {
            w >= h
        } else {
            w >= 2.0 * min
        };
        if along_x {
            let s = snap(rng.random_range(r[0] + min..=r[2] - min));
            rects.push([r[0], r[1], s, r[3]]);
            rects.push([s, r[1], r[2], r[3]]);
        } else {
            let s = snap(rng.random_range(r[1] + min..=r[3] - min));
            rects.push([r[0], r[1], r[2], s]);
            rects.push([r[0], s, r[2], r[3]]);
        }
    }
    rects.sort_by(|a, b| a[1].total_cmp(&b[1]).then(a[0].total_cmp(&b[0])));
    rects
}

fn area(r: &[f32; 4]) -> f32 {
    (r[2] - r[0]) * (r[3] - r[1])
}

fn assign_types(rng: &mut ChaCha8Rng, rects: Vec<[f32; 4]>) -> Vec<Room> {
    let mut by_area: Vec<usize> = (0..rects.len()).collect();
    by_area.sort_by(|&a, &b| area(&rects[b]).total_cmp(&area(&rects[a])));
    let mut kinds = vec![None; rects.len()];
    kinds[by_area[0]] = Some(RoomType::LivingRoom);
    kinds[by_area[1]] = Some(RoomType::Kitchen);
    kinds[*by_area.last().expect("rooms")] = Some(RoomType::Bathroom);
    let mut first_other = true;
    for &k in &by_area[2..by_area.len() - 1] {
        kinds[k] = Some(if first_other {
            first_other = false;
            RoomType::Bedroom
        } else {
            [
                RoomType::Bedroom,
                RoomType::Office,
                RoomType::DiningRoom,
                RoomType::Hallway,
            ][rng.random_range(0..4)]
        });
    }
    rects
        .iter()
        .enumerate()
        .map(|(id, r)| Room {
            id,
            kind: kinds[id].expect("every room typed"),
            min: [r[0], r[1]],
            max: [r[2], r[3]],
        })
        .collect()
}

/// Shared wall segments between rooms: `(a, b, along_x, fixed coordinate, lo, hi)`.
fn adjacency(rooms: &[Room]) -> Vec<(usize, usize, bool, f32, f32, f32)> {
    let mut out = Vec::new();
    let eps = 1e-3;
    for a in 0..rooms.len() {
        for b in a + 1..rooms.len() {
            let (ra, rb) = (&rooms[a], &rooms[b]);
            // Vertical shared wall (x fixed): door passes along x.
            for (x, ok) in [
                (ra.max[0], (ra.max[0] - rb.min[0]).abs() < eps),
                (ra.min[0], (ra.min[0] - rb.max[0]).abs() < eps),
            ] {
                if ok {
                    let lo = ra.min[1].max(rb.min[1]);
                    let hi = ra.max[1].min(rb.max[1]);
                    if hi - lo >= DOOR_WIDTH + 0.4 {
                        out.push((a, b, false, x, lo, hi));
                    }
                }
            }
            for (y, ok) in [
                (ra.max[1], (ra.max[1] - rb.min[1]).abs() < eps),
                (ra.min[1], (ra.min[1] - rb.max[1]).abs() < eps),
            ] {
                if ok {
                    let lo = ra.min[0].max(rb.min[0]);
                    let hi = ra.max[0].min(rb.max[0]);
                    if hi - lo >= DOOR_WIDTH + 0.4 {
                        out.push((a, b, true, y, lo, hi));
                    }
                }
            }
        }
    }
    out
}

fn place_doors(rng: &mut ChaCha8Rng, rooms: &[Room]) -> Vec<Door> {
    let mut edges = adjacency(rooms);
    // Fisher-Yates with the seeded stream, then Kruskal: a random spanning tree.
    for i in (1..edges.len()).rev() {
        let j = rng.random_range(0..=i);
        edges.swap(i, j);
    }
    let mut parent: Vec<usize> = (0..rooms.len()).collect();
    fn find(p: &mut [usize], x: usize) -> usize {
        let mut r = x;
        while p[r] != r {
            r = p[r];
        }
        p[x] = r;
        r
    }
    let mut doors = Vec::new();
    for &(a, b, along_x, fixed, lo, hi) in &edges {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        let tree = ra != rb;
        if tree {
            parent[ra] = rb;
        }
        if tree || rng.random_bool(0.33) {
            let m = DOOR_WIDTH / 2.0 + 0.2;
            let t = snap(rng.random_range(lo + m..=hi - m));
            let center = if along_x { [t, fixed] } else { [fixed, t] };
            doors.push(Door {
                rooms: (a, b),
                center,
                along_x,
            });
        }
    }
    doors
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimConfig;

    #[test]
    fn houses_are_deterministic_connected_and_furnished() {
        let cfg = SimConfig::default();
        for seed in 0..6 {
            let a = House::generate(seed, &cfg.house, cfg.robot.radius_m);
            let b = House::generate(seed, &cfg.house, cfg.robot.radius_m);
            assert_eq!(a.objects, b.objects, "seed {seed}");
            assert_eq!(a.blocks, b.blocks);
            assert_eq!(a.cells, b.cells);
            assert!(a.rooms.len() >= 4, "seed {seed}: {} rooms", a.rooms.len());
            assert!(a.doors.len() >= a.rooms.len() - 1);
            assert!(a.all_rooms_reachable(cfg.robot.radius_m), "seed {seed}");
            let kinds: Vec<_> = a.rooms.iter().map(|r| r.kind).collect();
            for k in [
                RoomType::LivingRoom,
                RoomType::Kitchen,
                RoomType::Bedroom,
                RoomType::Bathroom,
            ] {
                assert!(kinds.contains(&k), "seed {seed}: {kinds:?}");
            }
            for o in &a.objects {
                let want = match o.name() {
                    "bed" => Some(RoomType::Bedroom),
                    "toilet" => Some(RoomType::Bathroom),
                    "fridge" | "oven" => Some(RoomType::Kitchen),
                    "sofa" => Some(RoomType::LivingRoom),
                    _ => None,
                };
                if let Some(k) = want {
                    assert_eq!(
                        a.rooms[o.room].kind,
                        k,
                        "seed {seed}: {} in {:?}",
                        o.name(),
                        a.rooms[o.room].kind
                    );
                }
            }
            for must in ["sofa", "toilet", "fridge", "bed"] {
                assert!(a.instances_of(must).count() >= 1, "seed {seed}: no {must}");
            }
        }
        let c = House::generate(1, &cfg.house, cfg.robot.radius_m);
        let d = House::generate(2, &cfg.house, cfg.robot.radius_m);
        assert_ne!(c.objects, d.objects);
    }
}
