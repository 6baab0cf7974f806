//! LoRA adapters (Hu et al., 2021) for the local decoders: a frozen weight `W` (`out × in`) gains a
//! low-rank update, `W' = W + (alpha / r) · B · A` with `A` (`r × in`) and `B` (`out × r`), so a
//! few hundred thousand trained numbers steer a model of hundreds of millions.
//!
//! An adapter file is safetensors: `blk.{i}.{target}.lora_a` / `.lora_b` per adapted matrix
//! (targets named as the GGUF names them: `attn_q`, `attn_k`, `attn_v`, `attn_output`,
//! `ffn_gate`, `ffn_up`, `ffn_down`), stored as f16, and string metadata: the format, the base
//! model's `general.name` and architecture (an adapter trained for another model is refused at
//! load, naming both), rank and alpha, and the DCoN prompt template the adapter was trained with
//! (it ships with the adapter: the planner renders its prompt with it).

use candle_core::{DType, Device, Tensor};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The matrices an adapter may target, as GGUF tensor names call them.
pub const TARGETS: [&str; 7] = [
    "attn_q",
    "attn_k",
    "attn_v",
    "attn_output",
    "ffn_gate",
    "ffn_up",
    "ffn_down",
];

/// The `format` metadata value of the files this module writes.
pub const FORMAT: &str = "instructnav-lora-1";

#[derive(Debug, thiserror::Error)]
pub enum AdapterError {
    #[error("adapter {file}: {message}")]
    File { file: String, message: String },
    #[error("adapter: {0}")]
    Candle(#[from] candle_core::Error),
}

/// The model an adapter was trained on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BaseModel {
    /// GGUF `general.name` (or the file name when the GGUF has none).
    pub name: String,
    /// GGUF `general.architecture`.
    pub arch: String,
}

/// A trained adapter: the `(A, B)` pair of every adapted matrix.
#[derive(Debug, Clone)]
pub struct Adapter {
    pub rank: usize,
    pub alpha: f32,
    pub base: BaseModel,
    /// The DCoN prompt template the adapter was trained with, if it ships one.
    pub prompt_template: Option<String>,
    /// Free text: what it was trained on (suites, examples, steps).
    pub trained_on: String,
    /// `blk.{i}.{target}` → (`A` `(r, in)`, `B` `(out, r)`), f32.
    pub pairs: BTreeMap<String, (Tensor, Tensor)>,
}

impl Adapter {
    /// `alpha / r`.
    pub fn scale(&self) -> f64 {
        self.alpha as f64 / self.rank.max(1) as f64
    }

    /// The update `(alpha / r) · B · A` (`out × in`, f32) for `name` (`blk.{i}.{target}`).
    pub fn delta(&self, name: &str) -> candle_core::Result<Option<Tensor>> {
        match self.pairs.get(name) {
            Some((a, b)) => Ok(Some((b.matmul(a)? * self.scale())?)),
            None => Ok(None),
        }
    }

    /// Writes the adapter as f16 safetensors with its metadata (the shipped form).
    pub fn save(&self, path: &Path) -> Result<(), AdapterError> {
        self.save_as(path, DType::F16)
    }

    /// Writes the adapter with its tensors as `dtype` (f32 for checkpoints, so a resumed run
    /// continues from exactly the values it stopped at).
    pub fn save_as(&self, path: &Path, dtype: DType) -> Result<(), AdapterError> {
        let err = |m: String| AdapterError::File {
            file: path.display().to_string(),
            message: m,
        };
        let mut tensors: Vec<(String, Tensor)> = Vec::new();
        for (name, (a, b)) in &self.pairs {
            tensors.push((format!("{name}.lora_a"), a.to_dtype(dtype)?));
            tensors.push((format!("{name}.lora_b"), b.to_dtype(dtype)?));
        }
        let mut md = HashMap::new();
        md.insert("format".to_string(), FORMAT.to_string());
        md.insert("base_model".to_string(), self.base.name.clone());
        md.insert("base_arch".to_string(), self.base.arch.clone());
        md.insert("rank".to_string(), self.rank.to_string());
        md.insert("alpha".to_string(), self.alpha.to_string());
        md.insert("trained_on".to_string(), self.trained_on.clone());
        if let Some(t) = &self.prompt_template {
            md.insert("prompt_template".to_string(), t.clone());
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
        }
        // Written beside and renamed, so an interrupted save never leaves half a file.
        let tmp = path.with_extension("safetensors.partial");
        safetensors::tensor::serialize_to_file(tensors, Some(md), &tmp)
            .map_err(|e| err(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))?;
        Ok(())
    }

