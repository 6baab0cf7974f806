//! Object instances lifted from detections and associated across frames by overlap.
//!
//! Each detection's obstacle-band points become a set of map cells. A detection cell overlaps an
//! existing instance of the same label when that instance owns the cell or one of its 8 neighbours
//! (one cell of tolerance: the same face seen from a step further on lands its points in the next
//! cells, and with exact overlap a robot observing at 20 Hz made ~8 instances per object and filled
//! the arena within a minute). The instance overlapping the most detection cells wins; if it
//! overlaps at least `association_overlap` of them the detection is merged into it, else a new
//! instance is made (as the authors' code does, with their 0.25 default). Detections covering
//! fewer than `object_min_cells` cells are dropped as noise. All buffers are preallocated; with
//! the instance table full a detection is merged into the best overlapping instance of its label
//! whatever the overlap, and only one overlapping none is refused (and counted).

use super::ObserveStats;
use crate::map::{LabelId, WorldMap};

#[derive(Debug, Clone)]
pub struct ObjectScratch {
    /// `(detection, cell)` pairs of this frame.
    pub pairs: Vec<(u16, u32)>,
    /// Label of each detection of this frame (`None`: the label table was full).
    pub det_label: Vec<Option<LabelId>>,
    overlap: Vec<u32>,
    touched: Vec<u16>,
}

impl ObjectScratch {
    pub fn new(max_points: usize, max_objects: usize) -> Self {
        Self {
            pairs: Vec::with_capacity(max_points),
            det_label: Vec::with_capacity(max_objects),
            overlap: vec![0; max_objects],
            touched: Vec::with_capacity(max_objects),
        }
    }

    pub fn bytes(&self) -> usize {
        self.pairs.capacity() * 8
            + self.det_label.capacity() * 4
            + self.overlap.capacity() * 4
            + self.touched.capacity() * 2
    }

    pub fn clear(&mut self) {
        self.pairs.clear();
        self.det_label.clear();
    }

