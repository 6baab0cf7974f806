//! Wall-clock samples (per tick, per frame, per decision) in a ring allocated once: a node that
//! runs for hours keeps the newest [`Samples::capacity`] of them and its memory stays fixed.
//! Serialised as their [`Summary`].

/// An hour of 20 Hz ticks.
pub const DEFAULT_CAPACITY: usize = 72_000;

#[derive(Debug, Clone)]
pub struct Samples {
    kept: Vec<f64>,
    next: usize,
    seen: u64,
}

/// Count and quantiles of the samples kept (nearest rank).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Samples taken (the quantiles are over the newest kept ones).
    pub n: u64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "median {:.2} p99 {:.2} max {:.2} (n {})",
            self.median, self.p99, self.max, self.n
        )
    }
}

impl Default for Samples {
    fn default() -> Self {
        Samples::with_capacity(DEFAULT_CAPACITY)
    }
}

impl Samples {
    pub fn with_capacity(capacity: usize) -> Self {
        Samples {
            kept: Vec::with_capacity(capacity.max(1)),
            next: 0,
            seen: 0,
        }
    }

    pub fn capacity(&self) -> usize {
        self.kept.capacity()
    }

    /// Keeps `x`, over the oldest sample once the ring is full (never reallocates).
    pub fn push(&mut self, x: f64) {
        if self.kept.len() < self.kept.capacity() {
            self.kept.push(x);
        } else {
            self.kept[self.next] = x;
            self.next = (self.next + 1) % self.kept.len();
        }
        self.seen += 1;
    }

    /// Samples taken.
    pub fn count(&self) -> u64 {
        self.seen
    }

    /// The samples kept, in no particular order.
    pub fn values(&self) -> &[f64] {
        &self.kept
    }

    pub fn summary(&self) -> Summary {
        let mut v = self.kept.clone();
        v.sort_by(f64::total_cmp);
        let at = |p: f64| {
            v.get(((v.len().max(1) - 1) as f64 * p).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        Summary {
            n: self.seen,
            median: at(0.5),
            p99: at(0.99),
            max: v.last().copied().unwrap_or(0.0),
        }
    }
}

impl serde::Serialize for Samples {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.summary().serialize(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_keeps_the_newest_without_growing() {
        let mut s = Samples::with_capacity(4);
        for x in 1..=10 {
            s.push(x as f64);
        }
        assert_eq!(s.count(), 10);
        assert_eq!(s.capacity(), 4);
        let mut v = s.values().to_vec();
        v.sort_by(f64::total_cmp);
        assert_eq!(v, [7.0, 8.0, 9.0, 10.0]);
        let q = s.summary();
        assert_eq!((q.n, q.max), (10, 10.0));
        assert_eq!(Samples::with_capacity(3).summary(), Summary::default());
    }
}
