//! Episodes for the three instruction types, generated from seeds and saved as JSON.
//!
//! - **ObjNav**: "Find the <category>." for one of the six HM3D goal categories present in the house;
//!   success within 1.0 m of any instance.
//! - **VLN**: step-by-step instructions written from the shortest path between a start and a goal
//!   point next to a piece of furniture in another room: the rooms left and entered, the turns at the
//!   doors, landmarks passed within 1.2 m, and where to stop ("Exit the bedroom, turn left, walk past
//!   the sofa and stop next to the fridge."); success within 3.0 m (geodesic) of the goal point.
//! - **DDN**: a demand ("I am thirsty.") with every category in the house that satisfies it; success
//!   within 1.5 m of any satisfying instance.
//!
//! Start poses are free cells with a finite geodesic distance to the goal of at least 2 m, so every
//! goal is reachable. Suites: `*-mini` (3 episodes in 3 houses, for CI) and `*-val` (50 episodes in
//! 10 houses); the suite seed derives every house and episode, so another seed is a fresh held-out set.

use crate::categories::{self, Placement, CATEGORIES, DEMANDS, OBJNAV_GOALS};
use crate::config::SimConfig;
use crate::house::{House, WALL};
use crate::navgrid::NavGrid;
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
    pub episodes: Vec<Episode>,
}

pub const SUITES: [&str; 6] = [
    "objnav-mini",
    "vln-mini",
    "ddn-mini",
    "objnav-val",
    "vln-val",
    "ddn-val",
];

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

fn readable(name: &str) -> String {
    name.replace('_', " ")
}

fn salient(o: &crate::house::Object) -> bool {
    o.on.is_none() && CATEGORIES[o.category].placement != Placement::OnSupport
}

impl Suite {
    /// Parses a suite name into (kind, houses, episodes per house).
    fn plan(name: &str) -> Result<(EpisodeKind, usize, usize), SimError> {
        Ok(match name {
            "objnav-mini" => (EpisodeKind::Objnav, 3, 1),
            "vln-mini" => (EpisodeKind::Vln, 3, 1),
            "ddn-mini" => (EpisodeKind::Ddn, 3, 1),
            "objnav-val" => (EpisodeKind::Objnav, 10, 5),
            "vln-val" => (EpisodeKind::Vln, 10, 5),
            "ddn-val" => (EpisodeKind::Ddn, 10, 5),
            other => return Err(SimError::UnknownSuite(other.to_string())),
        })
    }

    /// Generates the named suite from `seed`.
    pub fn generate(name: &str, seed: u64, cfg: &SimConfig) -> Result<Suite, SimError> {
        let (kind, houses, per_house) = Self::plan(name)?;
        let mut episodes = Vec::new();
        let mut attempt = 0u64;
        let mut h = 0;
        while h < houses {
            let house_seed = derive_seed(seed, (kind as u64 + 1) * 1_000_003 + attempt);
            attempt += 1;
            let house = House::generate(house_seed, &cfg.house, cfg.robot.radius_m);
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(house_seed, 0x45504953));
            let mut made = Vec::new();
            for _ in 0..per_house * 20 {
                if made.len() == per_house {
                    break;
                }
                let id = format!("{name}-{:03}", episodes.len() + made.len());
                if let Some(ep) = make_episode(&mut rng, &house, kind, &id) {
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
            episodes,
        })
    }

