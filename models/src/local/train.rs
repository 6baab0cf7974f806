//! Training LoRA adapters ([`super::lora`]) for Gemma 3 on the CPU with candle's autograd.
//!
//! candle's quantized matmul has no backward pass, so training runs on a float copy of the GGUF's
//! weights: every tensor dequantized to f32 once at load. The forward is the one of
//! [`super::gemma3`] written with differentiable operations only (RMS norm, rotary embedding and
//! softmax composed of elementwise ops), over one whole sequence without a KV cache.
//!
//! Two things keep a step cheap on two cores:
//! - The frozen matrices are applied by [`FrozenLinear`], a custom op whose backward returns the
//!   input's gradient `g · W` only. candle's own matmul backward also forms `xᵀ · g`, the
//!   gradient of the frozen weight: as much work again as the forward, thrown away.
//! - Logits are computed for the answer positions only, so the 262 144-row output matrix costs
//!   one product per answer token, not per prompt token.
//!
//! The loss is the mean cross-entropy of the answer tokens given everything before them
//! (`-1/|a| Σ log p(a_k | prompt, a_<k)`); prompt tokens are context, never targets.

use super::common::{causal_mask, gguf_arch, rope_tables, ModelError};
use super::lora::{base_of, Adapter, BaseModel, TARGETS};
use candle_core::{CpuStorage, CustomOp1, DType, Device, Layout, Shape, Tensor, Var, D};
use std::collections::BTreeMap;
use std::path::Path;

/// `y = x · Wᵀ` for a frozen `W` (`out × in`), `x` 2-D (`n × in`); backward gives `x` its
/// gradient `g · W` and `W` none.
pub struct FrozenLinear {
    /// `out × in`, f32, contiguous.
    pub w: Tensor,
}

impl FrozenLinear {
    pub fn apply(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.contiguous()?
            .apply_op1(FrozenLinear { w: self.w.clone() })
    }
}

impl CustomOp1 for FrozenLinear {
    fn name(&self) -> &'static str {
        "frozen-linear"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (start, end) = l
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("frozen-linear: input not contiguous".into()))?;
        let x = Tensor::from_slice(&s.as_slice::<f32>()?[start..end], l.shape(), &Device::Cpu)?;
        let y = x.matmul(&self.w.t()?)?;
        let shape = y.shape().clone();
        Ok((CpuStorage::F32(y.flatten_all()?.to_vec1::<f32>()?), shape))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.matmul(&self.w)?))
    }
}

/// Which matrices get adapters and how large they are.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LoraSpec {
    /// `r`.
    #[serde(default = "default_rank")]
    pub rank: usize,
    /// `alpha` (the update is scaled by `alpha / r`).
    #[serde(default = "default_alpha")]
    pub alpha: f32,
    /// Matrices to adapt, of [`TARGETS`].
    #[serde(default = "default_targets")]
    pub targets: Vec<String>,
    /// Layers below this one stay untouched (their backward pass is skipped entirely).
    #[serde(default)]
    pub first_layer: usize,
}

