//! The weight matrices of a decoder's forward pass: Q8_0 packed for this CPU's int8 instructions
//! ([`super::q8`]) where that applies, candle's `QMatMul` otherwise; and the token embedding,
//! which reads its rows from a packed tied output matrix instead of keeping a dense copy.

use super::common::ModelError;
use super::q8::{Level, Q8Matrix, QK};
use candle_core::quantized::{gguf_file, GgmlDType, QMatMul, QTensor};
use candle_core::{DType, Device, Module, Tensor};
use std::path::Path;

/// `y = x · Wᵀ` for one weight `W (n, k)`.
pub enum Linear {
    Packed(Q8Matrix),
    Candle(QMatMul),
    /// A LoRA adapter applied at run time: `y = x·Wᵀ + s·(x·Aᵀ)·Bᵀ`, with `a_t = Aᵀ (k, r)` and
    /// `b_t = s·Bᵀ (r, n)`, f32.
    LowRank {
        base: Box<Linear>,
        a_t: Tensor,
        b_t: Tensor,
    },
}

impl Linear {
    /// Packs `q` for `level` when one is given and `q` is a Q8_0 matrix on the CPU with rows of
    /// whole blocks; else candle's kernels. At [`Level::Portable`] every other quantized matrix
    /// (K-quants, Q4_0, Q5_0, …) is re-quantized to Q8_0 and packed too, so that no candle
    /// quantized kernel runs (see [`super::q8`]: on an Arm CPU without dotprod they fault).
    pub fn new(q: QTensor, level: Option<Level>) -> candle_core::Result<Self> {
        let float = matches!(q.dtype(), GgmlDType::F32 | GgmlDType::F16 | GgmlDType::BF16);
        if level == Some(Level::Portable) && !float && q.dtype() != GgmlDType::Q8_0 {
            return Self::q8_0_from(&q.dequantize(&Device::Cpu)?, level);
        }
        if let Some((level, n, k)) = Self::packs(&q, level) {
            let p =
                Q8Matrix::from_q8_0(&q.data()?, n, k, level).map_err(candle_core::Error::Msg)?;
            return Ok(Linear::Packed(p));
        }
        Ok(Linear::Candle(QMatMul::from_qtensor(q)?))
    }

    /// `w (n, k)` quantized to Q8_0 (a re-quantization): packed straight from the values when
    /// packing applies, else a candle Q8_0 `QMatMul`. Either way the Q8_0 bytes candle's
    /// quantizer makes.
    pub fn q8_0_from(w: &Tensor, level: Option<Level>) -> candle_core::Result<Self> {
        let (n, k) = w.dims2()?;
        if let (Some(level), true) = (level, k.is_multiple_of(QK)) {
            let v = w.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            let p = Q8Matrix::from_f32(&v, n, k, level).map_err(candle_core::Error::Msg)?;
            return Ok(Linear::Packed(p));
        }
        Ok(Linear::Candle(QMatMul::from_qtensor(QTensor::quantize(
            w,
            GgmlDType::Q8_0,
        )?)?))
    }

    /// The GGUF matrix `name`: a Q8_0 one that packs is read from `f` in chunks of rows straight
    /// into the packed layout ([`Q8Matrix::from_q8_0_reader`]); any other is read whole and goes
    /// to [`Linear::new`]. Errors name `path` and the tensor.
    pub fn from_gguf(
        ct: &gguf_file::Content,
        f: &mut std::fs::File,
        path: &Path,
        name: &str,
        level: Option<Level>,
    ) -> Result<Self, ModelError> {
        let streamed = level.filter(|_| Self::streams(ct, name, level));
        let (Some(level), Some(info)) = (streamed, ct.tensor_infos.get(name)) else {
            return Ok(Linear::new(read_qtensor(ct, f, path, name)?, level)?);
        };
        let (n, k) = info.shape.dims2()?;
        let err = |m: String| ModelError::File {
            file: path.display().to_string(),
            message: format!("tensor {name}: {m}"),
        };
        use std::io::{Seek, SeekFrom};
        f.seek(SeekFrom::Start(ct.tensor_data_offset + info.offset))
            .map_err(|e| err(e.to_string()))?;
        Ok(Linear::Packed(
            Q8Matrix::from_q8_0_reader(f, n, k, level).map_err(err)?,
        ))
    }

    /// Whether [`Linear::from_gguf`] streams the GGUF tensor `name` into the packed layout.
    fn streams(ct: &gguf_file::Content, name: &str, level: Option<Level>) -> bool {
        ct.tensor_infos.get(name).is_some_and(|i| {
            level.is_some()
                && i.ggml_dtype == GgmlDType::Q8_0
                && i.shape.dims2().is_ok_and(|(_, k)| k.is_multiple_of(QK))
        })
    }

