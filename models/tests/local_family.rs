//! The rest of the Llama family on tiny random models the test writes itself (no such weights are
//! on this machine): Qwen 2 (q/k/v biases, tied output), Qwen 3 (per-head q/k norms, heads wider
//! than `hidden / n_head`), Phi-3 (fused q-k-v and gate-up matrices, LongRoPE factors) and Mistral
//! (a sliding window). Each gives the logits of candle-transformers' implementation of the same
//! weights, with f32 and with Q8_0 matrices on the packed int8 kernels, through a prompt and a
//! decoding step; a cache cut back to a prefix resumes exactly; `debug llm-bench`'s backend answers.

mod support;
use support::{max_diff, random, tmp};

use candle_core::quantized::{gguf_file, GgmlDType, QTensor};
use candle_core::{Device, Tensor};
use instructnav_models::local::common::{Kernels, LoadOptions};
use instructnav_models::local::model::LocalModel;
use instructnav_models::local::q8::Level;
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role, TextBackend};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const HIDDEN: usize = 32;
const HEADS: usize = 4;
const KV_HEADS: usize = 2;
const LAYERS: usize = 2;
const FFN: usize = 64;
const CHATML: [&str; 3] = ["<|endoftext|>", "<|im_start|>", "<|im_end|>"];

/// The 256 byte symbols, a few merges (digits among them), then ChatML's control tokens.
fn vocab() -> (Vec<String>, Vec<String>, Vec<i32>) {
    support::byte_level_vocab(&["Ġ t", "h e", "Ġt he", "1 2", "12 3", "o n"], &CHATML)
}

/// One architecture's tiny model.
#[derive(Clone, Copy)]
struct Spec {
    arch: &'static str,
    /// Head width (`attention.key_length` when not `HIDDEN / HEADS`).
    head_dim: usize,
    bias: bool,
    qk_norm: bool,
    fused: bool,
    tied: bool,
}

const QWEN2: Spec = Spec {
    arch: "qwen2",
    head_dim: HIDDEN / HEADS,
    bias: true,
    qk_norm: false,
    fused: false,
    tied: true,
};
const QWEN3: Spec = Spec {
    arch: "qwen3",
    head_dim: 16,
    bias: false,
    qk_norm: true,
    fused: false,
    tied: false,
};
const PHI3: Spec = Spec {
    arch: "phi3",
    head_dim: HIDDEN / HEADS,
    bias: false,
    qk_norm: false,
    fused: true,
    tied: false,
};

/// Every tensor of `spec`'s model, in Hugging Face naming, f32 (seeded by name order, so the GGUF
/// and the safetensors copies of one spec hold the same weights).
fn weights(spec: Spec) -> Vec<(String, Tensor)> {
    let dev = Device::Cpu;
    let n_vocab = vocab().0.len();
    let (q_w, kv_w) = (HEADS * spec.head_dim, KV_HEADS * spec.head_dim);
    let mut out = Vec::new();
    let mut seed = 0u64;
    let mut add = |name: String, shape: &[usize], std: f32| {
        seed += 1;
        out.push((name, random(seed, shape, std, &dev)));
    };
    add("model.embed_tokens.weight".into(), &[n_vocab, HIDDEN], 0.5);
    add("model.norm.weight".into(), &[HIDDEN], 1.0);
    if !spec.tied {
        add("lm_head.weight".into(), &[n_vocab, HIDDEN], 0.3);
    }
    for i in 0..LAYERS {
        let p = format!("model.layers.{i}");
        add(format!("{p}.input_layernorm.weight"), &[HIDDEN], 1.0);
        add(
            format!("{p}.post_attention_layernorm.weight"),
            &[HIDDEN],
            1.0,
        );
        if spec.fused {
            add(
                format!("{p}.self_attn.qkv_proj.weight"),
                &[q_w + 2 * kv_w, HIDDEN],
                0.3,
            );
            add(
                format!("{p}.mlp.gate_up_proj.weight"),
                &[2 * FFN, HIDDEN],
                0.3,
            );
        } else {
            add(format!("{p}.self_attn.q_proj.weight"), &[q_w, HIDDEN], 0.3);
            add(format!("{p}.self_attn.k_proj.weight"), &[kv_w, HIDDEN], 0.3);
            add(format!("{p}.self_attn.v_proj.weight"), &[kv_w, HIDDEN], 0.3);
            add(format!("{p}.mlp.gate_proj.weight"), &[FFN, HIDDEN], 0.3);
            add(format!("{p}.mlp.up_proj.weight"), &[FFN, HIDDEN], 0.3);
        }
        if spec.bias {
            add(format!("{p}.self_attn.q_proj.bias"), &[q_w], 0.5);
            add(format!("{p}.self_attn.k_proj.bias"), &[kv_w], 0.5);
            add(format!("{p}.self_attn.v_proj.bias"), &[kv_w], 0.5);
        }
        if spec.qk_norm {
            add(
                format!("{p}.self_attn.q_norm.weight"),
                &[spec.head_dim],
                1.0,
            );
            add(
                format!("{p}.self_attn.k_norm.weight"),
                &[spec.head_dim],
                1.0,
            );
        }
        add(format!("{p}.self_attn.o_proj.weight"), &[HIDDEN, q_w], 0.3);
        add(format!("{p}.mlp.down_proj.weight"), &[HIDDEN, FFN], 0.3);
    }
    out
}