fn default_rank() -> usize {
    8
}
fn default_alpha() -> f32 {
    16.0
}
fn default_targets() -> Vec<String> {
    ["attn_q", "attn_v", "attn_output", "ffn_up", "ffn_down"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

impl Default for LoraSpec {
    fn default() -> Self {
        Self {
            rank: default_rank(),
            alpha: default_alpha(),
            targets: default_targets(),
            first_layer: 0,
        }
    }
}

impl LoraSpec {
    /// Every target is one of [`TARGETS`] and the rank is positive.
    pub fn check(&self) -> Result<(), String> {
        if self.rank == 0 {
            return Err("rank must be at least 1".into());
        }
        if self.targets.is_empty() {
            return Err(format!(
                "targets is empty (choose from {})",
                TARGETS.join(", ")
            ));
        }
        for t in &self.targets {
            if !TARGETS.contains(&t.as_str()) {
                return Err(format!("target {t:?} is not one of {}", TARGETS.join(", ")));
            }
        }
        Ok(())
    }
}

/// One adapted or frozen matrix.
struct Matrix {
    frozen: FrozenLinear,
    /// `(A, B)`: `A` `(r, in)`, `B` `(out, r)`.
    lora: Option<(Var, Var)>,
}

struct Layer {
    m: BTreeMap<&'static str, Matrix>,
    q_norm: Tensor,
    k_norm: Tensor,
    attn_norm: Tensor,
    post_attn_norm: Tensor,
    ffn_norm: Tensor,
    post_ffn_norm: Tensor,
    sliding: bool,
}

/// Gemma 3 in f32 with LoRA adapters, for training.
pub struct TrainModel {
    /// `vocab × hidden`: the input embedding and the tied output projection.
    embed: FrozenLinear,
    layers: Vec<Layer>,
    norm: Tensor,
    hidden: usize,
    n_head: usize,
    n_kv: usize,
    head_dim: usize,
    window: usize,
    eps: f64,
    rope_local: (Tensor, Tensor),
    rope_global: (Tensor, Tensor),
    pub context: usize,
    pub spec: LoraSpec,
    pub base: BaseModel,
}

/// A small deterministic generator for the adapters' initial values (xorshift64*).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (x >> 40) as f32 / (1u64 << 24) as f32
    }
}

