//! Bytes of model files: GGUF headers and metadata, and text through the GGUF tokenizers.

use std::io::Cursor;

/// A GGUF file: our bounded header check; where it passes (and with candle), candle's reader,
/// every tensor read, and the tokenizer its metadata describes.
pub fn gguf(data: &[u8]) {
    let mut c = Cursor::new(data);
    if instructnav_models::gguf::check_header(&mut c, data.len() as u64).is_err() {
        return;
    }
    #[cfg(feature = "candle")]
    {
        use candle_core::quantized::gguf_file::Content;
        c.set_position(0);
        let ct = Content::read(&mut c).expect("a header our check accepts is one candle reads");
        for name in ct.tensor_infos.keys() {
            let _ = ct.tensor(&mut c, name, &candle_core::Device::Cpu);
        }
        if let Ok(tok) = instructnav_models::local::tokenizer::GgufTokenizer::from_gguf(&ct) {
            let _ = tok.encode("Find the sofa.<start_of_turn>", true);
        }
    }
}

#[cfg(feature = "candle")]
pub use with_candle::*;

#[cfg(feature = "candle")]
mod with_candle {
    use candle_core::quantized::gguf_file::{self, Value};
    use instructnav_models::local::tokenizer::GgufTokenizer;
    use std::sync::OnceLock;

    /// A metadata-only GGUF (no tensors) with a small tokenizer of `model` (`"llama"`:
    /// SentencePiece pieces with scores and control tokens; `"gpt2"`: byte-level BPE with merges).
    pub fn tokenizer_gguf(model: &str) -> Vec<u8> {
        let (tokens, types, scores, merges): (Vec<String>, Vec<i32>, Vec<f32>, Vec<String>) =
            if model == "gpt2" {
                // The 256 byte symbols of byte-level BPE, a few merges, two control tokens.
                let mut tokens: Vec<String> = byte_symbols();
                let merges = ["Ġ s", "o f", "Ġs of", "Ġsof a"];
                for m in &merges {
                    tokens.push(m.replace(' ', ""));
                }
                tokens.dedup();
                let mut types = vec![1; tokens.len()];
                for t in ["<|begin_of_text|>", "<|eot_id|>"] {
                    tokens.push(t.into());
                    types.push(3);
                }
                let scores = vec![0.0; tokens.len()];
                (
                    tokens,
                    types,
                    scores,
                    merges.iter().map(|s| s.to_string()).collect(),
                )
            } else {
                let mut tokens: Vec<String> = ["<unk>", "<bos>", "<eos>", "<start_of_turn>"]
                    .iter()
                    .map(|s| s.to_string())
                    .collect();
                let mut types = vec![2, 3, 3, 3];
                for b in 0..=255u8 {
                    tokens.push(format!("<0x{b:02X}>"));
                    types.push(6);
                }
                for p in ["▁", "s", "o", "f", "a", "▁s", "of", "▁sof", "▁sofa", "\n\n"] {
                    tokens.push(p.into());
                    types.push(if p == "\n\n" { 4 } else { 1 });
                }
                let scores = (0..tokens.len()).map(|i| -(i as f32)).collect();
                (tokens, types, scores, Vec::new())
            };
        let strs =
            |v: &[String]| Value::Array(v.iter().map(|s| Value::String(s.clone())).collect());
        let mut md: Vec<(&str, Value)> = vec![
            ("general.architecture", Value::String("llama".into())),
            ("tokenizer.ggml.model", Value::String(model.into())),
            ("tokenizer.ggml.tokens", strs(&tokens)),
            (
                "tokenizer.ggml.token_type",
                Value::Array(types.iter().map(|&t| Value::I32(t)).collect()),
            ),
            ("tokenizer.ggml.bos_token_id", Value::U32(1)),
            ("tokenizer.ggml.eos_token_id", Value::U32(2)),
        ];
        if model == "gpt2" {
            md.push(("tokenizer.ggml.merges", strs(&merges)));
        } else {
            md.push((
                "tokenizer.ggml.scores",
                Value::Array(scores.iter().map(|&s| Value::F32(s)).collect()),
            ));
        }
        let refs: Vec<(&str, &Value)> = md.iter().map(|(k, v)| (*k, v)).collect();
        let mut out = Cursor::new(Vec::new());
        gguf_file::write(&mut out, &refs, &[]).expect("writing to memory");
        out.into_inner()
    }

