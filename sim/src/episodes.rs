//! Episodes for the three instruction types, generated from seeds and saved as JSON.
//!
//! - **ObjNav**: one of the six HM3D goal categories present in the house, asked for in one of the
//!   split's phrasings with one of the names people use for it ([`crate::phrasing`]: "Could you take
//!   me to the couch?"); success within 1.0 m of any instance.
//! - **VLN**: step-by-step instructions written from the shortest path between a start and a goal
//!   point next to a piece of furniture in another room: the rooms left and entered, the turns at the
//!   doors, landmarks passed within 1.2 m, and where to stop, in the split's vocabulary ("Leave the
//!   bedroom, then bear left to go into the kitchen and wait by the fridge."); success within 3.0 m
//!   (geodesic) of the goal point.
//! - **DDN**: a demand from the split's bank ([`crate::demands`]: "My throat is parched.") with every
//!   category in the house that satisfies it; success within 1.5 m of any satisfying instance.
//!
//! Start poses are free cells with a finite geodesic distance to the goal of at least 2 m, so every
//! goal is reachable. Suites per task ([`SUITES`]):
//!
//! | suite | episodes | houses | phrasings | default perception |
//! |---|---|---|---|---|
//! | `*-mini` | 3 in 3 | standard (`[house]`) | train | gt |
//! | `*-train` | 50 in 10 | harder (`[hard_house]`) | train | detector |
//! | `*-val` | 50 in 10 | harder (`[hard_house]`), other seeds than train | val | detector |
//! | `*-template` | 50 in 10 | standard | the one template of the first suites | gt |
//!
//! `*-template` is bit for bit the first suites' `*-val`. The suite seed derives every house and
//! episode, so another seed is a fresh held-out set.