impl TrainModel {
    /// Loads the GGUF at `path` (architecture `gemma3`) as f32 with fresh adapters: `A` uniform in
    /// `±1/sqrt(in)` (seeded), `B` zero, so training starts from the base model exactly. With
    /// `from` (a checkpoint or an adapter to continue), its pairs replace the fresh ones.
    pub fn load(
        path: &Path,
        spec: &LoraSpec,
        context: usize,
        seed: u64,
        from: Option<&Adapter>,
    ) -> Result<Self, ModelError> {
        let file_err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: m,
        };
        spec.check().map_err(|m| file_err(format!("lora: {m}")))?;
        let (mut f, ct) = super::common::open_gguf(
            path,
            " (install the small models with models/fetch-weights)",
        )?;
        let arch = gguf_arch(&ct);
        if arch != "gemma3" {
            return Err(file_err(format!(
                "architecture {arch:?}: adapters are trained for gemma3 only"
            )));
        }
        let base = base_of(&ct, path);
        let super::gemma3::Hparams {
            n_head,
            n_kv,
            layers: layers_n,
            hidden,
            head_dim,
            window,
            eps,
            base_global,
            base_local,
            pattern,
            context,
        } = super::gemma3::Hparams::read(&ct, path, context)?;
        let dev = Device::Cpu;
        let mut dense = |name: &str| -> Result<Tensor, ModelError> {
            let q = ct
                .tensor(&mut f, name, &dev)
                .map_err(|e| file_err(format!("tensor {name}: {e}")))?;
            Ok(q.dequantize(&dev)?.to_dtype(DType::F32)?.contiguous()?)
        };
        let embed = FrozenLinear {
            w: dense("token_embd.weight")?,
        };
        let norm = dense("output_norm.weight")?;
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let mut layers = Vec::with_capacity(layers_n);
        for i in 0..layers_n {
            let p = format!("blk.{i}");
            let mut m = BTreeMap::new();
            for t in TARGETS {
                let name = format!("{p}.{t}");
                let w = dense(&format!("{name}.weight"))?;
                let lora = if i >= spec.first_layer && spec.targets.iter().any(|s| s == t) {
                    let (out, inp) = w.dims2()?;
                    let (a, b) = match from.and_then(|a| a.pairs.get(&name)) {
                        Some((a, b)) => {
                            if a.dims2()? != (spec.rank, inp) || b.dims2()? != (out, spec.rank) {
                                return Err(file_err(format!(
                                    "{name}: the adapter to continue from does not fit (rank {})",
                                    spec.rank
                                )));
                            }
                            (a.clone(), b.clone())
                        }
                        None => {
                            let bound = 1.0 / (inp as f32).sqrt();
                            let v: Vec<f32> = (0..spec.rank * inp)
                                .map(|_| (rng.uniform() * 2.0 - 1.0) * bound)
                                .collect();
                            (
                                Tensor::from_vec(v, (spec.rank, inp), &dev)?,
                                Tensor::zeros((out, spec.rank), DType::F32, &dev)?,
                            )
                        }
                    };
                    Some((Var::from_tensor(&a)?, Var::from_tensor(&b)?))
                } else {
                    None
                };
                m.insert(
                    t,
                    Matrix {
                        frozen: FrozenLinear { w },
                        lora,
                    },
                );
            }
            layers.push(Layer {
                m,
                q_norm: dense(&format!("{p}.attn_q_norm.weight"))?,
                k_norm: dense(&format!("{p}.attn_k_norm.weight"))?,
                attn_norm: dense(&format!("{p}.attn_norm.weight"))?,
                post_attn_norm: dense(&format!("{p}.post_attention_norm.weight"))?,
                ffn_norm: dense(&format!("{p}.ffn_norm.weight"))?,
                post_ffn_norm: dense(&format!("{p}.post_ffw_norm.weight"))?,
                sliding: (i + 1) % pattern.max(1) != 0,
            });
        }
        Ok(Self {
            embed,
            layers,
            norm,
            hidden,
            n_head,
            n_kv,
            head_dim,
            window,
            eps,
            rope_local: rope_tables(head_dim, base_local, None, context, &dev)?,
            rope_global: rope_tables(head_dim, base_global, None, context, &dev)?,
            context,
            spec: spec.clone(),
            base,
        })
    }

    /// The trained variables, in a fixed order (layer, then target name).
    pub fn vars(&self) -> Vec<(String, &Var)> {
        let mut out = Vec::new();
        for (i, l) in self.layers.iter().enumerate() {
            for (t, m) in &l.m {
                if let Some((a, b)) = &m.lora {
                    out.push((format!("blk.{i}.{t}.lora_a"), a));
                    out.push((format!("blk.{i}.{t}.lora_b"), b));
                }
            }
        }
        out
    }

    /// Number of trained values.
    pub fn trained_params(&self) -> usize {
        self.vars().iter().map(|(_, v)| v.elem_count()).sum()
    }

    fn scale(&self) -> f64 {
        self.spec.alpha as f64 / self.spec.rank as f64
    }

    fn linear(&self, m: &Matrix, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = m.frozen.apply(x)?;
        match &m.lora {
            Some((a, b)) => {
                let low = x.matmul(&a.as_tensor().t()?)?.matmul(&b.as_tensor().t()?)?;
                y + (low * self.scale())?
            }
            None => Ok(y),
        }
    }

    fn rms(&self, x: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
        let ms = x.sqr()?.mean_keepdim(D::Minus1)?;
        x.broadcast_div(&(ms + self.eps)?.sqrt()?)?.broadcast_mul(w)
    }

    /// The final-normed hidden states `(n, hidden)` of `tokens` (one sequence from position 0).
    pub fn hidden_states(&self, tokens: &[u32]) -> Result<Tensor, ModelError> {
        let l = tokens.len();
        if l == 0 || l > self.context {
            return Err(ModelError::Candle(candle_core::Error::Msg(format!(
                "a training sequence of {l} tokens (the context is {})",
                self.context
            ))));
        }
        let dev = Device::Cpu;
        let ids = Tensor::new(tokens, &dev)?;
        let mut x = (self.embed.w.index_select(&ids, 0)? * (self.hidden as f64).sqrt())?;
        let mask_local = causal_mask(l, 0, Some(self.window), &dev)?;
        let mask_global = causal_mask(l, 0, None, &dev)?;
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        for layer in &self.layers {
            let lin = |t: &str, x: &Tensor| self.linear(&layer.m[t], x);
            let h = self.rms(&x, &layer.attn_norm)?;
            let (cos, sin) = if layer.sliding {
                &self.rope_local
            } else {
                &self.rope_global
            };
            let (cos, sin) = (cos.narrow(0, 0, l)?, sin.narrow(0, 0, l)?);
            let heads = |t: Tensor, n: usize| -> candle_core::Result<Tensor> {
                t.reshape((1, l, n, self.head_dim))?.transpose(1, 2)
            };
            let q = self.rms(&heads(lin("attn_q", &h)?, self.n_head)?, &layer.q_norm)?;
            let k = self.rms(&heads(lin("attn_k", &h)?, self.n_kv)?, &layer.k_norm)?;
            let v = heads(lin("attn_v", &h)?, self.n_kv)?;
            let q = candle_nn::rotary_emb::rope_slow(&q.contiguous()?, &cos, &sin)?;
            let k = candle_nn::rotary_emb::rope_slow(&k.contiguous()?, &cos, &sin)?;
            let rep = self.n_head / self.n_kv;
            let k = candle_transformers::utils::repeat_kv(k.contiguous()?, rep)?;
            let v = candle_transformers::utils::repeat_kv(v.contiguous()?, rep)?;
            let mask = if layer.sliding {
                &mask_local
            } else {
                &mask_global
            };
            let att = (q.matmul(&k.t()?.contiguous()?)? * scale)?.broadcast_add(mask)?;
            let att = candle_nn::ops::softmax(&att, D::Minus1)?;
            let o = att.matmul(&v.contiguous()?)?; // (1, H, l, D)
            let o = o
                .transpose(1, 2)?
                .reshape((l, self.n_head * self.head_dim))?;
            let o = self.rms(&lin("attn_output", &o)?, &layer.post_attn_norm)?;
            let h = (o + &x)?;
            let f = self.rms(&h, &layer.ffn_norm)?;
            let g = lin("ffn_gate", &f)?.gelu()?;
            let u = lin("ffn_up", &f)?;
            let f = self.rms(&lin("ffn_down", &(g * u)?)?, &layer.post_ffn_norm)?;
            x = (f + h)?;
        }
        Ok(self.rms(&x, &self.norm)?)
    }

    /// Logits `(vocab,)` after the last of `tokens`.
    pub fn last_logits(&self, tokens: &[u32]) -> Result<Tensor, ModelError> {
        let h = self.hidden_states(tokens)?;
        let last = h.narrow(0, tokens.len() - 1, 1)?;
        Ok(self.embed.apply(&last)?.squeeze(0)?)
    }

    /// Mean cross-entropy of `answer` after `prompt` (a scalar that backpropagates into the
    /// adapters), and the number of answer tokens.
    pub fn loss(&self, prompt: &[u32], answer: &[u32]) -> Result<Tensor, ModelError> {
        if prompt.is_empty() || answer.is_empty() {
            return Err(ModelError::Candle(candle_core::Error::Msg(
                "a training example needs prompt and answer tokens".into(),
            )));
        }
        let seq: Vec<u32> = prompt.iter().chain(answer).copied().collect();
        let h = self.hidden_states(&seq)?;
        // Position k predicts token k + 1: the answer is predicted from prompt.len() - 1 on.
        let at = h.narrow(0, prompt.len() - 1, answer.len())?;
        let logits = self.embed.apply(&at)?;
        let targets = Tensor::new(answer, &Device::Cpu)?;
        Ok(candle_nn::loss::cross_entropy(&logits, &targets)?)
    }

    /// Greedy continuation of `prompt` for `n` tokens (no cache: for tests on tiny models).
    pub fn greedy(&self, prompt: &[u32], n: usize) -> Result<Vec<u32>, ModelError> {
        let mut seq = prompt.to_vec();
        let mut out = Vec::new();
        for _ in 0..n {
            let t = super::gemma3::argmax(&self.last_logits(&seq)?)?;
            seq.push(t);
            out.push(t);
        }
        Ok(out)
    }

    /// The adapters as they are now.
    pub fn adapter(&self, prompt_template: Option<String>, trained_on: String) -> Adapter {
        let mut pairs = BTreeMap::new();
        for (i, l) in self.layers.iter().enumerate() {
            for (t, m) in &l.m {
                if let Some((a, b)) = &m.lora {
                    pairs.insert(
                        format!("blk.{i}.{t}"),
                        (a.as_tensor().clone(), b.as_tensor().clone()),
                    );
                }
            }
        }
        Adapter {
            rank: self.spec.rank,
            alpha: self.spec.alpha,
            base: self.base.clone(),
            prompt_template,
            trained_on,
            pairs,
        }
    }
}

