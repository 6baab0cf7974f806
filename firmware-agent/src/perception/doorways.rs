//! Doorways found in the map's own geometry, so `Enter` / `Exit` (Approach + `doorway`) work
//! with any detector: no common one has a door class.
//!
//! A **doorway** is a navigable gap of `min_width_m`–`max_width_m` in a line of obstacle cells,
//! joining two open regions. Along every row and every column of the seen window, each maximal run
//! of navigable cells `[a, b]` is a candidate when:
//! 1. the cells just outside it, `a − 1` and `b + 1`, are obstacles, and the obstacle continues
//!    for `jamb_m` beyond each end along the line (a wall, not two chair legs nor the end faces
//!    of a corridor's walls), and is thin across it: at `a − 1` and `b + 1` the obstacle spans at
//!    most `max_depth_m` across the line (a wall, not the side of a sofa or a bed);
//! 2. its width `(b − a + 1) · res` is in `[min_width_m, max_width_m]`;
//! 3. the passage through it is open: every cell from `clearance_m` on one side of the line to
//!    `clearance_m` on the other, through the gap's middle, is navigable;
//! 4. it is a constriction: at `clearance_m` on both sides, the free run through the middle is
//!    wider than the gap by more than `widen_m` (a corridor of the same width is not a door, nor
//!    a gap between furniture and a wall that opens on one side only).
//!
//! Candidates on consecutive lines whose gaps overlap by half are one doorway (a wall is a few
//! cells thick); one spanning more than `max_depth_m` across the line is a narrow corridor and is
//! dropped. A doorway becomes a `doorway` object owning its jamb cells (obstacles already, so
//! nothing about navigability changes; the semantic map then points at the gap between them),
//! merged into the `doorway` instance that already owns one of those cells, anchored at the gap's
//! centre (once the robot has been within 0.3 m of it, the doorway is passed and no longer a
//! landmark: `Enter` / `Exit` then head for the next one). All buffers are sized
//! in [`DoorwayFinder::new`]; with them full the search stops and the overflow is counted.

use crate::map::{CellClass, LabelId, WorldMap};
use crate::params::{count_in_range, in_range, ParamError, Params};

/// The label doorway objects get (the landmark `Enter` / `Exit` are rewritten to).
pub const DOORWAY: &str = "doorway";

/// `[perception.doorways]`.
#[derive(Debug, Clone, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DoorwayConfig {
    pub enabled: bool,
    pub min_width_m: f32,
    pub max_width_m: f32,
    /// Open space needed on both sides of the wall, through the gap.
    pub clearance_m: f32,
    /// Wall needed beyond each side of the gap, along the wall.
    pub jamb_m: f32,
    /// A gap running longer than this across the wall is a corridor.
    pub max_depth_m: f32,
    /// At `clearance_m` on each side the free run through the gap's middle is wider than the
    /// gap by more than this (open space on both sides, not a channel).
    pub widen_m: f32,
    /// Search the map every this many observed frames.
    pub every_frames: u32,
}

impl Default for DoorwayConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_width_m: 0.6,
            max_width_m: 1.2,
            clearance_m: 0.4,
            jamb_m: 0.25,
            max_depth_m: 0.5,
            widen_m: 0.1,
            every_frames: 10,
        }
    }
}

impl Params for DoorwayConfig {
    fn validate(&self) -> Result<(), ParamError> {
        in_range("min_width_m", self.min_width_m, 0.1, 5.0)?;
        in_range("max_width_m", self.max_width_m, self.min_width_m, 5.0)?;
        in_range("clearance_m", self.clearance_m, 0.0, 5.0)?;
        in_range("jamb_m", self.jamb_m, 0.0, 2.0)?;
        in_range("max_depth_m", self.max_depth_m, 0.0, 5.0)?;
        in_range("widen_m", self.widen_m, 0.0, 5.0)?;
        count_in_range("every_frames", self.every_frames as usize, 1, 100_000)
    }
}

/// One doorway: its centre (world metres), width, and whether its wall runs along the grid's
/// columns (`along_rows`: the gap was found scanning a row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Doorway {
    pub center: [f32; 2],
    pub width_m: f32,
    pub along_rows: bool,
}

