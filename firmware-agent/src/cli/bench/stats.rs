//! The statistics of a bench report.
//!
//! - SR: the Wilson score interval, `(p̂ + z²/2n ± z·√(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)`, z = 1.96;
//!   unlike p̂ ± z·√(p̂(1−p̂)/n) it stays inside [0, 1] and is not empty at SR 0 or 1.
//! - SPL (and any mean of a bounded per-episode value): the percentile bootstrap, 2000 resamples
//!   of the episodes with a fixed seed, so a report is reproducible.
//! - Paired SR difference of two rows on the same episodes: McNemar's exact test on the
//!   discordant pairs `b` (only A succeeds) and `c` (only B): `p = min(1, 2·P[X ≤ min(b, c)])`
//!   with `X ~ Binomial(b + c, ½)`.

/// The normal quantile of a two-sided 95 % interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval of `k` successes in `n` trials (`(0, 1)` for `n = 0`).
pub fn wilson(k: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let centre = p + z2 / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    let d = 1.0 + z2 / n;
    (
        ((centre - half) / d).max(0.0),
        ((centre + half) / d).min(1.0),
    )
}

/// Mean of `xs` (0 for none).
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        0.0
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// The `q`-quantile (0..=1) by linear interpolation between order statistics; `None` for none.
pub fn quantile(xs: &[f64], q: f64) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

/// A deterministic generator for resampling (xorshift64*).
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) as usize % n
    }
}

/// Percentile-bootstrap 95 % interval of the mean of `xs` (`resamples` draws, fixed seed).
pub fn bootstrap_mean(xs: &[f64], resamples: usize) -> (f64, f64) {
    if xs.len() < 2 {
        let m = mean(xs);
        return (m, m);
    }
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let means: Vec<f64> = (0..resamples)
        .map(|_| (0..xs.len()).map(|_| xs[rng.below(xs.len())]).sum::<f64>() / xs.len() as f64)
        .collect();
    (
        quantile(&means, 0.025).unwrap_or(0.0),
        quantile(&means, 0.975).unwrap_or(0.0),
    )
}

/// McNemar's exact two-sided p-value for `b` and `c` discordant pairs.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // P[X <= k] for X ~ Bin(n, 1/2), in logs so n in the thousands does not underflow.
    let ln_half_n = n as f64 * 0.5f64.ln();
    let mut ln_choose = 0.0f64; // ln C(n, 0)
    let mut cdf = 0.0;
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        cdf += (ln_choose + ln_half_n).exp();
    }
    (2.0 * cdf).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // 8 of 10: the Wilson 95 % interval is [0.490, 0.943] (Newcombe 1998, Table I style).
        let (lo, hi) = wilson(8, 10, Z95);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 20, Z95);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.1611).abs() < 1e-3, "{hi}");
        assert_eq!(wilson(0, 0, Z95), (0.0, 1.0));
    }

    #[test]
    fn mcnemar_exact_values() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // b = 0, c = 6: 2 · 0.5^6 = 0.03125.
        assert!((mcnemar_exact(0, 6) - 0.03125).abs() < 1e-12);
        // b = 3, c = 7: 2 · P[X <= 3], X ~ Bin(10, ½) = 2 · 176/1024 = 0.34375.
        assert!((mcnemar_exact(7, 3) - 0.34375).abs() < 1e-12);
        assert!(mcnemar_exact(5, 5) >= 1.0 - 1e-12);
    }

    #[test]
    fn quantiles_and_bootstrap() {
        let xs = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&xs, 0.5), Some(2.5));
        assert_eq!(quantile(&xs, 0.0), Some(1.0));
        assert_eq!(quantile(&[], 0.5), None);
        let ys: Vec<f64> = (0..100).map(|i| (i % 10) as f64 / 10.0).collect();
        let (lo, hi) = bootstrap_mean(&ys, 2000);
        let m = mean(&ys);
        assert!(lo < m && m < hi && hi - lo < 0.2, "{lo} {m} {hi}");
        assert_eq!(bootstrap_mean(&ys, 2000), (lo, hi), "reproducible");
    }
}