/// AdamW (Loshchilov & Hutter, 2019) over a fixed list of variables, with global-norm gradient
/// clipping; its moments can be saved and restored, so training resumes exactly.
pub struct AdamW {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// Gradients are scaled down to this global L2 norm when above it (0: off).
    pub clip: f64,
    pub t: u64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl AdamW {
    pub fn new(vars: &[&Var], lr: f64, weight_decay: f64) -> candle_core::Result<Self> {
        let zeros = |v: &&Var| v.zeros_like();
        Ok(Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            clip: 1.0,
            t: 0,
            m: vars.iter().map(zeros).collect::<Result<_, _>>()?,
            v: vars.iter().map(zeros).collect::<Result<_, _>>()?,
        })
    }

    /// One update with `grads` (one per variable, same order); returns the gradients' global
    /// norm before clipping.
    pub fn step(&mut self, vars: &[&Var], grads: &[Tensor]) -> candle_core::Result<f64> {
        let mut sq = 0.0f64;
        for g in grads {
            sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
        let norm = sq.sqrt();
        let k = if self.clip > 0.0 && norm > self.clip {
            self.clip / norm
        } else {
            1.0
        };
        self.t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let c1 = 1.0 - b1.powi(self.t as i32);
        let c2 = 1.0 - b2.powi(self.t as i32);
        for (i, (var, g)) in vars.iter().zip(grads).enumerate() {
            let g = (g * k)?;
            self.m[i] = ((&self.m[i] * b1)? + (&g * (1.0 - b1))?)?;
            self.v[i] = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let mhat = (&self.m[i] / c1)?;
            let vhat = (&self.v[i] / c2)?;
            let upd = (mhat / (vhat.sqrt()? + self.eps)?)?;
            let decayed = (var.as_tensor() * (1.0 - self.lr * self.weight_decay))?;
            var.set(&(decayed - (upd * self.lr)?)?)?;
        }
        Ok(norm)
    }

    /// The moments as named tensors (`m.{k}`, `v.{k}`), for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (k, (m, v)) in self.m.iter().zip(&self.v).enumerate() {
            out.push((format!("m.{k}"), m.clone()));
            out.push((format!("v.{k}"), v.clone()));
        }
        out
    }

    /// Restores moments saved by [`AdamW::state`] after `t` steps; shapes must match.
    pub fn restore(
        &mut self,
        t: u64,
        state: &std::collections::HashMap<String, Tensor>,
    ) -> Result<(), String> {
        for k in 0..self.m.len() {
            for (name, slot) in [("m", &mut self.m[k]), ("v", &mut self.v[k])] {
                let key = format!("{name}.{k}");
                let s = state
                    .get(&key)
                    .ok_or_else(|| format!("the checkpoint has no optimizer state {key}"))?;
                if s.dims() != slot.dims() {
                    return Err(format!(
                        "optimizer state {key} is {:?}, the variable is {:?}",
                        s.dims(),
                        slot.dims()
                    ));
                }
                *slot = s.to_dtype(DType::F32).map_err(|e| e.to_string())?;
            }
        }
        self.t = t;
        Ok(())
    }
}