/// A Hugging Face tensor name in GGUF's naming.
fn gguf_name(hf: &str) -> String {
    let table = [
        ("model.embed_tokens", "token_embd"),
        ("model.norm", "output_norm"),
        ("lm_head", "output"),
        ("input_layernorm", "attn_norm"),
        ("post_attention_layernorm", "ffn_norm"),
        ("self_attn.qkv_proj", "attn_qkv"),
        ("self_attn.q_proj", "attn_q"),
        ("self_attn.k_proj", "attn_k"),
        ("self_attn.v_proj", "attn_v"),
        ("self_attn.o_proj", "attn_output"),
        ("self_attn.q_norm", "attn_q_norm"),
        ("self_attn.k_norm", "attn_k_norm"),
        ("mlp.gate_up_proj", "ffn_up"),
        ("mlp.gate_proj", "ffn_gate"),
        ("mlp.up_proj", "ffn_up"),
        ("mlp.down_proj", "ffn_down"),
        ("model.layers", "blk"),
    ];
    let mut s = hf.to_string();
    for (a, b) in table {
        s = s.replace(a, b);
    }
    s
}

/// Writes `spec`'s model as `{arch}.gguf` with its matrices stored as `dtype`, plus `extra`
/// metadata and tensors.
fn write_gguf(
    dir: &Path,
    spec: Spec,
    dtype: GgmlDType,
    extra_md: Vec<(String, gguf_file::Value)>,
    extra_tensors: Vec<(String, Tensor)>,
) -> PathBuf {
    use gguf_file::Value as V;
    let (tokens, merges, types) = vocab();
    let n_vocab = tokens.len();
    let tensors: Vec<(String, QTensor)> = weights(spec)
        .into_iter()
        .map(|(n, t)| (gguf_name(&n), t))
        .chain(extra_tensors)
        .map(|(n, t)| {
            let dt = if t.rank() == 2 { dtype } else { GgmlDType::F32 };
            (n, QTensor::quantize(&t, dt).unwrap())
        })
        .collect();
    let a = spec.arch;
    let strs = |v: &[String]| V::Array(v.iter().map(|s| V::String(s.clone())).collect());
    let mut md: Vec<(String, V)> = vec![
        ("general.architecture".into(), V::String(a.into())),
        (format!("{a}.block_count"), V::U32(LAYERS as u32)),
        (format!("{a}.embedding_length"), V::U32(HIDDEN as u32)),
        (format!("{a}.feed_forward_length"), V::U32(FFN as u32)),
        (format!("{a}.attention.head_count"), V::U32(HEADS as u32)),
        (
            format!("{a}.attention.head_count_kv"),
            V::U32(KV_HEADS as u32),
        ),
        (
            format!("{a}.attention.key_length"),
            V::U32(spec.head_dim as u32),
        ),
        (
            format!("{a}.attention.value_length"),
            V::U32(spec.head_dim as u32),
        ),
        (
            format!("{a}.rope.dimension_count"),
            V::U32(spec.head_dim as u32),
        ),
        // candle's Phi-3 fixes the base at 10 000, as Phi-3 is trained.
        (format!("{a}.rope.freq_base"), V::F32(10_000.0)),
        (
            format!("{a}.attention.layer_norm_rms_epsilon"),
            V::F32(1e-6),
        ),
        (format!("{a}.context_length"), V::U32(4096)),
        ("tokenizer.ggml.model".into(), V::String("gpt2".into())),
        ("tokenizer.ggml.pre".into(), V::String("qwen2".into())),
        ("tokenizer.ggml.tokens".into(), strs(&tokens)),
        ("tokenizer.ggml.merges".into(), strs(&merges)),
        (
            "tokenizer.ggml.token_type".into(),
            V::Array(types.iter().map(|&t| V::I32(t)).collect()),
        ),
        ("tokenizer.ggml.add_bos_token".into(), V::Bool(false)),
        (
            "tokenizer.ggml.eos_token_id".into(),
            V::U32((n_vocab - 1) as u32),
        ),
    ];
    for (k, v) in extra_md {
        md.retain(|(key, _)| *key != k);
        md.push((k, v));
    }
    let path = dir.join(format!("{a}.gguf"));
    let mut f = std::fs::File::create(&path).unwrap();
    let md_refs: Vec<(&str, &V)> = md.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let t_refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
    gguf_file::write(&mut f, &md_refs, &t_refs).unwrap();
    path
}