/// A candidate: free run `[a, b]` on `line` (a row, or a column).
#[derive(Debug, Clone, Copy)]
struct Gap {
    line: u32,
    a: u32,
    b: u32,
}

/// Counters of one search.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DoorwayStats {
    pub searches: u64,
    pub candidates: u64,
    pub doorways: u64,
    /// Candidates or doorways beyond the preallocated buffers.
    pub overflow: u64,
}

/// The search and its buffers.
#[derive(Debug, Clone)]
pub struct DoorwayFinder {
    pub cfg: DoorwayConfig,
    gaps: Vec<Gap>,
    /// Cluster of each gap, and the clusters' sums.
    cluster_of: Vec<u16>,
    clusters: Vec<Cluster>,
    found: Vec<Doorway>,
    /// Jamb cells (grid indices) of each found doorway, `found.len()` runs in `jambs`.
    jambs: Vec<u32>,
    jamb_runs: Vec<(u32, u32)>,
    pub stats: DoorwayStats,
}

const MAX_GAPS: usize = 4096;
const MAX_DOORWAYS: usize = 64;

impl DoorwayFinder {
    pub fn new(cfg: &DoorwayConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            gaps: Vec::with_capacity(MAX_GAPS),
            cluster_of: Vec::with_capacity(MAX_GAPS),
            clusters: Vec::with_capacity(MAX_GAPS),
            found: Vec::with_capacity(MAX_DOORWAYS),
            jambs: Vec::with_capacity(MAX_GAPS * 8),
            jamb_runs: Vec::with_capacity(MAX_DOORWAYS),
            stats: DoorwayStats::default(),
        }
    }

    pub fn bytes(&self) -> usize {
        self.gaps.capacity() * std::mem::size_of::<Gap>()
            + self.cluster_of.capacity() * 2
            + self.clusters.capacity() * std::mem::size_of::<Cluster>()
            + self.found.capacity() * std::mem::size_of::<Doorway>()
            + self.jambs.capacity() * 4
            + self.jamb_runs.capacity() * 8
    }

    /// The doorways of the last search.
    pub fn doorways(&self) -> &[Doorway] {
        &self.found
    }

    /// Searches `map` and gives each doorway's jamb cells to a `doorway` instance (made or
    /// reused); `frame` is the frame counter the instances are stamped with.
    pub fn update(&mut self, map: &mut WorldMap, frame: u32) {
        self.search(map);
        let Some(label) = map.labels.intern(DOORWAY) else {
            map.overflow.labels_refused += 1;
            return;
        };
        for k in 0..self.found.len() {
            let (s, e) = self.jamb_runs[k];
            let [x, y] = self.found[k].center;
            let gap = map.spec.cell_of(x, y).map(|(r, c)| map.spec.index(r, c));
            self.paint(map, label, frame, s as usize, e as usize, gap);
        }
    }

    fn paint(
        &self,
        map: &mut WorldMap,
        label: LabelId,
        frame: u32,
        s: usize,
        e: usize,
        gap: Option<usize>,
    ) {
        let cells = &self.jambs[s..e];
        let existing = cells.iter().find_map(|&i| {
            map.object_at(i as usize)
                .filter(|&id| map.objects()[id].label == label)
        });
        let Some(id) = existing.or_else(|| map.new_object(label, frame)) else {
            return;
        };
        let spec = map.spec;
        for &i in cells {
            let i = i as usize;
            // Only wall cells, and never another object's.
            let other = map
                .object_at(i)
                .is_some_and(|o| map.objects()[o].label != label);
            if map.class(i) == CellClass::Obstacle && !other {
                map.assign_object(spec.cell_of_index(i), id, frame);
            }
        }
        map.confirm_object(id);
        if let Some(g) = gap {
            map.set_anchor(id, g);
        }
    }

    /// Finds the doorways of `map` (into [`Self::doorways`]).
    pub fn search(&mut self, map: &WorldMap) {
        self.found.clear();
        self.jambs.clear();
        self.jamb_runs.clear();
        self.stats.searches += 1;
        let w = map.bounds();
        if w.is_empty() {
            return;
        }
        for along_rows in [true, false] {
            self.gaps.clear();
            let (lines, span) = if along_rows {
                (w.r0..w.r1, w.c0..w.c1)
            } else {
                (w.c0..w.c1, w.r0..w.r1)
            };
            let at = |line: usize, pos: usize| {
                let (r, c) = if along_rows { (line, pos) } else { (pos, line) };
                map.class(map.spec.index(r, c))
            };
            let res = map.spec.resolution;
            let cells = |m: f32| (m / res).round() as usize;
            let (wmin, wmax) = (
                cells(self.cfg.min_width_m).max(1),
                cells(self.cfg.max_width_m),
            );
            let (jamb, clear) = (cells(self.cfg.jamb_m), cells(self.cfg.clearance_m));
            let depth = cells(self.cfg.max_depth_m).max(1);
            let widen = cells(self.cfg.widen_m);
            for line in lines.clone() {
                let mut pos = span.start;
                while pos < span.end {
                    if at(line, pos) != CellClass::Navigable {
                        pos += 1;
                        continue;
                    }
                    let a = pos;
                    while pos < span.end && at(line, pos) == CellClass::Navigable {
                        pos += 1;
                    }
                    let b = pos - 1;
                    let width = b - a + 1;
                    if !(wmin..=wmax).contains(&width) {
                        continue;
                    }
                    // 1. Wall on both sides, `jamb` cells long.
                    let wall = |p: isize| {
                        p >= span.start as isize
                            && (p as usize) < span.end
                            && at(line, p as usize) == CellClass::Obstacle
                    };
                    let walls = (0..jamb.max(1) as isize)
                        .all(|j| wall(a as isize - 1 - j) && wall(b as isize + 1 + j));
                    if !walls {
                        continue;
                    }
                    // Thin across the line: at most `depth` obstacle cells through each jamb.
                    let thin = |p: usize| {
                        run(
                            |l| at(l, p),
                            line,
                            lines.clone(),
                            CellClass::Obstacle,
                            depth,
                        ) <= depth
                    };
                    if !(thin(a - 1) && thin(b + 1)) {
                        continue;
                    }
                    // 3. Open through the middle, `clear` cells to each side.
                    let mid = (a + b) / 2;
                    let open = |l: isize| {
                        l >= lines.start as isize
                            && (l as usize) < lines.end
                            && at(l as usize, mid) == CellClass::Navigable
                    };
                    let l = line as isize;
                    if !(-(clear as isize)..=clear as isize).all(|t| open(l + t)) {
                        continue;
                    }
                    // 4. Wider than the gap on both sides.
                    let limit = width + widen;
                    let wider = |l: usize| {
                        run(|p| at(l, p), mid, span.clone(), CellClass::Navigable, limit) > limit
                    };
                    if !(wider(line - clear) && wider(line + clear)) {
                        continue;
                    }
                    self.stats.candidates += 1;
                    if self.gaps.len() == self.gaps.capacity() {
                        self.stats.overflow += 1;
                        continue;
                    }
                    self.gaps.push(Gap {
                        line: line as u32,
                        a: a as u32,
                        b: b as u32,
                    });
                }
            }
            self.cluster(map, along_rows, jamb.max(1));
        }
    }

    /// Groups this orientation's candidates into doorways: a gap joins the cluster of a gap on
    /// the previous line that it overlaps by half the narrower width.
    fn cluster(&mut self, map: &WorldMap, along_rows: bool, jamb: usize) {
        self.cluster_of.clear();
        self.clusters.clear();
        // Gaps are in (line, a) order; `prev` is the index range of the previous line's gaps.
        let (mut prev, mut cur) = ((0, 0), (0, 0));
        for k in 0..self.gaps.len() {
            let g = self.gaps[k];
            if k == 0 || g.line != self.gaps[k - 1].line {
                prev = if k > 0 && self.gaps[k - 1].line + 1 == g.line {
                    cur
                } else {
                    (k, k)
                };
                cur = (k, k);
            }
            cur.1 = k + 1;
            let joined = (prev.0..prev.1).find(|&j| {
                let h = self.gaps[j];
                let overlap = g.b.min(h.b) as i64 - g.a.max(h.a) as i64 + 1;
                overlap >= ((g.b - g.a + 1).min(h.b - h.a + 1) as i64 / 2).max(1)
            });
            let id = match joined {
                Some(j) => self.cluster_of[j],
                None => {
                    self.clusters.push(Cluster {
                        first: g.line,
                        last: g.line,
                        n: 0,
                        line: 0.0,
                        mid: 0.0,
                        width: 0.0,
                    });
                    (self.clusters.len() - 1) as u16
                }
            };
            self.cluster_of.push(id);
            let c = &mut self.clusters[id as usize];
            c.last = c.last.max(g.line);
            c.n += 1;
            c.line += g.line as f32;
            c.mid += (g.a + g.b) as f32 / 2.0;
            c.width += (g.b - g.a + 1) as f32;
        }
        let max_depth = (self.cfg.max_depth_m / map.spec.resolution).round() as u32 + 1;
        for id in 0..self.clusters.len() {
            let c = self.clusters[id];
            if c.last - c.first < max_depth {
                self.emit(map, along_rows, jamb, id as u16, c);
            }
        }
    }

    fn emit(&mut self, map: &WorldMap, along_rows: bool, jamb: usize, id: u16, c: Cluster) {
        let spec = map.spec;
        let n = c.n as f32;
        let (line, mid) = (c.line / n, c.mid / n);
        let (r, col) = if along_rows { (line, mid) } else { (mid, line) };
        let center = [
            spec.origin[0] + (col + 0.5) * spec.resolution,
            spec.origin[1] + ((spec.rows - 1) as f32 - r + 0.5) * spec.resolution,
        ];
        // Another orientation's doorway at the same place is the same doorway.
        if self.found.iter().any(|d| {
            (d.center[0] - center[0]).hypot(d.center[1] - center[1]) < self.cfg.min_width_m
        }) {
            return;
        }
        if self.found.len() == self.found.capacity() {
            self.stats.overflow += 1;
            return;
        }
        let js = self.jambs.len();
        for (k, g) in self.gaps.iter().enumerate() {
            if self.cluster_of[k] != id {
                continue;
            }
            for j in 0..jamb as i64 {
                for p in [g.a as i64 - 1 - j, g.b as i64 + 1 + j] {
                    if p < 0 || self.jambs.len() == self.jambs.capacity() {
                        continue;
                    }
                    let (r, c) = if along_rows {
                        (g.line as usize, p as usize)
                    } else {
                        (p as usize, g.line as usize)
                    };
                    if r < spec.rows && c < spec.cols {
                        self.jambs.push(spec.index(r, c) as u32);
                    }
                }
            }
        }
        self.jamb_runs.push((js as u32, self.jambs.len() as u32));
        self.found.push(Doorway {
            center,
            width_m: c.width / n * spec.resolution,
            along_rows,
        });
        self.stats.doorways += 1;
    }
}

