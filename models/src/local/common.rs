//! What the local decoders share: the error type, the KV cache that can be cut back to a prefix,
//! RoPE tables bounded by the configured context, the causal mask and GGUF metadata access.

use super::attention::{attend_rows, Heads, Span};
pub use super::q8::Kernels;
use candle_core::quantized::gguf_file;
use candle_core::{CpuStorage, DType, Device, Storage, Tensor};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{file}: {message}")]
    File { file: String, message: String },
    #[error("model: {0}")]
    Candle(#[from] candle_core::Error),
}

/// How a local model is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoadOptions {
    /// Positions the model may use (RoPE tables and masks are sized to this).
    pub context: usize,
    /// Gemma 3: re-quantize Q5_0 tensors to Q8_0 at load, and with our kernels every other
    /// quantized matrix that is not Q8_0 (K-quants) too.
    pub requantize: bool,
    /// Which kernels run Q8_0 weights ([`super::q8`]): ours at the best level this CPU has by
    /// default; candle's for every weight with [`Kernels::Candle`].
    pub kernels: Kernels,
    /// An adapter's low-rank product is added at run time (`W·x + s·B·(A·x)`) instead of merged
    /// into `W` at load.
    pub lora_runtime: bool,
}

impl LoadOptions {
    /// `context` positions, re-quantized and packed.
    pub fn new(context: usize) -> Self {
        Self {
            context,
            requantize: true,
            kernels: Kernels::Auto,
            lora_runtime: false,
        }
    }

    /// The level Q8_0 weights are packed for ([`Kernels::level`]); an error names `file`.
    pub(crate) fn level(&self, file: &Path) -> Result<Option<super::q8::Level>, ModelError> {
        self.kernels.level().map_err(|m| ModelError::File {
            file: file.display().to_string(),
            message: format!("kernels: {m}"),
        })
    }
}

/// Keys and values per layer, in buffers `(1, n_kv_head, capacity, head_dim)` that a forward
/// pass writes in place: a decoding step appends one position instead of copying the cache. The
/// capacity doubles as needed, up to the model's context.
///
/// Not `Clone`: two caches sharing buffers would overwrite each other.
#[derive(Default)]
pub struct KvCache {
    pub(crate) layers: Vec<Option<LayerKv>>,
    len: usize,
}

/// One layer's key and value buffers; positions `0..len` of the owning cache are valid.
pub(crate) struct LayerKv {
    k: Tensor,
    v: Tensor,
}

impl LayerKv {
    /// New buffers of `cap` positions shaped like `like` (`(1, n_kv, _, head_dim)`), holding a
    /// copy of positions `0..keep` of `from`.
    fn with_capacity(
        like: &Tensor,
        cap: usize,
        from: Option<&LayerKv>,
        keep: usize,
    ) -> candle_core::Result<Self> {
        let (_, n_kv, _, head_dim) = like.dims4()?;
        let zeros = || Tensor::zeros((1, n_kv, cap, head_dim), like.dtype(), like.device());
        let new = LayerKv {
            k: zeros()?,
            v: zeros()?,
        };
        if let Some(old) = from.filter(|_| keep > 0) {
            new.k
                .slice_set(&old.k.narrow(2, 0, keep)?.contiguous()?, 2, 0)?;
            new.v
                .slice_set(&old.v.narrow(2, 0, keep)?.contiguous()?, 2, 0)?;
        }
        Ok(new)
    }
}

