//! The local text backend: a GGUF Gemma 3 or Llama on candle behind [`TextBackend`].
//!
//! - Chat templates: `gemma3` (`<start_of_turn>user ... <end_of_turn>`, system text folded into
//!   the first user turn as Gemma 3 has no system role) and `llama3`
//!   (`<|start_header_id|>role<|end_header_id|>\n\n ... <|eot_id|>`) for instruct models, `plain`
//!   (the message texts joined) for base models.
//! - Sampling: greedy at temperature 0, else seeded temperature / top-p (candle's
//!   `LogitsProcessor`); stops at EOS / `<end_of_turn>` / `<|eot_id|>`, a stop string, `max_tokens` or the deadline.
//! - Prefix cache: the KV cache of the previous prompt is kept; a new prompt reuses it up to their
//!   longest common token prefix, so the constant part of the DCoN prompt is processed once.
//! - With a JSON schema in the request (the DCoN answer), decoding is grammar-constrained
//!   ([`super::grammar`]) and always yields a parsable answer with allowed values.

use super::common::{Kernels, KvCache, LoadOptions};
use super::gemma3::argmax;
use super::grammar::{free_string_token, segments, Segment, Trie};
use super::model::LocalModel;
use super::tokenizer::GgufTokenizer;
use super::LocalConfig;
use crate::chat::{ChatRequest, Completion, Part, Role, TextBackend};
use crate::BackendError;
use candle_core::{Device, Tensor};
use candle_transformers::generation::LogitsProcessor;
use std::path::Path;
use std::time::Instant;

/// Counters of the last generation, for `debug llm-bench`.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct GenStats {
    pub prompt_tokens: usize,
    /// Prompt tokens taken from the prefix cache.
    pub cached_tokens: usize,
    pub prompt_s: f64,
    pub gen_tokens: usize,
    pub gen_s: f64,
    /// Generated tokens that were forced (JSON punctuation), not chosen.
    pub forced_tokens: usize,
    /// Time spent applying the grammar (masks, allowed-token selection), not in the model.
    pub grammar_s: f64,
}

pub struct LocalBackend {
    file: String,
    model: LocalModel,
    tok: GgufTokenizer,
    cfg: LocalConfig,
    end_of_turn: Option<u32>,
    /// Vocabulary mask for free JSON string text: 0 allowed, -inf not.
    free_mask: Tensor,
    prefix: Option<(Vec<u32>, KvCache)>,
    /// The kernels Q8_0 weights run on: a level's name, or `candle`.
    kernels: &'static str,
    pub load_s: f64,
    pub last: GenStats,
}

impl LocalBackend {
    pub fn load(cfg: LocalConfig, file: &Path) -> Result<Self, BackendError> {
        let t0 = Instant::now();
        let name = file.display().to_string();
        let err = |m: String| BackendError::Config {
            file: name.clone(),
            message: m,
        };
        if !matches!(cfg.template.as_str(), "gemma3" | "llama3" | "plain") {
            return Err(err(format!(
                "template = {:?}: expected \"gemma3\", \"llama3\" or \"plain\"",
                cfg.template
            )));
        }
        let kernels =
            Kernels::parse(&cfg.kernels).map_err(|m| err(format!("[local] kernels = {m}")))?;
        let (model, tok) = LocalModel::load(
            &cfg.model,
            LoadOptions {
                context: cfg.context,
                requantize: cfg.requantize,
                kernels,
            },
        )
        .map_err(|e| err(e.to_string()))?;
        let n = model.vocab().min(tok.vocab_size());
        let mut mask = vec![f32::NEG_INFINITY; model.vocab()];
        for (m, piece) in mask.iter_mut().zip(&tok.pieces).take(n) {
            if free_string_token(piece) {
                *m = 0.0;
            }
        }
        let free_mask =
            Tensor::from_vec(mask, model.vocab(), &Device::Cpu).map_err(|e| err(e.to_string()))?;
        Ok(LocalBackend {
            file: name,
            end_of_turn: tok
                .token_id("<end_of_turn>")
                .or_else(|| tok.token_id("<|eot_id|>")),
            model,
            tok,
            cfg,
            free_mask,
            prefix: None,
            // The model resolved the same value without an error.
            kernels: kernels
                .level()
                .ok()
                .flatten()
                .map_or("candle", |l| l.name()),
            load_s: t0.elapsed().as_secs_f64(),
            last: GenStats::default(),
        })
    }

