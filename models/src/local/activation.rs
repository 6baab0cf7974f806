//! Gemma's feed-forward gate, fused: `y = gelu(g) · u` with the tanh form of GELU
//! (`gelu_pytorch_tanh`, what candle's `gelu()` computes):
//! `gelu(g) = ½·g·(1 + tanh(√(2/π)·(g + 0.044715·g³)))`.
//!
//! Why: candle evaluates it with a libm `tanhf` call per value (`expm1f` inside), 4–5 % of a
//! Gemma 3 270M decoding step on 2 cores and more of a prompt. Here `tanh(a) = 1 − 2/(e^{2a} + 1)`
//! (odd, so on `|a|`, clamped at 10, beyond which it is 1 in f32), `e^z = 2ⁿ·p(r)` with `n = ⌊z·log₂e + ½⌋`,
//! `r = z − n·ln 2` (in two parts) and `p` the degree-6 Taylor polynomial (relative error
//! below 2·10⁻⁷ on `|r| ≤ ln 2 / 2`), all in plain arithmetic that the compiler vectorizes: no
//! call per value. The product's absolute error against the exact formula stays below
//! `2·10⁻⁷·|g·u|` (a test checks it over a range of inputs).

use super::common::with_f32;
use candle_core::{DType, Tensor};

/// `gelu(g) · u`, elementwise, for f32 tensors of one shape.
pub fn gelu_mul(g: &Tensor, u: &Tensor) -> candle_core::Result<Tensor> {
    if g.shape() != u.shape() {
        candle_core::bail!("gelu_mul: shapes {:?} and {:?}", g.shape(), u.shape());
    }
    // Read in place (no-ops for the contiguous f32 outputs of the projections): no copies.
    let (g, u) = (
        g.to_dtype(DType::F32)?.contiguous()?,
        u.to_dtype(DType::F32)?.contiguous()?,
    );
    let mut out = vec![0f32; g.elem_count()];
    with_f32(&g, |gv| {
        with_f32(&u, |uv| gelu_mul_slices(gv, uv, &mut out))
    })??; // one `?` per view
    Tensor::from_vec(out, g.shape(), g.device())
}

/// [`gelu_mul`] on slices of one length.
pub fn gelu_mul_slices(g: &[f32], u: &[f32], out: &mut [f32]) {
    assert!(
        g.len() == u.len() && u.len() == out.len(),
        "gelu_mul: lengths"
    );
    const C: f32 = 0.797_884_6; // √(2/π)
    for ((o, &x), &v) in out.iter_mut().zip(g).zip(u) {
        let a = C * (x + 0.044_715 * x * x * x);
        *o = 0.5 * x * (1.0 + tanh(a)) * v;
    }
}

/// `tanh(a)` as the module docs say.
#[inline(always)]
fn tanh(a: f32) -> f32 {
    let m = a.abs().min(10.0);
    let t = 1.0 - 2.0 / (exp_small(2.0 * m) + 1.0);
    t.copysign(a)
}

/// `e^z` for `0 ≤ z ≤ 20`.
#[inline(always)]
fn exp_small(z: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that `n·LN2_HI` is exact for the n that occur (≤ 29).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // z ≥ 0, so truncation is the floor.
    let n = (z * LOG2E + 0.5) as i32;
    let nf = n as f32;
    let r = z - nf * LN2_HI - nf * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact(x: f64) -> f64 {
        let c = (2.0 / std::f64::consts::PI).sqrt();
        0.5 * x * (1.0 + (c * (x + 0.044715 * x * x * x)).tanh())
    }

    #[test]
    fn matches_the_formula_to_float_rounding() {
        let g: Vec<f32> = (-40_000..=40_000).map(|i| i as f32 * 2.5e-4).collect();
        let u: Vec<f32> = g.iter().map(|x| 1.0 + 0.3 * x.sin()).collect();
        let mut out = vec![0f32; g.len()];
        gelu_mul_slices(&g, &u, &mut out);
        for ((&x, &v), &y) in g.iter().zip(&u).zip(&out) {
            let want = exact(x as f64) * v as f64;
            let tol = 2e-7 * (x as f64 * v as f64).abs().max(1e-3) + 1e-12;
            assert!((y as f64 - want).abs() <= tol, "x {x}: {y} vs {want}");
        }
    }

    #[test]
    fn extremes_saturate_and_keep_their_sign() {
        let g = [0.0, -0.0, 1e-30, 30.0, -30.0, 1e4, -1e4];
        let mut out = [f32::NAN; 7];
        gelu_mul_slices(&g, &[1.0; 7], &mut out);
        assert_eq!(out[0], 0.0);
        assert_eq!(out[3], 30.0);
        assert_eq!(out[4], -0.0);
        assert_eq!(out[5], 1e4);
        assert!(out[6] == 0.0 && out.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn agrees_with_candles_gelu() {
        let x: Vec<f32> = (0..4096).map(|i| (i as f32 - 2048.0) / 256.0).collect();
        let t = Tensor::from_vec(x.clone(), (2, 2048), &candle_core::Device::Cpu).unwrap();
        let ones = Tensor::ones((2, 2048), DType::F32, &candle_core::Device::Cpu).unwrap();
        let ours = gelu_mul(&t, &ones)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let theirs = t
            .gelu()
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (i, (a, b)) in ours.iter().zip(&theirs).enumerate() {
            assert!(
                (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                "x {}: {a} vs {b}",
                x[i]
            );
        }
    }
}
