//! Grouped-query attention of new positions over a layer's KV cache, on f32 slices.
//!
//! For query head `h` at position `p = past + i` (row `i` of the pass):
//! `o_{i,h} = Σ_j softmax_j(q_{i,h} · k_{j,g} / sqrt(d)) v_{j,g}` over the visible keys `j`,
//! `g = h / (n_head / n_kv)` the key/value head the query head shares, and `j` visible when
//! `j ≤ p` and, with a sliding window `w`, `p - j < w` (each position sees itself and the
//! `w - 1` before it, llama.cpp's and Hugging Face's window).
//!
//! One (head, row) pair is one task on candle's thread pool. Every pair is computed alone, in
//! the same order of operations whatever else runs in the pass, so a position's output does not
//! depend on how positions are grouped into passes (a prefix resumed from the cache attends
//! exactly as in a fresh run) nor on the instruction set: the dot products keep 16 partial sums
//! combined by fused multiply-adds (`f32::mul_add`), which AVX-512, AVX2 + FMA, NEON and the
//! portable fallback all evaluate exactly. The softmax is candle's: `exp(s - max) / Σ`.
//! Hidden keys are never visited, so a causal pass costs half a dense product and a sliding
//! layer at most its window; no mask is built.

/// The heads of an attention layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Heads {
    pub n_head: usize,
    pub n_kv: usize,
    pub head_dim: usize,
}

/// The positions of one pass and the cache they attend over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Span {
    /// New positions in this pass.
    pub l: usize,
    /// Positions before them, already in the cache.
    pub past: usize,
    /// Positions each key/value head's buffer has room for (its row stride).
    pub cap: usize,
    pub window: Option<usize>,
}

impl Span {
    /// The keys row `i` sees: `lo..hi`.
    fn visible(&self, i: usize) -> std::ops::Range<usize> {
        let p = self.past + i;
        let lo = self.window.map_or(0, |w| (p + 1).saturating_sub(w));
        lo..p + 1
    }
}

/// `out (l, n_head·head_dim)` from `q (n_head, l, head_dim)` and the cache's `k`, `v`
/// (`(n_kv, cap, head_dim)`, positions `0..past + l` written). Panics if a slice is shorter than
/// its shape says (a caller's bug, not input).
pub(crate) fn attend_rows(h: Heads, s: Span, q: &[f32], k: &[f32], v: &[f32], out: &mut [f32]) {
    let d = h.head_dim;
    assert!(h.n_kv > 0 && h.n_head.is_multiple_of(h.n_kv) && d > 0);
    assert!(s.past + s.l <= s.cap, "attend_rows: {s:?} past the cache");
    assert!(q.len() >= h.n_head * s.l * d, "attend_rows: q too short");
    assert!(k.len() >= h.n_kv * s.cap * d && v.len() >= h.n_kv * s.cap * d);
    assert!(
        out.len() >= s.l * h.n_head * d,
        "attend_rows: out too short"
    );
    let kernel = kernel();
    let rep = h.n_head / h.n_kv;
    let scale = (d as f32).sqrt();
    let out_ptr = super::q8::SharedOut(out.as_mut_ptr());
    let out_ptr = &out_ptr;
    candle_core::utils::barrier_pool().execute_chunked(h.n_head * s.l, |tasks| {
        let mut scores = Vec::new();
        for task in tasks {
            let (head, i) = (task / s.l, task % s.l);
            let g = head / rep;
            let keys = s.visible(i);
            let rows = (g * s.cap + keys.start) * d..(g * s.cap + keys.end) * d;
            let qrow = &q[(head * s.l + i) * d..][..d];
            // SAFETY: task (head, i) writes only `out[i][head·d .. head·d + d]`, so the
            // workers' writes are disjoint; `out` outlives the pool call and is long enough.
            let orow = unsafe {
                std::slice::from_raw_parts_mut(out_ptr.0.add((i * h.n_head + head) * d), d)
            };
            kernel(qrow, &k[rows.clone()], &v[rows], scale, &mut scores, orow);
        }
    });
}

/// One query row against its visible keys: `out = softmax(q·kⱼ / scale) · v`.
type RowKernel = fn(&[f32], &[f32], &[f32], f32, &mut Vec<f32>, &mut [f32]);

