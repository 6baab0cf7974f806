//! The tokenizer of a GGUF file, built as a `tokenizers` BPE model from the GGUF vocabulary:
//! `tokenizer.ggml.model = "llama"` (SentencePiece BPE: Llama 2, Gemma, Mistral) or `"gpt2"`
//! (byte-level BPE with a merge list: Llama 3).
//!
//! Byte-level BPE (`gpt2`): the merges are stored; text is split by the pre-tokenizer pattern
//! `tokenizer.ggml.pre` names, Llama 3's (contractions, letter runs with one leading non-letter,
//! digit triples, punctuation runs, newlines, spaces) or Qwen's (the same with single digits), each
//! piece mapped to the 256 printable byte symbols, then merged.
//!
//! SentencePiece BPE merges, at each step, the adjacent pair whose concatenation is the vocabulary
//! piece with the highest score. The same result as a ranked merge list: every split of a normal
//! piece into two vocabulary pieces is a merge, ranked by that piece's score (highest first).
//! Spaces become `▁` (no prefix space when `add_space_prefix` is false), characters outside the
//! vocabulary fall back to `<0xXX>` byte pieces, control pieces (`<bos>`, `<start_of_turn>`, ...)
//! are special tokens matched in the text, and BOS is prepended by the caller.

use super::spm::{byte_piece, SpmModel};
use ahash::AHashMap;
use candle_core::quantized::gguf_file::{Content, Value};
use tokenizers::decoders::byte_fallback::ByteFallback;
use tokenizers::decoders::fuse::Fuse;
use tokenizers::decoders::sequence::Sequence;
use tokenizers::models::bpe::BPE;
use tokenizers::normalizers::replace::Replace;
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::split::{Split, SplitPattern};
use tokenizers::{
    AddedToken, DecoderWrapper, NormalizerWrapper, PreTokenizerWrapper, SplitDelimiterBehavior,
    Tokenizer,
};

/// Llama 3's pre-tokenizer split pattern (`tokenizer.ggml.pre = "llama-bpe"`).
const LLAMA3_SPLIT: &str = r"(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}{1,3}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+";

/// Qwen 2 / 2.5 / 3's pattern (`tokenizer.ggml.pre = "qwen2"`): Llama 3's with every digit a
/// piece of its own.
const QWEN2_SPLIT: &str = r"(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+";

/// The split pattern of a byte-level vocabulary's `tokenizer.ggml.pre`: Qwen's for `qwen2` (and
/// the DeepSeek-R1 distillations of Qwen), Llama 3's for `llama-bpe`, `llama3`, `smaug-bpe` or no key; another
/// value is refused, naming it, rather than splitting text unlike the model was trained.
fn byte_level_split(ct: &Content) -> Result<&'static str, String> {
    let pre = match ct.metadata.get("tokenizer.ggml.pre") {
        None => return Ok(LLAMA3_SPLIT),
        Some(v) => v
            .to_string()
            .map_err(|e| format!("`tokenizer.ggml.pre`: {e}"))?,
    };
    match pre.as_str() {
        "llama-bpe" | "llama3" | "smaug-bpe" | "default" => Ok(LLAMA3_SPLIT),
        "qwen2" | "deepseek-r1-qwen" => Ok(QWEN2_SPLIT),
        other => Err(format!(
            "`tokenizer.ggml.pre` {other:?} is not a pre-tokenizer we run \
             (known: llama-bpe, llama3, smaug-bpe, qwen2, deepseek-r1-qwen)"
        )),
    }
}

/// SentencePiece token types as GGUF stores them.
const NORMAL: i32 = 1;
const CONTROL: i32 = 3;
const USER_DEFINED: i32 = 4;

/// What turns text into ids and back.
enum Engine {
    /// `tokenizers`: byte-level BPE, a Hugging Face `tokenizer.json`, and the reference
    /// SentencePiece build.
    Hf(Box<Tokenizer>),
    /// Our compact SentencePiece BPE ([`super::spm`]).
    Spm(Box<SpmModel>),
}