/// A candle-transformers model run as `forward(ids (1, l), offset)`, its logits flattened.
type Reference = Box<dyn FnMut(&[u32], usize) -> Tensor>;

fn input(ids: &[u32]) -> Tensor {
    Tensor::new(ids, &Device::Cpu)
        .unwrap()
        .unsqueeze(0)
        .unwrap()
}

/// Ours on `path` against `reference` for a prompt and one step, then a cache cut back to a
/// prefix against a fresh run.
fn agrees(path: &Path, arch: &str, mut reference: Reference, tol: f32) {
    let (ours, _) = LocalModel::load(path, LoadOptions::new(256)).unwrap();
    assert_eq!(ours.arch(), arch);
    let ids: Vec<u32> = vec![258, 3, 77, 120, 9, 200, 31, 64, 5];
    let mut cache = ours.new_cache();
    let a = ours.forward(&ids, &mut cache).unwrap();
    let b = reference(&ids, 0);
    let spread = b.abs().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
    assert!(spread > 0.1, "{arch}: logits carry signal: {spread}");
    let d = max_diff(&a, &b);
    assert!(d < tol, "{arch}: prompt logits differ by {d}");
    let a = ours.forward(&[42], &mut cache).unwrap();
    let b = reference(&[42], ids.len());
    let d = max_diff(&a, &b);
    assert!(d < tol, "{arch}: step logits differ by {d}");
    cache.truncate(4);
    let resumed = ours.forward(&ids[4..], &mut cache).unwrap();
    let fresh = ours.forward(&ids, &mut ours.new_cache()).unwrap();
    assert!(max_diff(&resumed, &fresh) < 1e-5, "{arch}: resumed prefix");
}

fn read(path: &Path) -> (std::fs::File, gguf_file::Content) {
    let mut f = std::fs::File::open(path).unwrap();
    let ct = gguf_file::Content::read(&mut f).unwrap();
    (f, ct)
}