use crate::categories::{self, Placement, CATEGORIES, OBJNAV_GOALS};
use crate::config::SimConfig;
use crate::house::{House, WALL};
use crate::navgrid::NavGrid;
use crate::phrasing::{Clause, Split, Turn};
use crate::{derive_seed, SimError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EpisodeKind {
    Objnav,
    Vln,
    Ddn,
}

impl EpisodeKind {
    /// Success radius of Habitat's definitions (ObjNav 1.0 m, VLN 3.0 m, DDN 1.5 m).
    pub fn success_radius(self) -> f32 {
        match self {
            EpisodeKind::Objnav => 1.0,
            EpisodeKind::Vln => 3.0,
            EpisodeKind::Ddn => 1.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// Goal categories (ObjNav: one; DDN: every satisfying category present; VLN: the stop landmark).
    pub categories: Vec<String>,
    /// Goal instances (indices into the house's objects).
    #[serde(default)]
    pub instances: Vec<usize>,
    /// VLN goal point.
    #[serde(default)]
    pub point: Option<[f32; 2]>,
    pub radius_m: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    pub id: String,
    pub kind: EpisodeKind,
    pub house_seed: u64,
    pub instruction: String,
    /// `[x, y, yaw]`.
    pub start: [f32; 3],
    pub goal: Goal,
    /// Geodesic distance from the start to the goal (the `l` of SPL).
    pub geodesic_m: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    pub suite: String,
    pub seed: u64,
    /// The phrasing family of its instructions (files from before the split: `template`).
    #[serde(default)]
    pub split: Split,
    /// Which house spec its house seeds are generated with (files from before: `standard`).
    #[serde(default)]
    pub houses: Houses,
    pub episodes: Vec<Episode>,
}

pub const SUITES: [&str; 12] = [
    "objnav-mini",
    "vln-mini",
    "ddn-mini",
    "objnav-train",
    "vln-train",
    "ddn-train",
    "objnav-val",
    "vln-val",
    "ddn-val",
    "objnav-template",
    "vln-template",
    "ddn-template",
];

/// The house spec of a suite's houses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Houses {
    /// `[house]`.
    #[default]
    Standard,
    /// `[hard_house]`.
    Hard,
}

/// How a named suite is made.
#[derive(Debug, Clone, Copy)]
struct SuitePlan {
    kind: EpisodeKind,
    houses: usize,
    per_house: usize,
    split: Split,
    /// `[hard_house]` instead of `[house]`.
    hard: bool,
    /// Keeps the house seeds of train, val and the rest apart.
    salt: u64,
}

/// Geodesic distances to an episode's goal, and its success test.
pub struct GoalField {
    pub kind: EpisodeKind,
    pub dist: Vec<f32>,
}

impl GoalField {
    /// ObjNav / DDN: distance to the set of free cells within the radius of a goal instance and in
    /// its line of sight (no wall between). VLN: distance to the goal point.
    pub fn new(ep: &Episode, house: &House) -> Result<Self, SimError> {
        let nav = &house.nav;
        let bad = |m: &str| SimError::BadEpisode {
            id: ep.id.clone(),
            message: m.to_string(),
        };
        let sources: Vec<usize> = match ep.kind {
            EpisodeKind::Vln => {
                let p = ep
                    .goal
                    .point
                    .ok_or_else(|| bad("VLN episode without a goal point"))?;
                vec![nav
                    .nearest_free(p[0], p[1], 0.5)
                    .ok_or_else(|| bad("goal point is not on free floor"))?]
            }
            _ => {
                let mut v = Vec::new();
                for &k in &ep.goal.instances {
                    let o = house
                        .objects
                        .get(k)
                        .ok_or_else(|| bad("goal instance is not in the house"))?;
                    v.extend(view_cells(house, o, ep.goal.radius_m));
                }
                v
            }
        };
        if sources.is_empty() {
            return Err(bad("no free floor within the success radius of the goal"));
        }
        Ok(Self {
            kind: ep.kind,
            dist: nav.geodesic(sources),
        })
    }

    /// Geodesic distance from `(x, y)` to the goal (from the nearest free cell).
    pub fn distance(&self, nav: &NavGrid, x: f32, y: f32) -> f32 {
        nav.nearest_free(x, y, 0.3)
            .map_or(f32::INFINITY, |i| self.dist[i])
    }

    /// [`GoalField::distance`], or for a point off the grid (no free cell within 0.3 m that reaches
    /// the goal) the least `geodesic(cell) + |cell − point|` over free cells within 2 m; the flag
    /// says which. Infinite only when no reachable cell is that near.
    pub fn distance_snapped(&self, nav: &NavGrid, x: f32, y: f32) -> (f32, bool) {
        let d = self.distance(nav, x, y);
        if d.is_finite() {
            return (d, false);
        }
        let g = nav.grid;
        let mut best = f32::INFINITY;
        let k = (2.0 / g.res).ceil() as isize;
        let Some((r0, c0)) = g.cell_of(
            x.clamp(g.origin[0], g.origin[0] + g.cols as f32 * g.res - 1e-3),
            y.clamp(g.origin[1], g.origin[1] + g.rows as f32 * g.res - 1e-3),
        ) else {
            return (best, true);
        };
        for dr in -k..=k {
            for dc in -k..=k {
                let (r, c) = (r0 as isize + dr, c0 as isize + dc);
                if r < 0 || c < 0 || r >= g.rows as isize || c >= g.cols as isize {
                    continue;
                }
                let i = g.index(r as usize, c as usize);
                if !nav.free[i] || !self.dist[i].is_finite() {
                    continue;
                }
                let [cx, cy] = g.center(r as usize, c as usize);
                let off = (cx - x).hypot(cy - y);
                if off <= 2.0 {
                    best = best.min(self.dist[i] + off);
                }
            }
        }
        (best, true)
    }

    pub fn success(&self, nav: &NavGrid, x: f32, y: f32) -> bool {
        let d = self.distance(nav, x, y);
        match self.kind {
            EpisodeKind::Vln => d <= EpisodeKind::Vln.success_radius(),
            _ => d == 0.0,
        }
    }
}

/// Free cells within `radius` of `o`'s footprint with no wall on the straight line to it.
pub fn view_cells(house: &House, o: &crate::house::Object, radius: f32) -> Vec<usize> {
    let g = house.grid;
    let mut out = Vec::new();
    let (x0, y0, x1, y1) = (
        o.min[0] - radius,
        o.min[1] - radius,
        o.max[0] + radius,
        o.max[1] + radius,
    );
    let (Some((r0, c0)), Some((r1, c1))) = (
        g.cell_of(x0.max(g.origin[0]), y0.max(g.origin[1])),
        g.cell_of(
            x1.min(g.origin[0] + g.cols as f32 * g.res - 1e-3),
            y1.min(g.origin[1] + g.rows as f32 * g.res - 1e-3),
        ),
    ) else {
        return out;
    };
    for r in r0..=r1 {
        for c in c0..=c1 {
            let i = g.index(r, c);
            if !house.nav.free[i] {
                continue;
            }
            let [x, y] = g.center(r, c);
            if o.distance_2d(x, y) > radius {
                continue;
            }
            // Nearest point of the footprint, then walk the segment looking for a wall cell.
            let (px, py) = (x.clamp(o.min[0], o.max[0]), y.clamp(o.min[1], o.max[1]));
            let n = ((px - x).hypot(py - y) / 0.025).ceil() as usize;
            let clear = (0..=n).all(|k| {
                let t = k as f32 / n.max(1) as f32;
                g.index_of(x + (px - x) * t, y + (py - y) * t)
                    .is_none_or(|j| house.cells[j] != WALL)
            });
            if clear {
                out.push(i);
            }
        }
    }
    out
}

fn salient(o: &crate::house::Object) -> bool {
    o.on.is_none() && CATEGORIES[o.category].placement != Placement::OnSupport
}

impl Suite {
    /// Parses a suite name.
    fn plan(name: &str) -> Result<SuitePlan, SimError> {
        let unknown = || SimError::UnknownSuite(name.to_string());
        let (task, set) = name.split_once('-').ok_or_else(unknown)?;
        let kind = match task {
            "objnav" => EpisodeKind::Objnav,
            "vln" => EpisodeKind::Vln,
            "ddn" => EpisodeKind::Ddn,
            _ => return Err(unknown()),
        };
        let (houses, per_house, split, hard, salt) = match set {
            "mini" => (3, 1, Split::Train, false, 0),
            "train" => (10, 5, Split::Train, true, 17_000_000_017),
            "val" => (10, 5, Split::Val, true, 29_000_000_029),
            "template" => (10, 5, Split::Template, false, 0),
            _ => return Err(unknown()),
        };
        Ok(SuitePlan {
            kind,
            houses,
            per_house,
            split,
            hard,
            salt,
        })
    }

    /// What `asked` means for this suite: `auto` resolved by [`Suite::default_perception`].
    pub fn perception(
        &self,
        asked: crate::detector::PerceptionMode,
    ) -> crate::detector::PerceptionMode {
        match asked {
            crate::detector::PerceptionMode::Auto => self.default_perception(),
            m => m,
        }
    }

    /// The perception a run of this suite uses unless told otherwise: the detector model for the
    /// train and val families, ground truth for `*-mini` and `*-template`.
    pub fn default_perception(&self) -> crate::detector::PerceptionMode {
        use crate::detector::PerceptionMode;
        match (self.split, self.suite.ends_with("-mini")) {
            (Split::Template, _) | (_, true) => PerceptionMode::Gt,
            _ => PerceptionMode::Detector,
        }
    }

    /// The house spec of this suite's houses (`[house]` or `[hard_house]`).
    pub fn house_spec<'a>(&self, cfg: &'a SimConfig) -> &'a crate::config::HouseSpec {
        match self.houses {
            Houses::Standard => &cfg.house,
            Houses::Hard => &cfg.hard_house,
        }
    }

    /// Generates the named suite from `seed`.
    pub fn generate(name: &str, seed: u64, cfg: &SimConfig) -> Result<Suite, SimError> {
        let plan = Self::plan(name)?;
        let (kind, houses, per_house) = (plan.kind, plan.houses, plan.per_house);
        let spec = if plan.hard {
            &cfg.hard_house
        } else {
            &cfg.house
        };
        let mut episodes = Vec::new();
        let mut attempt = 0u64;
        let mut h = 0;
        while h < houses {
            let house_seed = derive_seed(seed, plan.salt + (kind as u64 + 1) * 1_000_003 + attempt);
            attempt += 1;
            let house = House::generate(house_seed, spec, cfg.robot.radius_m);
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(house_seed, 0x45504953));
            // Wording draws come from their own stream: the episodes of a house are the same
            // whatever the phrasing.
            let mut words = ChaCha8Rng::seed_from_u64(derive_seed(house_seed, 0x574f524453));
            let mut made = Vec::new();
            for _ in 0..per_house * 20 {
                if made.len() == per_house {
                    break;
                }
                let id = format!("{name}-{:03}", episodes.len() + made.len());
                if let Some(ep) = make_episode(&mut rng, &mut words, &house, kind, plan.split, &id)
                {
                    made.push(ep);
                }
            }
            if made.len() == per_house {
                episodes.extend(made);
                h += 1;
            }
            if attempt > 10 * houses as u64 + 10 {
                break;
            }
        }
        Ok(Suite {
            suite: name.to_string(),
            seed,
            split: plan.split,
            houses: if plan.hard {
                Houses::Hard
            } else {
                Houses::Standard
            },
            episodes,
        })
    }

    /// Reads a suite file. Each episode is read on its own, so an error names the episode id and
    /// the field; use [`Suite::validate`] for what needs the houses.
    pub fn load(file: &Path) -> Result<Suite, SimError> {
        let text = std::fs::read_to_string(file).map_err(|source| SimError::Io {
            file: file.to_path_buf(),
            reason: source,
        })?;
        Self::from_json(&text, file)
    }

    /// Parses a suite from its JSON text; `file` names it in errors (as [`Suite::load`]).
    pub fn from_json(text: &str, file: &Path) -> Result<Suite, SimError> {
        let malformed = |message: String| SimError::Malformed {
            file: file.to_path_buf(),
            message,
        };
        let mut v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| malformed(e.to_string()))?;
        let raw = match v.get_mut("episodes").map(serde_json::Value::take) {
            Some(serde_json::Value::Array(a)) => a,
            Some(_) => return Err(malformed("`episodes` is not an array".into())),
            None => return Err(malformed("missing field `episodes`".into())),
        };
        v["episodes"] = serde_json::Value::Array(Vec::new());
        let mut s: Suite = serde_json::from_value(v).map_err(|e| malformed(e.to_string()))?;
        for (i, e) in raw.into_iter().enumerate() {
            let id = e
                .get("id")
                .and_then(|x| x.as_str())
                .map_or_else(|| format!("#{i}"), str::to_string);
            let ep: Episode = serde_json::from_value(e)
                .map_err(|err| malformed(format!("episode {id}: {err}")))?;
            let finite = |field: &str, ok: bool| {
                if ok {
                    Ok(())
                } else {
                    Err(malformed(format!(
                        "episode {id}: field `{field}` must be finite"
                    )))
                }
            };
            finite("start", ep.start.iter().all(|v| v.is_finite()))?;
            finite(
                "goal.radius_m",
                ep.goal.radius_m.is_finite() && ep.goal.radius_m > 0.0,
            )?;
            finite("geodesic_m", ep.geodesic_m.is_finite())?;
            if let Some(c) = ep.goal.categories.iter().find(|c| !category_known(c)) {
                return Err(malformed(format!(
                    "episode {id}: field `goal.categories`: unknown category `{c}`"
                )));
            }
            s.episodes.push(ep);
        }
        Ok(s)
    }

    /// Checks every episode against its house: goal instances exist and are of the goal
    /// categories, the start is on free floor and the goal is reachable from it. Errors name the
    /// episode id and the field.
    pub fn validate(&self, cfg: &SimConfig) -> Result<(), SimError> {
        let spec = self.house_spec(cfg);
        let mut houses: std::collections::HashMap<u64, House> = Default::default();
        for ep in &self.episodes {
            let bad = |m: String| SimError::BadEpisode {
                id: ep.id.clone(),
                message: m,
            };
            let house = houses
                .entry(ep.house_seed)
                .or_insert_with(|| House::generate(ep.house_seed, spec, cfg.robot.radius_m));
            for &k in &ep.goal.instances {
                let o = house.objects.get(k).ok_or_else(|| {
                    bad(format!(
                        "field `goal.instances`: house {} has no object {k}",
                        ep.house_seed
                    ))
                })?;
                if ep.kind != EpisodeKind::Vln && !ep.goal.categories.iter().any(|c| c == o.name())
                {
                    return Err(bad(format!(
                        "field `goal.instances`: object {k} is a {}, not one of {:?}",
                        o.name(),
                        ep.goal.categories
                    )));
                }
            }
            if !house.nav.is_free_at(ep.start[0], ep.start[1]) {
                return Err(bad(format!(
                    "field `start`: ({:.2}, {:.2}) is not on free floor",
                    ep.start[0], ep.start[1]
                )));
            }
            let field = GoalField::new(ep, house)?;
            if !field
                .distance(&house.nav, ep.start[0], ep.start[1])
                .is_finite()
            {
                return Err(bad(
                    "field `goal`: the goal is unreachable from the start".into()
                ));
            }
        }
        Ok(())
    }
}

