//! The local text backend: a GGUF Gemma 3 or Llama on candle behind [`TextBackend`].
//!
//! - Chat templates ([`super::template`]): `auto` (the default) renders the model's own Jinja
//!   template (GGUF `tokenizer.chat_template`, or `tokenizer_config.json` beside a safetensors
//!   checkpoint) and falls back to the hand-written one of its architecture when the file has
//!   none; `gguf` insists on the file's; a `.jinja` or `tokenizer_config.json` path gives one;
//!   `gemma3` (`<start_of_turn>user ... <end_of_turn>`, system text folded into the first user
//!   turn as Gemma 3 has no system role), `llama3` (`<|start_header_id|>role<|end_header_id|>\n\n
//!   ... <|eot_id|>`) and `plain` (the message texts joined, for base models) name the
//!   hand-written ones. A template's leading `bos_token` is dropped when the tokenizer adds BOS
//!   itself (one BOS, not two).
//! - Sampling: greedy at temperature 0, else seeded temperature / top-p (candle's
//!   `LogitsProcessor`); stops at EOS / `<end_of_turn>` / `<|eot_id|>`, a stop string, `max_tokens` or the deadline.
//! - Prefix cache: the KV cache of the previous prompt is kept; a new prompt reuses it up to their
//!   longest common token prefix, so the constant part of the DCoN prompt is processed once.
//! - With a JSON schema in the request (the DCoN answer), decoding is grammar-constrained
//!   ([`super::grammar`]) and always yields a parsable answer with allowed values.
//! - Speculative constrained decoding (`[local] speculate`, on by default): drafts looked up in
//!   the model's recent answers ([`super::draft`]) run in the same forward pass and are kept as
//!   far as the grammar's greedy choices agree with them.

use super::common::{Kernels, KvCache, LoadOptions};
use super::draft::Drafter;
use super::gemma3::argmax;
use super::grammar::{free_string_token, segments, Segment, Trie};
use super::model::LocalModel;
use super::template::{ChatTemplate, JinjaTemplate};
use super::tokenizer::GgufTokenizer;
use super::LocalConfig;
use crate::chat::{ChatRequest, Completion, TextBackend};
use crate::BackendError;
use candle_core::{Device, IndexOp, Tensor};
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
    /// Draft tokens run ahead of the answer (speculative decoding), and those the answer kept.
    pub drafted_tokens: usize,
    pub accepted_tokens: usize,
    /// Forward passes the answer took (after the prompt's).
    pub passes: usize,
}

/// Recent answers a draft is looked up in.
const DRAFT_ANSWERS: usize = 8;

/// A draft's longest run ahead of the answer, in tokens: the first of an answer may be a whole
/// earlier answer.
const MAX_DRAFT: usize = 40;
/// After a draft the answer left early, the next is twice as long as what it kept, at least
/// this: once an answer has gone its own way, a 2-token key matches somewhere in the recent
/// answers at almost every token, and full-length drafts rejected at every token cost a
/// 40-position pass per token.
const MIN_DRAFT: usize = 2;

/// The draft that ran through the model ahead of the answer: its tokens, and the hidden states
/// `(tokens.len() + 1, hidden)` from the state the answer is at (row 0, the decoder's `h`;
/// row `i` predicts `tokens[i]`); the cache holds the draft's positions after the answer's.
/// `logits`: full logits of rows `0..n`, once a free string needed them.
#[derive(Default)]
struct Ahead {
    tokens: Vec<u32>,
    hidden: Option<Tensor>,
    logits: Option<Tensor>,
}

impl Ahead {
    /// The hidden state `(1, hidden)` after draft token `i`.
    fn hidden(&self, i: usize) -> candle_core::Result<Tensor> {
        match &self.hidden {
            Some(h) => h.i(i + 1..i + 2),
            None => candle_core::bail!("no draft ran"),
        }
    }

    /// The answer has taken the first `m` tokens: rows shift by `m` (row 0 is then the state
    /// after them).
    fn consume(&mut self, m: usize) -> candle_core::Result<()> {
        self.tokens.drain(..m);
        if let Some(h) = self.hidden.take() {
            self.hidden = Some(h.i(m..)?);
        }
        self.logits = match self.logits.take() {
            Some(l) if l.dim(0)? > m => Some(l.i(m..)?),
            _ => None,
        };
        Ok(())
    }
}

