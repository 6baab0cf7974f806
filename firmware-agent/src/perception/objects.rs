//! Object instances lifted from detections and associated across frames by overlap.
//!
//! Each detection's obstacle-band points become a set of map cells. Among the existing instances of
//! the same label, the one owning the most of those cells wins; if it owns at least
//! `association_overlap` of them the detection is merged into it, else a new instance is made (as
//! the authors' code does, with their 0.25 default). Detections covering fewer than
//! `object_min_cells` cells are dropped as noise. All buffers are preallocated; a full instance
//! table refuses new instances and counts it.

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
        for &(_, cell) in &self.pairs[start..end] {
            if let Some(id) = map.object_at(cell as usize) {
                if map.objects()[id].label == label {
                    if self.overlap[id] == 0 {
                        self.touched.push(id as u16);
                    }
                    self.overlap[id] += 1;
                }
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
            Some((count, id)) if count as f32 >= min_overlap * n as f32 => {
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
            let spec = map.spec;
            for k in start..end {
                let cell = spec.cell_of_index(self.pairs[k].1 as usize);
                map.assign_object(cell, id, frame);
            }
        }
    }
}