    use std::io::Cursor;

    /// GPT-2's printable stand-ins for the 256 bytes, in byte order.
    fn byte_symbols() -> Vec<String> {
        (0..=255u32)
            .map(|b| {
                let printable =
                    (33..=126).contains(&b) || (161..=172).contains(&b) || (174..=255).contains(&b);
                let c = if printable {
                    char::from_u32(b).unwrap()
                } else {
                    // Unprintable bytes map to 256.. in order.
                    let rank = (0..b)
                        .filter(|&x| {
                            !((33..=126).contains(&x)
                                || (161..=172).contains(&x)
                                || (174..=255).contains(&x))
                        })
                        .count() as u32;
                    char::from_u32(256 + rank).unwrap()
                };
                c.to_string()
            })
            .collect()
    }

    /// The tokenizers `tokenizer` runs against: the two small ones, and Gemma 3's real vocabulary
    /// (262 144 pieces) when `models/fetch-weights` has installed it; each SentencePiece one with
    /// the `tokenizers` build of the same vocabulary that it must agree with.
    fn tokenizers() -> &'static [(GgufTokenizer, Option<GgufTokenizer>)] {
        static ALL: OnceLock<Vec<(GgufTokenizer, Option<GgufTokenizer>)>> = OnceLock::new();
        let pair = |ct: &gguf_file::Content| {
            let ours = GgufTokenizer::from_gguf(ct).ok()?;
            let reference = ours
                .hf()
                .is_none()
                .then(|| GgufTokenizer::from_gguf_via_tokenizers(ct).expect("reference"));
            Some((ours, reference))
        };
        ALL.get_or_init(|| {
            let mut all = Vec::new();
            for model in ["llama", "gpt2"] {
                let bytes = tokenizer_gguf(model);
                let ct = gguf_file::Content::read(&mut Cursor::new(bytes)).expect("our GGUF");
                all.push(pair(&ct).expect("our tokenizer"));
            }
            let gemma = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../models/weights/gemma3-270m/gemma-3-270m-q4_k_m.gguf");
            if let Ok(mut f) = std::fs::File::open(&gemma) {
                if let Ok(ct) = gguf_file::Content::read(&mut f) {
                    all.extend(pair(&ct));
                }
            }
            all
        })
    }

    /// Builds the tokenizers once, before the first input (Gemma's vocabulary twice, ~15 s under
    /// AddressSanitizer, would otherwise count against that input's timeout).
    pub fn tokenizer_init() {
        tokenizers();
    }

    /// Arbitrary text through each tokenizer (encoded, the ids decoded again), and the input's
    /// bytes as token ids (in range and out of it) decoded; a SentencePiece tokenizer gives what
    /// its `tokenizers` reference gives.
    pub fn tokenizer(data: &[u8]) {
        let text = super::super::lossy(data);
        let ids: Vec<u32> = data
            .chunks(3)
            .map(|c| c.iter().fold(0u32, |a, &b| a << 8 | b as u32))
            .collect();
        for (t, reference) in tokenizers() {
            let enc = t.encode(&text, true);
            if let Ok(enc) = &enc {
                assert!(enc.iter().all(|&i| (i as usize) < t.vocab_size()));
                let _ = t.decode(enc);
            }
            let _ = t.decode(&ids);
            if let Some(r) = reference {
                assert_eq!(enc, r.encode(&text, true), "ids of {text:?}");
                assert_eq!(t.decode(&ids), r.decode(&ids), "text of {ids:?}");
            }
        }
    }
}