/// A constrained answer being decoded: the tokens committed (`out`; its tail `pending` has not
/// run yet), the cache, the hidden state after the last token that ran (`h`), the draft run
/// ahead (when there is one, its row 0 is `h`), and counters.
struct Run {
    out: Vec<u32>,
    pending: Vec<u32>,
    cache: KvCache,
    h: Tensor,
    ahead: Ahead,
    /// The next draft's length limit, and how much of the current draft the answer has taken.
    draft_cap: usize,
    draft_kept: usize,
    drafted: usize,
    accepted: usize,
    passes: usize,
}

impl Run {
    fn new(cache: KvCache, h: Tensor) -> Self {
        Self {
            out: Vec::new(),
            pending: Vec::new(),
            cache,
            h,
            ahead: Ahead::default(),
            draft_cap: MAX_DRAFT,
            draft_kept: 0,
            drafted: 0,
            accepted: 0,
            passes: 0,
        }
    }

    fn commit(&mut self, tokens: &[u32]) {
        self.out.extend_from_slice(tokens);
        self.pending.extend_from_slice(tokens);
    }
}

pub struct LocalBackend {
    file: String,
    model: LocalModel,
    tok: GgufTokenizer,
    cfg: LocalConfig,
    template: ChatTemplate,
    end_of_turn: Option<u32>,
    /// Vocabulary mask for free JSON string text: 0 allowed, -inf not.
    free_mask: Tensor,
    prefix: Option<(Vec<u32>, KvCache)>,
    /// The adapter's DCoN prompt template, when one is merged and ships one.
    prompt_template: Option<String>,
    /// The kernels Q8_0 weights run on: a level's name, or `candle`.
    kernels: &'static str,
    /// Forced tokens of a constrained answer run in one forward pass (see
    /// [`LocalBackend::set_batch_forced`]).
    batch_forced: bool,
    /// Drafts run ahead of a constrained answer (`[local] speculate`).
    speculate: bool,
    drafter: Drafter,
    pub load_s: f64,
    pub last: GenStats,
}

impl LocalBackend {
    pub fn load(cfg: LocalConfig, file: &Path) -> Result<Self, BackendError> {
        crate::threads::pin();
        let t0 = Instant::now();
        let name = file.display().to_string();
        let err = |m: String| BackendError::Config {
            file: name.clone(),
            message: m,
        };
        let kernels =
            Kernels::parse(&cfg.kernels).map_err(|m| err(format!("[local] kernels = {m}")))?;
        let adapter = match &cfg.adapter {
            Some(a) => Some(
                super::lora::Adapter::load(a).map_err(|e| err(format!("[local] adapter: {e}")))?,
            ),
            None => None,
        };
        let (model, tok) = LocalModel::load_with_adapter(
            &cfg.model,
            LoadOptions {
                context: cfg.context,
                requantize: cfg.requantize,
                kernels,
                lora_runtime: match cfg.adapter_mode.as_str() {
                    "merge" => false,
                    "runtime" => true,
                    other => {
                        return Err(err(format!(
                            "[local] adapter_mode = {other:?}: expected \"merge\" or \"runtime\""
                        )))
                    }
                },
            },
            cfg.adapter.as_deref().zip(adapter.as_ref()),
        )
        .map_err(|e| err(e.to_string()))?;
        if let (Some(file), Some(a)) = (&cfg.adapter, &adapter) {
            tracing::info!(
                "{name}: adapter {} merged ({} matrices, rank {}; {})",
                file.display(),
                a.pairs.len(),
                a.rank,
                a.trained_on
            );
        }
        let template = resolve_template(&cfg, &tok, model.arch(), file).map_err(err)?;
        tracing::info!("{name}: chat template {}", template.describe());
        let n = model.vocab().min(tok.vocab_size());
        let mut mask = vec![f32::NEG_INFINITY; model.vocab()];
        for (m, piece) in mask.iter_mut().zip(&tok.pieces).take(n) {
            if free_string_token(piece) {
                *m = 0.0;
            }
        }
        let free_mask =
            Tensor::from_vec(mask, model.vocab(), &Device::Cpu).map_err(|e| err(e.to_string()))?;
        let speculate = cfg.speculate;
        Ok(LocalBackend {
            file: name,
            end_of_turn: tok
                .token_id("<end_of_turn>")
                .or_else(|| tok.token_id("<|eot_id|>")),
            model,
            tok,
            template,
            free_mask,
            prefix: None,
            prompt_template: adapter.and_then(|a| a.prompt_template),
            // The model resolved the same value without an error.
            kernels: kernels
                .level()
                .ok()
                .flatten()
                .map_or("candle", |l| l.name()),
            load_s: t0.elapsed().as_secs_f64(),
            cfg,
            batch_forced: true,
            speculate,
            drafter: Drafter::new(DRAFT_ANSWERS),
            last: GenStats::default(),
        })
    }