/// Length of the run of `class` cells through `from` along one axis (`get(i)` for `i` in
/// `range`), counted up to `limit + 1`.
fn run(
    get: impl Fn(usize) -> CellClass,
    from: usize,
    range: std::ops::Range<usize>,
    class: CellClass,
    limit: usize,
) -> usize {
    let mut n = 1;
    let mut i = from;
    while i > range.start && n <= limit && get(i - 1) == class {
        i -= 1;
        n += 1;
    }
    let mut i = from;
    while i + 1 < range.end && n <= limit && get(i + 1) == class {
        i += 1;
        n += 1;
    }
    n
}

/// Running sums of one cluster of gaps.
#[derive(Debug, Clone, Copy)]
struct Cluster {
    first: u32,
    last: u32,
    n: u32,
    line: f32,
    mid: f32,
    width: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::GridSpec;

    /// A 6 m x 4 m map at 5 cm: everything navigable, then `walls` (row/col ranges) obstacles.
    fn map(walls: &[(std::ops::Range<usize>, std::ops::Range<usize>)]) -> WorldMap {
        let spec = GridSpec {
            rows: 80,
            cols: 120,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        let mut m = WorldMap::new(spec, 16, 8, 8);
        for r in 0..80 {
            for c in 0..120 {
                m.set_class((r, c), CellClass::Navigable);
            }
        }
        for (rows, cols) in walls {
            for r in rows.clone() {
                for c in cols.clone() {
                    m.set_class((r, c), CellClass::Obstacle);
                }
            }
        }
        m
    }

    /// Two rooms split by a 10 cm wall along the rows with a 0.9 m gap: one doorway at the
    /// gap's centre; its jamb cells become a confirmed `doorway` instance and stay obstacles;
    /// the gap stays navigable.
    #[test]
    fn a_gap_in_a_wall_between_two_rooms_is_a_doorway() {
        // Wall rows 40..42, gap columns 50..68 (18 cells = 0.9 m).
        let mut m = map(&[(40..42, 0..50), (40..42, 68..120)]);
        m.set_min_object_frames(3);
        let mut f = DoorwayFinder::new(&DoorwayConfig::default());
        f.update(&mut m, 7);
        assert_eq!(f.doorways().len(), 1, "{:?}", f.doorways());
        let d = f.doorways()[0];
        let want = m.spec.center(40, 59);
        assert!(
            (d.center[0] - (want[0] - 0.025)).abs() < 0.06,
            "{d:?} vs {want:?}"
        );
        assert!(
            (d.center[1] - (want[1] - 0.025)).abs() < 0.06,
            "{d:?} vs {want:?}"
        );
        assert!((d.width_m - 0.9).abs() < 0.01);
        let label = m.labels.find(DOORWAY).unwrap();
        assert_eq!(
            m.observed_labels().map(|(_, n)| n).collect::<Vec<_>>(),
            [DOORWAY]
        );
        for r in 40..42 {
            assert_eq!(m.object_label(m.spec.index(r, 49)), Some(label));
            assert_eq!(m.object_label(m.spec.index(r, 68)), Some(label));
            assert!(m.is_navigable(m.spec.index(r, 59)));
        }
        // Found again: the same instance, not a second one.
        f.update(&mut m, 8);
        assert_eq!(m.live_objects(), 1);
        // Anchored at the gap: passed once the robot has been through it, and then no longer a
        // landmark for the value maps.
        assert!(!m.passed(0));
        let mut cells = crate::values::cells::CellFlags::new(&m.spec);
        let mut nav = vec![false; m.spec.len()];
        let all = m.spec.full_window();
        cells.classify(&m, all, Some(label), &mut nav);
        assert!(!cells.landmark_bounds.is_empty());
        m.push_pose(d.center[0], d.center[1] + 0.2, 0.0);
        assert!(m.passed(0));
        cells.classify(&m, all, Some(label), &mut nav);
        assert!(
            cells.landmark_bounds.is_empty(),
            "a passed doorway is no landmark"
        );
    }

    /// A corridor as narrow as a door is not one, nor is a gap too wide or too narrow, nor a gap
    /// between two posts (no wall beyond them).
    #[test]
    fn corridors_wide_gaps_and_posts_are_not_doorways() {
        // A 0.9 m corridor along the rows, from column 20 to 100: walls on rows 30..32 and
        // 50..52 (18 free rows between), closed at neither end.
        let corridor = map(&[(30..32, 20..100), (50..52, 20..100)]);
        let mut f = DoorwayFinder::new(&DoorwayConfig::default());
        f.search(&corridor);
        assert!(f.doorways().is_empty(), "{:?}", f.doorways());
        // 1.5 m and 0.4 m gaps.
        for gap in [30, 8] {
            let m = map(&[(40..42, 0..50), (40..42, 50 + gap..120)]);
            f.search(&m);
            assert!(f.doorways().is_empty(), "gap {gap}: {:?}", f.doorways());
        }
        // Two single-cell posts 0.9 m apart.
        let m = map(&[(40..42, 49..50), (40..42, 68..69)]);
        f.search(&m);
        assert!(f.doorways().is_empty(), "{:?}", f.doorways());
    }

    /// A doorway in a wall along the columns is found by the column scan.
    #[test]
    fn doorways_in_either_orientation() {
        let m = map(&[(0..30, 60..62), (48..80, 60..62)]);
        let mut f = DoorwayFinder::new(&DoorwayConfig::default());
        f.search(&m);
        assert_eq!(f.doorways().len(), 1, "{:?}", f.doorways());
        assert!(!f.doorways()[0].along_rows);
    }
}
