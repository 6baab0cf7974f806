//! Per-cell flags for one decision. One pass over the map's layers classifies the window, so every
//! later pass tests bits of a byte per cell (branch-free, vectorisable) instead of deriving a cell's
//! class and label again each time.

use crate::map::{GridSpec, LabelId, Window, WorldMap};

/// Seen and not an obstacle ([`crate::map::CellClass::Navigable`]).
pub const NAVIGABLE: u8 = 1;
/// Seen and an obstacle ([`crate::map::CellClass::Obstacle`]); neither bit means unknown.
pub const OBSTACLE: u8 = 2;
/// Owned by an instance of the queried landmark label.
pub const LANDMARK: u8 = 4;
/// On the robot's trajectory.
pub const VISITED: u8 = 8;

/// The flag grid plus a per-instance "is the landmark" table, both allocated once.
#[derive(Debug, Clone)]
pub struct CellFlags {
    pub flags: Vec<u8>,
    /// Indexed by the map's object layer (instance index + 1; entry 0 is "no instance").
    landmark_instance: Vec<bool>,
    /// The smallest window holding every landmark cell of the last [`Self::classify`] (empty
    /// without one).
    pub landmark_bounds: Window,
}

impl CellFlags {
    pub fn new(spec: &GridSpec) -> Self {
        Self {
            flags: vec![0; spec.len()],
            landmark_instance: vec![false; u16::MAX as usize + 1],
            landmark_bounds: Window::default(),
        }
    }

    pub fn bytes(&self) -> usize {
        self.flags.capacity() + self.landmark_instance.capacity()
    }

    /// Classifies every cell of `win` and writes `navigable` (indexed like the grid) on the way.
    pub fn classify(
        &mut self,
        map: &WorldMap,
        win: Window,
        landmark: Option<LabelId>,
        navigable: &mut [bool],
    ) {
        let objects = map.objects();
        let table = &mut self.landmark_instance;
        table.fill(false);
        let mut any_landmark = false;
        for (k, o) in objects.iter().enumerate() {
            // A doorway the robot already went through is not the way on.
            table[k + 1] = Some(o.label) == landmark && map.is_confirmed(k) && !map.passed(k);
            any_landmark |= table[k + 1];
        }
        let layers = map.layers();
        let cols = map.spec.cols;
        let mut bounds = Window::default();
        for r in win.r0..win.r1 {
            let row = r * cols + win.c0..r * cols + win.c1;
            let cells = self.flags[row.clone()]
                .iter_mut()
                .zip(&mut navigable[row.clone()])
                .zip(&layers.seen[row.clone()])
                .zip(&layers.evidence[row.clone()])
                .zip(&layers.object[row.clone()])
                .zip(&layers.visited[row.clone()]);
            for (((((flag, nav), &seen), &evidence), &object), &visited) in cells {
                let occupied = (evidence > 0) | (object != 0);
                let free = seen & !occupied;
                *nav = free;
                *flag = free as u8 | (((seen & occupied) as u8) << 1) | ((visited as u8) << 3);
            }
            // Object cells are few: a second, branchy loop keeps the table lookup (a gather) out
            // of the vectorised one above.
            if any_landmark {
                let owned = self.flags[row.clone()].iter_mut().zip(&layers.object[row]);
                for (c, (flag, &object)) in (win.c0..).zip(owned) {
                    if object != 0 && table[object as usize] {
                        *flag |= LANDMARK;
                        bounds = bounds.union(&Window::around((r, c)));
                    }
                }
            }
        }
        self.landmark_bounds = bounds;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::CellClass;

    #[test]
    fn flags_agree_with_the_map_classes() {
        let spec = GridSpec {
            rows: 6,
            cols: 7,
            resolution: 0.1,
            origin: [0.0, 0.0],
        };
        let mut map = WorldMap::new(spec, 4, 4, 8);
        let sofa = map.labels.intern("sofa").unwrap();
        let bed = map.labels.intern("bed").unwrap();
        for c in 0..5 {
            map.mark_free((1, c));
        }
        map.mark_obstacle((2, 2));
        let s = map.new_object(sofa, 0).unwrap();
        let b = map.new_object(bed, 0).unwrap();
        map.assign_object((3, 3), s, 0);
        map.assign_object((3, 4), b, 0);
        map.push_pose(0.05, 0.45, 0.0);
        let win = map.bounds();
        let mut f = CellFlags::new(&spec);
        let mut nav = vec![false; spec.len()];
        f.classify(&map, win, Some(sofa), &mut nav);
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = spec.index(r, c);
                let flag = f.flags[i];
                let class = map.class(i);
                assert_eq!(
                    flag & NAVIGABLE != 0,
                    class == CellClass::Navigable,
                    "({r},{c})"
                );
                assert_eq!(nav[i], class == CellClass::Navigable);
                assert_eq!(
                    flag & OBSTACLE != 0,
                    class == CellClass::Obstacle,
                    "({r},{c})"
                );
                assert_eq!(flag & LANDMARK != 0, map.object_label(i) == Some(sofa));
                assert_eq!(flag & VISITED != 0, map.is_visited(i));
            }
        }
        assert_eq!(f.flags[spec.index(3, 3)] & LANDMARK, LANDMARK);
        assert_eq!(f.landmark_bounds, Window::around((3, 3)));
        // Another query re-labels: the bed is the landmark now, the sofa is not.
        f.classify(&map, win, Some(bed), &mut nav);
        assert_eq!(f.flags[spec.index(3, 3)] & LANDMARK, 0);
        assert_eq!(f.flags[spec.index(3, 4)] & LANDMARK, LANDMARK);
        f.classify(&map, win, None, &mut nav);
        assert!(f.landmark_bounds.is_empty());
    }
}