pub struct GgufTokenizer {
    engine: Engine,
    pub bos: u32,
    pub eos: u32,
    /// Every token's text as it would appear decoded (`▁` as space, byte pieces as their byte
    /// when it is ASCII), for constrained decoding.
    pub pieces: Vec<String>,
    pub add_bos: bool,
    /// The GGUF's `tokenizer.chat_template` (a Hugging Face checkpoint's is read from its
    /// `tokenizer_config.json` instead).
    pub chat_template: Option<String>,
}

fn meta<'a>(ct: &'a Content, key: &str) -> Result<&'a Value, String> {
    ct.metadata
        .get(key)
        .ok_or_else(|| format!("GGUF metadata has no `{key}`"))
}

fn strings(v: &Value, key: &str) -> Result<Vec<String>, String> {
    let arr = v.to_vec().map_err(|e| format!("`{key}`: {e}"))?;
    arr.iter()
        .map(|x| x.to_string().cloned().map_err(|e| format!("`{key}`: {e}")))
        .collect()
}

/// BOS, EOS and whether BOS is prepended (`tokenizer.ggml.add_bos_token`, default true), from the
/// GGUF's `tokenizer.ggml.bos_token_id` / `eos_token_id`, else the tokens named in `by_name`. EOS
/// is required (a generation could not end without it), BOS when it is prepended; an id past the
/// vocabulary is an error. Errors name the key.
fn special_ids(
    ct: &Content,
    tokens: &[String],
    by_name: Option<(&str, &str)>,
) -> Result<(u32, u32, bool), String> {
    let add_bos = ct
        .metadata
        .get("tokenizer.ggml.add_bos_token")
        .and_then(|v| v.to_bool().ok())
        .unwrap_or(true);
    let find = |key: &str, name: Option<&str>| -> Result<Option<u32>, String> {
        let id = match ct.metadata.get(key) {
            Some(v) => Some(v.to_u32().map_err(|e| format!("`{key}`: {e}"))?),
            None => name.and_then(|n| tokens.iter().position(|t| t == n).map(|i| i as u32)),
        };
        match id {
            Some(i) if i as usize >= tokens.len() => Err(format!(
                "`{key}` = {i} is past the vocabulary of {} tokens",
                tokens.len()
            )),
            other => Ok(other),
        }
    };
    let missing = |key: &str, what: &str, name: Option<&str>| {
        let also = name.map_or(String::new(), |n| format!(" and no {n} token"));
        format!("the tokenizer has no {what}: `{key}` is missing{also}")
    };
    let (bos_name, eos_name) = by_name.unzip();
    let eos = find("tokenizer.ggml.eos_token_id", eos_name)?.ok_or_else(|| {
        missing(
            "tokenizer.ggml.eos_token_id",
            "end-of-sequence token (a generation could not stop)",
            eos_name,
        )
    })?;
    let bos = match find("tokenizer.ggml.bos_token_id", bos_name)? {
        Some(b) => b,
        None if add_bos => {
            return Err(missing(
                "tokenizer.ggml.bos_token_id",
                "beginning-of-sequence token, which `tokenizer.ggml.add_bos_token` asks for",
                bos_name,
            ))
        }
        None => 0,
    };
    Ok((bos, eos, add_bos))
}

impl GgufTokenizer {
    /// The tokenizer of a GGUF: SentencePiece BPE on our compact encoder ([`super::spm`]) or
    /// byte-level BPE on `tokenizers`.
    pub fn from_gguf(ct: &Content) -> Result<Self, String> {
        Self::build(ct, false)
    }

    /// The same, a SentencePiece vocabulary built as a `tokenizers` BPE (a merge for every
    /// split of every piece; ~67 MB for Gemma 3 against a few for [`GgufTokenizer::from_gguf`]):
    /// the reference the compact encoder is tested and fuzzed against.
    pub fn from_gguf_via_tokenizers(ct: &Content) -> Result<Self, String> {
        Self::build(ct, true)
    }

