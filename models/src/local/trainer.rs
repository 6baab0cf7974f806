//! The training loop for LoRA adapters ([`super::train`]): seeded shuffles per epoch, one example
//! per forward pass (no padding), gradients summed over `accumulate` examples and averaged, then
//! one AdamW step with a linear warm-up of the learning rate. A checkpoint (the adapter and the
//! optimizer's moments and position) is written every `checkpoint_every` steps and at the end, so
//! an interrupted run resumes where it stopped and ends with the same adapter.

use super::lora::Adapter;
use super::train::{AdamW, LoraSpec, TrainModel};
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A training file (`distil train --config`): `[lora]` and `[train]`.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    #[serde(default)]
    pub lora: LoraSpec,
    #[serde(default)]
    pub train: TrainParams,
}

/// `[train]`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrainParams {
    /// Peak learning rate (after warm-up).
    #[serde(default = "d_lr")]
    pub lr: f64,
    #[serde(default)]
    pub weight_decay: f64,
    /// Examples per optimizer step.
    #[serde(default = "d_accumulate")]
    pub accumulate: usize,
    #[serde(default = "d_epochs")]
    pub epochs: usize,
    /// Optimizer steps over which the learning rate rises linearly to `lr`.
    #[serde(default = "d_warmup")]
    pub warmup: u64,
    /// Seeds the adapters' initial values and the shuffles.
    #[serde(default = "d_seed")]
    pub seed: u64,
    /// A checkpoint every this many optimizer steps.
    #[serde(default = "d_checkpoint")]
    pub checkpoint_every: u64,
    /// Examples longer than this (prompt + answer tokens) are skipped, and counted.
    #[serde(default = "d_max_tokens")]
    pub max_tokens: usize,
    /// Stop after this many optimizer steps (0: run every epoch).
    #[serde(default)]
    pub max_steps: u64,
}

fn d_lr() -> f64 {
    1e-3
}
fn d_accumulate() -> usize {
    8
}
fn d_epochs() -> usize {
    1
}
fn d_warmup() -> u64 {
    5
}
fn d_seed() -> u64 {
    17
}
fn d_checkpoint() -> u64 {
    20
}
fn d_max_tokens() -> usize {
    512
}

impl Default for TrainParams {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

/// One tokenized example.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    pub prompt: Vec<u32>,
    pub answer: Vec<u32>,
}

/// Where a run stands, for the progress bar.
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    /// Optimizer steps done / planned.
    pub step: u64,
    pub steps: u64,
    /// Mean loss of the last step's examples.
    pub loss: f64,
    /// Tokens (prompt + answer) processed per second since this run started.
    pub tokens_per_s: f64,
    pub examples_per_s: f64,
}

/// What a run did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    pub steps: u64,
    pub examples_seen: usize,
    pub skipped_too_long: usize,
    /// Mean loss of the first and of the last optimizer step of this run.
    pub first_loss: f64,
    pub last_loss: f64,
    pub examples_per_s: f64,
    pub tokens_per_s: f64,
    pub resumed_from_step: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Model(#[from] super::common::ModelError),
    #[error("{0}")]
    Adapter(#[from] super::lora::AdapterError),
    #[error("training: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("checkpoint {file}: {message}")]
    Checkpoint { file: String, message: String },
}

/// The checkpoint directory of a run writing `out` (`NAME.safetensors` → `NAME.ckpt/`).
pub fn checkpoint_dir(out: &Path) -> PathBuf {
    out.with_extension("ckpt")
}

/// A checkpoint's adapter, if the directory holds one (to continue from it).
pub fn checkpoint_adapter(dir: &Path) -> Result<Option<Adapter>, TrainError> {
    let f = dir.join("adapter.safetensors");
    if !f.exists() {
        return Ok(None);
    }
    Ok(Some(Adapter::load(&f)?))
}

/// The order of epoch `epoch`'s examples (Fisher–Yates with a seeded xorshift).
fn order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let mut x = (seed ^ (epoch as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)) | 1;
    for i in (1..n).rev() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        idx.swap(i, (x % (i as u64 + 1)) as usize);
    }
    idx
}