/// A random start for `field`: free, reachable, at least `min_m` from the goal.
fn pick_start(
    rng: &mut ChaCha8Rng,
    house: &House,
    field: &GoalField,
    min_m: f32,
    max_m: f32,
) -> Option<([f32; 3], f32)> {
    let cand: Vec<usize> = (0..house.grid.len())
        .filter(|&i| {
            house.nav.free[i]
                && field.dist[i].is_finite()
                && field.dist[i] >= min_m
                && field.dist[i] <= max_m
        })
        .collect();
    if cand.is_empty() {
        return None;
    }
    let i = cand[rng.random_range(0..cand.len())];
    let (r, c) = house.grid.cell(i);
    let [x, y] = house.grid.center(r, c);
    let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
    Some(([x, y, yaw], field.dist[i]))
}

fn make_episode(
    rng: &mut ChaCha8Rng,
    words: &mut ChaCha8Rng,
    house: &House,
    kind: EpisodeKind,
    split: Split,
    id: &str,
) -> Option<Episode> {
    let (instruction, categories_, instances, point) = match kind {
        EpisodeKind::Objnav => {
            let present: Vec<&str> = OBJNAV_GOALS
                .iter()
                .copied()
                .filter(|g| house.instances_of(g).count() > 0)
                .collect();
            let cat = *present.get(rng.random_range(0..present.len().max(1)))?;
            let inst: Vec<usize> = house.instances_of(cat).map(|o| o.id).collect();
            (
                crate::phrasing::objnav_instruction(words, cat, split),
                vec![cat.to_string()],
                inst,
                None,
            )
        }
        EpisodeKind::Ddn => {
            let bank = crate::demands::bank(split);
            let demand = bank[rng.random_range(0..bank.len())];
            let present: Vec<&str> = demand
                .satisfied_by
                .iter()
                .copied()
                .filter(|c| house.instances_of(c).count() > 0)
                .collect();
            if present.is_empty() {
                return None;
            }
            let inst: Vec<usize> = house
                .objects
                .iter()
                .filter(|o| present.contains(&o.name()))
                .map(|o| o.id)
                .collect();
            (
                demand.text.to_string(),
                present.iter().map(|s| s.to_string()).collect(),
                inst,
                None,
            )
        }
        EpisodeKind::Vln => return make_vln(rng, words, house, split, id),
    };
    let mut ep = Episode {
        id: id.to_string(),
        kind,
        house_seed: house.seed,
        instruction,
        start: [0.0; 3],
        goal: Goal {
            categories: categories_,
            instances,
            point,
            radius_m: kind.success_radius(),
        },
        geodesic_m: 0.0,
    };
    let field = GoalField::new(&ep, house).ok()?;
    let (start, l) = pick_start(rng, house, &field, 2.0, 30.0)?;
    ep.start = start;
    ep.geodesic_m = l;
    Some(ep)
}