    /// Reads an adapter file; a file without the pairs or the metadata this module writes is an
    /// error naming it and what is missing.
    pub fn load(path: &Path) -> Result<Self, AdapterError> {
        let file = path.display().to_string();
        let err = |m: String| AdapterError::File {
            file: file.clone(),
            message: m,
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let md = meta.metadata().clone().unwrap_or_default();
        let get = |k: &str| -> Result<String, AdapterError> {
            md.get(k)
                .cloned()
                .ok_or_else(|| err(format!("metadata has no `{k}`")))
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(err(format!("format {format:?}, expected {FORMAT:?}")));
        }
        let rank: usize = get("rank")?
            .parse()
            .map_err(|e| err(format!("rank: {e}")))?;
        let alpha: f32 = get("alpha")?
            .parse()
            .map_err(|e| err(format!("alpha: {e}")))?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
        let mut pairs = BTreeMap::new();
        for (key, a) in &tensors {
            let Some(name) = key.strip_suffix(".lora_a") else {
                continue;
            };
            let b = tensors
                .get(&format!("{name}.lora_b"))
                .ok_or_else(|| err(format!("{name}.lora_a has no {name}.lora_b")))?;
            let (a, b) = (a.to_dtype(DType::F32)?, b.to_dtype(DType::F32)?);
            let (ra, _) = a.dims2()?;
            let (_, rb) = b.dims2()?;
            if ra != rank || rb != rank {
                return Err(err(format!(
                    "{name}: A has rank {ra}, B has rank {rb}, the metadata says {rank}"
                )));
            }
            pairs.insert(name.to_string(), (a, b));
        }
        if pairs.is_empty() {
            return Err(err("no `*.lora_a` / `*.lora_b` tensors".into()));
        }
        Ok(Adapter {
            rank,
            alpha,
            base: BaseModel {
                name: get("base_model")?,
                arch: get("base_arch")?,
            },
            prompt_template: md.get("prompt_template").cloned(),
            trained_on: md.get("trained_on").cloned().unwrap_or_default(),
            pairs,
        })
    }

    /// Checks that this adapter was trained on `base` and that every pair fits the matrix
    /// `shape_of(name)` (`(out, in)`) of that model; the error names the adapter file, both models
    /// and the first matrix that does not fit.
    pub fn check_fits(
        &self,
        file: &Path,
        base: &BaseModel,
        model_file: &Path,
        shape_of: impl Fn(&str) -> Option<(usize, usize)>,
    ) -> Result<(), AdapterError> {
        let err = |m: String| AdapterError::File {
            file: file.display().to_string(),
            message: m,
        };
        if self.base != *base {
            return Err(err(format!(
                "trained for {} ({}), but the model is {} ({}, {})",
                self.base.name,
                self.base.arch,
                base.name,
                base.arch,
                model_file.display()
            )));
        }
        for (name, (a, b)) in &self.pairs {
            let Some((out, inp)) = shape_of(name) else {
                return Err(err(format!(
                    "adapts {name}, which {} ({}) does not have",
                    base.name,
                    model_file.display()
                )));
            };
            let (_, a_in) = a.dims2()?;
            let (b_out, _) = b.dims2()?;
            if a_in != inp || b_out != out {
                return Err(err(format!(
                    "{name}: the adapter's update is {b_out} x {a_in}, the matrix of {} ({}) is {out} x {inp}",
                    base.name,
                    model_file.display()
                )));
            }
        }
        Ok(())
    }
}

/// The base model of an open GGUF (`general.name`, else the file stem; `general.architecture`).
pub fn base_of(ct: &candle_core::quantized::gguf_file::Content, path: &Path) -> BaseModel {
    let name = ct
        .metadata
        .get("general.name")
        .and_then(|v| v.to_string().ok().cloned())
        .unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        });
    BaseModel {
        name,
        arch: super::common::gguf_arch(ct),
    }
}