impl KvCache {
    pub fn new(layers: usize) -> Self {
        Self {
            layers: (0..layers).map(|_| None).collect(),
            len: 0,
        }
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Keeps the first `n` positions (a shared prompt prefix); the next forward pass overwrites
    /// the rest.
    pub fn truncate(&mut self, n: usize) {
        self.len = self.len.min(n);
    }

    /// Before a forward pass of `l` tokens: at least one token, within `context`, and a cache
    /// shaped for `layers` layers (a foreign one is replaced by an empty one).
    pub(crate) fn check(
        &mut self,
        l: usize,
        context: usize,
        layers: usize,
    ) -> Result<(), ModelError> {
        let msg = |m: String| ModelError::Candle(candle_core::Error::Msg(m));
        if l == 0 {
            return Err(msg("forward with no tokens".into()));
        }
        if self.len + l > context {
            return Err(msg(format!(
                "{} positions exceed the configured context of {context}",
                self.len + l
            )));
        }
        if self.layers.len() != layers {
            *self = KvCache::new(layers);
        }
        Ok(())
    }

    pub(crate) fn advance(&mut self, l: usize) {
        self.len += l;
    }
}

/// Smallest capacity of a layer's buffers, in positions.
const MIN_KV_CAPACITY: usize = 256;

/// Writes `k`, `v` (`(1, n_kv, l, head_dim)`) at positions `past..past+l` of a layer's buffers
/// (growing them, at most to `context`) and returns them (positions `0..past+l` valid).
fn append_kv<'a>(
    slot: &'a mut Option<LayerKv>,
    k: &Tensor,
    v: &Tensor,
    past: usize,
    context: usize,
) -> candle_core::Result<&'a LayerKv> {
    let need = past + k.dims()[2];
    let cap = slot.as_ref().map_or(0, |s| s.k.dims()[2]);
    if cap < need {
        let cap = need
            .next_power_of_two()
            .max(MIN_KV_CAPACITY)
            .min(context.max(need));
        *slot = Some(LayerKv::with_capacity(k, cap, slot.as_ref(), past)?);
    }
    let s = slot.as_ref().expect("allocated above");
    s.k.slice_set(&k.contiguous()?, 2, past)?;
    s.v.slice_set(&v.contiguous()?, 2, past)?;
    Ok(s)
}

/// RoPE `(cos, sin)` tables, `(context, head_dim / 2)`: angle `pos · base^(-2i/d) / factor_i`
/// (`factors`: Llama 3.1's per-frequency divisors, 1 without).
pub fn rope_tables(
    head_dim: usize,
    base: f32,
    factors: Option<&[f32]>,
    context: usize,
    dev: &Device,
) -> candle_core::Result<(Tensor, Tensor)> {
    let inv: Vec<f32> = (0..head_dim)
        .step_by(2)
        .enumerate()
        .map(|(k, i)| {
            let div = factors.and_then(|f| f.get(k)).copied().unwrap_or(1.0);
            1.0 / base.powf(i as f32 / head_dim as f32) / div
        })
        .collect();
    let inv = Tensor::new(inv.as_slice(), dev)?.reshape((1, head_dim / 2))?;
    let pos = Tensor::arange(0u32, context as u32, dev)?
        .to_dtype(DType::F32)?
        .reshape((context, 1))?;
    let angles = pos.matmul(&inv)?;
    Ok((angles.cos()?, angles.sin()?))
}

/// Additive mask `(1, 1, L, T)` for `L` new positions after `past` cached ones: `-inf` on keys in
/// the future and, with a `window` `w`, on keys `w` or more positions back, so each position sees
/// itself and the `w - 1` before it (llama.cpp's and Hugging Face's sliding window).
pub fn causal_mask(
    l: usize,
    past: usize,
    window: Option<usize>,
    dev: &Device,
) -> candle_core::Result<Tensor> {
    let t = past + l;
    let mut m = vec![0f32; l * t];
    for i in 0..l {
        let qi = past + i;
        for j in 0..t {
            let hidden = j > qi || window.is_some_and(|w| qi - j >= w);
            if hidden {
                m[i * t + j] = f32::NEG_INFINITY;
            }
        }
    }
    Tensor::from_vec(m, (1, 1, l, t), dev)
}

/// A forward pass of `l` tokens can return the hidden states of its last `n`, `1 ≤ n ≤ l`.
pub(crate) fn last_n_check(n: usize, l: usize) -> Result<(), ModelError> {
    if n == 0 || n > l {
        return Err(ModelError::Candle(candle_core::Error::Msg(format!(
            "the last {n} hidden states of a {l}-token pass were asked for"
        ))));
    }
    Ok(())
}