fn angle_of(a: [f32; 2], b: [f32; 2]) -> f32 {
    (b[1] - a[1]).atan2(b[0] - a[0])
}

fn turn_of(delta: f32) -> Option<Turn> {
    let d = crate::wrap_angle(delta).to_degrees();
    if !(-135.0..=135.0).contains(&d) {
        Some(Turn::Around)
    } else if d > 45.0 {
        Some(Turn::Left)
    } else if d < -45.0 {
        Some(Turn::Right)
    } else {
        None
    }
}

fn make_vln(
    rng: &mut ChaCha8Rng,
    words: &mut ChaCha8Rng,
    house: &House,
    split: Split,
    id: &str,
) -> Option<Episode> {
    let goals: Vec<&crate::house::Object> = house.objects.iter().filter(|o| salient(o)).collect();
    let goal_obj = *goals.get(rng.random_range(0..goals.len().max(1)))?;
    // Goal point: the free, visible cell nearest the goal object.
    let view = view_cells(house, goal_obj, 1.0);
    let gi = *view.iter().min_by(|&&a, &&b| {
        let (ra, ca) = house.grid.cell(a);
        let (rb, cb) = house.grid.cell(b);
        let [xa, ya] = house.grid.center(ra, ca);
        let [xb, yb] = house.grid.center(rb, cb);
        goal_obj
            .distance_2d(xa, ya)
            .total_cmp(&goal_obj.distance_2d(xb, yb))
            .then(a.cmp(&b))
    })?;
    let (gr, gc) = house.grid.cell(gi);
    let point = house.grid.center(gr, gc);
    let mut ep = Episode {
        id: id.to_string(),
        kind: EpisodeKind::Vln,
        house_seed: house.seed,
        instruction: String::new(),
        start: [0.0; 3],
        goal: Goal {
            categories: vec![goal_obj.name().to_string()],
            instances: vec![goal_obj.id],
            point: Some(point),
            radius_m: EpisodeKind::Vln.success_radius(),
        },
        geodesic_m: 0.0,
    };
    let field = GoalField::new(&ep, house).ok()?;
    let goal_room = house.room_at(point[0], point[1]).or(Some(goal_obj.room))?;
    // Start in another room, 4-20 m away.
    let mut start = None;
    for _ in 0..20 {
        let s = pick_start(rng, house, &field, 4.0, 20.0)?;
        if house
            .room_at(s.0[0], s.0[1])
            .is_some_and(|r| r != goal_room)
        {
            start = Some(s);
            break;
        }
    }
    let (start, l) = start?;
    ep.start = start;
    ep.geodesic_m = l;
    let parts = describe_path(house, &field, start, goal_obj)?;
    ep.instruction = crate::phrasing::vln_instruction(words, &parts, split)?;
    let _ = goal_room;
    Some(ep)
}

