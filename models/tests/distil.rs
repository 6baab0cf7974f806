//! LoRA training on a tiny random Gemma 3 the test writes itself: the training forward gives the
//! serving forward's logits, a few steps lower the loss on a fixed batch, the adapter round-trips
//! through safetensors, merged serving (weights updated at load) gives the greedy tokens of the
//! unmerged training model, an interrupted run resumes to the same adapter, and an adapter for
//! another model (by name or by shape) is refused naming both.

mod support;
use support::{max_diff, random, tmp};

use candle_core::quantized::{gguf_file, GgmlDType, QTensor};
use candle_core::Device;
use instructnav_models::local::common::Decoder;
use instructnav_models::local::common::{Kernels, LoadOptions};
use instructnav_models::local::gemma3::{argmax, Gemma3};
use instructnav_models::local::lora::Adapter;
use instructnav_models::local::train::{LoraSpec, TrainModel};
use instructnav_models::local::trainer::{self, Example, TrainParams};
use std::path::{Path, PathBuf};

const VOCAB: usize = 48;
const HIDDEN: usize = 32;
const HEADS: usize = 2;
const KV_HEADS: usize = 1;
const HEAD_DIM: usize = 16;
const LAYERS: usize = 2;
const FFN: usize = 64;

/// A Gemma 3 GGUF with random F32 weights, named `name`; one sliding and one global layer.
fn write_tiny_gemma(dir: &Path, name: &str) -> PathBuf {
    let mut tensors: Vec<(String, QTensor)> = Vec::new();
    let mut seed = 0u64;
    let mut add = |n: String, shape: &[usize], std: f32, offset: f32| {
        seed += 1;
        let t = (random(seed, shape, std, &Device::Cpu) + offset as f64).unwrap();
        tensors.push((n, QTensor::quantize(&t, GgmlDType::F32).unwrap()));
    };
    add("token_embd.weight".into(), &[VOCAB, HIDDEN], 0.5, 0.0);
    add("output_norm.weight".into(), &[HIDDEN], 0.1, 1.0);
    for i in 0..LAYERS {
        let p = format!("blk.{i}");
        for n in [
            "attn_norm",
            "post_attention_norm",
            "ffn_norm",
            "post_ffw_norm",
        ] {
            add(format!("{p}.{n}.weight"), &[HIDDEN], 0.1, 1.0);
        }
        for n in ["attn_q_norm", "attn_k_norm"] {
            add(format!("{p}.{n}.weight"), &[HEAD_DIM], 0.1, 1.0);
        }
        add(
            format!("{p}.attn_q.weight"),
            &[HEADS * HEAD_DIM, HIDDEN],
            0.3,
            0.0,
        );
        add(
            format!("{p}.attn_k.weight"),
            &[KV_HEADS * HEAD_DIM, HIDDEN],
            0.3,
            0.0,
        );
        add(
            format!("{p}.attn_v.weight"),
            &[KV_HEADS * HEAD_DIM, HIDDEN],
            0.3,
            0.0,
        );
        add(
            format!("{p}.attn_output.weight"),
            &[HIDDEN, HEADS * HEAD_DIM],
            0.3,
            0.0,
        );
        add(format!("{p}.ffn_gate.weight"), &[FFN, HIDDEN], 0.3, 0.0);
        add(format!("{p}.ffn_up.weight"), &[FFN, HIDDEN], 0.3, 0.0);
        add(format!("{p}.ffn_down.weight"), &[HIDDEN, FFN], 0.3, 0.0);
    }
    use gguf_file::Value as V;
    let md: Vec<(&str, V)> = vec![
        ("general.architecture", V::String("gemma3".into())),
        ("general.name", V::String(name.into())),
        ("gemma3.block_count", V::U32(LAYERS as u32)),
        ("gemma3.embedding_length", V::U32(HIDDEN as u32)),
        ("gemma3.feed_forward_length", V::U32(FFN as u32)),
        ("gemma3.attention.head_count", V::U32(HEADS as u32)),
        ("gemma3.attention.head_count_kv", V::U32(KV_HEADS as u32)),
        ("gemma3.attention.key_length", V::U32(HEAD_DIM as u32)),
        ("gemma3.attention.value_length", V::U32(HEAD_DIM as u32)),
        ("gemma3.attention.sliding_window", V::U32(4)),
        ("gemma3.attention.sliding_window_type", V::U32(2)),
        ("gemma3.attention.layer_norm_rms_epsilon", V::F32(1e-6)),
        ("gemma3.rope.freq_base", V::F32(1_000_000.0)),
        ("gemma3.rope.local_freq_base", V::F32(10_000.0)),
        ("gemma3.context_length", V::U32(256)),
    ];
    let path = dir.join(format!("{name}.gguf"));
    let mut f = std::fs::File::create(&path).unwrap();
    let md_refs: Vec<(&str, &V)> = md.iter().map(|(k, v)| (*k, v)).collect();
    let t_refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
    gguf_file::write(&mut f, &md_refs, &t_refs).unwrap();
    path
}