/// Trains `model`'s adapters on `examples`; checkpoints go to `ckpt` (resumed from when it holds
/// one and `resume` is set: `model` must then have been loaded from its adapter). `template` and
/// `trained_on` go into every adapter written. Returns the final adapter.
#[allow(clippy::too_many_arguments)]
pub fn train(
    model: &TrainModel,
    examples: &[Example],
    p: &TrainParams,
    ckpt: &Path,
    resume: bool,
    template: Option<String>,
    trained_on: &str,
    mut on_step: impl FnMut(&Progress),
) -> Result<(Adapter, Summary), TrainError> {
    let named = model.vars();
    let vars: Vec<&candle_core::Var> = named.iter().map(|(_, v)| *v).collect();
    let mut opt = AdamW::new(&vars, p.lr, p.weight_decay)?;
    let ck_err = |m: String| TrainError::Checkpoint {
        file: ckpt.display().to_string(),
        message: m,
    };
    let usable: Vec<&Example> = examples
        .iter()
        .filter(|e| e.prompt.len() + e.answer.len() <= p.max_tokens.min(model.context))
        .collect();
    let mut summary = Summary {
        skipped_too_long: examples.len() - usable.len(),
        ..Summary::default()
    };
    let n = usable.len();
    if n == 0 {
        return Err(ck_err(format!(
            "no example fits max_tokens = {} (of {})",
            p.max_tokens,
            examples.len()
        )));
    }
    let acc = p.accumulate.max(1);
    let per_epoch = n.div_ceil(acc) as u64;
    let mut steps = per_epoch * p.epochs.max(1) as u64;
    if p.max_steps > 0 {
        steps = steps.min(p.max_steps);
    }
    let opt_file = ckpt.join("optimizer.safetensors");
    if resume && opt_file.exists() {
        let bytes = std::fs::read(&opt_file).map_err(|e| ck_err(e.to_string()))?;
        let (_, meta) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| ck_err(e.to_string()))?;
        let t: u64 = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("step"))
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| ck_err("optimizer.safetensors has no `step`".into()))?;
        let state: HashMap<String, Tensor> =
            candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
        opt.restore(t, &state).map_err(ck_err)?;
        summary.resumed_from_step = t;
    }
    let save = |opt: &AdamW| -> Result<(), TrainError> {
        std::fs::create_dir_all(ckpt).map_err(|e| ck_err(e.to_string()))?;
        model
            .adapter(template.clone(), format!("{trained_on}; step {}", opt.t))
            .save_as(&ckpt.join("adapter.safetensors"), candle_core::DType::F32)?;
        let mut md = HashMap::new();
        md.insert("step".to_string(), opt.t.to_string());
        let tmp = ckpt.join("optimizer.safetensors.partial");
        safetensors::tensor::serialize_to_file(opt.state(), Some(md), &tmp)
            .map_err(|e| ck_err(e.to_string()))?;
        std::fs::rename(&tmp, &opt_file).map_err(|e| ck_err(e.to_string()))?;
        Ok(())
    };
    let t0 = Instant::now();
    let mut tokens = 0usize;
    while opt.t < steps {
        let step = opt.t;
        let epoch = (step / per_epoch) as usize;
        let ord = order(n, p.seed, epoch);
        let from = ((step % per_epoch) as usize) * acc;
        let batch: Vec<&Example> = ord[from..(from + acc).min(n)]
            .iter()
            .map(|&i| usable[i])
            .collect();
        let mut sums: Vec<Option<Tensor>> = vec![None; vars.len()];
        let mut loss_sum = 0.0;
        for e in &batch {
            let loss = model.loss(&e.prompt, &e.answer)?;
            loss_sum += loss.to_scalar::<f32>()? as f64;
            let grads = loss.backward()?;
            for (k, v) in vars.iter().enumerate() {
                if let Some(g) = grads.get(v) {
                    sums[k] = Some(match sums[k].take() {
                        Some(s) => (s + g)?,
                        None => g.clone(),
                    });
                }
            }
            tokens += e.prompt.len() + e.answer.len();
        }
        let grads: Vec<Tensor> = sums
            .into_iter()
            .zip(&vars)
            .map(|(s, v)| match s {
                Some(s) => s / batch.len() as f64,
                None => v.zeros_like(),
            })
            .collect::<Result<_, _>>()?;
        opt.lr = p.lr * ((step + 1) as f64 / p.warmup.max(1) as f64).min(1.0);
        opt.step(&vars, &grads)?;
        summary.examples_seen += batch.len();
        let loss = loss_sum / batch.len() as f64;
        if summary.steps == 0 {
            summary.first_loss = loss;
        }
        summary.steps += 1;
        summary.last_loss = loss;
        let secs = t0.elapsed().as_secs_f64().max(1e-9);
        on_step(&Progress {
            step: opt.t,
            steps,
            loss,
            tokens_per_s: tokens as f64 / secs,
            examples_per_s: summary.examples_seen as f64 / secs,
        });
        if opt.t % p.checkpoint_every.max(1) == 0 || opt.t == steps {
            save(&opt)?;
        }
    }
    let secs = t0.elapsed().as_secs_f64().max(1e-9);
    summary.examples_per_s = summary.examples_seen as f64 / secs;
    summary.tokens_per_s = tokens as f64 / secs;
    let adapter = model.adapter(
        template.clone(),
        format!("{trained_on}; {} steps of {acc} examples", opt.t),
    );
    Ok((adapter, summary))
}