/// The clauses of the step-by-step instruction for the shortest path from `start`, grouped as they
/// are said (a turn with the room clause that follows it).
fn describe_path(
    house: &House,
    field: &GoalField,
    start: [f32; 3],
    goal: &crate::house::Object,
) -> Option<Vec<Vec<Clause>>> {
    let g = house.grid;
    let si = house.nav.nearest_free(start[0], start[1], 0.3)?;
    let cells = house.nav.descend(&field.dist, si, 1000.0);
    let pts: Vec<[f32; 2]> = cells
        .iter()
        .map(|&i| {
            let (r, c) = g.cell(i);
            g.center(r, c)
        })
        .collect();
    let rooms_at: Vec<Option<usize>> = pts.iter().map(|p| house.room_at(p[0], p[1])).collect();
    // Room sequence with the index where each room is entered.
    let mut seq: Vec<(usize, usize)> = Vec::new();
    for (k, r) in rooms_at.iter().enumerate() {
        if let Some(r) = r {
            if seq.last().is_none_or(|&(last, _)| last != *r) {
                seq.push((*r, k));
            }
        }
    }
    let at = |k: usize, ahead: f32| -> [f32; 2] {
        // The point `ahead` metres further along the path (or the last).
        let mut acc = 0.0;
        let mut j = k;
        while j + 1 < pts.len() && acc < ahead {
            acc += (pts[j + 1][0] - pts[j][0]).hypot(pts[j + 1][1] - pts[j][1]);
            j += 1;
        }
        pts[j]
    };
    let behind = |k: usize, back: f32| -> [f32; 2] {
        let mut acc = 0.0;
        let mut j = k;
        while j > 0 && acc < back {
            acc += (pts[j][0] - pts[j - 1][0]).hypot(pts[j][1] - pts[j - 1][1]);
            j -= 1;
        }
        pts[j]
    };
    let mut parts: Vec<Vec<Clause>> = Vec::new();
    if let Some(t) = turn_of(angle_of(pts[0], at(0, 1.0)) - start[2]) {
        parts.push(vec![Clause::Turn(t)]);
    }
    if seq.len() > 1 {
        let room = house.rooms[seq[0].0].kind.name().to_string();
        parts.push(vec![Clause::Exit(room)]);
    }
    let mut used: Vec<usize> = vec![goal.id];
    for (n, &(room, k)) in seq.iter().enumerate().skip(1) {
        let before = angle_of(behind(k, 0.8), pts[k]);
        let after = angle_of(pts[k], at(k, 1.5));
        let last = n + 1 == seq.len();
        let kind = house.rooms[room].kind;
        // Two rooms of one type in a row: "the next bedroom".
        let next = house.rooms[seq[n - 1].0].kind == kind;
        let name = kind.name().to_string();
        let mut part: Vec<Clause> = turn_of(after - before)
            .map(Clause::Turn)
            .into_iter()
            .collect();
        part.push(if last {
            Clause::Enter { room: name, next }
        } else {
            Clause::Through { room: name, next }
        });
        parts.push(part);
        // A landmark passed in this room: the largest salient object within 1.2 m of the path.
        let end = seq.get(n + 1).map_or(pts.len(), |s| s.1);
        let lm = house
            .objects
            .iter()
            .filter(|o| o.room == room && salient(o) && !used.contains(&o.id))
            .filter(|o| pts[k..end].iter().any(|p| o.distance_2d(p[0], p[1]) < 1.2))
            .max_by(|a, b| {
                let area =
                    |o: &&crate::house::Object| (o.max[0] - o.min[0]) * (o.max[1] - o.min[1]);
                area(a).total_cmp(&area(b)).then(b.id.cmp(&a.id))
            });
        if let Some(o) = lm {
            if !(last && o.name() == goal.name()) {
                parts.push(vec![Clause::Pass(o.name().to_string())]);
                used.push(o.id);
            }
        }
    }
    parts.push(vec![Clause::Stop(goal.name().to_string())]);
    Some(parts)
}