    fn build(ct: &Content, via_tokenizers: bool) -> Result<Self, String> {
        let model = meta(ct, "tokenizer.ggml.model")?
            .to_string()
            .map_err(|e| e.to_string())?;
        match model.as_str() {
            "llama" => {}
            "gpt2" => return Self::byte_level(ct),
            _ => {
                return Err(format!(
                    "tokenizer.ggml.model = {model:?}: supported are \"llama\" (SentencePiece BPE) and \"gpt2\" (byte-level BPE)"
                ))
            }
        }
        let tokens = strings(meta(ct, "tokenizer.ggml.tokens")?, "tokenizer.ggml.tokens")?;
        let scores: Vec<f32> = meta(ct, "tokenizer.ggml.scores")?
            .to_vec()
            .map_err(|e| e.to_string())?
            .iter()
            .map(|v| v.to_f32().unwrap_or(0.0))
            .collect();
        let types: Vec<i32> = meta(ct, "tokenizer.ggml.token_type")?
            .to_vec()
            .map_err(|e| e.to_string())?
            .iter()
            .map(|v| v.to_i32().unwrap_or(NORMAL))
            .collect();
        if scores.len() != tokens.len() || types.len() != tokens.len() {
            return Err(format!(
                "{} tokens but {} scores and {} types",
                tokens.len(),
                scores.len(),
                types.len()
            ));
        }
        let (bos, eos, add_bos) = special_ids(ct, &tokens, None)?;
        let unk = ct
            .metadata
            .get("tokenizer.ggml.unknown_token_id")
            .and_then(|v| v.to_u32().ok())
            .unwrap_or(0);
        let space_prefix = ct
            .metadata
            .get("tokenizer.ggml.add_space_prefix")
            .and_then(|v| v.to_bool().ok())
            .unwrap_or(true);

        let pieces = tokens
            .iter()
            .zip(&types)
            .map(|(t, &ty)| match byte_piece(t) {
                _ if ty == CONTROL => String::new(),
                Some(b) if b.is_ascii() => (b as char).to_string(),
                Some(_) => String::new(),
                None => t.replace('▁', " "),
            })
            .collect();
        let engine = if via_tokenizers {
            Engine::Hf(Box::new(spm_via_tokenizers(
                &tokens,
                &scores,
                &types,
                unk,
                space_prefix,
            )?))
        } else {
            Engine::Spm(Box::new(SpmModel::new(
                &tokens,
                &scores,
                &types,
                unk,
                space_prefix,
            )?))
        };
        Ok(GgufTokenizer {
            engine,
            bos,
            eos,
            pieces,
            add_bos,
            chat_template: chat_template(ct)?,
        })
    }