    /// Off: every token of a constrained answer runs through the model on its own, as a plain
    /// decoder would (the reference the batched runs are compared with; slower).
    pub fn set_batch_forced(&mut self, on: bool) {
        self.batch_forced = on;
    }

    /// Off: no drafts run ahead of a constrained answer (`[local] speculate = false`).
    pub fn set_speculate(&mut self, on: bool) {
        self.speculate = on;
    }

    pub fn threads(&self) -> usize {
        crate::threads::count()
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

    /// The prompt text for `req` under the model's chat template.
    pub fn render(&self, req: &ChatRequest) -> Result<String, BackendError> {
        let text = self.template.render(req).map_err(|e| self.err(e))?;
        // The tokenizer adds BOS itself: a template's own leading one would be a second.
        let bos = self.tok.token_text(self.tok.bos).unwrap_or_default();
        Ok(match text.strip_prefix(bos.as_str()) {
            Some(rest) if self.tok.add_bos && !bos.is_empty() => rest.to_string(),
            _ => text,
        })
    }

    /// The chat template in use (its origin, or the built-in's name).
    pub fn template(&self) -> String {
        self.template.describe()
    }

    /// Runs the prompt, reusing the prefix cache; returns the cache and the last hidden state
    /// (its logits are computed only where the decoder needs them).
    fn prefill(&mut self, ids: &[u32]) -> Result<(KvCache, Tensor), BackendError> {
        let t0 = Instant::now();
        // Taken, not shared: this pass and the answer write into the cache in place, and it comes
        // back as the next prefix only when the answer succeeds ([`Self::keep_prefix`]); a failed
        // one leaves no half-written prefix behind.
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
        let h = self
            .model
            .forward_hidden(&ids[start..], &mut cache)
            .map_err(|e| self.err(e))?;
        self.last = GenStats {
            prompt_tokens: ids.len(),
            cached_tokens: start,
            prompt_s: t0.elapsed().as_secs_f64(),
            ..Default::default()
        };
        Ok((cache, h))
    }

    /// Keeps `cache` as the next call's prefix: it holds the positions of the prompt `ids` and
    /// then of the answer tokens that ran through the model, `ran`. No copy: the next prompt cuts
    /// it back to what it shares.
    fn keep_prefix(&mut self, ids: Vec<u32>, ran: &[u32], cache: KvCache) {
        if self.cfg.prefix_cache {
            let mut all = ids;
            all.extend_from_slice(ran);
            all.truncate(cache.len());
            self.prefix = Some((all, cache));
        }
    }

    /// One token more; the new last hidden state.
    fn step(&mut self, t: u32, cache: &mut KvCache) -> Result<Tensor, BackendError> {
        self.model
            .forward_hidden(&[t], cache)
            .map_err(|e| self.err(e))
    }

    fn logits(&self, h: &Tensor) -> Result<Tensor, BackendError> {
        self.model.logits(h).map_err(|e| self.err(e))
    }

    /// Decodes the answer segment by segment (see [`super::grammar`]).
    ///
    /// Tokens the grammar forces (literals, the rest of an option once only one continues it) and
    /// each chosen token wait in `pending` and run through the model together, in one forward
    /// pass, only when the next choice needs the hidden state; the closing literal never runs.
    /// Logits are computed only where a token is chosen: every row for a free string, only the
    /// allowed rows for a choice ([`LocalModel::logits_of`], bit-identical to the full product).
    ///
    /// Speculative decoding ([`super::draft`]): each pass also runs a draft of what may follow,
    /// looked up in the recent answers; while the tokens the decoder commits agree
    /// with the draft, their hidden states (and the free-string logits, in one product for the
    /// drafted run) are already there, so an answer like an earlier one takes one or two passes
    /// instead of one per choice. The choices are made exactly as without a draft.
    /// Returns the answer, the cache and the answer's tokens that ran through it.
    fn constrained(
        &mut self,
        segs: &[Segment],
        cache: KvCache,
        h: Tensor,
        deadline: Instant,
    ) -> Result<(String, KvCache, Vec<u32>), BackendError> {
        let t0 = Instant::now();
        let mut run = Run::new(cache, h);
        let mut forced = 0;
        let mut grammar_s = 0.0;
        let budget = self.model.context();
        let room = |run: &Run, more: usize| run.cache.len() + run.pending.len() + more < budget;
        // Each literal's tokens, encoded once: its own forced run, and its first token closes the
        // free string or option before it.
        let lits: Vec<Vec<u32>> = segs
            .iter()
            .map(|s| match s {
                Segment::Literal(text) => self.tok.encode(text, false).map_err(|e| self.err(e)),
                _ => Ok(Vec::new()),
            })
            .collect::<Result<_, _>>()?;
        for (i, seg) in segs.iter().enumerate() {
            let close = lits.get(i + 1).map_or(&[][..], Vec::as_slice);
            match seg {
                Segment::Literal(_) => {
                    let toks = &lits[i];
                    if !room(&run, toks.len() + 1) {
                        return Err(self.err("the answer ran past the configured context"));
                    }
                    forced += toks.len();
                    run.commit(toks);
                }
                Segment::FreeString { max_tokens } => {
                    let mut n = 0;
                    while n < *max_tokens && Instant::now() <= deadline {
                        self.flush(&mut run)?;
                        let logits = self.free_logits(&mut run)?;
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
                        if !room(&run, 2) {
                            return Err(self.err("the answer ran past the configured context"));
                        }
                        run.commit(&[best_free]);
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
                    let mut node = &trie;
                    while !node.is_leaf() {
                        let tg = Instant::now();
                        let end = node.terminal.then_some(close.first().copied()).flatten();
                        let allowed: Vec<u32> = node.next().chain(end).collect();
                        let pick = if let [only] = allowed[..] {
                            // Forced: no logits needed.
                            forced += 1;
                            only
                        } else {
                            self.flush(&mut run)?;
                            let v = self
                                .model
                                .logits_of(&run.h, &allowed)
                                .map_err(|e| self.err(e))?;
                            (0..allowed.len())
                                .max_by(|&a, &b| v[a].total_cmp(&v[b]))
                                .map(|k| allowed[k])
                                .ok_or_else(|| self.err("empty choice"))?
                        };
                        grammar_s += tg.elapsed().as_secs_f64();
                        if Some(pick) == end {
                            break;
                        }
                        if !room(&run, 2) {
                            return Err(self.err("the answer ran past the configured context"));
                        }
                        run.commit(&[pick]);
                        node = node.child(pick).expect("picked among the children");
                    }
                }
            }
        }
        // A draft that ran past the end leaves the cache.
        let Run {
            mut out,
            pending,
            mut cache,
            ahead,
            drafted,
            accepted,
            passes,
            ..
        } = run;
        cache.truncate(cache.len() - ahead.tokens.len());
        self.last.gen_tokens = out.len();
        self.last.forced_tokens = forced;
        self.last.grammar_s = grammar_s;
        self.last.drafted_tokens = drafted;
        self.last.accepted_tokens = accepted;
        self.last.passes = passes;
        self.last.gen_s = t0.elapsed().as_secs_f64();
        let text = self.tok.decode(&out).map_err(|e| self.err(e))?;
        self.drafter.remember(out.clone());
        // What is still pending (the closing literal) never ran.
        out.truncate(out.len() - pending.len());
        Ok((text, cache, out))
    }

    /// Makes `run.h` the hidden state after everything committed (`run.out`, whose tail is
    /// `run.pending`): from the draft that already ran, as far as it agrees, else by running the
    /// rest of `pending`, with a new draft behind it when speculating.
    fn flush(&mut self, run: &mut Run) -> Result<(), BackendError> {
        if run.pending.is_empty() {
            return Ok(());
        }
        let m = run
            .pending
            .iter()
            .zip(&run.ahead.tokens)
            .take_while(|(a, b)| a == b)
            .count();
        run.accepted += m;
        if m == run.pending.len() {
            run.draft_kept += m;
            run.h = run.ahead.hidden(m - 1).map_err(|e| self.err(e))?;
            run.ahead.consume(m).map_err(|e| self.err(e))?;
            run.pending.clear();
            return Ok(());
        }
        // The draft went wrong after `m` tokens (or was used up): its positions from there leave
        // the cache, and the next draft is as long as this one proved useful.
        let draft_len = run.draft_kept + run.ahead.tokens.len();
        if draft_len > 0 {
            let kept = run.draft_kept + m;
            run.draft_cap = if kept == draft_len {
                (2 * run.draft_cap).min(MAX_DRAFT)
            } else {
                (2 * kept).clamp(MIN_DRAFT, MAX_DRAFT)
            };
        }
        run.draft_kept = 0;
        let len = run.cache.len();
        run.cache.truncate(len - (run.ahead.tokens.len() - m));
        run.ahead = Ahead::default();
        run.pending.drain(..m);
        let batch = self.batch_forced;
        let draft = if self.speculate && batch {
            // Not near the end of the context, where positions run ahead would crowd out the
            // answer's own.
            let max = self
                .model
                .context()
                .saturating_sub(run.cache.len() + run.pending.len() + 3 * MAX_DRAFT);
            self.drafter.draft(&run.out, max.min(run.draft_cap))
        } else {
            Vec::new()
        };
        run.drafted += draft.len();
        run.passes += 1;
        if !batch {
            // One token at a time: the reference the batched runs are tested against.
            for &t in &run.pending {
                run.h = self.step(t, &mut run.cache)?;
            }
            run.pending.clear();
            return Ok(());
        }
        // The rest of `pending` and the draft in one pass.
        run.pending.extend_from_slice(&draft);
        let hs = self
            .model
            .forward_last(&run.pending, &mut run.cache, draft.len() + 1)
            .map_err(|e| self.err(e))?;
        run.pending.clear();
        run.h = hs.i(0..1).map_err(|e| self.err(e))?;
        if !draft.is_empty() {
            run.ahead = Ahead {
                tokens: draft,
                hidden: Some(hs),
                logits: None,
            };
        }
        Ok(())
    }

    /// Every logit of `run.h`. When a draft ran on from it, from one product over `h` and the
    /// drafted free-text states after it (up to the first drafted token that is not free text,
    /// whose row decides whether the string closes there).
    fn free_logits(&self, run: &mut Run) -> Result<Tensor, BackendError> {
        let a = &mut run.ahead;
        let Some(hidden) = &a.hidden else {
            return self.logits(&run.h);
        };
        if a.logits.is_none() {
            let free = a
                .tokens
                .iter()
                .take_while(|&&t| {
                    self.tok
                        .pieces
                        .get(t as usize)
                        .is_some_and(|p| free_string_token(p))
                })
                .count();
            let h = hidden.narrow(0, 0, free + 1).map_err(|e| self.err(e))?;
            a.logits = Some(self.model.logits_rows(&h).map_err(|e| self.err(e))?);
        }
        let l = a.logits.as_ref().expect("computed above");
        l.get(0).map_err(|e| self.err(e))
    }

    /// Returns the text, the cache and the generated tokens that ran through it.
    fn free(
        &mut self,
        req: &ChatRequest,
        mut cache: KvCache,
        mut h: Tensor,
        deadline: Instant,
    ) -> Result<(String, KvCache, Vec<u32>), BackendError> {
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
        let mut ran = 0;
        let mut text = String::new();
        while out.len() < o.max_tokens as usize && Instant::now() < deadline {
            let logits = self.logits(&h)?;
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
            h = self.step(t, &mut cache)?;
            ran += 1;
        }
        self.last.gen_tokens = out.len();
        self.last.gen_s = t0.elapsed().as_secs_f64();
        out.truncate(ran);
        Ok((text, cache, out))
    }

    /// One training example as this backend would see and produce it: the ids of `prompt` sent
    /// as one user message under the chat template (BOS first), and the ids of `answer` (a flat
    /// JSON object, as `(key, value)` in the schema's order) as constrained decoding emits them:
    /// each JSON literal (`{"Reason": "`, `", "Action": "` ...) and each value tokenized on its own.
    pub fn training_ids(
        &self,
        prompt: &str,
        answer: &[(&str, serde_json::Value)],
    ) -> Result<(Vec<u32>, Vec<u32>), BackendError> {
        use crate::chat::{ChatMessage, Role};
        let req = ChatRequest {
            messages: vec![ChatMessage::text(Role::User, prompt)],
            options: Default::default(),
        };
        let ids = self.tokenize(&self.render(&req)?)?;
        let mut out = Vec::new();
        let mut lit = String::from("{");
        let push = |lit: &mut String, out: &mut Vec<u32>| -> Result<(), BackendError> {
            out.extend(self.tok.encode(lit, false).map_err(|e| self.err(e))?);
            lit.clear();
            Ok(())
        };
        for (i, (key, value)) in answer.iter().enumerate() {
            if i > 0 {
                lit.push_str(", ");
            }
            lit.push_str(&serde_json::to_string(key).map_err(|e| self.err(e))?);
            lit.push_str(": ");
            let text = match value {
                serde_json::Value::String(v) => {
                    lit.push('"');
                    push(&mut lit, &mut out)?;
                    lit.push('"');
                    super::grammar::escape(v)
                }
                other => {
                    push(&mut lit, &mut out)?;
                    other.to_string()
                }
            };
            if !text.is_empty() {
                out.extend(self.tok.encode(&text, false).map_err(|e| self.err(e))?);
            }
        }
        lit.push('}');
        push(&mut lit, &mut out)?;
        Ok((ids, out))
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
    fn prompt_template(&self) -> Option<String> {
        self.prompt_template.clone()
    }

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
        let prompt = self.render(req)?;
        let ids = self.tok.encode(&prompt, true).map_err(|e| self.err(e))?;
        if ids.len() + 8 >= self.model.context() {
            return Err(self.err(format!(
                "the prompt is {} tokens; the configured context is {}",
                ids.len(),
                self.model.context()
            )));
        }
        let (cache, h) = self.prefill(&ids)?;
        let (text, cache, ran) = match &req.options.json_schema {
            Some(schema) => {
                let segs = segments(schema, self.cfg.reason_tokens).map_err(|e| self.err(e))?;
                self.constrained(&segs, cache, h, deadline)?
            }
            None => self.free(req, cache, h, deadline)?,
        };
        let prompt_tokens = ids.len();
        self.keep_prefix(ids, &ran, cache);
        Ok(Completion {
            text,
            prompt_tokens: Some(prompt_tokens as u32),
            completion_tokens: Some(self.last.gen_tokens as u32),
        })
    }
}

/// The prompt text for `req` under a hand-written template (`gemma3`, `llama3` or `plain`).
pub fn render_prompt(template: &str, req: &ChatRequest) -> String {
    super::template::render_named(template, req)
}

/// `[local] template` for this model (see the module docs); errors say what was asked and why
/// it cannot be had.
fn resolve_template(
    cfg: &LocalConfig,
    tok: &GgufTokenizer,
    arch: &str,
    backend_file: &Path,
) -> Result<ChatTemplate, String> {
    let name = cfg.template.trim();
    if let Some(t) = ChatTemplate::named(name) {
        return Ok(t);
    }
    let token = |id: u32| tok.token_text(id).unwrap_or_default();
    let (bos, eos) = (token(tok.bos), token(tok.eos));
    let model = &cfg.model;
    let rel = |p: &str| {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            backend_file.parent().unwrap_or(Path::new(".")).join(p)
        }
    };
    match name {
        "auto" | "gguf" => {
            let own = own_template(model, tok.chat_template.as_deref(), &bos, &eos)?;
            match (own, name) {
                (Some(t), _) => Ok(ChatTemplate::Jinja(t)),
                (None, "gguf") => Err(format!(
                    "template = \"gguf\": {} has no chat template (GGUF `tokenizer.chat_template` or a tokenizer_config.json `chat_template`); set [local] template to gemma3, llama3, plain or a .jinja file",
                    model.display()
                )),
                (None, _) => Ok(ChatTemplate::Named(fallback_for(arch))),
            }
        }
        p if p.ends_with(".jinja") => super::template::from_jinja_file(&rel(p), &bos, &eos)
            .map(ChatTemplate::Jinja)
            .map_err(|e| e.to_string()),
        p if p.ends_with(".json") => super::template::from_tokenizer_config(&rel(p))
            .map(ChatTemplate::Jinja)
            .map_err(|e| e.to_string()),
        other => Err(format!(
            "template = {other:?}: expected \"auto\", \"gguf\", a .jinja or tokenizer_config.json file, or one of {}",
            super::template::NAMED.join(", ")
        )),
    }
}

/// The model file's own template: GGUF `tokenizer.chat_template` (`gguf_template`, read with the
/// tokenizer), or the `chat_template` of the `tokenizer_config.json` next to a safetensors
/// checkpoint; `None` when it has none.
fn own_template(
    model: &Path,
    gguf_template: Option<&str>,
    bos: &str,
    eos: &str,
) -> Result<Option<JinjaTemplate>, String> {
    if model.is_dir() || model.extension().is_some_and(|e| e == "safetensors") {
        let dir = if model.is_dir() {
            model
        } else {
            model.parent().unwrap_or(Path::new("."))
        };
        let cfg = dir.join("tokenizer_config.json");
        if !cfg.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&cfg).map_err(|e| format!("{}: {e}", cfg.display()))?;
        if !text.contains("\"chat_template\"") {
            return Ok(None);
        }
        return super::template::from_tokenizer_config(&cfg)
            .map(Some)
            .map_err(|e| e.to_string());
    }
    let Some(source) = gguf_template else {
        return Ok(None);
    };
    let t = JinjaTemplate::new(
        source.to_string(),
        format!("{}: tokenizer.chat_template", model.display()),
        bos,
        eos,
    );
    t.check().map_err(|e| e.to_string())?;
    Ok(Some(t))
}

