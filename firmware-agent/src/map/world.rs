//! The world map: per-cell occupancy evidence, explored flag, object instance and visited flag, plus
//! the object-instance table and the trajectory ring. All of it is allocated in [`WorldMap::new`].
//!
//! A cell is **unknown** until a ray touches it; then it is an **obstacle** while its evidence is
//! positive or an object instance owns it, and **navigable** otherwise. Floor rays lower the evidence
//! by 1 and obstacle hits raise it by [`OBSTACLE_HIT`], both saturating at ±[`EVIDENCE_MAX`], so a
//! wall seen once needs several clear views of the floor behind it before it is erased.

use super::grid::{Cell, GridSpec, Window};
use super::labels::{LabelId, LabelTable};

pub const EVIDENCE_MAX: i8 = 40;
/// An anchored instance counts as passed once the robot was this close to its anchor (metres).
pub const PASSED_M: f32 = 0.3;
pub const OBSTACLE_HIT: i8 = 4;

/// The class of a cell, derived from its layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellClass {
    Unknown,
    Navigable,
    Obstacle,
}

/// One object instance: a label and the cells it owns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectInstance {
    pub label: LabelId,
    pub cells: u32,
    /// Frame counter of the last detection merged into it.
    pub last_seen: u32,
    /// Frames in which a detection was merged into it.
    pub frames: u32,
    /// The cell the robot passes through to use it (a doorway's gap centre), `u32::MAX` for none.
    pub anchor: u32,
}

/// Counted capacity events (never a reallocation, never a panic).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct MapOverflow {
    pub objects_refused: u64,
    pub labels_refused: u64,
    pub trajectory_evicted: u64,
}

/// The raw per-cell layers (indexed like the grid), for passes that classify whole rows at once
/// instead of calling [`WorldMap::class`] per cell.
#[derive(Debug, Clone, Copy)]
pub struct Layers<'a> {
    pub seen: &'a [bool],
    /// Occupancy evidence: positive means obstacle (for a seen cell).
    pub evidence: &'a [i8],
    /// Instance index + 1 owning the cell, 0 for none (an owned seen cell is an obstacle).
    pub object: &'a [u16],
    pub visited: &'a [bool],
}

/// A copy of `v` with `v`'s capacity: the arenas' capacities are their limits (the trajectory ring
/// is full at capacity), which `Vec::clone` would shrink to the length.
fn same_capacity<T: Clone>(v: &Vec<T>) -> Vec<T> {
    let mut out = Vec::with_capacity(v.capacity());
    out.extend_from_slice(v);
    out
}

/// A fresh map epoch.
fn next_epoch() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

#[derive(Debug)]
pub struct WorldMap {
    pub spec: GridSpec,
    evidence: Vec<i8>,
    seen: Vec<bool>,
    /// Instance index + 1 owning the cell, 0 for none.
    object: Vec<u16>,
    visited: Vec<bool>,
    /// Cells in the order they were first visited (each at most once, so the capacity of one entry
    /// per cell is never exceeded): lets a consumer fold in only what is new.
    visited_log: Vec<u32>,
    /// Unique to this map's contents since its creation or last [`clear`](Self::clear) (drawn
    /// from a process-wide counter, so two maps never share one): a consumer's cache keyed on
    /// another epoch is void.
    epoch: u64,
    objects: Vec<ObjectInstance>,
    max_objects: usize,
    /// Frames an instance needs before it counts as observed ([`Self::set_min_object_frames`]).
    min_object_frames: u32,
    pub labels: LabelTable,
    trajectory: Vec<[f32; 3]>,
    traj_head: usize,
    /// Bounding box of every cell that was ever seen or visited.
    bounds: Window,
    pub overflow: MapOverflow,
}

impl Clone for WorldMap {
    /// A copy gets an epoch of its own: it may diverge from the original, so a cache built on one
    /// must not be reused for the other.
    fn clone(&self) -> Self {
        Self {
            spec: self.spec,
            evidence: self.evidence.clone(),
            seen: self.seen.clone(),
            object: self.object.clone(),
            visited: self.visited.clone(),
            visited_log: same_capacity(&self.visited_log),
            epoch: next_epoch(),
            objects: same_capacity(&self.objects),
            max_objects: self.max_objects,
            min_object_frames: self.min_object_frames,
            labels: self.labels.clone(),
            trajectory: same_capacity(&self.trajectory),
            traj_head: self.traj_head,
            bounds: self.bounds,
            overflow: self.overflow,
        }
    }