    /// The byte-level BPE (`tokenizer.ggml.model = "gpt2"`) of Llama 3 and Qwen.
    fn byte_level(ct: &Content) -> Result<Self, String> {
        let tokens = strings(meta(ct, "tokenizer.ggml.tokens")?, "tokenizer.ggml.tokens")?;
        let merges = strings(meta(ct, "tokenizer.ggml.merges")?, "tokenizer.ggml.merges")?;
        let types: Vec<i32> = match ct.metadata.get("tokenizer.ggml.token_type") {
            Some(v) => v
                .to_vec()
                .map_err(|e| e.to_string())?
                .iter()
                .map(|v| v.to_i32().unwrap_or(NORMAL))
                .collect(),
            None => vec![NORMAL; tokens.len()],
        };
        if types.len() != tokens.len() {
            return Err(format!("{} tokens but {} types", tokens.len(), types.len()));
        }
        let mut vocab = AHashMap::with_capacity(tokens.len());
        for (i, t) in tokens.iter().enumerate() {
            vocab.entry(t.clone()).or_insert(i as u32);
        }
        let merges = merges
            .iter()
            .map(|m| {
                m.split_once(' ')
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .ok_or_else(|| format!("merge {m:?} is not two pieces"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let bpe = BPE::builder()
            .vocab_and_merges(vocab, merges)
            .build()
            .map_err(|e| format!("BPE model: {e}"))?;
        let mut tk = Tokenizer::new(bpe);
        let split = Split::new(
            SplitPattern::Regex(byte_level_split(ct)?.into()),
            SplitDelimiterBehavior::Isolated,
            false,
        )
        .map_err(|e| format!("pre-tokenizer: {e}"))?;
        tk.with_pre_tokenizer(Some(PreTokenizerWrapper::Sequence(
            tokenizers::pre_tokenizers::sequence::Sequence::new(vec![
                split.into(),
                ByteLevel::new(false, true, false).into(),
            ]),
        )));
        tk.with_decoder(Some(ByteLevel::default()));
        add_control_tokens(&mut tk, &tokens, &types)?;
        let (bos, eos, add_bos) =
            special_ids(ct, &tokens, Some(("<|begin_of_text|>", "<|end_of_text|>")))?;
        // A token's text is its bytes; one that is only part of a UTF-8 character (or a control
        // token) is never free text.
        let pieces = (0..tokens.len() as u32)
            .zip(&types)
            .map(|(i, &ty)| {
                let text = tk.decode(&[i], false).unwrap_or_default();
                if ty == CONTROL || text.contains('\u{FFFD}') {
                    String::new()
                } else {
                    text
                }
            })
            .collect();
        Ok(GgufTokenizer {
            engine: Engine::Hf(Box::new(tk)),
            bos,
            eos,
            pieces,
            add_bos,
            chat_template: chat_template(ct)?,
        })
    }

    /// A Hugging Face `tokenizer.json` (the safetensors checkpoints). BOS and EOS come from the
    /// model's `config.json`; BOS is prepended by [`encode`](Self::encode), not by the file's
    /// post-processor.
    pub fn from_hf_file(
        path: &std::path::Path,
        bos: Option<u32>,
        eos: Option<u32>,
    ) -> Result<Self, String> {
        let tk = Tokenizer::from_file(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let special: std::collections::HashSet<u32> = tk
            .get_added_tokens_decoder()
            .iter()
            .filter(|(_, t)| t.special)
            .map(|(&i, _)| i)
            .collect();
        let n = tk.get_vocab_size(true) as u32;
        let pieces = (0..n)
            .map(|i| {
                let text = tk.decode(&[i], false).unwrap_or_default();
                if special.contains(&i) || text.contains('\u{FFFD}') {
                    String::new()
                } else {
                    text
                }
            })
            .collect();
        Ok(GgufTokenizer {
            bos: bos.unwrap_or(0),
            eos: eos.unwrap_or(0),
            add_bos: bos.is_some(),
            engine: Engine::Hf(Box::new(tk)),
            pieces,
            chat_template: None,
        })
    }

    /// Token ids of `text` (special tokens in it are matched), BOS first when the model wants it.
    pub fn encode(&self, text: &str, bos: bool) -> Result<Vec<u32>, String> {
        let mut ids = Vec::new();
        if bos && self.add_bos {
            ids.push(self.bos);
        }
        match &self.engine {
            Engine::Hf(tk) => {
                let enc = tk
                    .encode(text, false)
                    .map_err(|e| format!("tokenize: {e}"))?;
                ids.extend_from_slice(enc.get_ids());
            }
            Engine::Spm(m) => ids.extend(m.encode(text)),
        }
        Ok(ids)
    }

    /// The text of `ids`, control tokens left out.
    pub fn decode(&self, ids: &[u32]) -> Result<String, String> {
        match &self.engine {
            Engine::Hf(tk) => tk.decode(ids, true).map_err(|e| format!("detokenize: {e}")),
            Engine::Spm(m) => Ok(m.decode(ids)),
        }
    }

    /// The id of the vocabulary entry spelled `piece`.
    pub fn token_id(&self, piece: &str) -> Option<u32> {
        match &self.engine {
            Engine::Hf(tk) => tk.token_to_id(piece),
            Engine::Spm(m) => m.token_id(piece),
        }
    }

    /// The vocabulary entry of `id` as spelled there (`▁` and all).
    pub fn token_text(&self, id: u32) -> Option<String> {
        match &self.engine {
            Engine::Hf(tk) => tk.id_to_token(id),
            Engine::Spm(m) => m.token_text(id).map(str::to_string),
        }
    }

    /// The `tokenizers` tokenizer behind a byte-level or Hugging Face vocabulary (and the
    /// reference SentencePiece build); `None` for the compact SentencePiece encoder.
    pub fn hf(&self) -> Option<&Tokenizer> {
        match &self.engine {
            Engine::Hf(tk) => Some(tk),
            Engine::Spm(_) => None,
        }
    }

    pub fn vocab_size(&self) -> usize {
        self.pieces.len()
    }
}

/// The reference build of a SentencePiece vocabulary as a `tokenizers` BPE: every split of a
/// normal piece into two pieces of the vocabulary is a merge, ranked by that piece's score.
fn spm_via_tokenizers(
    tokens: &[String],
    scores: &[f32],
    types: &[i32],
    unk: u32,
    space_prefix: bool,
) -> Result<Tokenizer, String> {
    let mut vocab = AHashMap::with_capacity(tokens.len());
    for (i, t) in tokens.iter().enumerate() {
        vocab.entry(t.clone()).or_insert(i as u32);
    }
    // Merges: every split of a normal piece into two pieces of the vocabulary.

    let mut ranked: Vec<(f32, u32, String, String)> = Vec::new();
    for (i, t) in tokens.iter().enumerate() {
        if types[i] != NORMAL || t.chars().nth(1).is_none() {
            continue;
        }
        for (k, _) in t.char_indices().skip(1) {
            let (a, b) = t.split_at(k);
            if vocab.contains_key(a) && vocab.contains_key(b) {
                ranked.push((scores[i], i as u32, a.to_string(), b.to_string()));
            }
        }
    }
    ranked.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    let merges = ranked.into_iter().map(|(_, _, a, b)| (a, b)).collect();
    let unk_token = tokens
        .get(unk as usize)
        .cloned()
        .unwrap_or_else(|| "<unk>".into());
    let bpe = BPE::builder()
        .vocab_and_merges(vocab, merges)
        .unk_token(unk_token)
        .byte_fallback(true)
        .fuse_unk(true)
        .build()
        .map_err(|e| format!("BPE model: {e}"))?;
    let mut tk = Tokenizer::new(bpe);
    let space = Replace::new(" ", "▁").map_err(|e| e.to_string())?;
    if space_prefix {
        let prepend = tokenizers::normalizers::prepend::Prepend::new("▁".into());
        tk.with_normalizer(Some(NormalizerWrapper::Sequence(
            tokenizers::normalizers::Sequence::new(vec![prepend.into(), space.into()]),
        )))
        .map_err(|e| e.to_string())?;
    } else {
        tk.with_normalizer(Some(space)).map_err(|e| e.to_string())?;
    }
    tk.with_decoder(Some(DecoderWrapper::Sequence(Sequence::new(vec![
        DecoderWrapper::Replace(Replace::new("▁", " ").map_err(|e| e.to_string())?),
        DecoderWrapper::ByteFallback(ByteFallback::new()),
        DecoderWrapper::Fuse(Fuse::new()),
    ]))));
    // Control pieces are special (skipped when decoding); user-defined pieces (runs of
    // newlines and spaces, markup) are matched whole in the raw text, as llama.cpp does.
    add_control_tokens(&mut tk, tokens, types)?;
    let user: Vec<AddedToken> = tokens
        .iter()
        .zip(types)
        .filter(|(_, &ty)| ty == USER_DEFINED)
        .map(|(t, _)| AddedToken::from(t.clone(), false).normalized(false))
        .collect();
    tk.add_tokens(user).map_err(|e| e.to_string())?;
    Ok(tk)
}

/// Registers the GGUF's control tokens (`<bos>`, `<|eot_id|>`, ...) as special: matched whole in
/// the text, skipped when decoding.
fn add_control_tokens(tk: &mut Tokenizer, tokens: &[String], types: &[i32]) -> Result<(), String> {
    let special: Vec<AddedToken> = tokens
        .iter()
        .zip(types)
        .filter(|(_, &ty)| ty == CONTROL)
        .map(|(t, _)| AddedToken::from(t.clone(), true))
        .collect();
    tk.add_special_tokens(special).map_err(|e| e.to_string())?;
    Ok(())
}

/// `tokenizer.chat_template`, when the file has one; a value that is not a string is an error.
fn chat_template(ct: &Content) -> Result<Option<String>, String> {
    ct.metadata
        .get("tokenizer.chat_template")
        .map(|v| {
            v.to_string()
                .cloned()
                .map_err(|e| format!("`tokenizer.chat_template`: {e}"))
        })
        .transpose()
}
