//! Llama on tiny randomly initialised models that the test writes itself (no Llama weights exist on
//! this machine), as GGUF and as a Hugging Face safetensors checkpoint: our forward pass gives the
//! logits of candle's own `quantized_llama` and `llama` on the same weights, a cache cut back to a
//! prefix resumes exactly, the byte-level (`gpt2`) GGUF tokenizer round-trips, and the local
//! backend returns a constrained DCoN answer that parses with the Llama 3 chat template.

mod support;
use support::{max_diff, random, tmp};

use candle_core::quantized::{gguf_file, GgmlDType, QTensor};
use candle_core::{Device, Tensor};
use instructnav_models::local::common::LoadOptions;
use instructnav_models::local::model::LocalModel;
use instructnav_models::local::tokenizer::GgufTokenizer;
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Role, TextBackend};
use std::path::{Path, PathBuf};

const HIDDEN: usize = 32;
const HEADS: usize = 4;
const KV_HEADS: usize = 2;
const LAYERS: usize = 2;
const FFN: usize = 64;
const SPECIALS: [&str; 5] = [
    "<|begin_of_text|>",
    "<|end_of_text|>",
    "<|start_header_id|>",
    "<|end_header_id|>",
    "<|eot_id|>",
];

/// The 256 byte symbols of byte-level BPE, then a few merges, then the Llama 3 control tokens.
fn vocab() -> (Vec<String>, Vec<String>, Vec<i32>) {
    support::byte_level_vocab(
        &["Ġ t", "h e", "Ġt he", "Ġ a", "Ġ R", "e a", "o n"],
        &SPECIALS,
    )
}

/// The same kind of model as a Hugging Face checkpoint: `model.safetensors`, `config.json` (with
/// Llama 3.1 rope scaling) and `tokenizer.json`.
fn write_tiny_hf(dir: &Path, gguf: &Path) -> serde_json::Value {
    let dev = Device::Cpu;
    let (tokens, _, _) = vocab();
    let n_vocab = tokens.len();
    let head_dim = HIDDEN / HEADS;
    let mut t = std::collections::HashMap::new();
    let mut seed = 100u64;
    let mut add = |name: String, shape: &[usize], std: f32| {
        seed += 1;
        t.insert(name, random(seed, shape, std, &dev));
    };
    add("model.embed_tokens.weight".into(), &[n_vocab, HIDDEN], 0.5);
    add("model.norm.weight".into(), &[HIDDEN], 1.0);
    add("lm_head.weight".into(), &[n_vocab, HIDDEN], 0.3);
    for i in 0..LAYERS {
        let p = format!("model.layers.{i}");
        add(format!("{p}.input_layernorm.weight"), &[HIDDEN], 1.0);
        add(
            format!("{p}.post_attention_layernorm.weight"),
            &[HIDDEN],
            1.0,
        );
        add(
            format!("{p}.self_attn.q_proj.weight"),
            &[HIDDEN, HIDDEN],
            0.3,
        );
        add(
            format!("{p}.self_attn.k_proj.weight"),
            &[KV_HEADS * head_dim, HIDDEN],
            0.3,
        );
        add(
            format!("{p}.self_attn.v_proj.weight"),
            &[KV_HEADS * head_dim, HIDDEN],
            0.3,
        );
        add(
            format!("{p}.self_attn.o_proj.weight"),
            &[HIDDEN, HIDDEN],
            0.3,
        );
        add(format!("{p}.mlp.gate_proj.weight"), &[FFN, HIDDEN], 0.3);
        add(format!("{p}.mlp.up_proj.weight"), &[FFN, HIDDEN], 0.3);
        add(format!("{p}.mlp.down_proj.weight"), &[HIDDEN, FFN], 0.3);
    }
    candle_core::safetensors::save(&t, dir.join("model.safetensors")).unwrap();
    let config = serde_json::json!({
        "architectures": ["LlamaForCausalLM"],
        "hidden_size": HIDDEN, "intermediate_size": FFN, "num_hidden_layers": LAYERS,
        "num_attention_heads": HEADS, "num_key_value_heads": KV_HEADS, "rms_norm_eps": 1e-5,
        "rope_theta": 500000.0, "vocab_size": n_vocab, "max_position_embeddings": 4096,
        "tie_word_embeddings": false, "bos_token_id": n_vocab - 5,
        "eos_token_id": [n_vocab - 4, n_vocab - 1],
        "rope_scaling": {"rope_type": "llama3", "factor": 8.0, "low_freq_factor": 1.0,
                          "high_freq_factor": 4.0, "original_max_position_embeddings": 16}
    });
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let mut f = std::fs::File::open(gguf).unwrap();
    let ct = gguf_file::Content::read(&mut f).unwrap();
    GgufTokenizer::from_gguf(&ct)
        .unwrap()
        .hf()
        .unwrap()
        .save(dir.join("tokenizer.json"), false)
        .unwrap();
    config
}