    /// Copies `o` into this map's buffers (no allocation when both hold arenas of one size: the
    /// robot's decision thread plans on such a snapshot). The copy gets an epoch of its own.
    fn clone_from(&mut self, o: &Self) {
        self.spec = o.spec;
        self.evidence.clone_from(&o.evidence);
        self.seen.clone_from(&o.seen);
        self.object.clone_from(&o.object);
        self.visited.clone_from(&o.visited);
        self.visited_log.clone_from(&o.visited_log);
        self.epoch = next_epoch();
        self.objects.clone_from(&o.objects);
        self.max_objects = o.max_objects;
        self.min_object_frames = o.min_object_frames;
        self.labels.clone_from(&o.labels);
        self.trajectory.clone_from(&o.trajectory);
        self.traj_head = o.traj_head;
        self.bounds = o.bounds;
        self.overflow = o.overflow;
    }
}

impl WorldMap {
    pub fn new(
        spec: GridSpec,
        max_objects: usize,
        max_labels: usize,
        max_trajectory: usize,
    ) -> Self {
        let n = spec.len();
        Self {
            spec,
            evidence: vec![0; n],
            seen: vec![false; n],
            object: vec![0; n],
            visited: vec![false; n],
            visited_log: Vec::with_capacity(n),
            epoch: next_epoch(),
            objects: Vec::with_capacity(max_objects),
            max_objects,
            min_object_frames: 1,
            labels: LabelTable::new(max_labels),
            trajectory: Vec::with_capacity(max_trajectory),
            traj_head: 0,
            bounds: Window {
                r0: 0,
                c0: 0,
                r1: 0,
                c1: 0,
            },
            overflow: MapOverflow::default(),
        }
    }

    /// Bytes held by each layer, for `Agent::memory_report`.
    pub fn memory(&self) -> [(&'static str, usize); 6] {
        [
            ("map.evidence", self.evidence.capacity()),
            ("map.seen", self.seen.capacity()),
            ("map.object", self.object.capacity() * 2),
            (
                "map.visited",
                self.visited.capacity() + self.visited_log.capacity() * 4,
            ),
            (
                "map.objects+labels",
                self.objects.capacity() * std::mem::size_of::<ObjectInstance>()
                    + self.labels.bytes_reserved(),
            ),
            ("map.trajectory", self.trajectory.capacity() * 12),
        ]
    }

    /// Forgets everything (new episode), keeping the allocations.
    pub fn clear(&mut self) {
        self.evidence.fill(0);
        self.seen.fill(false);
        self.object.fill(0);
        self.visited.fill(false);
        self.visited_log.clear();
        self.epoch = next_epoch();
        self.objects.clear();
        self.labels.clear();
        self.trajectory.clear();
        self.traj_head = 0;
        self.bounds = Window {
            r0: 0,
            c0: 0,
            r1: 0,
            c1: 0,
        };
        self.overflow = MapOverflow::default();
    }

    #[inline]
    fn grow(&mut self, cell: Cell) {
        self.bounds = self.bounds.union(&Window::around(cell));
    }

    /// Window of all cells ever seen or visited (empty before the first observation).
    pub fn bounds(&self) -> Window {
        self.bounds
    }

    #[inline]
    pub fn class(&self, i: usize) -> CellClass {
        if !self.seen[i] {
            CellClass::Unknown
        } else if self.evidence[i] > 0 || self.object[i] != 0 {
            CellClass::Obstacle
        } else {
            CellClass::Navigable
        }
    }

    /// The layers [`class`](Self::class) is derived from, as slices.
    pub fn layers(&self) -> Layers<'_> {
        Layers {
            seen: &self.seen,
            evidence: &self.evidence,
            object: &self.object,
            visited: &self.visited,
        }
    }

    #[inline]
    pub fn is_navigable(&self, i: usize) -> bool {
        self.class(i) == CellClass::Navigable
    }

    #[inline]
    pub fn is_seen(&self, i: usize) -> bool {
        self.seen[i]
    }

    /// Visited cells (grid indices) in the order of their first visit.
    pub fn visited_log(&self) -> &[u32] {
        &self.visited_log
    }