    pub fn threads(&self) -> usize {
        candle_core::utils::get_num_threads()
    }

    /// The kernels Q8_0 weights run on: a level's name, or `candle`.
    pub fn kernels(&self) -> &'static str {
        self.kernels
    }

    fn err(&self, m: impl std::fmt::Display) -> BackendError {
        BackendError::Config {
            file: self.file.clone(),
            message: m.to_string(),
        }
    }

    /// The prompt text for `req` under the configured template.
    pub fn render(&self, req: &ChatRequest) -> String {
        render_prompt(&self.cfg.template, req)
    }

    /// Runs the prompt, reusing the prefix cache; returns the cache and the last logits.
    fn prefill(&mut self, ids: &[u32]) -> Result<(KvCache, Tensor), BackendError> {
        let t0 = Instant::now();
        // Taken, not shared: this pass writes into the cache in place (a failed pass leaves no
        // half-written prefix behind).
        let (mut cache, start) = match (self.prefix.take(), self.cfg.prefix_cache) {
            (Some((prev, mut cache)), true) => {
                let lcp = prev.iter().zip(ids).take_while(|(a, b)| a == b).count();
                // At least one token must run, for its logits.
                let keep = lcp.min(ids.len() - 1).min(cache.len());
                cache.truncate(keep);
                (cache, keep)
            }
            _ => (self.model.new_cache(), 0),
        };
        let logits = self
            .model
            .forward(&ids[start..], &mut cache)
            .map_err(|e| self.err(e))?;
        self.last = GenStats {
            prompt_tokens: ids.len(),
            cached_tokens: start,
            prompt_s: t0.elapsed().as_secs_f64(),
            ..Default::default()
        };
        if self.cfg.prefix_cache {
            let kept = cache.fork().map_err(|e| self.err(e))?;
            self.prefix = Some((ids.to_vec(), kept));
        }
        Ok((cache, logits))
    }

    fn step(&mut self, t: u32, cache: &mut KvCache) -> Result<Tensor, BackendError> {
        self.model.forward(&[t], cache).map_err(|e| self.err(e))
    }

    /// Decodes the answer segment by segment (see [`super::grammar`]).
    fn constrained(
        &mut self,
        segs: &[Segment],
        mut cache: KvCache,
        mut logits: Tensor,
        deadline: Instant,
    ) -> Result<String, BackendError> {
        let t0 = Instant::now();
        let mut out: Vec<u32> = Vec::new();
        let mut forced = 0;
        let mut grammar_s = 0.0;
        let budget = self.model.context();
        let push = |me: &mut Self,
                    t: u32,
                    cache: &mut KvCache,
                    out: &mut Vec<u32>|
         -> Result<Tensor, BackendError> {
            if cache.len() + 1 >= budget {
                return Err(me.err("the answer ran past the configured context"));
            }
            out.push(t);
            me.step(t, cache)
        };
        let mut i = 0;
        while i < segs.len() {
            match &segs[i] {
                Segment::Literal(text) => {
                    // Forced text needs no choice: one forward pass over all its tokens.
                    let toks = self.tok.encode(text, false).map_err(|e| self.err(e))?;
                    if cache.len() + toks.len() + 1 >= budget {
                        return Err(self.err("the answer ran past the configured context"));
                    }
                    logits = self
                        .model
                        .forward(&toks, &mut cache)
                        .map_err(|e| self.err(e))?;
                    forced += toks.len();
                    out.extend(toks);
                }
                Segment::FreeString { max_tokens } => {
                    // The closing literal's first token ends the string when the model picks it.
                    let close = match segs.get(i + 1) {
                        Some(Segment::Literal(l)) => {
                            self.tok.encode(l, false).map_err(|e| self.err(e))?
                        }
                        _ => Vec::new(),
                    };
                    let mut n = 0;
                    loop {
                        if n >= *max_tokens || Instant::now() > deadline {
                            break;
                        }
                        let tg = Instant::now();
                        let masked = (&logits + &self.free_mask).map_err(|e| self.err(e))?;
                        let best_free = argmax(&masked).map_err(|e| self.err(e))?;
                        if let Some(&c) = close.first() {
                            let at = |t: u32| -> Result<f32, BackendError> {
                                logits
                                    .get(t as usize)
                                    .and_then(|x| x.to_scalar::<f32>())
                                    .map_err(|e| self.err(e))
                            };
                            if n > 0 && at(c)? >= at(best_free)? {
                                grammar_s += tg.elapsed().as_secs_f64();
                                break;
                            }
                        }
                        grammar_s += tg.elapsed().as_secs_f64();
                        logits = push(self, best_free, &mut cache, &mut out)?;
                        n += 1;
                    }
                }
                Segment::Choice(options) => {
                    let toks: Vec<Vec<u32>> = options
                        .iter()
                        .map(|o| self.tok.encode(o, false))
                        .collect::<Result<_, _>>()
                        .map_err(|e| self.err(e))?;
                    let trie = Trie::build(&toks);
                    let close = match segs.get(i + 1) {
                        Some(Segment::Literal(l)) => self
                            .tok
                            .encode(l, false)
                            .map_err(|e| self.err(e))?
                            .first()
                            .copied(),
                        _ => None,
                    };
                    let mut node = &trie;
                    loop {
                        if node.is_leaf() {
                            break;
                        }
                        let tg = Instant::now();
                        let end = node.terminal.then_some(close).flatten();
                        let allowed: Vec<u32> = node.next().chain(end).collect();
                        let ids = Tensor::new(allowed.as_slice(), &Device::Cpu)
                            .map_err(|e| self.err(e))?;
                        let v = logits
                            .index_select(&ids, 0)
                            .and_then(|x| x.to_vec1::<f32>())
                            .map_err(|e| self.err(e))?;
                        let pick = (0..allowed.len())
                            .max_by(|&a, &b| v[a].total_cmp(&v[b]))
                            .map(|k| allowed[k])
                            .ok_or_else(|| self.err("empty choice"))?;
                        grammar_s += tg.elapsed().as_secs_f64();
                        if Some(pick) == end {
                            break;
                        }
                        logits = push(self, pick, &mut cache, &mut out)?;
                        node = node.child(pick).expect("picked among the children");
                    }
                }
            }
            i += 1;
        }
        let gen_tokens = out.len();
        self.last.gen_tokens = gen_tokens;
        self.last.forced_tokens = forced;
        self.last.grammar_s = grammar_s;
        self.last.gen_s = t0.elapsed().as_secs_f64();
        self.tok.decode(&out).map_err(|e| self.err(e))
    }

    fn free(
        &mut self,
        req: &ChatRequest,
        mut cache: KvCache,
        mut logits: Tensor,
        deadline: Instant,
    ) -> Result<String, BackendError> {
        let t0 = Instant::now();
        let o = &req.options;
        let mut sampler = (o.temperature > 0.0).then(|| {
            LogitsProcessor::new(
                o.seed.unwrap_or(0),
                Some(o.temperature as f64),
                (o.top_p < 1.0).then_some(o.top_p as f64),
            )
        });
        let mut out = Vec::new();
        let mut text = String::new();
        while out.len() < o.max_tokens as usize && Instant::now() < deadline {
            let t = match sampler.as_mut() {
                Some(s) => s.sample(&logits).map_err(|e| self.err(e))?,
                None => argmax(&logits).map_err(|e| self.err(e))?,
            };
            if t == self.tok.eos || Some(t) == self.end_of_turn {
                break;
            }
            out.push(t);
            text = self.tok.decode(&out).map_err(|e| self.err(e))?;
            if let Some(k) = o.stop.iter().filter_map(|s| text.find(s.as_str())).min() {
                text.truncate(k);
                break;
            }
            if cache.len() + 1 >= self.model.context() {
                break;
            }
            logits = self.step(t, &mut cache)?;
        }
        self.last.gen_tokens = out.len();
        self.last.gen_s = t0.elapsed().as_secs_f64();
        Ok(text)
    }

    /// Token ids of `text` as this backend feeds it (BOS first).
    pub fn tokenize(&self, text: &str) -> Result<Vec<u32>, BackendError> {
        self.tok.encode(text, true).map_err(|e| self.err(e))
    }

    /// Generates with the grammar off even when the request has a schema (for measuring).
    pub fn generate_unconstrained(
        &mut self,
        req: &ChatRequest,
    ) -> Result<Completion, BackendError> {
        let mut r = req.clone();
        r.options.json_schema = None;
        self.generate(&r)
    }
}

