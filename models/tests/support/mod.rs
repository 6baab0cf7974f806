//! What the local-model tests share: the DCoN answer schema they constrain decoding with, the
//! check that an answer parses and uses only the allowed values, and the helpers of the tests that
//! write tiny random models (not every test crate uses every one of them).
#![allow(dead_code)]

use candle_core::{Device, Tensor};
use std::path::PathBuf;

/// A fixed pseudo-random fill in `[-std, std)` (candle's `randn` takes no seed on the CPU).
pub fn random(seed: u64, shape: &[usize], std: f32, dev: &Device) -> Tensor {
    let n: usize = shape.iter().product();
    let mut x = 0x9e37_79b9_7f4a_7c15u64 ^ seed.wrapping_mul(0x2545_f491_4f6c_dd1d);
    let v: Vec<f32> = (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0 * std
        })
        .collect();
    Tensor::from_vec(v, shape, dev).unwrap()
}

/// A fresh directory for one test's files.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("instructnav-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The largest absolute difference of two tensors of one shape.
pub fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// `Action` from three DCoN actions, `Landmark` from two labels or empty.
pub fn dcon_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": {
            "Reason": {"type": "string"},
            "Action": {"type": "string", "enum": ["Explore", "Approach", "Exit"]},
            "Landmark": {"type": "string", "enum": ["fridge", "doorway", ""]},
            "Flag": {"type": "boolean"}
        },
        "required": ["Reason", "Action", "Landmark", "Flag"]
    })
}

/// Panics unless `text` is a JSON answer within [`dcon_schema`].
pub fn assert_dcon_answer(text: &str) {
    let v: serde_json::Value =
        serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"));
    assert!(
        ["Explore", "Approach", "Exit"].contains(&v["Action"].as_str().unwrap()),
        "{v}"
    );
    assert!(
        ["fridge", "doorway", ""].contains(&v["Landmark"].as_str().unwrap()),
        "{v}"
    );
    assert!(v["Flag"].is_boolean() && v["Reason"].is_string(), "{v}");
}

/// A byte-level BPE vocabulary: the 256 byte symbols, the pieces of `merges` (each `"a b"`), then
/// `specials` as control tokens (type 3). Returns the tokens, the merges and the token types.
pub fn byte_level_vocab(
    merges: &[&str],
    specials: &[&str],
) -> (Vec<String>, Vec<String>, Vec<i32>) {
    let mut bytes: Vec<char> = tokenizers::pre_tokenizers::byte_level::ByteLevel::alphabet()
        .into_iter()
        .collect();
    bytes.sort();
    let mut tokens: Vec<String> = bytes.iter().map(|c| c.to_string()).collect();
    for m in merges {
        tokens.push(m.replace(' ', ""));
    }
    let mut types = vec![1; tokens.len()];
    for s in specials {
        tokens.push(s.to_string());
        types.push(3);
    }
    (
        tokens,
        merges.iter().map(|m| m.to_string()).collect(),
        types,
    )
}

/// A tiny model's backend: `model` under `template`, `context` positions, 8 `Reason` tokens,
/// the prefix cache as asked, everything else the defaults.
pub fn tiny_backend(
    model: PathBuf,
    template: &str,
    context: usize,
    prefix_cache: bool,
) -> Result<instructnav_models::local::LocalBackend, instructnav_models::BackendError> {
    instructnav_models::local::LocalBackend::load(
        instructnav_models::local::LocalConfig {
            model,
            template: template.into(),
            context,
            requantize: true,
            kernels: "auto".into(),
            prefix_cache,
            speculate: true,
            reason_tokens: 8,
            adapter: None,
            adapter_mode: "merge".into(),
        },
        std::path::Path::new("tiny.toml"),
    )
}