/// A `u32` metadata value as `usize`, with an error naming the key and the file.
pub fn gguf_usize(ct: &gguf_file::Content, key: &str, path: &Path) -> Result<usize, ModelError> {
    let err = |m: String| ModelError::File {
        file: path.display().to_string(),
        message: m,
    };
    let v = ct
        .metadata
        .get(key)
        .ok_or_else(|| err(format!("no `{key}` in the metadata")))?;
    Ok(v.to_u32().map_err(|e| err(format!("`{key}`: {e}")))? as usize)
}

/// Opens the GGUF at `path` and reads its header, after [`crate::gguf::check_header`] has found
/// every count and size in it consistent with the file (so no corrupt count can make candle's
/// reader abort on an allocation). Errors name the file; `hint` is added to an open error.
pub fn open_gguf(
    path: &Path,
    hint: &str,
) -> Result<(std::fs::File, gguf_file::Content), ModelError> {
    let file_err = |m: String| ModelError::File {
        file: path.display().to_string(),
        message: m,
    };
    let mut f = std::fs::File::open(path).map_err(|e| file_err(format!("{e}{hint}")))?;
    crate::gguf::check_file(&mut f, path).map_err(file_err)?;
    let ct = gguf_file::Content::read(&mut f).map_err(|e| file_err(e.to_string()))?;
    Ok((f, ct))
}

/// `Ok` unless the GGUF `ct` (at `path`) would run a quantized tensor on candle's kernels
/// (`level` `None`: `kernels = "candle"`, or `auto` where no level of ours applies) on a CPU
/// where those fault; then an error naming `path`. candle 0.11.1's aarch64 kernels use the
/// dot-product extension (`sdot`, ARMv8.2) without checking for it, so on a CPU without it (the
/// Raspberry Pi 4's Cortex-A72) the first product would end the process with SIGILL. `auto`
/// runs [`super::q8::Level::Portable`] there, which re-quantizes every weight for our kernels.
pub(crate) fn quantized_kernels_run(
    ct: &gguf_file::Content,
    path: &Path,
    level: Option<super::q8::Level>,
) -> Result<(), ModelError> {
    use candle_core::quantized::GgmlDType::{BF16, F16, F32};
    let quantized = level.is_none()
        && ct
            .tensor_infos
            .values()
            .any(|i| !matches!(i.ggml_dtype, F32 | F16 | BF16));
    if quantized && !super::q8::candle_quantized_kernels_run() {
        return Err(ModelError::File {
            file: path.display().to_string(),
            message: "kernels = \"candle\": this CPU lacks the Arm dot-product extension \
                      (dotprod, ARMv8.2; the Raspberry Pi 4's Cortex-A72 has none), which \
                      candle's kernels for quantized weights use unchecked; use kernels = \
                      \"auto\" or \"portable\" (every weight re-quantized to Q8_0 for ours)"
                .into(),
        });
    }
    Ok(())
}

/// Hands the allocator's free pages back to the system (glibc keeps what a large build freed,
/// so the resident size would stay at its peak); a no-op elsewhere.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns unused heap pages; it touches no live allocation.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// `general.architecture` of a GGUF.
pub fn gguf_arch(ct: &gguf_file::Content) -> String {
    ct.metadata
        .get("general.architecture")
        .and_then(|v| v.to_string().ok().cloned())
        .unwrap_or_default()
}