fn opts() -> LoadOptions {
    LoadOptions {
        context: 64,
        requantize: false,
        kernels: Kernels::Candle,
        lora_runtime: false,
    }
}

fn spec() -> LoraSpec {
    LoraSpec {
        rank: 4,
        alpha: 8.0,
        targets: ["attn_q", "attn_v", "attn_output", "ffn_up", "ffn_down"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        first_layer: 0,
    }
}

/// A fixed batch: the "answer" is a function of the prompt's first token, so it can be learned.
fn batch() -> Vec<Example> {
    (0..6u32)
        .map(|k| Example {
            prompt: vec![1, 2 + k, 9, 10 + k % 3, 11],
            answer: vec![20 + k, 30, 40 + k % 2],
        })
        .collect()
}

fn params(steps: u64) -> TrainParams {
    TrainParams {
        lr: 2e-2,
        accumulate: 3,
        epochs: 100,
        warmup: 1,
        checkpoint_every: 2,
        max_steps: steps,
        ..TrainParams::default()
    }
}

fn mean_loss(m: &TrainModel, ex: &[Example]) -> f32 {
    let s: f32 = ex
        .iter()
        .map(|e| {
            m.loss(&e.prompt, &e.answer)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        })
        .sum();
    s / ex.len() as f32
}

/// Greedy tokens of the serving model (KV cache, merged weights).
fn serve_greedy(m: &Gemma3, prompt: &[u32], n: usize) -> Vec<u32> {
    let mut cache = m.new_cache();
    let mut logits = m.forward(prompt, &mut cache).unwrap();
    let mut out = Vec::new();
    for _ in 0..n {
        let t = argmax(&logits).unwrap();
        out.push(t);
        logits = m.forward(&[t], &mut cache).unwrap();
    }
    out
}

#[test]
fn training_forward_gives_the_serving_forward_logits() {
    let dir = tmp("distil-forward");
    let path = write_tiny_gemma(&dir, "tiny-gemma");
    let tm = TrainModel::load(&path, &spec(), 64, 1, None).unwrap();
    let (serve, _) = Gemma3::load(&path, opts()).unwrap();
    // Longer than the sliding window (4), so the local layer's mask matters.
    let tokens: Vec<u32> = (0..12).map(|i| (i * 7 % VOCAB) as u32).collect();
    let a = tm.last_logits(&tokens).unwrap();
    let mut cache = serve.new_cache();
    let b = serve.forward(&tokens, &mut cache).unwrap();
    let d = max_diff(&a, &b);
    // The serving model keeps the embedding rows as f16.
    assert!(d < 2e-3, "training and serving logits differ by {d}");
}

#[test]
fn a_few_steps_lower_the_loss_and_merged_serving_matches() {
    let dir = tmp("distil-train");
    let path = write_tiny_gemma(&dir, "tiny-gemma");
    let tm = TrainModel::load(&path, &spec(), 64, 1, None).unwrap();
    let ex = batch();
    let before = mean_loss(&tm, &ex);
    let ckpt = dir.join("a.ckpt");
    let (adapter, summary) = trainer::train(
        &tm,
        &ex,
        &params(40),
        &ckpt,
        false,
        Some("T {instruction}".into()),
        "test",
        |_| {},
    )
    .unwrap();
    let after = mean_loss(&tm, &ex);
    assert!(
        after < 0.5 * before,
        "loss {before} -> {after} after {} steps",
        summary.steps
    );
    assert_eq!(summary.steps, 40);

    // Round trip (f16 on disk).
    let file = dir.join("a.safetensors");
    adapter.save(&file).unwrap();
    let back = Adapter::load(&file).unwrap();
    assert_eq!(back.rank, 4);
    assert_eq!(back.base.name, "tiny-gemma");
    assert_eq!(back.prompt_template.as_deref(), Some("T {instruction}"));
    assert_eq!(back.pairs.len(), adapter.pairs.len());
    for (name, (a, b)) in &adapter.pairs {
        let (a2, b2) = &back.pairs[name];
        assert!(max_diff(a, a2) < 1e-2 && max_diff(b, b2) < 1e-2, "{name}");
    }

    // Merged at load (serving) vs applied at run time (the training model), same adapter values.
    let unmerged = TrainModel::load(&path, &spec(), 64, 1, Some(&back)).unwrap();
    let (mut f, ct) = instructnav_models::local::common::open_gguf(&path, "").unwrap();
    let merged = Gemma3::from_gguf(&ct, &mut f, &path, opts(), Some((&file, &back))).unwrap();
    for e in &ex {
        // The trained answer's first tokens (clear margins; later ones may be near ties that
        // the serving model's f16 embedding rows decide differently).
        let a = unmerged.greedy(&e.prompt, 2).unwrap();
        let b = serve_greedy(&merged, &e.prompt, 2);
        assert_eq!(a, b, "prompt {:?}", e.prompt);
        assert_eq!(a, e.answer[..2], "the trained answer");
        let seq: Vec<u32> = e.prompt.iter().chain(&e.answer).copied().collect();
        let mut cache = merged.new_cache();
        let u = unmerged.last_logits(&seq).unwrap();
        let d = max_diff(&u, &merged.forward(&seq, &mut cache).unwrap());
        let scale = u.abs().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert!(
            d < 1e-3 * scale.max(1.0),
            "merged and unmerged logits differ by {d} (largest {scale})"
        );
    }
    // Applied at run time (the low-rank product added to each output) instead of merged.
    let (mut f, ct) = instructnav_models::local::common::open_gguf(&path, "").unwrap();
    let runtime = Gemma3::from_gguf(
        &ct,
        &mut f,
        &path,
        LoadOptions {
            lora_runtime: true,
            ..opts()
        },
        Some((&file, &back)),
    )
    .unwrap();
    for e in &ex {
        let seq: Vec<u32> = e.prompt.iter().chain(&e.answer).copied().collect();
        let (mut c1, mut c2) = (merged.new_cache(), runtime.new_cache());
        let d = max_diff(
            &merged.forward(&seq, &mut c1).unwrap(),
            &runtime.forward(&seq, &mut c2).unwrap(),
        );
        assert!(d < 1e-3, "merged and run-time adapters differ by {d}");
        assert_eq!(serve_greedy(&runtime, &e.prompt, 2), e.answer[..2]);
    }
    // The adapter changed the answers (it is not a no-op).
    let (base, _) = Gemma3::load(&path, opts()).unwrap();
    let changed = ex
        .iter()
        .filter(|e| serve_greedy(&base, &e.prompt, 3) != serve_greedy(&merged, &e.prompt, 3))
        .count();
    assert!(changed > 0);
}

#[test]
fn an_interrupted_run_resumes_to_the_same_adapter() {
    let dir = tmp("distil-resume");
    let path = write_tiny_gemma(&dir, "tiny-gemma");
    let ex = batch();
    let straight = TrainModel::load(&path, &spec(), 64, 1, None).unwrap();
    let (a, _) = trainer::train(
        &straight,
        &ex,
        &params(6),
        &dir.join("s.ckpt"),
        false,
        None,
        "s",
        |_| {},
    )
    .unwrap();
    let first = TrainModel::load(&path, &spec(), 64, 1, None).unwrap();
    let ckpt = dir.join("r.ckpt");
    trainer::train(&first, &ex, &params(4), &ckpt, false, None, "r", |_| {}).unwrap();
    let from = trainer::checkpoint_adapter(&ckpt)
        .unwrap()
        .expect("a checkpoint");
    let second = TrainModel::load(&path, &spec(), 64, 1, Some(&from)).unwrap();
    let (b, s) = trainer::train(&second, &ex, &params(6), &ckpt, true, None, "r", |_| {}).unwrap();
    assert_eq!(s.resumed_from_step, 4);
    assert_eq!(s.steps, 2);
    for (name, (xa, xb)) in &a.pairs {
        let (ya, yb) = &b.pairs[name];
        let d = max_diff(xa, ya).max(max_diff(xb, yb));
        assert!(d < 1e-5, "{name} differs by {d}");
    }
}

#[test]
fn an_adapter_for_another_model_is_refused_naming_both() {
    let dir = tmp("distil-refuse");
    let path = write_tiny_gemma(&dir, "tiny-gemma");
    let other = write_tiny_gemma(&dir, "other-gemma");
    let tm = TrainModel::load(&other, &spec(), 64, 1, None).unwrap();
    let file = dir.join("other.safetensors");
    tm.adapter(None, "x".into()).save(&file).unwrap();
    let a = Adapter::load(&file).unwrap();
    let (mut f, ct) = instructnav_models::local::common::open_gguf(&path, "").unwrap();
    let err = Gemma3::from_gguf(&ct, &mut f, &path, opts(), Some((&file, &a)))
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("other-gemma")
            && err.contains("tiny-gemma")
            && err.contains("other.safetensors"),
        "{err}"
    );
    // Same name, wrong shapes: a rank-4 update of a 32 x 32 matrix declared for a 16-wide one.
    let mut bad = Adapter::load(&file).unwrap();
    bad.base.name = "tiny-gemma".into();
    let (name, (a0, b0)) = bad
        .pairs
        .iter()
        .next()
        .map(|(k, v)| (k.clone(), v.clone()))
        .unwrap();
    bad.pairs
        .insert(name.clone(), (a0.narrow(1, 0, 16).unwrap(), b0));
    let err = Gemma3::from_gguf(&ct, &mut f, &path, opts(), Some((&file, &bad)))
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains(&name) && err.contains("tiny-gemma"), "{err}");
    // A file that is not an adapter names itself.
    std::fs::write(dir.join("junk.safetensors"), b"not safetensors").unwrap();
    let err = Adapter::load(&dir.join("junk.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("junk.safetensors"), "{err}");
}