fn write_tiny_llama(dir: &Path) -> PathBuf {
    write_tiny_llama_as(dir, GgmlDType::F32)
}

/// The tiny Llama GGUF with its matrices stored as `dtype` (norms stay F32).
fn write_tiny_llama_as(dir: &Path, dtype: GgmlDType) -> PathBuf {
    write_tiny_llama_with(dir, dtype, None)
}

/// The same with `tokenizer.chat_template` set to `template`.
fn write_tiny_llama_with(dir: &Path, dtype: GgmlDType, template: Option<&str>) -> PathBuf {
    write_tiny_llama_meta(dir, dtype, template, vec![])
}

/// A metadata key replaced (`Some`) or removed (`None`).
type MetaEdit = (&'static str, Option<gguf_file::Value>);

/// The same with metadata keys replaced or removed.
fn write_tiny_llama_meta(
    dir: &Path,
    dtype: GgmlDType,
    template: Option<&str>,
    edits: Vec<MetaEdit>,
) -> PathBuf {
    let dev = Device::Cpu;
    let (tokens, merges, types) = vocab();
    let n_vocab = tokens.len();
    let mut tensors: Vec<(String, QTensor)> = Vec::new();
    let mut seed = 0u64;
    let mut add = |name: String, shape: &[usize], std: f32| {
        seed += 1;
        let t = random(seed, shape, std, &dev);
        let dt = if shape.len() == 2 {
            dtype
        } else {
            GgmlDType::F32
        };
        tensors.push((name, QTensor::quantize(&t, dt).unwrap()));
    };
    let head_dim = HIDDEN / HEADS;
    add("token_embd.weight".into(), &[n_vocab, HIDDEN], 0.5);
    add("output_norm.weight".into(), &[HIDDEN], 1.0);
    add("output.weight".into(), &[n_vocab, HIDDEN], 0.3);
    for i in 0..LAYERS {
        let p = format!("blk.{i}");
        add(format!("{p}.attn_norm.weight"), &[HIDDEN], 1.0);
        add(format!("{p}.ffn_norm.weight"), &[HIDDEN], 1.0);
        add(format!("{p}.attn_q.weight"), &[HIDDEN, HIDDEN], 0.3);
        add(
            format!("{p}.attn_k.weight"),
            &[KV_HEADS * head_dim, HIDDEN],
            0.3,
        );
        add(
            format!("{p}.attn_v.weight"),
            &[KV_HEADS * head_dim, HIDDEN],
            0.3,
        );
        add(format!("{p}.attn_output.weight"), &[HIDDEN, HIDDEN], 0.3);
        add(format!("{p}.ffn_gate.weight"), &[FFN, HIDDEN], 0.3);
        add(format!("{p}.ffn_up.weight"), &[FFN, HIDDEN], 0.3);
        add(format!("{p}.ffn_down.weight"), &[HIDDEN, FFN], 0.3);
    }
    use gguf_file::Value as V;
    let strs = |v: &[String]| V::Array(v.iter().map(|s| V::String(s.clone())).collect());
    let md: Vec<(&str, V)> = vec![
        ("general.architecture", V::String("llama".into())),
        ("llama.block_count", V::U32(LAYERS as u32)),
        ("llama.embedding_length", V::U32(HIDDEN as u32)),
        ("llama.feed_forward_length", V::U32(FFN as u32)),
        ("llama.attention.head_count", V::U32(HEADS as u32)),
        ("llama.attention.head_count_kv", V::U32(KV_HEADS as u32)),
        ("llama.rope.dimension_count", V::U32(head_dim as u32)),
        ("llama.rope.freq_base", V::F32(500_000.0)),
        ("llama.attention.layer_norm_rms_epsilon", V::F32(1e-5)),
        ("llama.context_length", V::U32(4096)),
        ("tokenizer.ggml.model", V::String("gpt2".into())),
        ("tokenizer.ggml.tokens", strs(&tokens)),
        ("tokenizer.ggml.merges", strs(&merges)),
        (
            "tokenizer.ggml.token_type",
            V::Array(types.iter().map(|&t| V::I32(t)).collect()),
        ),
        ("tokenizer.ggml.bos_token_id", V::U32((n_vocab - 5) as u32)),
        ("tokenizer.ggml.eos_token_id", V::U32((n_vocab - 4) as u32)),
    ];
    let mut md = md;
    if let Some(t) = template {
        md.push(("tokenizer.chat_template", V::String(t.into())));
    }
    for (key, value) in edits {
        md.retain(|(k, _)| *k != key);
        md.extend(value.map(|v| (key, v)));
    }
    let path = dir.join("tiny-llama.gguf");
    let mut f = std::fs::File::create(&path).unwrap();
    let md_refs: Vec<(&str, &V)> = md.iter().map(|(k, v)| (*k, v)).collect();
    let t_refs: Vec<(&str, &QTensor)> = tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
    gguf_file::write(&mut f, &md_refs, &t_refs).unwrap();
    path
}

#[test]
fn forward_matches_candle_quantized_llama_and_the_cache_resumes() {
    matches_candle_quantized_llama("llama-fwd", GgmlDType::F32, 1e-4);
}

/// Q8_0 weights run on the packed int8 kernels (on an x86-64 CPU with AVX2), the reference on
/// candle's own.
#[test]
fn packed_q8_forward_matches_candle_quantized_llama() {
    matches_candle_quantized_llama("llama-q8", GgmlDType::Q8_0, 1e-4);
}

fn matches_candle_quantized_llama(name: &str, dtype: GgmlDType, tol: f32) {
    let dir = tmp(name);
    let path = write_tiny_llama_as(&dir, dtype);
    let (ours, _) = LocalModel::load(&path, LoadOptions::new(256)).unwrap();
    assert_eq!(ours.arch(), "llama");
    let mut f = std::fs::File::open(&path).unwrap();
    let ct = gguf_file::Content::read(&mut f).unwrap();
    let mut reference = candle_transformers::models::quantized_llama::ModelWeights::from_gguf(
        ct,
        &mut f,
        &Device::Cpu,
    )
    .unwrap();
    let ids: Vec<u32> = vec![260, 3, 77, 120, 9, 200, 31];
    let mut cache = ours.new_cache();
    let a = ours.forward(&ids, &mut cache).unwrap();
    let b = reference
        .forward(
            &Tensor::new(ids.as_slice(), &Device::Cpu)
                .unwrap()
                .unsqueeze(0)
                .unwrap(),
            0,
        )
        .unwrap()
        .squeeze(0)
        .unwrap();
    let spread = b.abs().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
    assert!(spread > 0.1, "logits carry signal: {spread}");
    assert!(
        max_diff(&a, &b) < tol,
        "prompt logits differ by {}",
        max_diff(&a, &b)
    );
    // One more token, through both caches.
    let a = ours.forward(&[42], &mut cache).unwrap();
    let b = reference
        .forward(&Tensor::new(&[[42u32]], &Device::Cpu).unwrap(), ids.len())
        .unwrap()
        .squeeze(0)
        .unwrap();
    assert!(
        max_diff(&a, &b) < tol,
        "step logits differ by {}",
        max_diff(&a, &b)
    );
    // Cut back to a shared prefix: resumes like a fresh run.
    cache.truncate(4);
    let resumed = ours.forward(&ids[4..], &mut cache).unwrap();
    let fresh = ours.forward(&ids, &mut ours.new_cache()).unwrap();
    assert!(max_diff(&resumed, &fresh) < 1e-5);
    // The last n hidden states of one pass are those of running the tokens one at a time (what
    // a drafted run is checked against); n out of range is an error.
    let all = ours.forward_last(&ids, &mut ours.new_cache(), 4).unwrap();
    assert_eq!(all.dims()[0], 4);
    let mut step_cache = ours.new_cache();
    for (i, &t) in ids.iter().enumerate() {
        let h = ours.forward_hidden(&[t], &mut step_cache).unwrap();
        if i >= ids.len() - 4 {
            let row = all.get(i + 4 - ids.len()).unwrap().unsqueeze(0).unwrap();
            assert!(
                max_diff(&row, &h) < 1e-4,
                "position {i}: {}",
                max_diff(&row, &h)
            );
        }
    }
    assert!(ours.forward_last(&ids, &mut ours.new_cache(), 0).is_err());
    assert!(ours
        .forward_last(&ids, &mut ours.new_cache(), ids.len() + 1)
        .is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn safetensors_checkpoint_matches_candle_llama() {
    let dir = tmp("llama-hf");
    let gguf = write_tiny_llama(&dir);
    let hf = dir.join("hf");
    std::fs::create_dir_all(&hf).unwrap();
    let config = write_tiny_hf(&hf, &gguf);
    let (ours, tok) = LocalModel::load(&hf, LoadOptions::new(256)).unwrap();
    assert_eq!(tok.bos, config["bos_token_id"].as_u64().unwrap() as u32);
    assert_eq!(tok.encode("the", true).unwrap()[0], tok.bos);
    use candle_transformers::models::llama as reference;
    let cfg: reference::LlamaConfig = serde_json::from_value(config).unwrap();
    let cfg = cfg.into_config(false);
    let weights =
        candle_core::safetensors::load(hf.join("model.safetensors"), &Device::Cpu).unwrap();
    let vb = candle_nn::VarBuilder::from_tensors(weights, candle_core::DType::F32, &Device::Cpu);
    let model = reference::Llama::load(vb, &cfg).unwrap();
    let mut rcache =
        reference::Cache::new(true, candle_core::DType::F32, &cfg, &Device::Cpu).unwrap();
    // Positions beyond the scaling's original context, so the Llama 3.1 divisors matter.
    let ids: Vec<u32> = (0..24).map(|k| (k * 37 % 260) as u32).collect();
    let mut cache = ours.new_cache();
    let a = ours.forward(&ids, &mut cache).unwrap();
    let input = Tensor::new(ids.as_slice(), &Device::Cpu)
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let b = model
        .forward(&input, 0, &mut rcache)
        .unwrap()
        .squeeze(0)
        .unwrap();
    assert!(
        max_diff(&a, &b) < 1e-4,
        "prompt logits differ by {}",
        max_diff(&a, &b)
    );
    let a = ours.forward(&[7], &mut cache).unwrap();
    let b = model
        .forward(
            &Tensor::new(&[[7u32]], &Device::Cpu).unwrap(),
            ids.len(),
            &mut rcache,
        )
        .unwrap()
        .squeeze(0)
        .unwrap();
    assert!(
        max_diff(&a, &b) < 1e-4,
        "step logits differ by {}",
        max_diff(&a, &b)
    );
    // A missing tensor is named with the file.
    std::fs::remove_file(hf.join("tokenizer.json")).unwrap();
    let e = LocalModel::load(&hf, LoadOptions::new(256))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("tokenizer.json"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn byte_level_gguf_tokenizer_round_trips() {
    let dir = tmp("llama-tok");
    let path = write_tiny_llama(&dir);
    let mut f = std::fs::File::open(&path).unwrap();
    let ct = gguf_file::Content::read(&mut f).unwrap();
    let tk = GgufTokenizer::from_gguf(&ct).unwrap();
    let (tokens, _, _) = vocab();
    let id = |t: &str| tokens.iter().position(|x| x == t).unwrap() as u32;
    // " the" is merged in two steps; the BOS token is prepended.
    assert_eq!(
        tk.encode(" the", true).unwrap(),
        [id("<|begin_of_text|>"), id("Ġthe")]
    );
    assert_eq!(tk.encode("<|eot_id|>", false).unwrap(), [id("<|eot_id|>")]);
    for s in [
        "Go to the fridge.",
        "émoji 🤖, tabs\tand  two spaces\n\nend",
        "{\"Reason\": \"x\"}",
    ] {
        let ids = tk.encode(s, false).unwrap();
        assert_eq!(tk.decode(&ids).unwrap(), s);
    }
    // Control tokens and partial UTF-8 bytes are never free JSON text.
    assert_eq!(tk.pieces[id("<|eot_id|>") as usize], "");
    assert_eq!(tk.pieces[id("Ġthe") as usize], " the");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn backend_gives_a_constrained_answer_with_the_llama3_template() {
    let dir = tmp("llama-backend");
    let path = write_tiny_llama(&dir);
    let mut b = support::tiny_backend(path, "llama3", 512, true).unwrap();
    let schema = support::dcon_schema();
    let req = ChatRequest {
        messages: vec![
            ChatMessage::text(Role::System, "You guide a robot."),
            ChatMessage::text(Role::User, "Go to the fridge. Observed: doorway."),
        ],
        options: GenerateOptions {
            json_schema: Some(schema),
            ..GenerateOptions::default()
        },
    };
    let prompt = b.render(&req).unwrap();
    assert!(
        prompt.starts_with(
            "<|start_header_id|>system<|end_header_id|>\n\nYou guide a robot.<|eot_id|>"
        ) && prompt.ends_with("<|start_header_id|>assistant<|end_header_id|>\n\n"),
        "{prompt:?}"
    );
    let c = b.generate(&req).unwrap();
    support::assert_dcon_answer(&c.text);
    // Again: the whole prompt but its last token comes from the prefix cache.
    b.generate(&req).unwrap();
    assert_eq!(
        b.last.cached_tokens,
        b.last.prompt_tokens - 1,
        "{:?}",
        b.last
    );
    // The next turn carries the answer: the answer's positions, kept in the cache, are reused
    // too, and the reply is the one a backend without a prefix cache gives.
    let first = b.last.prompt_tokens;
    let mut next = req.clone();
    next.messages
        .push(ChatMessage::text(Role::Assistant, &c.text));
    next.messages
        .push(ChatMessage::text(Role::User, "Observed: fridge."));
    let d = b.generate(&next).unwrap();
    assert!(b.last.cached_tokens > first, "{:?}", b.last);
    let mut fresh =
        support::tiny_backend(dir.join("tiny-llama.gguf"), "llama3", 512, false).unwrap();
    assert_eq!(fresh.generate(&next).unwrap().text, d.text);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_unknown_architecture_is_named() {
    let dir = tmp("llama-arch");
    let path = dir.join("other.gguf");
    let mut f = std::fs::File::create(&path).unwrap();
    let arch = gguf_file::Value::String("mamba".into());
    gguf_file::write(&mut f, &[("general.architecture", &arch)], &[]).unwrap();
    drop(f);
    let e = LocalModel::load(&path, LoadOptions::new(256))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("other.gguf") && e.contains("mamba") && e.contains("llama"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A tiny random LLaVA-NeXT checkpoint (original layout, `anyres`, `spatial_unpad`, a 2-layer CLIP
/// tower on 32 x 32 crops): loads from disk, preprocesses a PNG into `1 + tiles` normalised crops,
/// and answers text + image requests through the backend, deterministically.
#[test]
fn tiny_llava_checkpoint_loads_preprocesses_and_answers() {
    use candle_transformers::models::clip::{
        text_model::Activation, vision_model::ClipVisionConfig,
    };
    use candle_transformers::models::llava::{config::LLaVAConfig, LLaVA};
    use instructnav_models::local::llava::{Llava, LlavaBackend};
    let dir = tmp("llava");
    let gguf = write_tiny_llama(&dir);
    let ck = dir.join("llava");
    std::fs::create_dir_all(&ck).unwrap();
    let (tokens, _, _) = vocab();
    let n_vocab = tokens.len();
    let config = serde_json::json!({
        "architectures": ["LlavaLlamaForCausalLM"], "model_type": "llava_llama",
        "bos_token_id": n_vocab - 5, "eos_token_id": n_vocab - 4, "pad_token_id": 0,
        "hidden_size": HIDDEN, "intermediate_size": FFN, "num_hidden_layers": LAYERS,
        "num_attention_heads": HEADS, "num_key_value_heads": KV_HEADS, "rms_norm_eps": 1e-5,
        "rope_theta": 10000.0, "vocab_size": n_vocab, "max_position_embeddings": 512,
        "image_aspect_ratio": "anyres", "image_crop_resolution": 32, "image_split_resolution": 32,
        "image_grid_pinpoints": [[32, 32], [64, 32], [32, 64], [64, 64]],
        "mm_hidden_size": 16, "mm_patch_merge_type": "spatial_unpad", "mm_projector_type": "mlp2x_gelu",
        "mm_use_im_start_end": false, "mm_vision_select_feature": "patch", "mm_vision_select_layer": -2,
        "mm_vision_tower": "tiny-clip", "tokenizer_model_max_length": null, "torch_dtype": "float32",
        "use_cache": true, "tie_word_embeddings": false,
        "vision_config": {"hidden_size": 16, "intermediate_size": 32, "num_hidden_layers": 2,
                          "num_attention_heads": 2, "image_size": 32, "patch_size": 8, "projection_dim": 16}
    });
    std::fs::write(ck.join("config.json"), config.to_string()).unwrap();
    // Random weights: build the model once on a VarMap (each tensor initialised as candle's layers
    // do) and save it.
    let clip = ClipVisionConfig {
        embed_dim: 16,
        activation: Activation::QuickGelu,
        intermediate_size: 32,
        num_hidden_layers: 2,
        num_attention_heads: 2,
        projection_dim: 16,
        num_channels: 3,
        image_size: 32,
        patch_size: 8,
    };
    let varmap = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &Device::Cpu);
    let cfg: LLaVAConfig = serde_json::from_value(config).unwrap();
    LLaVA::load(vb, &cfg, Some(clip)).unwrap();
    varmap.save(ck.join("model.safetensors")).unwrap();
    let mut f = std::fs::File::open(&gguf).unwrap();
    let ct = gguf_file::Content::read(&mut f).unwrap();
    GgufTokenizer::from_gguf(&ct)
        .unwrap()
        .hf()
        .unwrap()
        .save(ck.join("tokenizer.json"), false)
        .unwrap();

    // A 50 x 30 PNG: the grid that keeps most of it is 64 x 64 (64 x 38 of image), four tiles, plus
    // the whole image.
    let img = image::RgbImage::from_fn(50, 30, |x, y| {
        image::Rgb([(x * 5) as u8, (y * 8) as u8, 128])
    });
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let llava = Llava::load(&ck).unwrap();
    let (crops, size) = llava.preprocess(&png).unwrap();
    assert_eq!(size, (50, 30));
    assert_eq!(crops.dims(), [5, 3, 32, 32]);
    let v = crops.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert!(
        v.iter().all(|x| x.is_finite() && x.abs() < 3.0),
        "normalised pixels"
    );
    drop(llava);

    use base64::Engine;
    let b64 = base64::engine::general_purpose::STANDARD.encode(&png);
    let req = ChatRequest {
        messages: vec![ChatMessage {
            role: Role::User,
            parts: vec![
                instructnav_models::Part::ImagePng { base64: b64 },
                instructnav_models::Part::Text {
                    text: "Which direction? Answer Judgement: Direction k".into(),
                },
            ],
        }],
        options: GenerateOptions {
            max_tokens: 6,
            ..GenerateOptions::default()
        },
    };
    let mut backend = LlavaBackend::load(&ck).unwrap();
    let a = backend.generate(&req).unwrap();
    // The image becomes dozens of positions (16 for the whole image, the tiles' features with a
    // newline per row), far more than its one placeholder token.
    let text_only = ChatRequest {
        messages: vec![ChatMessage::text(
            Role::User,
            "Which direction? Answer Judgement: Direction k",
        )],
        options: req.options.clone(),
    };
    let t = backend.generate(&text_only).unwrap();
    assert!(
        a.prompt_tokens.unwrap() >= t.prompt_tokens.unwrap() + 16,
        "{a:?} vs {t:?}"
    );
    assert!(a.completion_tokens.unwrap() <= 6);
    assert_eq!(
        backend.generate(&req).unwrap(),
        a,
        "greedy is deterministic"
    );
    // The same through a backend file, as the agent builds it.
    let toml = dir.join("llava.toml");
    std::fs::write(
        &toml,
        "kind = \"local-vision\"\n[local_vision]\nmodel = \"llava\"\n",
    )
    .unwrap();
    let mut built = instructnav_models::build_backend(&toml).unwrap();
    // Same positions; the random model's near-tied logits may round differently in another
    // instance (candle's CPU matmul picks kernels by alignment), so the text is not compared.
    assert_eq!(built.generate(&req).unwrap().prompt_tokens, a.prompt_tokens);
    // The checkpoint's own chat template, when it ships one: a llava-hf style ChatML template
    // that iterates the content parts (LLaVA 1.6 34B's format), then a string-content
    // Mistral-instruct one (LLaVA 1.6 Mistral's), BOS left to the ids.
    let chatml = "{% for message in messages %}{{ '<|im_start|>' + message['role'] + '\\n' }}{% for item in message['content'] %}{% if item['type'] == 'image' %}{{ '<image>\\n' }}{% elif item['type'] == 'text' %}{{ item['text'] }}{% endif %}{% endfor %}{{ '<|im_end|>' + '\\n' }}{% endfor %}{% if add_generation_prompt %}{{ '<|im_start|>assistant\\n' }}{% endif %}";
    std::fs::write(
        ck.join("tokenizer_config.json"),
        serde_json::json!({"chat_template": chatml}).to_string(),
    )
    .unwrap();
    let llava = Llava::load(&ck).unwrap();
    assert_eq!(
        llava.prompt_text(&req).unwrap(),
        "<|im_start|>user\n<image>\nWhich direction? Answer Judgement: Direction k<|im_end|>\n<|im_start|>assistant\n"
    );
    let mistral = "{{ bos_token }}{% for message in messages %}{% if message['role'] == 'user' %}{{ '[INST] ' + message['content'] + ' [/INST]' }}{% else %}{{ message['content'] + eos_token }}{% endif %}{% endfor %}";
    std::fs::write(
        ck.join("tokenizer_config.json"),
        serde_json::json!({"chat_template": mistral, "bos_token": "<s>"}).to_string(),
    )
    .unwrap();
    let llava = Llava::load(&ck).unwrap();
    assert_eq!(
        llava.prompt_text(&req).unwrap(),
        "[INST] <image>\nWhich direction? Answer Judgement: Direction k [/INST]"
    );
    let mut templated = LlavaBackend::load(&ck).unwrap();
    assert!(templated.generate(&req).unwrap().prompt_tokens.unwrap() >= 16);
    drop(llava);
    std::fs::write(
        ck.join("tokenizer_config.json"),
        "{\"chat_template\": \"{% if %}\"}",
    )
    .unwrap();
    let e = Llava::load(&ck).err().unwrap().to_string();
    assert!(e.contains("tokenizer_config.json"), "{e}");
    std::fs::remove_file(ck.join("tokenizer_config.json")).unwrap();
    // A missing checkpoint is named.
    let e = LlavaBackend::load(&dir.join("nope"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("nope"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `template = "auto"` renders the GGUF's own `tokenizer.chat_template` (its leading BOS left to
/// the tokenizer), falls back to the architecture's built-in when there is none; `gguf` without
/// one, and a template that does not parse, are errors naming the file.
#[test]
fn the_gguf_chat_template_is_used_and_errors_name_the_file() {
    let dir = tmp("llama-template");
    // Llama 3's own template, as its tokenizer_config.json ships it.
    let llama3 = "{% set loop_messages = messages %}{% for message in loop_messages %}{% set content = '<|start_header_id|>' + message['role'] + '<|end_header_id|>\n\n'+ message['content'] | trim + '<|eot_id|>' %}{% if loop.index0 == 0 %}{% set content = bos_token + content %}{% endif %}{{ content }}{% endfor %}{% if add_generation_prompt %}{{ '<|start_header_id|>assistant<|end_header_id|>\n\n' }}{% endif %}";
    let load = |path: PathBuf, template: &str| support::tiny_backend(path, template, 256, true);
    let req = ChatRequest {
        messages: vec![
            ChatMessage::text(Role::System, "You guide a robot."),
            ChatMessage::text(Role::User, "  Go to the fridge.  "),
        ],
        options: GenerateOptions::default(),
    };
    let with = write_tiny_llama_with(&dir, GgmlDType::F32, Some(llama3));
    let b = load(with.clone(), "auto").unwrap();
    assert!(
        b.template().contains("tokenizer.chat_template"),
        "{}",
        b.template()
    );
    // The file's template trims the user text (the built-in does not): it is the one rendered.
    assert_eq!(
        b.render(&req).unwrap(),
        "<|start_header_id|>system<|end_header_id|>\n\nYou guide a robot.<|eot_id|><|start_header_id|>user<|end_header_id|>\n\nGo to the fridge.<|eot_id|><|start_header_id|>assistant<|end_header_id|>\n\n"
    );
    // No template in the file: auto falls back to llama3, gguf refuses.
    std::fs::remove_file(&with).unwrap();
    let without = write_tiny_llama_with(&dir, GgmlDType::F32, None);
    let b = load(without.clone(), "auto").unwrap();
    assert_eq!(b.template(), "llama3 (built in)");
    let e = load(without.clone(), "gguf").err().unwrap().to_string();
    assert!(
        e.contains("tiny-llama.gguf") && e.contains("no chat template"),
        "{e}"
    );
    let e = load(without, "chatml").err().unwrap().to_string();
    assert!(
        e.contains("\"chatml\"") && e.contains("gemma3, llama3, plain"),
        "{e}"
    );
    let broken = write_tiny_llama_with(&dir, GgmlDType::F32, Some("{% if %}"));
    let e = load(broken, "auto").err().unwrap().to_string();
    assert!(
        e.contains("tiny-llama.gguf: tokenizer.chat_template"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A tokenizer without its end-of-sequence token (or with ids past its vocabulary) is refused,
/// naming the file and the key, instead of decoding with a made-up id.
#[test]
fn a_tokenizer_missing_its_special_tokens_is_refused_naming_the_key() {
    use gguf_file::Value as V;
    let dir = tmp("llama-special");
    let (tokens, _, _) = vocab();
    let n = tokens.len() as u32;
    let renamed: Vec<V> = tokens
        .iter()
        .map(|t| V::String(t.replace("_of_text|>", "|>")))
        .collect();
    let cases: Vec<(Vec<MetaEdit>, &str)> = vec![
        (
            vec![
                ("tokenizer.ggml.eos_token_id", None),
                ("tokenizer.ggml.tokens", Some(V::Array(renamed.clone()))),
            ],
            "`tokenizer.ggml.eos_token_id` is missing and no <|end_of_text|> token",
        ),
        (
            vec![
                ("tokenizer.ggml.bos_token_id", None),
                ("tokenizer.ggml.tokens", Some(V::Array(renamed))),
            ],
            "`tokenizer.ggml.bos_token_id` is missing and no <|begin_of_text|> token",
        ),
        (
            vec![("tokenizer.ggml.eos_token_id", Some(V::U32(n + 7)))],
            "`tokenizer.ggml.eos_token_id` = ",
        ),
    ];
    for (edits, want) in cases {
        let path = write_tiny_llama_meta(&dir, GgmlDType::F32, None, edits);
        let e = LocalModel::load(&path, LoadOptions::new(64))
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("tiny-llama.gguf") && e.contains(want), "{e}");
    }
    // Without BOS prepended, a file need not name one.
    let path = write_tiny_llama_meta(
        &dir,
        GgmlDType::F32,
        None,
        vec![
            ("tokenizer.ggml.bos_token_id", None),
            ("tokenizer.ggml.add_bos_token", Some(V::Bool(false))),
        ],
    );
    let (_, tok) = LocalModel::load(&path, LoadOptions::new(64)).unwrap();
    assert!(!tok.add_bos);
    std::fs::remove_dir_all(&dir).ok();
}