    pub fn load(file: &Path) -> Result<Suite, SimError> {
        let text = std::fs::read_to_string(file).map_err(|source| SimError::Io {
            file: file.to_path_buf(),
            reason: source,
        })?;
        let s: Suite = serde_json::from_str(&text).map_err(|e| SimError::Malformed {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        for ep in &s.episodes {
            let ok = ep.start.iter().all(|v| v.is_finite())
                && ep.goal.radius_m.is_finite()
                && ep.goal.radius_m > 0.0;
            if !ok {
                return Err(SimError::Malformed {
                    file: file.to_path_buf(),
                    message: format!("episode {}: start and goal radius must be finite", ep.id),
                });
            }
        }
        Ok(s)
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
    house: &House,
    kind: EpisodeKind,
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
                format!("Find the {}.", readable(cat)),
                vec![cat.to_string()],
                inst,
                None,
            )
        }
        EpisodeKind::Ddn => {
            let (demand, cats) = DEMANDS[rng.random_range(0..DEMANDS.len())];
            let present: Vec<&str> = cats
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
                demand.to_string(),
                present.iter().map(|s| s.to_string()).collect(),
                inst,
                None,
            )
        }
        EpisodeKind::Vln => return make_vln(rng, house, id),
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

fn turn_phrase(delta: f32) -> Option<&'static str> {
    let d = crate::wrap_angle(delta).to_degrees();
    if !(-135.0..=135.0).contains(&d) {
        Some("turn around")
    } else if d > 45.0 {
        Some("turn left")
    } else if d < -45.0 {
        Some("turn right")
    } else {
        None
    }
}

fn make_vln(rng: &mut ChaCha8Rng, house: &House, id: &str) -> Option<Episode> {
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
    ep.instruction = describe_path(house, &field, start, goal_obj, goal_room)?;
    Some(ep)
}

/// Writes the step-by-step instruction for the shortest path from `start`.
fn describe_path(
    house: &House,
    field: &GoalField,
    start: [f32; 3],
    goal: &crate::house::Object,
    goal_room: usize,
) -> Option<String> {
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
    let mut parts: Vec<String> = Vec::new();
    if let Some(t) = turn_phrase(angle_of(pts[0], at(0, 1.0)) - start[2]) {
        parts.push(t.to_string());
    }
    if seq.len() > 1 {
        parts.push(format!("exit the {}", house.rooms[seq[0].0].kind.name()));
    }
    let mut used: Vec<usize> = vec![goal.id];
    for (n, &(room, k)) in seq.iter().enumerate().skip(1) {
        let before = angle_of(behind(k, 0.8), pts[k]);
        let after = angle_of(pts[k], at(k, 1.5));
        let last = n + 1 == seq.len();
        let kind = house.rooms[room].kind;
        // Two rooms of one type in a row: "the next bedroom".
        let name = if house.rooms[seq[n - 1].0].kind == kind {
            format!("next {}", kind.name())
        } else {
            kind.name().to_string()
        };
        let turn = turn_phrase(after - before);
        match (turn, last) {
            (Some(t), true) => parts.push(format!("{t} and enter the {name}")),
            (None, true) => parts.push(format!("enter the {name}")),
            (Some(t), false) => parts.push(format!("{t} and walk through the {name}")),
            (None, false) => parts.push(format!("walk through the {name}")),
        }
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
                parts.push(format!("walk past the {}", readable(o.name())));
                used.push(o.id);
            }
        }
    }
    let _ = goal_room;
    parts.push(format!("stop next to the {}", readable(goal.name())));
    let n = parts.len();
    let mut text = String::new();
    for (i, p) in parts.iter().enumerate() {
        if i > 0 {
            text.push_str(if i + 1 == n { " and " } else { ", " });
        }
        text.push_str(p);
    }
    let mut chars = text.chars();
    let first = chars.next()?.to_uppercase().collect::<String>();
    Some(format!("{first}{}.", chars.as_str()))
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
                assert!(ep.instruction.ends_with('.'), "{}", ep.instruction);
                for c in &ep.goal.categories {
                    assert!(category_known(c));
                }
                if ep.kind == EpisodeKind::Vln {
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
            }
        }
        let other = Suite::generate("objnav-mini", 8, &cfg).unwrap();
        assert_ne!(other, Suite::generate("objnav-mini", 7, &cfg).unwrap());
        assert!(matches!(
            Suite::generate("objnav-huge", 1, &cfg),
            Err(SimError::UnknownSuite(_))
        ));
    }
}