    /// Changes whenever cells stop being visited (a cleared map), so caches keyed on it stay exact.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    #[inline]
    pub fn is_visited(&self, i: usize) -> bool {
        self.visited[i]
    }

    /// Label of the confirmed object owning cell `i`, if any.
    #[inline]
    pub fn object_label(&self, i: usize) -> Option<LabelId> {
        match self.object[i] {
            0 => None,
            k => {
                let o = &self.objects[k as usize - 1];
                (o.frames >= self.min_object_frames).then_some(o.label)
            }
        }
    }

    /// An instance counts as observed (for the planner, the semantic map and the stop test) once
    /// detections in `n` distinct frames were merged into it: a detector's false positive or
    /// confusion of one frame is then never a goal. 1 (the default) counts every instance.
    pub fn set_min_object_frames(&mut self, n: u32) {
        self.min_object_frames = n.max(1);
    }

    /// Whether instance `id` has been seen in enough frames ([`Self::set_min_object_frames`]).
    #[inline]
    pub fn is_confirmed(&self, id: usize) -> bool {
        self.objects
            .get(id)
            .is_some_and(|o| o.frames >= self.min_object_frames)
    }

    /// Counts instance `id` as observed now, whatever its frames (an object found in the map's
    /// geometry rather than in noisy detections, such as a doorway).
    pub fn confirm_object(&mut self, id: usize) {
        let min = self.min_object_frames;
        if let Some(o) = self.objects.get_mut(id) {
            o.frames = o.frames.max(min);
        }
    }

    /// Sets instance `id`'s [`ObjectInstance::anchor`] (grid index).
    pub fn set_anchor(&mut self, id: usize, cell: usize) {
        if let Some(o) = self.objects.get_mut(id) {
            o.anchor = cell as u32;
        }
    }

    /// Whether the robot has been within [`PASSED_M`] of instance `id`'s anchor: a doorway it
    /// went through (a landmark for the way on no more; see `values::cells`).
    pub fn passed(&self, id: usize) -> bool {
        let Some(o) = self.objects.get(id).filter(|o| o.anchor != u32::MAX) else {
            return false;
        };
        let (r, c) = self.spec.cell_of_index(o.anchor as usize);
        let k = (PASSED_M / self.spec.resolution).round() as usize;
        let (r0, r1) = (r.saturating_sub(k), (r + k).min(self.spec.rows - 1));
        let (c0, c1) = (c.saturating_sub(k), (c + k).min(self.spec.cols - 1));
        (r0..=r1).any(|rr| (c0..=c1).any(|cc| self.visited[self.spec.index(rr, cc)]))
    }

    /// A floor ray passed through the cell.
    #[inline]
    pub fn mark_free(&mut self, cell: Cell) {
        let i = self.spec.index(cell.0, cell.1);
        self.seen[i] = true;
        self.evidence[i] = (self.evidence[i] - 1).max(-EVIDENCE_MAX);
        self.grow(cell);
    }

    /// A point of the obstacle band fell into the cell.
    #[inline]
    pub fn mark_obstacle(&mut self, cell: Cell) {
        let i = self.spec.index(cell.0, cell.1);
        self.seen[i] = true;
        self.evidence[i] = (self.evidence[i] + OBSTACLE_HIT).min(EVIDENCE_MAX);
        self.grow(cell);
    }

    /// Sets a cell's class outright (scenario files, tests).
    pub fn set_class(&mut self, cell: Cell, class: CellClass) {
        let i = self.spec.index(cell.0, cell.1);
        match class {
            CellClass::Unknown => {
                self.seen[i] = false;
                self.evidence[i] = 0;
            }
            CellClass::Navigable => {
                self.seen[i] = true;
                self.evidence[i] = -1;
                self.grow(cell);
            }
            CellClass::Obstacle => {
                self.seen[i] = true;
                self.evidence[i] = 1;
                self.grow(cell);
            }
        }
    }

    pub fn objects(&self) -> &[ObjectInstance] {
        &self.objects
    }

    /// The instance arena's capacity (`[arena] max_objects`).
    pub fn max_objects(&self) -> usize {
        self.max_objects
    }