/// Grouped-query attention of one layer for `l` new positions after `past` cached ones: writes
/// `k`, `v` (`(1, n_kv, l, head_dim)`) into the layer's cache `kv`, then
/// `softmax(q kᵀ / sqrt(head_dim)) v` over the keys each position sees (causal, and within
/// `window` positions on a sliding-window layer), every key/value head shared by
/// `n_head / n_kv` query heads ([`super::attention`]). Returns `(1, l, n_head·head_dim)`.
///
/// The keys and values are read in place, never repeated into a copy, and each position's
/// output is computed alone: it does not depend on how positions are grouped into passes, so a
/// prefix resumed from the cache attends exactly as in a fresh run.
pub(crate) fn attend(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    kv: &mut Option<LayerKv>,
    past: usize,
    context: usize,
    window: Option<usize>,
) -> candle_core::Result<Tensor> {
    let (_, n_head, l, head_dim) = q.dims4()?;
    let n_kv = k.dims()[1];
    let layer = append_kv(kv, k, v, past, context)?;
    let heads = Heads {
        n_head,
        n_kv,
        head_dim,
    };
    let span = Span {
        l,
        past,
        cap: layer.k.dims()[2],
        window,
    };
    let q = q.contiguous()?;
    let mut out = vec![0f32; l * n_head * head_dim];
    with_f32(&q, |q| {
        with_f32(&layer.k, |k| {
            with_f32(&layer.v, |v| attend_rows(heads, span, q, k, v, &mut out))
        })
    })???; // one `?` per tensor viewed
    Tensor::from_vec(out, (1, l, n_head * head_dim), q.device())
}

/// `f` on the values of a contiguous f32 CPU tensor, read in place.
pub(crate) fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let (storage, layout) = t.storage_and_layout();
    match (&*storage, layout.contiguous_offsets()) {
        (Storage::Cpu(CpuStorage::F32(data)), Some((a, b))) => Ok(f(&data[a..b])),
        _ => Err(candle_core::Error::Msg(format!(
            "expected a contiguous f32 CPU tensor, not {:?} {:?}",
            t.dtype(),
            t.device().location()
        ))),
    }
}