    /// Whether [`Linear::new`] would pack `q`, and how.
    fn packs(q: &QTensor, level: Option<Level>) -> Option<(Level, usize, usize)> {
        let (n, k) = q.shape().dims2().ok()?;
        let fits = q.dtype() == GgmlDType::Q8_0 && k.is_multiple_of(QK) && q.device().is_cpu();
        fits.then_some(())?;
        Some((level?, n, k))
    }

    pub fn packed(&self) -> Option<&Q8Matrix> {
        match self {
            Linear::Packed(p) => Some(p),
            Linear::Candle(_) => None,
            Linear::LowRank { base, .. } => base.packed(),
        }
    }

    /// `self` with the low-rank update `scale·B·A` (`A (r, k)`, `B (n, r)`) added to its output.
    pub fn with_low_rank(self, a: &Tensor, b: &Tensor, scale: f64) -> candle_core::Result<Self> {
        Ok(Linear::LowRank {
            base: Box::new(self),
            a_t: a.to_dtype(DType::F32)?.t()?.contiguous()?,
            b_t: (b.to_dtype(DType::F32)? * scale)?.t()?.contiguous()?,
        })
    }
}

impl From<QMatMul> for Linear {
    fn from(m: QMatMul) -> Self {
        Linear::Candle(m)
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Linear::Packed(p) => x.contiguous()?.apply_op1_no_bwd(p),
            Linear::Candle(m) => m.forward(x),
            Linear::LowRank { base, a_t, b_t } => {
                let y = base.forward(x)?;
                let low = x
                    .to_dtype(DType::F32)?
                    .broadcast_matmul(a_t)?
                    .broadcast_matmul(b_t)?;
                let dt = y.dtype();
                y + low.to_dtype(dt)?
            }
        }
    }
}

/// The GGUF tensor `name` read whole from `f`; errors name `path` and the tensor.
pub fn read_qtensor(
    ct: &gguf_file::Content,
    f: &mut std::fs::File,
    path: &Path,
    name: &str,
) -> Result<QTensor, ModelError> {
    ct.tensor(f, name, &Device::Cpu)
        .map_err(|e| ModelError::File {
            file: path.display().to_string(),
            message: format!("tensor {name}: {e}"),
        })
}

/// Token embeddings with the output projection they may be tied to.
pub struct EmbedOutput {
    /// Dense rows, `(vocab, hidden)`; `None` when they are read from the packed `output`.
    dense: Option<Tensor>,
    pub output: Linear,
    vocab: usize,
}