    /// Adds an instance of `label`; `None` (counted) when the instance arena is full. Once the
    /// arena's slots are all used, the slot of an instance left with no cell is reused: a small
    /// object on a larger one (a microwave on a counter) loses its cells to the larger one's
    /// detections and is made again at its next sighting, and those empty instances would
    /// otherwise fill the arena.
    pub fn new_object(&mut self, label: LabelId, frame: u32) -> Option<usize> {
        let fresh = ObjectInstance {
            label,
            cells: 0,
            last_seen: frame,
            frames: 1,
            anchor: u32::MAX,
        };
        if self.objects.len() < self.max_objects {
            self.objects.push(fresh);
            return Some(self.objects.len() - 1);
        }
        match self.objects.iter().position(|o| o.cells == 0) {
            Some(id) => {
                self.objects[id] = fresh;
                Some(id)
            }
            None => {
                self.overflow.objects_refused += 1;
                None
            }
        }
    }

    /// Whether [`Self::new_object`] would succeed.
    pub fn has_object_room(&self) -> bool {
        self.objects.len() < self.max_objects || self.objects.iter().any(|o| o.cells == 0)
    }

    /// Instances that own at least one cell.
    pub fn live_objects(&self) -> usize {
        self.objects.iter().filter(|o| o.cells > 0).count()
    }

    /// Gives cell `cell` to instance `id` (taking it from any previous owner); the cell becomes seen.
    pub fn assign_object(&mut self, cell: Cell, id: usize, frame: u32) {
        let i = self.spec.index(cell.0, cell.1);
        let prev = self.object[i];
        if self.objects[id].last_seen != frame {
            self.objects[id].frames += 1;
        }
        if prev as usize == id + 1 {
            self.objects[id].last_seen = frame;
            return;
        }
        if prev != 0 {
            self.objects[prev as usize - 1].cells -= 1;
        }
        self.object[i] = (id + 1) as u16;
        self.objects[id].cells += 1;
        self.objects[id].last_seen = frame;
        self.seen[i] = true;
        self.grow(cell);
    }

    /// Instance index owning cell `i`, if any.
    #[inline]
    pub fn object_at(&self, i: usize) -> Option<usize> {
        match self.object[i] {
            0 => None,
            k => Some(k as usize - 1),
        }
    }

    /// Records a robot pose; the oldest pose is evicted (and counted) when the ring is full. The
    /// visited layer keeps every cell ever visited.
    pub fn push_pose(&mut self, x: f32, y: f32, yaw: f32) {
        if let Some(cell) = self.spec.cell_of(x, y) {
            let i = self.spec.index(cell.0, cell.1);
            if !self.visited[i] {
                self.visited[i] = true;
                self.visited_log.push(i as u32);
            }
            self.grow(cell);
        }
        if self.trajectory.len() < self.trajectory.capacity() {
            self.trajectory.push([x, y, yaw]);
        } else if !self.trajectory.is_empty() {
            self.trajectory[self.traj_head] = [x, y, yaw];
            self.traj_head = (self.traj_head + 1) % self.trajectory.len();
            self.overflow.trajectory_evicted += 1;
        }
    }

    /// Poses in the ring, oldest first.
    pub fn trajectory(&self) -> impl Iterator<Item = &[f32; 3]> {
        let (a, b) = self.trajectory.split_at(self.traj_head);
        b.iter().chain(a.iter())
    }

    /// Distance (metres) from `(x, y)` to the nearest cell owned by an instance of `label`, over the
    /// seen window (infinite if none).
    pub fn distance_to_label(&self, label: LabelId, x: f32, y: f32) -> f32 {
        let w = self.bounds;
        let mut best = f32::INFINITY;
        for r in w.r0..w.r1 {
            for c in w.c0..w.c1 {
                if self.object_label(self.spec.index(r, c)) == Some(label) {
                    let [cx, cy] = self.spec.center(r, c);
                    best = best.min((cx - x).hypot(cy - y));
                }
            }
        }
        best
    }