/// The row kernel compiled for the best instruction set this CPU has (the same results on each).
fn kernel() -> RowKernel {
    #[cfg(target_arch = "x86_64")]
    {
        static PICK: std::sync::OnceLock<RowKernel> = std::sync::OnceLock::new();
        *PICK.get_or_init(|| {
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY (of the call inside): the CPU has AVX-512F, checked here.
                |q, k, v, s, sc, o| unsafe { x86::row_avx512(q, k, v, s, sc, o) }
            } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            {
                // SAFETY (of the call inside): the CPU has AVX2 and FMA, checked here.
                |q, k, v, s, sc, o| unsafe { x86::row_avx2(q, k, v, s, sc, o) }
            } else {
                row
            }
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        row
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    #[target_feature(enable = "avx512f,fma")]
    pub(super) unsafe fn row_avx512(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        scale: f32,
        scores: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        super::row(q, k, v, scale, scores, out)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn row_avx2(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        scale: f32,
        scores: &mut Vec<f32>,
        out: &mut [f32],
    ) {
        super::row(q, k, v, scale, scores, out)
    }
}

/// Partial sums a dot product keeps (one AVX-512 register, two AVX2 ones, four NEON ones).
const LANES: usize = 16;

/// `Σ aᵢ bᵢ` in [`LANES`] fused partial sums, then a fixed pairwise reduction.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let (a_body, a_tail) = a.split_at(a.len() / LANES * LANES);
    let (b_body, b_tail) = b.split_at(a_body.len());
    for (x, y) in a_body.chunks_exact(LANES).zip(b_body.chunks_exact(LANES)) {
        for j in 0..LANES {
            acc[j] = x[j].mul_add(y[j], acc[j]);
        }
    }
    for (j, (x, y)) in a_tail.iter().zip(b_tail).enumerate() {
        acc[j] = x.mul_add(*y, acc[j]);
    }
    let mut w = LANES;
    while w > 1 {
        w /= 2;
        for j in 0..w {
            acc[j] += acc[j + w];
        }
    }
    acc[0]
}

/// See [`RowKernel`]; `k` and `v` hold the visible rows only, `head_dim = q.len()` apart.
#[inline(always)]
fn row(q: &[f32], k: &[f32], v: &[f32], scale: f32, scores: &mut Vec<f32>, out: &mut [f32]) {
    let d = q.len();
    // Plain loops, no closures: a closure is a function of its own, compiled without the
    // caller's target features (its `mul_add` would become a call to `fmaf`).
    scores.clear();
    let mut max = f32::NEG_INFINITY;
    for kr in k.chunks_exact(d) {
        let s = dot(q, kr) / scale;
        max = max.max(s);
        scores.push(s);
    }
    let mut sum = 0f32;
    for s in scores.iter_mut() {
        *s = (*s - max).exp();
        sum += *s;
    }
    out.fill(0.0);
    for (p, vr) in scores.iter().zip(v.chunks_exact(d)) {
        let p = p / sum;
        for (o, x) in out.iter_mut().zip(vr) {
            *o = p.mul_add(*x, *o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic values in [-1, 1).
    fn det(n: usize, seed: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (((i * 7919 + seed * 104_729) % 2003) as f32 / 1001.5) - 1.0)
            .collect()
    }

    /// The definition in f64, dense, with an explicit mask.
    fn reference(h: Heads, s: Span, q: &[f32], k: &[f32], v: &[f32]) -> Vec<f64> {
        let d = h.head_dim;
        let mut out = vec![0f64; s.l * h.n_head * d];
        for head in 0..h.n_head {
            let g = head / (h.n_head / h.n_kv);
            for i in 0..s.l {
                let p = s.past + i;
                let vis = |j: usize| j <= p && s.window.is_none_or(|w| p - j < w);
                let sc: Vec<f64> = (0..s.past + s.l)
                    .map(|j| {
                        if !vis(j) {
                            return f64::NEG_INFINITY;
                        }
                        (0..d)
                            .map(|c| {
                                q[(head * s.l + i) * d + c] as f64
                                    * k[(g * s.cap + j) * d + c] as f64
                            })
                            .sum::<f64>()
                            / (d as f64).sqrt()
                    })
                    .collect();
                let m = sc.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = sc.iter().map(|x| (x - m).exp()).collect();
                let z: f64 = e.iter().sum();
                for (j, p) in e.iter().enumerate() {
                    for c in 0..d {
                        out[(i * h.n_head + head) * d + c] +=
                            p / z * v[(g * s.cap + j) * d + c] as f64;
                    }
                }
            }
        }
        out
    }

    fn run(h: Heads, s: Span, q: &[f32], k: &[f32], v: &[f32]) -> Vec<f32> {
        let mut out = vec![f32::NAN; s.l * h.n_head * h.head_dim];
        attend_rows(h, s, q, k, v, &mut out);
        out
    }

    #[test]
    fn matches_the_definition_with_causal_and_sliding_visibility() {
        for (n_head, n_kv, d) in [(4, 1, 256), (4, 2, 64), (2, 2, 20)] {
            let h = Heads {
                n_head,
                n_kv,
                head_dim: d,
            };
            for (l, past, window) in [
                (1, 0, None),
                (5, 0, None),
                (3, 9, None),
                (1, 40, Some(8)),
                (6, 10, Some(4)),
            ] {
                let s = Span {
                    l,
                    past,
                    cap: past + l + 3,
                    window,
                };
                let q = det(n_head * l * d, 1);
                let k = det(n_kv * s.cap * d, 2);
                let v = det(n_kv * s.cap * d, 3);
                let got = run(h, s, &q, &k, &v);
                let want = reference(h, s, &q, &k, &v);
                for (a, b) in got.iter().zip(&want) {
                    assert!((*a as f64 - b).abs() < 1e-5, "{h:?} {s:?}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn a_position_comes_out_bit_for_bit_however_passes_are_grouped() {
        let h = Heads {
            n_head: 4,
            n_kv: 1,
            head_dim: 256,
        };
        let cap = 64;
        let (k, v) = (det(cap * 256, 5), det(cap * 256, 6));
        let q = det(4 * 9 * 256, 7);
        let whole = run(
            h,
            Span {
                l: 9,
                past: 0,
                cap,
                window: Some(5),
            },
            &q,
            &k,
            &v,
        );
        // Position 8 alone, after 8 cached ones: its query rows picked out of `q`.
        let q8: Vec<f32> = (0..4)
            .flat_map(|head| q[(head * 9 + 8) * 256..][..256].to_vec())
            .collect();
        let alone = run(
            h,
            Span {
                l: 1,
                past: 8,
                cap,
                window: Some(5),
            },
            &q8,
            &k,
            &v,
        );
        assert_eq!(&whole[8 * 4 * 256..], &alone[..]);
    }

    #[test]
    fn every_instruction_set_gives_the_portable_result() {
        let (q, k, v) = (det(256, 1), det(40 * 256, 2), det(40 * 256, 3));
        let mut want = vec![0f32; 256];
        row(&q, &k, &v, 16.0, &mut Vec::new(), &mut want);
        let mut got = vec![0f32; 256];
        kernel()(&q, &k, &v, 16.0, &mut Vec::new(), &mut got);
        assert_eq!(got, want);
    }
}