/// The hand-written template of a model's architecture (GGUF `general.architecture`, or a
/// checkpoint's `model_type`).
fn fallback_for(arch: &str) -> &'static str {
    match arch {
        a if a.starts_with("gemma") => "gemma3",
        "llama" => "llama3",
        _ => "plain",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ChatMessage, GenerateOptions, Role};

    #[test]
    fn a_draft_the_answer_takes_shifts_its_rows() {
        let rows = |v: &[f32]| Tensor::from_vec(v.to_vec(), (v.len(), 1), &Device::Cpu).unwrap();
        let mut a = Ahead {
            tokens: vec![10, 11, 12],
            hidden: Some(rows(&[0.0, 1.0, 2.0, 3.0])),
            logits: Some(rows(&[0.5, 1.5, 2.5])),
        };
        // The state after token 11 is row 2.
        assert_eq!(a.hidden(1).unwrap().to_vec2::<f32>().unwrap(), [[2.0]]);
        a.consume(2).unwrap();
        assert_eq!(a.tokens, [12]);
        assert_eq!(
            a.hidden.as_ref().unwrap().to_vec2::<f32>().unwrap(),
            [[2.0], [3.0]]
        );
        let l = a.logits.as_ref().unwrap();
        assert_eq!(l.to_vec2::<f32>().unwrap(), [[2.5]]);
        a.consume(1).unwrap();
        assert!(a.tokens.is_empty() && a.logits.is_none());
        assert_eq!(
            a.hidden.as_ref().unwrap().to_vec2::<f32>().unwrap(),
            [[3.0]]
        );
    }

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