    /// Associates this frame's `(detection, cell)` pairs with the map's instances.
    pub fn associate(
        &mut self,
        map: &mut WorldMap,
        frame: u32,
        min_cells: usize,
        min_overlap: f32,
        stats: &mut ObserveStats,
    ) {
        self.pairs.sort_unstable();
        let mut w = 0;
        for k in 0..self.pairs.len() {
            if k == 0 || self.pairs[k] != self.pairs[w - 1] {
                self.pairs[w] = self.pairs[k];
                w += 1;
            }
        }
        self.pairs.truncate(w);
        let mut start = 0;
        while start < self.pairs.len() {
            let det = self.pairs[start].0;
            let mut end = start;
            while end < self.pairs.len() && self.pairs[end].0 == det {
                end += 1;
            }
            self.one(map, frame, det, start, end, min_cells, min_overlap, stats);
            start = end;
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn one(
        &mut self,
        map: &mut WorldMap,
        frame: u32,
        det: u16,
        start: usize,
        end: usize,
        min_cells: usize,
        min_overlap: f32,
        stats: &mut ObserveStats,
    ) {
        let Some(Some(label)) = self.det_label.get(det as usize).copied() else {
            return;
        };
        stats.detections += 1;
        let n = end - start;
        if n < min_cells {
            stats.detections_too_small += 1;
            return;
        }
        let spec = map.spec;
        for &(_, cell) in &self.pairs[start..end] {
            let (r, c) = spec.cell_of_index(cell as usize);
            // Distinct same-label owners of the 3 x 3 block, each counted once for this cell.
            let mut owners = [0u16; 9];
            let mut n_owners = 0;
            for rr in r.saturating_sub(1)..=(r + 1).min(spec.rows - 1) {
                for cc in c.saturating_sub(1)..=(c + 1).min(spec.cols - 1) {
                    let Some(id) = map.object_at(spec.index(rr, cc)) else {
                        continue;
                    };
                    if map.objects()[id].label == label
                        && !owners[..n_owners].contains(&(id as u16))
                    {
                        owners[n_owners] = id as u16;
                        n_owners += 1;
                    }
                }
            }
            for &id in &owners[..n_owners] {
                let id = id as usize;
                if self.overlap[id] == 0 {
                    self.touched.push(id as u16);
                }
                self.overlap[id] += 1;
            }
        }
        let mut best: Option<(u32, usize)> = None;
        for &id in &self.touched {
            let id = id as usize;
            let count = self.overlap[id];
            if best.is_none_or(|(c, b)| count > c || (count == c && id < b)) {
                best = Some((count, id));
            }
            self.overlap[id] = 0;
        }
        self.touched.clear();
        let target = match best {
            // A full arena (checked only when the overlap falls short: it scans the table).
            Some((count, id))
                if count as f32 >= min_overlap * n as f32 || !map.has_object_room() =>
            {
                stats.objects_merged += 1;
                Some(id)
            }
            _ => {
                let id = map.new_object(label, frame);
                if id.is_some() {
                    stats.objects_created += 1;
                }
                id
            }
        };
        if let Some(id) = target {
            for k in start..end {
                let cell = spec.cell_of_index(self.pairs[k].1 as usize);
                map.assign_object(cell, id, frame);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::GridSpec;

    fn map(max_objects: usize) -> WorldMap {
        let spec = GridSpec {
            rows: 20,
            cols: 20,
            resolution: 0.05,
            origin: [0.0, 0.0],
        };
        WorldMap::new(spec, max_objects, 8, 8)
    }

    /// Feeds one frame with one detection of `label` covering `cells` (row, col).
    fn detect(
        s: &mut ObjectScratch,
        m: &mut WorldMap,
        frame: u32,
        label: LabelId,
        cells: &[(usize, usize)],
        stats: &mut ObserveStats,
    ) {
        s.clear();
        s.det_label.push(Some(label));
        for &(r, c) in cells {
            s.pairs.push((0, m.spec.index(r, c) as u32));
        }
        s.associate(m, frame, 2, 0.25, stats);
    }

    /// The same face seen from a step further on lands one cell over: one instance, not two.
    #[test]
    fn a_detection_one_cell_over_is_merged_into_the_same_instance() {
        let (mut s, mut m) = (ObjectScratch::new(64, 8), map(8));
        let mut st = ObserveStats::default();
        let sofa = m.labels.intern("sofa").unwrap();
        let row = |r: usize| (5..10).map(move |c| (r, c)).collect::<Vec<_>>();
        detect(&mut s, &mut m, 0, sofa, &row(5), &mut st);
        detect(&mut s, &mut m, 1, sofa, &row(6), &mut st);
        assert_eq!((m.objects().len(), st.objects_merged), (1, 1), "{st:?}");
        // Two cells away is another instance; another label never merges.
        detect(&mut s, &mut m, 2, sofa, &row(9), &mut st);
        let chair = m.labels.intern("chair").unwrap();
        detect(&mut s, &mut m, 3, chair, &row(10), &mut st);
        assert_eq!(m.objects().len(), 3);
        assert_eq!(st.objects_created, 3);
    }

    /// With the arena full, a detection overlapping an instance of its label goes to it, however
    /// little it overlaps; one overlapping nothing is refused and counted.
    #[test]
    fn a_full_arena_merges_what_overlaps_and_refuses_the_rest() {
        let (mut s, mut m) = (ObjectScratch::new(64, 8), map(1));
        let mut st = ObserveStats::default();
        let sofa = m.labels.intern("sofa").unwrap();
        detect(&mut s, &mut m, 0, sofa, &[(5, 5), (5, 6)], &mut st);
        let mostly_new: Vec<_> = (6..16).map(|c| (5, c)).collect();
        detect(&mut s, &mut m, 1, sofa, &mostly_new, &mut st);
        assert_eq!(m.objects().len(), 1);
        assert_eq!(m.objects()[0].cells, 11);
        detect(&mut s, &mut m, 2, sofa, &[(15, 0), (15, 1)], &mut st);
        assert_eq!(m.overflow.objects_refused, 1);
        assert_eq!(m.objects()[0].cells, 11);
    }
}