    /// Distinct labels of instances that still own cells, in label-id order (no allocation: an
    /// iterator over the label table).
    pub fn observed_labels(&self) -> impl Iterator<Item = (LabelId, &str)> + '_ {
        (0..self.labels.len() as LabelId)
            .filter(|&l| {
                self.objects
                    .iter()
                    .any(|o| o.label == l && o.cells > 0 && o.frames >= self.min_object_frames)
            })
            .map(|l| (l, self.labels.name(l)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> GridSpec {
        GridSpec {
            rows: 10,
            cols: 10,
            resolution: 0.1,
            origin: [0.0, 0.0],
        }
    }

    #[test]
    fn an_instance_counts_once_seen_in_enough_frames() {
        let mut m = WorldMap::new(spec(), 4, 4, 4);
        m.set_min_object_frames(3);
        let chair = m.labels.intern("chair").unwrap();
        let id = m.new_object(chair, 1).unwrap();
        // One frame, several cells: still a single sighting.
        m.assign_object((2, 2), id, 1);
        m.assign_object((2, 3), id, 1);
        assert_eq!(m.object_label(m.spec.index(2, 2)), None);
        assert_eq!(m.observed_labels().count(), 0);
        m.assign_object((2, 2), id, 2);
        assert!(!m.is_confirmed(id));
        m.assign_object((2, 3), id, 3);
        assert!(m.is_confirmed(id));
        assert_eq!(m.object_label(m.spec.index(2, 2)), Some(chair));
        assert_eq!(
            m.observed_labels().map(|(_, n)| n).collect::<Vec<_>>(),
            ["chair"]
        );
    }

    #[test]
    fn evidence_needs_several_free_rays_to_clear_an_obstacle() {
        let mut m = WorldMap::new(spec(), 4, 4, 4);
        let i = m.spec.index(3, 3);
        assert_eq!(m.class(i), CellClass::Unknown);
        m.mark_obstacle((3, 3));
        assert_eq!(m.class(i), CellClass::Obstacle);
        for _ in 0..OBSTACLE_HIT {
            assert_eq!(m.class(i), CellClass::Obstacle);
            m.mark_free((3, 3));
        }
        assert_eq!(m.class(i), CellClass::Navigable);
        assert_eq!(m.bounds(), Window::around((3, 3)));
    }

    #[test]
    fn a_copy_keeps_the_arena_limits_and_gets_its_own_epoch() {
        let mut m = WorldMap::new(spec(), 4, 4, 8);
        m.push_pose(0.05, 0.05, 0.0);
        let c = m.clone();
        assert_ne!(c.epoch(), m.epoch());
        assert_eq!(c.trajectory.capacity(), m.trajectory.capacity());
        assert_eq!(c.visited_log.capacity(), m.visited_log.capacity());
        assert_eq!(c.objects.capacity(), 4);
        let e = m.epoch();
        m.clear();
        assert_ne!(m.epoch(), e);
    }

    /// A full arena reuses the slot of an instance whose cells all went to another one.
    #[test]
    fn a_full_object_arena_reuses_the_slot_of_an_instance_with_no_cells() {
        let mut m = WorldMap::new(spec(), 2, 4, 2);
        let counter = m.labels.intern("counter").unwrap();
        let microwave = m.labels.intern("microwave").unwrap();
        let c = m.new_object(counter, 0).unwrap();
        let w = m.new_object(microwave, 0).unwrap();
        m.assign_object((2, 2), c, 0);
        m.assign_object((2, 3), w, 0);
        assert!(!m.has_object_room());
        m.assign_object((2, 3), c, 1);
        assert_eq!((m.objects()[c].cells, m.objects()[w].cells), (2, 0));
        assert_eq!(m.live_objects(), 1);
        assert_eq!(m.new_object(microwave, 2), Some(w));
        assert_eq!(m.objects()[w].last_seen, 2);
        assert_eq!(m.overflow.objects_refused, 0);
    }

    #[test]
    fn object_capacity_and_trajectory_ring_are_counted() {
        let mut m = WorldMap::new(spec(), 1, 4, 2);
        let l = m.labels.intern("sofa").unwrap();
        let a = m.new_object(l, 0).unwrap();
        m.assign_object((1, 1), a, 0);
        assert!(!m.has_object_room());
        assert!(m.new_object(l, 0).is_none());
        assert_eq!(m.overflow.objects_refused, 1);
        m.assign_object((1, 1), a, 1);
        assert_eq!(m.objects()[a].cells, 1);
        assert_eq!(
            m.observed_labels().map(|(_, n)| n).collect::<Vec<_>>(),
            ["sofa"]
        );
        for k in 0..5 {
            m.push_pose(k as f32 * 0.1 + 0.05, 0.05, 0.0);
        }
        assert_eq!(m.overflow.trajectory_evicted, 3);
        let xs: Vec<f32> = m.trajectory().map(|p| p[0]).collect();
        assert_eq!(xs.len(), 2);
        assert!(xs[0] < xs[1]);
        assert!(m.is_visited(m.spec.index(9, 0)));
    }
}