/// `spec`'s model with f32 and with Q8_0 matrices against the candle-transformers model that
/// `load` builds from the same file.
fn matches_candle(spec: Spec, load: fn(gguf_file::Content, &mut std::fs::File) -> Reference) {
    for dtype in [GgmlDType::F32, GgmlDType::Q8_0] {
        let dir = tmp(&format!("{}-{dtype:?}", spec.arch));
        let path = write_gguf(&dir, spec, dtype, vec![], vec![]);
        let (mut f, ct) = read(&path);
        agrees(&path, spec.arch, load(ct, &mut f), 1e-4);
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// The logits a candle-transformers model returns, flattened.
fn flat(t: candle_core::Result<Tensor>) -> Tensor {
    t.unwrap().flatten_all().unwrap()
}

#[test]
fn qwen2_matches_candle_quantized_qwen2() {
    use candle_transformers::models::quantized_qwen2::ModelWeights;
    matches_candle(QWEN2, |ct, f| {
        let mut m = ModelWeights::from_gguf(ct, f, &Device::Cpu).unwrap();
        Box::new(move |ids, pos| flat(m.forward(&input(ids), pos)))
    });
}

#[test]
fn qwen3_matches_candle_quantized_qwen3() {
    use candle_transformers::models::quantized_qwen3::ModelWeights;
    matches_candle(QWEN3, |ct, f| {
        let mut m = ModelWeights::from_gguf(ct, f, &Device::Cpu).unwrap();
        Box::new(move |ids, pos| flat(m.forward(&input(ids), pos)))
    });
}

#[test]
fn phi3_matches_candle_quantized_phi3() {
    use candle_transformers::models::quantized_phi3::ModelWeights;
    matches_candle(PHI3, |ct, f| {
        let mut m = ModelWeights::from_gguf(false, ct, f, &Device::Cpu).unwrap();
        Box::new(move |ids, pos| flat(m.forward(&input(ids), pos)))
    });
}

/// Writes `weights` and `config` as a Hugging Face checkpoint in `dir` (with the GGUF's tokenizer
/// as `tokenizer.json`).
fn write_hf(dir: &Path, weights: Vec<(String, Tensor)>, config: &serde_json::Value, gguf: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let t: HashMap<String, Tensor> = weights.into_iter().collect();
    candle_core::safetensors::save(&t, dir.join("model.safetensors")).unwrap();
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let (_, ct) = read(gguf);
    instructnav_models::local::tokenizer::GgufTokenizer::from_gguf(&ct)
        .unwrap()
        .hf()
        .unwrap()
        .save(dir.join("tokenizer.json"), false)
        .unwrap();
}

/// candle-transformers' Phi-3 (safetensors) on `dir`, its LongRoPE short factors `short`.
///
/// candle multiplies each frequency by its factor where Phi-3 (Hugging Face, llama.cpp) divides
/// by it: it is given the reciprocals.
fn candle_phi3(dir: &Path, short: &[f32]) -> Reference {
    use candle_transformers::models::phi3;
    let n_vocab = vocab().0.len();
    let inv: Vec<f32> = short.iter().map(|f| 1.0 / f).collect();
    let cfg: phi3::Config = serde_json::from_value(serde_json::json!({
        "vocab_size": n_vocab, "hidden_act": "silu", "hidden_size": HIDDEN,
        "intermediate_size": FFN, "num_hidden_layers": LAYERS, "num_attention_heads": HEADS,
        "num_key_value_heads": KV_HEADS, "rms_norm_eps": 1e-6, "rope_theta": 10000.0,
        "max_position_embeddings": 4096, "original_max_position_embeddings": 4096,
        "rope_scaling": {"type": "longrope", "short_factor": inv, "long_factor": inv},
        "tie_word_embeddings": false
    }))
    .unwrap();
    let w = candle_core::safetensors::load(dir.join("model.safetensors"), &Device::Cpu).unwrap();
    let vb = candle_nn::VarBuilder::from_tensors(w, candle_core::DType::F32, &Device::Cpu);
    let mut m = phi3::Model::new(&cfg, vb).unwrap();
    Box::new(move |ids, pos| flat(m.forward(&input(ids), pos)))
}

/// Phi-3's LongRoPE factors, from GGUF (`rope_factors_short`) and from `config.json`
/// (`rope_scaling.short_factor`), give candle-transformers' Phi-3 with the same factors.
#[test]
fn phi3_rope_factors_match_candle_phi3() {
    let dir = tmp("phi3-longrope");
    let half = PHI3.head_dim / 2;
    let short: Vec<f32> = (0..half).map(|i| 1.0 + 0.7 * i as f32).collect();
    let factors = Tensor::new(short.as_slice(), &Device::Cpu).unwrap();
    let gguf = write_gguf(
        &dir,
        PHI3,
        GgmlDType::F32,
        vec![(
            "phi3.rope.scaling.original_context_length".into(),
            gguf_file::Value::U32(4096),
        )],
        vec![
            ("rope_factors_short.weight".into(), factors.clone()),
            ("rope_factors_long.weight".into(), (factors * 4.0).unwrap()),
        ],
    );
    let hf = dir.join("hf");
    let config = serde_json::json!({
        "model_type": "phi3", "hidden_size": HIDDEN, "intermediate_size": FFN,
        "num_hidden_layers": LAYERS, "num_attention_heads": HEADS, "num_key_value_heads": KV_HEADS,
        "rms_norm_eps": 1e-6, "rope_theta": 10000.0, "max_position_embeddings": 4096,
        "original_max_position_embeddings": 4096, "eos_token_id": vocab().0.len() - 1,
        "rope_scaling": {"type": "longrope", "short_factor": short, "long_factor": short},
        "tie_word_embeddings": false
    });
    write_hf(&hf, weights(PHI3), &config, &gguf);
    agrees(&gguf, "phi3", candle_phi3(&hf, &short), 1e-4);
    agrees(&hf, "phi3", candle_phi3(&hf, &short), 1e-4);
    // Without the factors the logits are others: they are applied.
    let plain_dir = dir.join("plain");
    std::fs::create_dir_all(&plain_dir).unwrap();
    let plain = write_gguf(&plain_dir, PHI3, GgmlDType::F32, vec![], vec![]);
    let load = |p: &Path| LocalModel::load(p, LoadOptions::new(64)).unwrap().0;
    let ids = [258u32, 3, 77, 120, 9, 200, 31, 64, 5, 11, 12];
    let (a, b) = (load(&gguf), load(&plain));
    let d = max_diff(
        &a.forward(&ids, &mut a.new_cache()).unwrap(),
        &b.forward(&ids, &mut b.new_cache()).unwrap(),
    );
    assert!(d > 1e-3, "factors change the logits: {d}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Mistral as a Hugging Face checkpoint with `sliding_window = 5` on a 12-token prompt gives
/// candle-transformers' Mistral (whose window counts one key more: it is given 4); a decoding step
/// past the window sees the same keys as a prompt that ends there.
#[test]
fn mistral_sliding_window_matches_candle_mistral() {
    use candle_transformers::models::mistral;
    let dir = tmp("mistral-window");
    let gguf = write_gguf(&dir, QWEN2, GgmlDType::F32, vec![], vec![]);
    let spec = Spec {
        arch: "mistral",
        bias: false,
        tied: false,
        ..QWEN2
    };
    let n_vocab = vocab().0.len();
    let config = serde_json::json!({
        "model_type": "mistral", "vocab_size": n_vocab, "hidden_size": HIDDEN,
        "intermediate_size": FFN, "num_hidden_layers": LAYERS, "num_attention_heads": HEADS,
        "num_key_value_heads": KV_HEADS, "rms_norm_eps": 1e-6, "rope_theta": 10000.0,
        "max_position_embeddings": 4096, "sliding_window": 5, "eos_token_id": n_vocab - 1,
        "tie_word_embeddings": false, "hidden_act": "silu"
    });
    let hf = dir.join("hf");
    write_hf(&hf, weights(spec), &config, &gguf);
    let (ours, _) = LocalModel::load(&hf, LoadOptions::new(256)).unwrap();
    assert_eq!(ours.arch(), "mistral");
    let mut cfg: mistral::Config = serde_json::from_value(config).unwrap();
    cfg.sliding_window = Some(4);
    let w = candle_core::safetensors::load(hf.join("model.safetensors"), &Device::Cpu).unwrap();
    let vb = candle_nn::VarBuilder::from_tensors(w, candle_core::DType::F32, &Device::Cpu);
    let mut reference = mistral::Model::new(&cfg, vb).unwrap();
    let ids: Vec<u32> = (0..12).map(|k| (k * 37 % 256) as u32).collect();
    let mut cache = ours.new_cache();
    let a = ours.forward(&ids, &mut cache).unwrap();
    let b = reference
        .forward(&input(&ids), 0)
        .unwrap()
        .flatten_all()
        .unwrap();
    let d = max_diff(&a, &b);
    assert!(d < 1e-4, "windowed prompt logits differ by {d}");
    // The window hides keys: the unwindowed model gives other logits.
    let mut cfg_full = cfg.clone();
    cfg_full.sliding_window = None;
    let w = candle_core::safetensors::load(hf.join("model.safetensors"), &Device::Cpu).unwrap();
    let vb = candle_nn::VarBuilder::from_tensors(w, candle_core::DType::F32, &Device::Cpu);
    let full = mistral::Model::new(&cfg_full, vb)
        .unwrap()
        .forward(&input(&ids), 0)
        .unwrap()
        .flatten_all()
        .unwrap();
    assert!(max_diff(&a, &full) > 1e-3, "the window matters here");
    // Steps one at a time past the window give the logits of the whole prompt at once.
    let mut step_cache = ours.new_cache();
    let mut last = ours.forward(&ids[..3], &mut step_cache).unwrap();
    for &t in &ids[3..] {
        last = ours.forward(&[t], &mut step_cache).unwrap();
    }
    let d = max_diff(&last, &a);
    assert!(d < 1e-4, "stepped past the window: {d}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Qwen's pre-tokenizer splits digits one by one (Llama 3's keeps runs of three); an unknown
/// `tokenizer.ggml.pre` is refused naming the key.
#[test]
fn qwen_pre_tokenizer_splits_digits_and_unknown_ones_are_named() {
    use instructnav_models::local::tokenizer::GgufTokenizer;
    let dir = tmp("qwen-pre");
    let (tokens, _, _) = vocab();
    let id = |t: &str| tokens.iter().position(|x| x == t).unwrap() as u32;
    let tk = |pre: &str| {
        let p = write_gguf(
            &dir,
            QWEN2,
            GgmlDType::F32,
            vec![(
                "tokenizer.ggml.pre".into(),
                gguf_file::Value::String(pre.into()),
            )],
            vec![],
        );
        GgufTokenizer::from_gguf(&read(&p).1)
    };
    let qwen = tk("qwen2").unwrap();
    assert_eq!(
        qwen.encode("123", false).unwrap(),
        [id("1"), id("2"), id("3")]
    );
    assert_eq!(qwen.encode(" the", false).unwrap(), [id("Ġthe")]);
    assert!(!qwen.add_bos);
    let llama = tk("llama-bpe").unwrap();
    assert_eq!(llama.encode("123", false).unwrap(), [id("123")]);
    let e = tk("tekken").err().unwrap();
    assert!(
        e.contains("tokenizer.ggml.pre") && e.contains("tekken"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The local backend (what `debug llm-bench` and the agent run) answers a constrained DCoN request
/// on each architecture with the ChatML template the GGUF carries.
#[test]
fn each_architecture_gives_a_constrained_answer_with_its_file_template() {
    let template = "{% for m in messages %}<|im_start|>{{ m.role }}\n{{ m.content }}<|im_end|>\n\
                    {% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}";
    for spec in [QWEN2, QWEN3, PHI3] {
        let dir = tmp(&format!("family-backend-{}", spec.arch));
        let path = write_gguf(
            &dir,
            spec,
            GgmlDType::Q8_0,
            vec![(
                "tokenizer.chat_template".into(),
                gguf_file::Value::String(template.into()),
            )],
            vec![],
        );
        let mut b = support::tiny_backend(path, "auto", 512, true).unwrap();
        let req = ChatRequest {
            messages: vec![
                ChatMessage::text(Role::System, "You guide a robot."),
                ChatMessage::text(Role::User, "Go to the fridge. Observed: doorway."),
            ],
            options: GenerateOptions {
                json_schema: Some(support::dcon_schema()),
                ..GenerateOptions::default()
            },
        };
        let prompt = b.render(&req).unwrap();
        assert!(
            prompt.starts_with("<|im_start|>system\nYou guide a robot.<|im_end|>\n")
                && prompt.ends_with("<|im_start|>assistant\n"),
            "{}: {prompt:?}",
            spec.arch
        );
        let out = b.generate(&req).unwrap();
        support::assert_dcon_answer(&out.text);
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// The portable kernels (what `auto` runs on an Arm CPU without the dot-product extension, the
/// Raspberry Pi 4's Cortex-A72) give the logits of the SIMD / candle ones on the same Q8_0 file;
/// candle's own kernels, which would die of SIGILL on such a CPU, are refused there at load with
/// an error naming the file and the extension. (`scripts/test-aarch64` runs this under
/// `qemu-aarch64 -cpu cortex-a72` and `-cpu max`.)
#[test]
fn portable_kernels_run_everywhere_and_candle_is_refused_where_it_would_fault() {
    let dir = tmp("portable-q8");
    let path = write_gguf(&dir, QWEN2, GgmlDType::Q8_0, vec![], vec![]);
    let with = |kernels| LoadOptions {
        kernels,
        ..LoadOptions::new(64)
    };
    let ids = [258u32, 3, 77, 120, 9];
    let logits = |m: LocalModel| m.forward(&ids, &mut m.new_cache()).unwrap();
    let (portable, _) = LocalModel::load(&path, with(Kernels::Level(Level::Portable))).unwrap();
    let (auto, _) = LocalModel::load(&path, with(Kernels::Auto)).unwrap();
    let d = max_diff(&logits(portable), &logits(auto));
    assert!(d < 1e-4, "portable and auto logits differ by {d}");
    let candle_runs = instructnav_models::local::q8::candle_quantized_kernels_run();
    match LocalModel::load(&path, with(Kernels::Candle)) {
        Ok((m, _)) => {
            assert!(candle_runs, "loaded where candle's kernels would fault");
            assert!(
                max_diff(
                    &logits(m),
                    &logits(LocalModel::load(&path, with(Kernels::Auto)).unwrap().0)
                ) < 1e-3
            );
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(!candle_runs, "{msg}");
            assert!(
                msg.contains(&path.display().to_string()) && msg.contains("dotprod"),
                "{msg}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