/// A decoder's forward pass to the final hidden state, and the output projection that turns it
/// into logits (a constrained decoder asks for only the rows it may choose among).
pub trait Decoder {
    /// Runs `tokens` after what `cache` holds; the final (normalized) hidden states `(n, hidden)`
    /// of the last `n` of them (`1 ≤ n ≤ tokens.len()`), in order.
    fn forward_last(
        &self,
        tokens: &[u32],
        cache: &mut KvCache,
        n: usize,
    ) -> Result<Tensor, ModelError>;
    /// The final hidden state `(1, hidden)` of the last of `tokens`.
    fn forward_hidden(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        self.forward_last(tokens, cache, 1)
    }
    /// The output projection (tied to the embedding or not).
    fn head(&self) -> &super::linear::EmbedOutput;
    /// The logits `(vocab,)` of the last of `tokens`.
    fn forward(&self, tokens: &[u32], cache: &mut KvCache) -> Result<Tensor, ModelError> {
        let h = self.forward_hidden(tokens, cache)?;
        Ok(self.head().logits(&h)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(shape: (usize, usize, usize, usize), seed: usize) -> Tensor {
        let n = shape.0 * shape.1 * shape.2 * shape.3;
        let v: Vec<f32> = (0..n)
            .map(|i| (((i + seed) * 2654435761) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    /// The reference: keys and values concatenated and repeated per query head.
    fn naive(q: &Tensor, k: &Tensor, v: &Tensor, mask: Option<&Tensor>) -> Tensor {
        let (_, n_head, l, d) = q.dims4().unwrap();
        let rep = n_head / k.dims()[1];
        let k = candle_transformers::utils::repeat_kv(k.clone(), rep).unwrap();
        let v = candle_transformers::utils::repeat_kv(v.clone(), rep).unwrap();
        let mut att = (q.matmul(&k.t().unwrap()).unwrap() / (d as f64).sqrt()).unwrap();
        if let Some(m) = mask {
            att = att.broadcast_add(m).unwrap();
        }
        candle_nn::ops::softmax_last_dim(&att)
            .unwrap()
            .matmul(&v)
            .unwrap()
            .transpose(1, 2)
            .unwrap()
            .reshape((1, l, n_head * d))
            .unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    /// With a window of 3, position 5 (one new position after five cached ones) sees keys 3, 4
    /// and 5; without, keys 0 to 5; never a later one.
    #[test]
    fn the_window_keeps_itself_and_the_positions_just_before() {
        let visible = |m: Tensor| -> Vec<Vec<usize>> {
            let (_, _, l, t) = m.dims4().unwrap();
            let v = m.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            (0..l)
                .map(|i| (0..t).filter(|&j| v[i * t + j] == 0.0).collect())
                .collect()
        };
        let m = causal_mask(1, 5, Some(3), &Device::Cpu).unwrap();
        assert_eq!(visible(m), [vec![3, 4, 5]]);
        let m = causal_mask(1, 5, None, &Device::Cpu).unwrap();
        assert_eq!(visible(m), [vec![0, 1, 2, 3, 4, 5]]);
        let m = causal_mask(2, 1, Some(2), &Device::Cpu).unwrap();
        assert_eq!(visible(m), [vec![0, 1], vec![1, 2]]);
    }

    #[test]
    fn attention_over_the_in_place_cache_matches_concatenation() {
        for (n_head, n_kv, d) in [(4, 1, 8), (4, 2, 8), (2, 2, 8), (4, 1, 256)] {
            let mut slot = None;
            let (mut ks, mut vs): (Vec<Tensor>, Vec<Tensor>) = (vec![], vec![]);
            let mut past = 0;
            // A prompt, single steps past the first capacity, then a cut and a rewrite.
            for (step, (l, cut)) in [
                (9usize, 0usize),
                (1, 2),
                (5, 0),
                (1, 0),
                (1, 0),
                (300, 0),
                (1, 4),
                (1, 0),
            ]
            .into_iter()
            .enumerate()
            {
                if cut > 0 {
                    past -= cut;
                    for _ in 0..cut {
                        let last = ks.pop().unwrap();
                        let n = last.dims()[2];
                        if n > 1 {
                            ks.push(last.narrow(2, 0, n - 1).unwrap());
                        }
                        let last = vs.pop().unwrap();
                        if n > 1 {
                            vs.push(last.narrow(2, 0, n - 1).unwrap());
                        }
                    }
                }
                let q = det((1, n_head, l, d), step * 7 + 1);
                let k = det((1, n_kv, l, d), step * 7 + 2);
                let v = det((1, n_kv, l, d), step * 7 + 3);
                ks.push(k.clone());
                vs.push(v.clone());
                let mask = (l > 1).then(|| causal_mask(l, past, None, &Device::Cpu).unwrap());
                let got = attend(&q, &k, &v, &mut slot, past, 4096, None).unwrap();
                let kc = Tensor::cat(&ks, 2).unwrap();
                let vc = Tensor::cat(&vs, 2).unwrap();
                let want = naive(&q, &kc, &vc, mask.as_ref());
                assert!(
                    max_diff(&got, &want) < 1e-5,
                    "{n_head}/{n_kv} step {step}: {}",
                    max_diff(&got, &want)
                );
                past += l;
            }
        }
    }

    /// The rows of a prompt's prefix come out bit for bit as when the prefix runs alone: the
    /// prefix cache relies on it (Gemma 3 amplifies a 1e-5 difference into logits 0.8 apart).
    #[test]
    fn a_prefix_attends_bit_for_bit_as_alone() {
        for (n_head, n_kv, d) in [(4, 1, 256), (4, 2, 64)] {
            let (q, k, v) = (
                det((1, n_head, 9, d), 1),
                det((1, n_kv, 9, d), 2),
                det((1, n_kv, 9, d), 3),
            );
            let first = |t: &Tensor| t.narrow(2, 0, 7).unwrap().contiguous().unwrap();
            let long = attend(&q, &k, &v, &mut None, 0, 512, None)
                .unwrap()
                .narrow(1, 0, 7)
                .unwrap();
            let short =
                attend(&first(&q), &first(&k), &first(&v), &mut None, 0, 512, None).unwrap();
            assert_eq!(max_diff(&long, &short), 0.0, "{n_head}/{n_kv}");
        }
    }
}