impl TextBackend for LocalBackend {
    fn name(&self) -> String {
        format!(
            "local:{}",
            self.cfg
                .model
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default()
        )
    }

    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let deadline = Instant::now() + req.options.deadline;
        let prompt = self.render(req);
        let ids = self.tok.encode(&prompt, true).map_err(|e| self.err(e))?;
        if ids.len() + 8 >= self.model.context() {
            return Err(self.err(format!(
                "the prompt is {} tokens; the configured context is {}",
                ids.len(),
                self.model.context()
            )));
        }
        let (cache, logits) = self.prefill(&ids)?;
        let text = match &req.options.json_schema {
            Some(schema) => {
                let segs = segments(schema, self.cfg.reason_tokens).map_err(|e| self.err(e))?;
                self.constrained(&segs, cache, logits, deadline)?
            }
            None => self.free(req, cache, logits, deadline)?,
        };
        Ok(Completion {
            text,
            prompt_tokens: Some(ids.len() as u32),
            completion_tokens: Some(self.last.gen_tokens as u32),
        })
    }
}

/// The prompt text for `req` under `template` (`gemma3`, `llama3` or `plain`).
pub fn render_prompt(template: &str, req: &ChatRequest) -> String {
    let text = |m: &crate::ChatMessage| {
        m.parts
            .iter()
            .filter_map(|p| match p {
                Part::Text { text } => Some(text.as_str()),
                Part::ImagePng { .. } => None,
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    if template == "plain" {
        return req
            .messages
            .iter()
            .map(text)
            .collect::<Vec<_>>()
            .join("\n\n");
    }
    if template == "llama3" {
        let mut out = String::new();
        for m in &req.messages {
            let role = match m.role {
                Role::System => "system",
                Role::User => "user",
                Role::Assistant => "assistant",
            };
            out.push_str(&format!(
                "<|start_header_id|>{role}<|end_header_id|>\n\n{}<|eot_id|>",
                text(m)
            ));
        }
        out.push_str("<|start_header_id|>assistant<|end_header_id|>\n\n");
        return out;
    }
    let mut out = String::new();
    let mut system = String::new();
    for m in &req.messages {
        match m.role {
            Role::System => {
                system.push_str(&text(m));
                system.push_str("\n\n");
            }
            Role::User => {
                out.push_str("<start_of_turn>user\n");
                out.push_str(&std::mem::take(&mut system));
                out.push_str(&text(m));
                out.push_str("<end_of_turn>\n");
            }
            Role::Assistant => {
                out.push_str("<start_of_turn>model\n");
                out.push_str(&text(m));
                out.push_str("<end_of_turn>\n");
            }
        }
    }
    out.push_str("<start_of_turn>model\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ChatMessage, GenerateOptions};

    #[test]
    fn a_bad_kernels_value_names_the_key() {
        let cfg: LocalConfig =
            toml::from_str("model = \"/nonexistent/m.gguf\"\nkernels = \"avx9\"").unwrap();
        let e = LocalBackend::load(cfg, Path::new("b.toml"))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("b.toml") && e.contains("[local] kernels") && e.contains("avx9"),
            "{e}"
        );
    }

    fn req() -> ChatRequest {
        ChatRequest {
            messages: vec![
                ChatMessage::text(Role::System, "You guide a robot."),
                ChatMessage::text(Role::User, "Find the sofa."),
                ChatMessage::text(Role::Assistant, "{}"),
                ChatMessage::text(Role::User, "Answer with JSON."),
            ],
            options: GenerateOptions::default(),
        }
    }

    #[test]
    fn gemma3_template_folds_the_system_text_into_the_first_user_turn() {
        assert_eq!(
            render_prompt("gemma3", &req()),
            "<start_of_turn>user\nYou guide a robot.\n\nFind the sofa.<end_of_turn>\n\
             <start_of_turn>model\n{}<end_of_turn>\n\
             <start_of_turn>user\nAnswer with JSON.<end_of_turn>\n<start_of_turn>model\n"
        );
    }

    #[test]
    fn llama3_template_has_a_header_per_message() {
        assert_eq!(
            render_prompt("llama3", &req()),
            "<|start_header_id|>system<|end_header_id|>\n\nYou guide a robot.<|eot_id|>\
             <|start_header_id|>user<|end_header_id|>\n\nFind the sofa.<|eot_id|>\
             <|start_header_id|>assistant<|end_header_id|>\n\n{}<|eot_id|>\
             <|start_header_id|>user<|end_header_id|>\n\nAnswer with JSON.<|eot_id|>\
             <|start_header_id|>assistant<|end_header_id|>\n\n"
        );
    }

    #[test]
    fn plain_template_joins_the_texts() {
        assert_eq!(
            render_prompt("plain", &req()),
            "You guide a robot.\n\nFind the sofa.\n\n{}\n\nAnswer with JSON."
        );
    }
}