impl EmbedOutput {
    /// From a GGUF's `token_embd` and, when the file has one, `output` (else the embedding is
    /// the output projection too). Dense rows are kept as `dense_dtype` only where the tied
    /// output is not packed.
    fn new(
        embed: QTensor,
        output: Option<QTensor>,
        level: Option<Level>,
        dense_dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Self> {
        let vocab = embed.shape().dims2()?.0;
        let dense_of = |q: &QTensor| match dense_dtype {
            DType::F16 => q.dequantize_f16(dev),
            dt => q.dequantize(dev)?.to_dtype(dt),
        };
        let (dense, output) = match output {
            Some(o) => (Some(dense_of(&embed)?), Linear::new(o, level)?),
            None => {
                let packed = Linear::packs(&embed, level).is_some();
                let dense = (!packed).then(|| dense_of(&embed)).transpose()?;
                (dense, Linear::new(embed, level)?)
            }
        };
        Ok(Self {
            dense,
            output,
            vocab,
        })
    }

    /// `token_embd` and, when the file has it, `output` of an open GGUF `f` (at `path`, named in
    /// errors). A matrix that packs is streamed from the file ([`Linear::from_gguf`]).
    pub fn from_gguf(
        ct: &gguf_file::Content,
        f: &mut std::fs::File,
        path: &Path,
        level: Option<Level>,
        dense_dtype: DType,
        dev: &Device,
    ) -> Result<Self, ModelError> {
        let has_output = ct.tensor_infos.contains_key("output.weight");
        let embed_packs = !has_output && Linear::streams(ct, "token_embd.weight", level);
        if embed_packs {
            // Tied and packed: the rows are read from the packed matrix, no dense copy.
            let output = Linear::from_gguf(ct, f, path, "token_embd.weight", level)?;
            let vocab = output.packed().map_or(0, |p| p.rows());
            return Ok(Self {
                dense: None,
                output,
                vocab,
            });
        }
        let embed = read_qtensor(ct, f, path, "token_embd.weight")?;
        let output = match has_output {
            true if Linear::streams(ct, "output.weight", level) => {
                let vocab = embed.shape().dims2()?.0;
                let dense = match dense_dtype {
                    DType::F16 => embed.dequantize_f16(dev)?,
                    dt => embed.dequantize(dev)?.to_dtype(dt)?,
                };
                return Ok(Self {
                    dense: Some(dense),
                    output: Linear::from_gguf(ct, f, path, "output.weight", level)?,
                    vocab,
                });
            }
            true => Some(read_qtensor(ct, f, path, "output.weight")?),
            false => None,
        };
        Ok(Self::new(embed, output, level, dense_dtype, dev)?)
    }

    /// Dense embedding `embed (vocab, hidden)` and a separate output projection (checkpoints
    /// that are not GGUF).
    pub fn from_dense(embed: Tensor, output: Linear) -> candle_core::Result<Self> {
        let vocab = embed.dims2()?.0;
        Ok(Self {
            dense: Some(embed),
            output,
            vocab,
        })
    }

    pub fn vocab(&self) -> usize {
        self.vocab
    }

    /// The logits `(vocab,)` f32 of one final hidden state `h (1, hidden)`.
    pub fn logits(&self, h: &Tensor) -> candle_core::Result<Tensor> {
        self.output.forward(h)?.squeeze(0)?.to_dtype(DType::F32)
    }

    /// Every logit of each row of `h` `(n, hidden)`: `(n, vocab)`.
    pub fn logits_rows(&self, h: &Tensor) -> candle_core::Result<Tensor> {
        self.output.forward(h)?.to_dtype(DType::F32)
    }

    /// The logits of `ids` only, each exactly as [`EmbedOutput::logits`] gives it: the packed
    /// output reads just the tiles that hold them; other kernels compute every row and gather.
    pub fn logits_of(&self, h: &Tensor, ids: &[u32]) -> candle_core::Result<Vec<f32>> {
        if let Linear::Packed(p) = &self.output {
            let x = h.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
            return p.matmul_rows(&x, ids).map_err(candle_core::Error::Msg);
        }
        let ids = Tensor::new(ids, h.device())?;
        self.logits(h)?.index_select(&ids, 0)?.to_vec1()
    }

    /// Rows of `tokens`, `(l, hidden)` f32. An id past the vocabulary is an error.
    pub fn embed(&self, tokens: &[u32], dev: &Device) -> candle_core::Result<Tensor> {
        if let Some(&bad) = tokens.iter().find(|&&t| t as usize >= self.vocab) {
            candle_core::bail!("token id {bad} is past the vocabulary of {}", self.vocab);
        }
        match (&self.dense, self.output.packed()) {
            (Some(d), _) => d
                .index_select(&Tensor::new(tokens, dev)?, 0)?
                .to_dtype(DType::F32),
            (None, Some(p)) => {
                let h = p.cols();
                let mut v = vec![0f32; tokens.len() * h];
                for (row, &t) in v.chunks_exact_mut(h).zip(tokens) {
                    p.row(t as usize, row);
                }
                Tensor::from_vec(v, (tokens.len(), h), dev)
            }
            // Not built: dense rows are kept unless the output is packed.
            (None, None) => candle_core::bail!("the embedding has no rows"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At the portable level a K-quant matrix is re-quantized to Q8_0 and packed (no candle
    /// quantized kernel runs), and its product stays within the re-quantization's error of
    /// candle's product with the stored matrix.
    #[test]
    fn portable_packs_k_quants_within_their_requantization_error() {
        let (n, k) = (48, 512);
        let v: Vec<f32> = (0..n * k)
            .map(|i| ((i * 7919 % 1013) as f32 / 506.5 - 1.0) * (1.0 + (i % 7) as f32 / 7.0))
            .collect();
        let w = Tensor::from_vec(v, (n, k), &Device::Cpu).unwrap();
        let x: Vec<f32> = (0..2 * k)
            .map(|i| ((i * 31 % 97) as f32 / 48.5) - 1.0)
            .collect();
        let x = Tensor::from_vec(x, (2, k), &Device::Cpu).unwrap();
        for dtype in [GgmlDType::Q4K, GgmlDType::Q6K, GgmlDType::Q4_0] {
            let q = QTensor::quantize(&w, dtype).unwrap();
            let want = QMatMul::from_qtensor(QTensor::quantize(&w, dtype).unwrap())
                .unwrap()
                .forward(&x)
                .unwrap();
            let lin = Linear::new(q, Some(Level::Portable)).unwrap();
            assert!(matches!(lin, Linear::Packed(_)), "{dtype:?} not packed");
            let got = lin.forward(&x).unwrap();
            let max_abs = |t: &Tensor| {
                t.abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            let (scale, d) = (max_abs(&want), max_abs(&(got - &want).unwrap()));
            assert!(d < 0.02 * scale, "{dtype:?}: {d} of {scale}");
        }
    }
}
