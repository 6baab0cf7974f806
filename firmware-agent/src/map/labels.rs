//! Label interning in a fixed byte arena, so that detections never allocate on the hot path.
//!
//! Labels compare case-insensitively (ASCII) and with `_` / `-` treated as spaces, so `tv_monitor`,
//! `TV monitor` and `tv-monitor` are one label. At most `capacity` labels of at most
//! [`MAX_LABEL_BYTES`] bytes each; longer labels are truncated at a character boundary.

pub const MAX_LABEL_BYTES: usize = 64;

/// Index into a [`LabelTable`].
pub type LabelId = u16;

#[derive(Debug, Clone)]
pub struct LabelTable {
    bytes: Vec<u8>,
    spans: Vec<(u32, u8)>,
    capacity: usize,
}

#[inline]
fn norm(b: u8) -> u8 {
    match b {
        b'_' | b'-' => b' ',
        _ => b.to_ascii_lowercase(),
    }
}

fn same_label(a: &[u8], b: &str) -> bool {
    let b = b.trim().as_bytes();
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| norm(*x) == norm(*y))
}

fn truncated(label: &str) -> &str {
    let label = label.trim();
    if label.len() <= MAX_LABEL_BYTES {
        return label;
    }
    let mut end = MAX_LABEL_BYTES;
    while !label.is_char_boundary(end) {
        end -= 1;
    }
    &label[..end]
}

impl LabelTable {
    pub fn new(capacity: usize) -> Self {
        Self {
            bytes: Vec::with_capacity(capacity * MAX_LABEL_BYTES),
            spans: Vec::with_capacity(capacity),
            capacity,
        }
    }

    pub fn len(&self) -> usize {
        self.spans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    pub fn bytes_reserved(&self) -> usize {
        self.bytes.capacity() + self.spans.capacity() * std::mem::size_of::<(u32, u8)>()
    }

    pub fn find(&self, label: &str) -> Option<LabelId> {
        let label = truncated(label);
        self.spans
            .iter()
            .position(|&(s, l)| same_label(&self.bytes[s as usize..s as usize + l as usize], label))
            .map(|i| i as LabelId)
    }

    /// The id of `label`, adding it if new; `None` when the table is full (the caller counts it).
    pub fn intern(&mut self, label: &str) -> Option<LabelId> {
        if let Some(id) = self.find(label) {
            return Some(id);
        }
        if self.spans.len() >= self.capacity {
            return None;
        }
        let label = truncated(label);
        let start = self.bytes.len() as u32;
        self.bytes.extend_from_slice(label.as_bytes());
        self.spans.push((start, label.len() as u8));
        Some((self.spans.len() - 1) as LabelId)
    }

    pub fn name(&self, id: LabelId) -> &str {
        let (s, l) = self.spans[id as usize];
        // Only whole `&str`s truncated at char boundaries are stored.
        std::str::from_utf8(&self.bytes[s as usize..s as usize + l as usize]).unwrap_or("")
    }

    pub fn clear(&mut self) {
        self.bytes.clear();
        self.spans.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interning_is_normalised_and_bounded() {
        let mut t = LabelTable::new(2);
        let a = t.intern("tv_monitor").unwrap();
        assert_eq!(t.intern("TV monitor"), Some(a));
        assert_eq!(t.find("tv-monitor"), Some(a));
        let b = t.intern("sofa").unwrap();
        assert_ne!(a, b);
        assert_eq!(t.intern("bed"), None);
        assert_eq!(t.name(b), "sofa");
        let long = "é".repeat(100);
        let mut t = LabelTable::new(1);
        let id = t.intern(&long).unwrap();
        assert!(t.name(id).len() <= MAX_LABEL_BYTES);
        assert_eq!(t.find(&long), Some(id));
    }
}