/// Every category name (for checks).
pub fn category_known(name: &str) -> bool {
    categories::index_of(name).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mini_suites_are_deterministic_reachable_and_well_formed() {
        let cfg = SimConfig::default();
        for name in ["objnav-mini", "vln-mini", "ddn-mini"] {
            let a = Suite::generate(name, 7, &cfg).unwrap();
            let b = Suite::generate(name, 7, &cfg).unwrap();
            assert_eq!(a, b);
            assert_eq!(a.episodes.len(), 3, "{name}");
            for ep in &a.episodes {
                let house = House::generate(ep.house_seed, &cfg.house, cfg.robot.radius_m);
                let field = GoalField::new(ep, &house).unwrap();
                let d = field.distance(&house.nav, ep.start[0], ep.start[1]);
                assert!(
                    d.is_finite() && (d - ep.geodesic_m).abs() < 1e-4,
                    "{}: {d}",
                    ep.id
                );
                assert!(
                    !field.success(&house.nav, ep.start[0], ep.start[1])
                        || ep.kind == EpisodeKind::Vln
                );
                assert!(ep.instruction.ends_with(['.', '?']), "{}", ep.instruction);
                for c in &ep.goal.categories {
                    assert!(category_known(c));
                }
                if ep.kind == EpisodeKind::Vln {
                    let goal = ep.goal.categories[0].replace('_', " ");
                    assert!(ep.instruction.contains(&goal), "{}", ep.instruction);
                }
            }
        }
        let t = Suite::generate("vln-template", 7, &cfg).unwrap();
        for ep in &t.episodes[..5] {
            assert!(
                ep.instruction.contains("stop next to the"),
                "{}",
                ep.instruction
            );
            assert!(
                ep.instruction.to_lowercase().contains("exit the"),
                "{}",
                ep.instruction
            );
        }
        let other = Suite::generate("objnav-mini", 8, &cfg).unwrap();
        assert_ne!(other, Suite::generate("objnav-mini", 7, &cfg).unwrap());
        for bad in ["objnav-huge", "objnav", "walk-val"] {
            assert!(matches!(
                Suite::generate(bad, 1, &cfg),
                Err(SimError::UnknownSuite(_))
            ));
        }
    }

    #[test]
    fn train_and_val_share_no_house_and_no_phrasing() {
        let cfg = SimConfig::default();
        for task in ["objnav", "vln", "ddn"] {
            let train = Suite::generate(&format!("{task}-train"), 2024, &cfg).unwrap();
            let val = Suite::generate(&format!("{task}-val"), 2024, &cfg).unwrap();
            assert_eq!(
                (train.episodes.len(), val.episodes.len()),
                (50, 50),
                "{task}"
            );
            assert_eq!((train.split, val.split), (Split::Train, Split::Val));
            for v in &val.episodes {
                assert!(train.episodes.iter().all(|t| t.house_seed != v.house_seed));
                assert!(
                    train
                        .episodes
                        .iter()
                        .all(|t| t.instruction != v.instruction),
                    "{}",
                    v.instruction
                );
            }
            assert_eq!(
                val.default_perception(),
                crate::detector::PerceptionMode::Detector
            );
        }
        for ep in &Suite::generate("ddn-val", 2024, &cfg).unwrap().episodes {
            assert!(crate::demands::VAL.iter().any(|d| d.text == ep.instruction));
        }
    }

    #[test]
    fn harder_houses_have_more_rooms_and_distractors() {
        let cfg = SimConfig::default();
        let val = Suite::generate("objnav-val", 2024, &cfg).unwrap();
        let mut seeds: Vec<u64> = val.episodes.iter().map(|e| e.house_seed).collect();
        seeds.dedup();
        let (mut misplaced, mut objects) = (0, 0);
        for s in seeds {
            let h = House::generate(s, &cfg.hard_house, cfg.robot.radius_m);
            assert!((8..=12).contains(&h.rooms.len()), "{} rooms", h.rooms.len());
            assert!(h.instances_of("chair").count() + h.instances_of("armchair").count() >= 2);
            // An object is out of place when its room type's priors do not list it.
            for o in &h.objects {
                objects += 1;
                misplaced += !h.rooms[o.room].kind.usually_has(o.name()) as usize;
            }
        }
        assert!(
            misplaced * 20 > objects,
            "{misplaced} of {objects} objects out of place"
        );
    }

    #[test]
    fn suite_files_name_the_episode_and_field() {
        let cfg = SimConfig::default();
        let dir = std::env::temp_dir().join(format!("suite-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let s = Suite::generate("objnav-mini", 3, &cfg).unwrap();
        let mut v = serde_json::to_value(&s).unwrap();
        let write = |v: &serde_json::Value| {
            let f = dir.join("s.json");
            std::fs::write(&f, v.to_string()).unwrap();
            f
        };
        let ok = Suite::load(&write(&v)).unwrap();
        ok.validate(&cfg).unwrap();
        v["episodes"][1]["goal"]["categories"][0] = "sofaa".into();
        let e = Suite::load(&write(&v)).unwrap_err().to_string();
        assert!(
            e.contains("objnav-mini-001") && e.contains("goal.categories") && e.contains("sofaa"),
            "{e}"
        );
        v["episodes"][1]["goal"]["categories"][0] = s.episodes[1].goal.categories[0].clone().into();
        v["episodes"][2]["start"] = serde_json::json!([1.0, "x", 0.0]);
        let e = Suite::load(&write(&v)).unwrap_err().to_string();
        assert!(e.contains("objnav-mini-002"), "{e}");
        v["episodes"][2]["start"] = serde_json::json!([-50.0, -50.0, 0.0]);
        let bad = Suite::load(&write(&v)).unwrap();
        let e = bad.validate(&cfg).unwrap_err().to_string();
        assert!(e.contains("objnav-mini-002") && e.contains("start"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
