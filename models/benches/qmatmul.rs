//! Quantized matrix products on the real Gemma 3 270M GGUF's tensors: candle's `QMatMul` against
//! the packed Q8_0 kernels (`local::q8`) at every level this CPU runs, for one row (a decoding
//! step) and 451 rows (the DCoN prompt). Prints medians and the speed-up over candle measured in
//! the same run.
//!
//! `cargo bench -p instructnav-models --bench qmatmul` (after `models/fetch-weights`)

use candle_core::quantized::{gguf_file, GgmlDType, QMatMul, QTensor};
use candle_core::{Device, Module, Tensor};
use instructnav_models::local::q8::{Level, Q8Matrix};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds of `reps` calls after two warm-up calls.
fn time(reps: usize, f: &dyn Fn() -> Tensor) -> f64 {
    let mut t = Vec::with_capacity(reps + 2);
    for _ in 0..reps + 2 {
        let s = Instant::now();
        std::hint::black_box(f());
        t.push(s.elapsed().as_secs_f64());
    }
    median(t[2..].to_vec())
}

fn main() {
    let path = instructnav_models::weights_dir().join("gemma3-270m/gemma-3-270m-q4_k_m.gguf");
    let Ok(mut f) = std::fs::File::open(&path) else {
        eprintln!("{} is missing: run models/fetch-weights", path.display());
        std::process::exit(2);
    };
    let ct = gguf_file::Content::read(&mut f).expect("a GGUF file");
    let dev = Device::Cpu;
    println!(
        "threads {}, levels {:?}",
        candle_core::utils::get_num_threads(),
        Level::available()
    );
    // (tensor, re-quantized Q5_0 -> Q8_0 as the backend loads it)
    for (name, requant) in [
        ("token_embd.weight", false),
        ("blk.0.ffn_gate.weight", true),
        ("blk.0.attn_q.weight", true),
        ("blk.0.attn_k.weight", true),
        ("blk.0.ffn_down.weight", false),
        ("blk.0.attn_output.weight", false),
    ] {
        let mut q = ct.tensor(&mut f, name, &dev).expect("a Gemma 3 tensor");
        if requant && q.dtype() == GgmlDType::Q5_0 {
            let d = q.dequantize(&dev).expect("dequantize");
            q = QTensor::quantize(&d, GgmlDType::Q8_0).expect("quantize");
        }
        let (n, k) = q.shape().dims2().expect("a matrix");
        let dt = q.dtype();
        let packed: Vec<Q8Matrix> = if dt == GgmlDType::Q8_0 {
            let bytes = q.data().expect("tensor bytes");
            Level::available()
                .into_iter()
                .map(|l| Q8Matrix::from_q8_0(&bytes, n, k, l).expect("packs"))
                .collect()
        } else {
            Vec::new()
        };
        let mm = QMatMul::from_qtensor(q).expect("QMatMul");
        for m in [1usize, 451] {
            if m > 1 && n > 100_000 {
                continue; // the output matrix only ever sees the last position
            }
            let x = Tensor::randn(0f32, 1.0, (1, m, k), &dev).expect("input");
            let reps = if m == 1 { 30 } else { 5 };
            let gmac = |t: f64| (m * n * k) as f64 / t / 1e9;
            let base = time(reps, &|| mm.forward(&x).expect("candle"));
            println!(
                "{name:<25} {:<5} {n:>6} x {k:<5} m={m:<4} candle       {:>9.3} ms {:>7.1} GMAC/s",
                format!("{dt:?}"),
                base * 1e3,
                gmac(base)
            );
            for p in &packed {
                let t = time(reps, &|| x.apply_op1_no_bwd(p).expect("packed"));
                println!(
                    "{:<57} {:<12} {:>9.3} ms {:>7.1} GMAC/s  x{:.2}",
                    "",
                    p.level().name(),
                    t * 1e3,
                    gmac(t),
                    base / t
                );
            }
        }
    }
}
