//! Q8_0 matrix products on the CPU's int8 dot-product instructions, chosen at run time.
//!
//! Why: candle multiplies a Q8_0 weight whose rows are not a multiple of 256 values long one
//! row-by-row dot product at a time (Gemma 3 270M: every 640-wide projection after the Q5_0 →
//! Q8_0 re-quantization, and the 262 144 × 640 output matrix), ~17 GMAC/s here against 100–130
//! for its repacked K-quant kernels. This packs such a weight once at load.
//!
//! Math (ggml's Q8_0): a row of `k` values is `k/32` blocks `(d, q[32])`, value `d·q`, so
//! `y[i,r] = Σ_b dw[r,b] · da[i,b] · Σ_j qw[r,b,j] · qa[i,b,j]` for activation row `i` (quantized
//! to Q8_0 per call, as candle and ggml do) and weight row `r`. `vpdpbusd` multiplies unsigned by
//! signed bytes, so weights are stored as `qw + 128`: `Σ_j (qw+128)·qa = Σ_j qw·qa + 128·Σ_j qa`,
//! and the second term is removed with the activation block's sum, `ca = 128·da·Σ_j qa`:
//! `y[i,r] = Σ_b dw[r,b] · (da[i,b] · Σ_j (qw+128)·qa − ca[i,b])`.
//!
//! Layout: tiles of [`TILE`] = 16 weight rows. Per tile and block: 16 f16 scales, and 8 lines of
//! 64 bytes, line `g` holding bytes `4g..4g+4` of the block for each of the 16 rows. One
//! `vpdpbusd` with 4 activation bytes broadcast thus advances 16 rows by 4 values, every lane a
//! whole row, and a tile's block ends with one `fmsub` and one `fma` per activation row.
//!
//! Levels: AVX-512 VNNI (16 lanes), AVX-VNNI (two 8-lane halves) and AVX2 + FMA (`vpmaddubsw`
//! on sign-adjusted operands, exact without the correction; its weights are stored as `qw`
//! itself, see [`Level::offset`]), and [`Level::Portable`]: the same layout multiplied by plain
//! integer code (the tests' reference), on every CPU. `auto` picks Portable only on aarch64 CPUs
//! without the dot-product extension (the Raspberry Pi 4's Cortex-A72), where candle 0.11.1's
//! quantized kernels die of SIGILL (they use `sdot` unchecked); at that level every quantized
//! weight is re-quantized to Q8_0 at load ([`super::linear::Linear::new`]) so that none of
//! candle's quantized kernels runs. Elsewhere off x86-64 [`Level::detect`] answers `None` and
//! callers keep candle's kernels. The same binary picks its level on each machine.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape};
use half::f16;
use std::sync::OnceLock;

#[cfg(target_arch = "x86_64")]
mod x86;

/// Weight rows per tile.
pub const TILE: usize = 16;
/// Values per Q8_0 block.
pub const QK: usize = 32;
/// Bytes of a GGUF Q8_0 block: f16 scale, 32 signed bytes.
const BLOCK_BYTES: usize = 34;
/// Lines (4 bytes of each of 16 rows) per block.
const GROUPS: usize = QK / 4;

/// 64 bytes, aligned so that a 512-bit load never splits a cache line.
#[repr(C, align(64))]
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) struct Line(pub(crate) [u8; 64]);

/// The instruction set a [`Q8Matrix`] product runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Avx512Vnni,
    AvxVnni,
    Avx2,
    /// Plain integer code, any CPU; see the module docs.
    Portable,
}

impl Level {
    /// The level `auto` runs: the best SIMD level of an x86-64 CPU with AVX2 / FMA / F16C,
    /// [`Level::Portable`] on an aarch64 CPU without dotprod, else `None` (candle's kernels).
    /// Detected once.
    pub fn detect() -> Option<Level> {
        static LEVEL: OnceLock<Option<Level>> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            if !candle_quantized_kernels_run() {
                return Some(Level::Portable);
            }
            Self::available()
                .into_iter()
                .find(|l| *l != Level::Portable)
        })
    }

    /// Every level this CPU runs, best first (the tests run each).
    pub fn available() -> Vec<Level> {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let mut v = Vec::new();
            if !(has!("avx2") && has!("fma") && has!("f16c")) {
                return vec![Level::Portable];
            }
            if has!("avx512f") && has!("avx512bw") && has!("avx512vnni") {
                v.push(Level::Avx512Vnni);
            }
            if has!("avxvnni") {
                v.push(Level::AvxVnni);
            }
            v.push(Level::Avx2);
            v.push(Level::Portable);
            v
        }
        #[cfg(not(target_arch = "x86_64"))]
        vec![Level::Portable]
    }

    /// What is added to a weight byte in storage: 128 for the `vpdpbusd` levels (unsigned
    /// operand), 0 for AVX2, whose `vpmaddubsw` takes the signed weight directly, and Portable.
    pub fn offset(self) -> i32 {
        match self {
            Level::Avx512Vnni | Level::AvxVnni => 128,
            Level::Avx2 | Level::Portable => 0,
        }
    }

    /// The level of a name ([`Level::name`]).
    pub fn from_name(name: &str) -> Option<Level> {
        [
            Level::Avx512Vnni,
            Level::AvxVnni,
            Level::Avx2,
            Level::Portable,
        ]
        .into_iter()
        .find(|l| l.name() == name)
    }

    /// `Err` naming the level when this CPU does not run it.
    fn check(self) -> Result<(), String> {
        if Self::available().contains(&self) {
            Ok(())
        } else {
            Err(format!("this CPU does not run the {} kernels", self.name()))
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Level::Avx512Vnni => "avx512-vnni",
            Level::AvxVnni => "avx-vnni",
            Level::Avx2 => "avx2",
            Level::Portable => "portable",
        }
    }
}

/// Whether candle's kernels for quantized weights run on this CPU: not on an aarch64 CPU
/// without the dot-product extension, where candle 0.11.1 executes `sdot` unchecked (SIGILL).
pub fn candle_quantized_kernels_run() -> bool {
    #[cfg(target_arch = "aarch64")]
    return std::arch::is_aarch64_feature_detected!("dotprod");
    #[cfg(not(target_arch = "aarch64"))]
    true
}

/// Which kernels multiply Q8_0 weights: the best level this CPU runs, a named one (to compare
/// levels on one machine), or candle's own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Kernels {
    #[default]
    Auto,
    Level(Level),
    Candle,
}

impl Kernels {
    /// `auto`, `candle`, or a level name (`avx512-vnni`, `avx-vnni`, `avx2`, `portable`).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Kernels::Auto),
            "candle" => Ok(Kernels::Candle),
            other => Level::from_name(other).map(Kernels::Level).ok_or_else(|| {
                format!("{other:?}: expected \"auto\", \"candle\", \"avx512-vnni\", \"avx-vnni\", \"avx2\" or \"portable\"")
            }),
        }
    }

    /// The level to pack Q8_0 weights for; `None`: candle's kernels (asked for, or `auto` on a CPU
    /// with no level). A named level this CPU lacks is an error.
    pub fn level(self) -> Result<Option<Level>, String> {
        match self {
            Kernels::Auto => Ok(Level::detect()),
            Kernels::Candle => Ok(None),
            Kernels::Level(l) => l.check().map(|_| Some(l)),
        }
    }
}

/// A Q8_0 weight `(n, k)` in the tiled layout above.
pub struct Q8Matrix {
    n: usize,
    k: usize,
    /// Blocks per row, `k / 32`.
    kb: usize,
    tiles: usize,
    /// `[tile][block][group]`.
    lines: Vec<Line>,
    /// `[tile][block][lane]`; rows past `n` in the last tile have scale 0.
    scales: Vec<f16>,
    level: Level,
}

impl Q8Matrix {
    /// Packs the raw bytes of a GGUF Q8_0 tensor of `n` rows of `k` values
    /// (`n·k/32` blocks of f16 `d` then 32 `i8`).
    /// `level` must be one this CPU runs ([`Level::available`]); any other is refused, as its
    /// kernel would execute instructions the CPU lacks.
    pub fn from_q8_0(bytes: &[u8], n: usize, k: usize, level: Level) -> Result<Self, String> {
        let expect = n * (k / QK.max(1)) * BLOCK_BYTES;
        if k.is_multiple_of(QK) && bytes.len() != expect {
            return Err(format!(
                "Q8_0 tensor ({n}, {k}) has {} bytes, not {expect}",
                bytes.len()
            ));
        }
        Self::from_q8_0_reader(&mut &bytes[..], n, k, level)
    }

    /// [`Q8Matrix::from_q8_0`] of the tensor's bytes as `r` yields them, read a few thousand
    /// rows at a time: packing a matrix costs its packed size and one chunk, not a second copy
    /// of the tensor (Gemma 3's 262 144-row embedding is 178 MB). An error names what `r`
    /// reported.
    pub fn from_q8_0_reader(
        r: &mut dyn std::io::Read,
        n: usize,
        k: usize,
        level: Level,
    ) -> Result<Self, String> {
        let threads = crate::threads::count();
        // Whole tiles per chunk, about 4 MiB of the file.
        let row_bytes = (k / QK).max(1) * BLOCK_BYTES;
        let chunk_tiles = ((4 << 20) / (row_bytes * TILE)).max(threads);
        Self::from_q8_0_chunks(r, n, k, level, chunk_tiles)
    }

    /// [`Q8Matrix::from_q8_0_reader`], `chunk_tiles · TILE` rows at a time.
    fn from_q8_0_chunks(
        r: &mut dyn std::io::Read,
        n: usize,
        k: usize,
        level: Level,
        chunk_tiles: usize,
    ) -> Result<Self, String> {
        level.check()?;
        if k == 0 || !k.is_multiple_of(QK) {
            return Err(format!("Q8_0 rows of {k} values (not a multiple of {QK})"));
        }
        let kb = k / QK;
        let tiles = n.div_ceil(TILE);
        let off = level.offset();
        let mut lines = vec![Line([off as u8; 64]); tiles * kb * GROUPS];
        let mut scales = vec![f16::ZERO; tiles * kb * TILE];
        let threads = crate::threads::count();
        let row_bytes = kb * BLOCK_BYTES;
        let chunk_tiles = chunk_tiles.max(1);
        let mut buf = vec![0u8; chunk_tiles * TILE * row_bytes];
        let chunks = lines
            .chunks_mut(chunk_tiles * kb * GROUPS)
            .zip(scales.chunks_mut(chunk_tiles * kb * TILE))
            .enumerate();
        for (c, (lines, scales)) in chunks {
            let first = c * chunk_tiles * TILE;
            let rows = (n - first).min(chunk_tiles * TILE);
            let bytes = &mut buf[..rows * row_bytes];
            r.read_exact(bytes).map_err(|e| {
                format!(
                    "Q8_0 tensor ({n}, {k}): reading rows {first}..{}: {e}",
                    first + rows
                )
            })?;
            let bytes = &*bytes;
            // A few tiles per task, each task writing only its own tiles.
            let per_task = rows.div_ceil(TILE).div_ceil(threads).max(1);
            std::thread::scope(|scope| {
                let tasks = lines
                    .chunks_mut(per_task * kb * GROUPS)
                    .zip(scales.chunks_mut(per_task * kb * TILE))
                    .enumerate();
                for (task, (lines, scales)) in tasks {
                    scope.spawn(move || {
                        let start = task * per_task * TILE;
                        for r in start..(start + per_task * TILE).min(rows) {
                            let (t, lane) = ((r - start) / TILE, r % TILE);
                            for b in 0..kb {
                                let src = &bytes[(r * kb + b) * BLOCK_BYTES..][..BLOCK_BYTES];
                                let slot = t * kb + b;
                                scales[slot * TILE + lane] = f16::from_le_bytes([src[0], src[1]]);
                                for g in 0..GROUPS {
                                    let dst =
                                        &mut lines[slot * GROUPS + g].0[lane * 4..lane * 4 + 4];
                                    for (d, &q) in
                                        dst.iter_mut().zip(&src[2 + g * 4..2 + g * 4 + 4])
                                    {
                                        *d = (q as i8 as i32 + off) as u8;
                                    }
                                }
                            }
                        }
                    });
                }
            });
        }
        Ok(Self {
            n,
            k,
            kb,
            tiles,
            lines,
            scales,
            level,
        })
    }

    /// Quantizes `x` (`n` rows of `k` values) to Q8_0 exactly as candle's `QTensor::quantize`
    /// does (ggml's rule, the same bytes) and packs it; without candle's scalar quantizer.
    pub fn from_f32(x: &[f32], n: usize, k: usize, level: Level) -> Result<Self, String> {
        level.check()?;
        if k == 0 || !k.is_multiple_of(QK) || x.len() != n * k {
            return Err(format!(
                "{} values are not {n} rows of {k} (a multiple of {QK})",
                x.len()
            ));
        }
        let mut bytes = vec![0u8; n * k / QK * BLOCK_BYTES];
        let per_task = (n * k / QK).div_ceil(crate::threads::count()).max(1);
        std::thread::scope(|scope| {
            for (xs, out) in x
                .chunks(per_task * QK)
                .zip(bytes.chunks_mut(per_task * BLOCK_BYTES))
            {
                #[cfg(target_arch = "x86_64")]
                if level != Level::Portable {
                    // SAFETY: a SIMD `Level` implies AVX2 and FMA.
                    scope.spawn(move || unsafe { x86::quantize_gguf(xs, out) });
                    continue;
                }
                scope.spawn(move || quantize_gguf_blocks(xs, out));
            }
        });
        Self::from_q8_0(&bytes, n, k, level)
    }

    pub fn rows(&self) -> usize {
        self.n
    }

    pub fn cols(&self) -> usize {
        self.k
    }

    pub fn level(&self) -> Level {
        self.level
    }

    /// The quantized weight a stored byte holds.
    fn weight(&self, byte: u8) -> i32 {
        match self.level.offset() {
            0 => byte as i8 as i32,
            off => byte as i32 - off,
        }
    }

    /// Row `r` as `d·q` values (an embedding lookup from a tied output matrix).
    pub fn row(&self, r: usize, out: &mut [f32]) {
        let (t, lane) = (r / TILE, r % TILE);
        for b in 0..self.kb {
            let slot = t * self.kb + b;
            let d = self.scales[slot * TILE + lane].to_f32();
            for g in 0..GROUPS {
                let q = &self.lines[slot * GROUPS + g].0[lane * 4..lane * 4 + 4];
                for (j, &v) in q.iter().enumerate() {
                    out[b * QK + g * 4 + j] = d * self.weight(v) as f32;
                }
            }
        }
    }

    /// `y (m × n) = x (m × k) · Wᵀ`, on candle's CPU thread pool.
    pub fn matmul(&self, x: &[f32], m: usize, y: &mut [f32]) {
        assert_eq!(
            x.len(),
            m * self.k,
            "Q8Matrix::matmul: x is not {m} × {}",
            self.k
        );
        assert_eq!(
            y.len(),
            m * self.n,
            "Q8Matrix::matmul: y is not {m} × {}",
            self.n
        );
        let a = QuantRows::new(x, m, self.k, self.level);
        let out = SharedOut(y.as_mut_ptr());
        let out = &out;
        candle_core::utils::barrier_pool().execute_chunked(self.tiles, |tiles| {
            for t in tiles {
                // SAFETY: tile `t` writes only columns `16t..16t+16` of `y`'s m rows, so the
                // workers' writes are disjoint; `y` outlives the pool call.
                unsafe { self.tile(t, &a, out.0.add(t * TILE), self.n) };
            }
        });
    }

    /// `x · W_rᵀ` for the weight rows `rows` only, `x` one row of `k` values: the tiles that hold
    /// them, through the same activation quantization and kernels as [`Q8Matrix::matmul`], so each
    /// value is bit-identical to that column of the full product (a constrained decoder that may
    /// pick among a few tokens needs only their logits; the full output matrix of a small model
    /// costs more than all its layers). A row past `n` is an error.
    pub fn matmul_rows(&self, x: &[f32], rows: &[u32]) -> Result<Vec<f32>, String> {
        if x.len() != self.k {
            return Err(format!(
                "Q8Matrix::matmul_rows: x has {} values, not {}",
                x.len(),
                self.k
            ));
        }
        if let Some(&bad) = rows.iter().find(|&&r| r as usize >= self.n) {
            return Err(format!("row {bad} is past the matrix's {} rows", self.n));
        }
        let a = QuantRows::new(x, 1, self.k, self.level);
        // One tile's 16 outputs at a time; rows of one tile are usually neighbours.
        let mut tile = [0f32; TILE];
        let mut done = None;
        let mut out = Vec::with_capacity(rows.len());
        for &r in rows {
            let t = r as usize / TILE;
            if done != Some(t) {
                // SAFETY: `tile` holds the tile's (at most 16) outputs of the one row.
                unsafe { self.tile(t, &a, tile.as_mut_ptr(), TILE) };
                done = Some(t);
            }
            out.push(tile[r as usize % TILE]);
        }
        Ok(out)
    }

    /// All `m` activation rows against tile `t`: row `i`'s outputs go to `y + i·stride`.
    ///
    /// # Safety
    /// `y` has room for the tile's (at most 16) outputs of each of the `m` rows, `stride` floats
    /// apart; no other thread writes them.
    unsafe fn tile(&self, t: usize, a: &QuantRows, y: *mut f32, stride: usize) {
        #[cfg(target_arch = "x86_64")]
        if self.level != Level::Portable {
            // SAFETY: the caller's contract; the level was checked to run on this CPU.
            return unsafe { x86::tile(self, t, a, y, stride) };
        }
        // SAFETY: the caller's contract.
        unsafe { scalar_tile(self, t, a, y, stride) }
    }
}

/// The output pointer, shared by the pool's workers (each writes its own tiles' columns).
pub(crate) struct SharedOut(pub(crate) *mut f32);
// SAFETY: see `Q8Matrix::matmul`: disjoint writes only.
unsafe impl Sync for SharedOut {}

/// Activation rows quantized to Q8_0: `q` (m × k), and per block `d` (rounded to f16 as ggml
/// stores it) and the correction `c = 128·d·Σq` (zero for the levels that store signed
/// weights, [`Level::offset`] 0, which need none).
pub(crate) struct QuantRows {
    pub(crate) m: usize,
    pub(crate) k: usize,
    pub(crate) q: Vec<i8>,
    pub(crate) d: Vec<f32>,
    pub(crate) c: Vec<f32>,
}

impl QuantRows {
    pub(crate) fn new(x: &[f32], m: usize, k: usize, level: Level) -> Self {
        let kb = k / QK;
        let mut r = Self {
            m,
            k,
            q: vec![0; m * k],
            d: vec![0.0; m * kb],
            c: vec![0.0; m * kb],
        };
        let correct = level.offset() != 0;
        #[cfg(target_arch = "x86_64")]
        if level != Level::Portable {
            // SAFETY: every SIMD level implies AVX2 and FMA, which `Level::available` checked.
            unsafe { x86::quantize(x, &mut r, correct) };
            return r;
        }
        quantize_blocks(x, &mut r, correct);
        r
    }
}

/// ggml's Q8_0 quantization of one 32-value block: `d = max|x| / 127`, `q = round(x / d)`
/// (halves away from zero), `d` kept as f16. Returns the f16 `d` and `Σq`.
#[inline(always)]
fn quantize_block(xs: &[f32], qs: &mut [i8]) -> (f16, i32) {
    let amax = xs.iter().fold(0f32, |m, v| m.max(v.abs()));
    let d = amax / 127.0;
    let id = if d != 0.0 { 1.0 / d } else { 0.0 };
    let mut sum = 0i32;
    for (q, &v) in qs.iter_mut().zip(xs) {
        *q = (v * id).round() as i8;
        sum += *q as i32;
    }
    (f16::from_f32(d), sum)
}

/// Activation rows, block by block ([`quantize_block`]); with `correct`, also `c = 128·d·Σq`.
#[inline(always)]
pub(crate) fn quantize_blocks(x: &[f32], r: &mut QuantRows, correct: bool) {
    for (b, (xs, qs)) in x.chunks_exact(QK).zip(r.q.chunks_exact_mut(QK)).enumerate() {
        let (d, sum) = quantize_block(xs, qs);
        let d = d.to_f32();
        r.d[b] = d;
        r.c[b] = if correct { 128.0 * d * sum as f32 } else { 0.0 };
    }
}

/// Weight values to GGUF Q8_0 blocks (f16 `d` little-endian, 32 `i8`), [`quantize_block`] each.
#[inline(always)]
pub(crate) fn quantize_gguf_blocks(x: &[f32], out: &mut [u8]) {
    let mut qs = [0i8; QK];
    for (xs, block) in x.chunks_exact(QK).zip(out.chunks_exact_mut(BLOCK_BYTES)) {
        let (d, _) = quantize_block(xs, &mut qs);
        block[..2].copy_from_slice(&d.to_le_bytes());
        for (b, q) in block[2..].iter_mut().zip(qs) {
            *b = q as u8;
        }
    }
}

/// The reference product of tile `t` (no SIMD): the tests' oracle, and [`Level::Portable`].
///
/// # Safety
/// As [`Q8Matrix::tile`].
pub(crate) unsafe fn scalar_tile(
    w: &Q8Matrix,
    t: usize,
    a: &QuantRows,
    y: *mut f32,
    stride: usize,
) {
    let valid = (w.n - t * TILE).min(TILE);
    for i in 0..a.m {
        for lane in 0..valid {
            let mut acc = 0f32;
            for b in 0..w.kb {
                let slot = t * w.kb + b;
                let mut dot = 0i32;
                for g in 0..GROUPS {
                    let q = &w.lines[slot * GROUPS + g].0[lane * 4..lane * 4 + 4];
                    let x = &a.q[i * a.k + b * QK + g * 4..][..4];
                    for j in 0..4 {
                        dot += w.weight(q[j]) * x[j] as i32;
                    }
                }
                acc += w.scales[slot * TILE + lane].to_f32() * a.d[i * w.kb + b] * dot as f32;
            }
            // SAFETY: the caller's contract.
            unsafe { *y.add(i * stride + lane) = acc };
        }
    }
}

impl CustomOp1 for Q8Matrix {
    fn name(&self) -> &'static str {
        "q8-matmul"
    }

    /// `x (…, k)` f32 → `(…, n)`.
    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let dims = layout.shape().dims();
        let k = *dims.last().unwrap_or(&0);
        if k != self.k {
            candle_core::bail!(
                "q8-matmul: input rows of {k} values, the weight has {}",
                self.k
            );
        }
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("q8-matmul: input is not contiguous");
        };
        let x = &storage.as_slice::<f32>()?[start..end];
        let m = x.len() / k;
        let mut y = vec![0f32; m * self.n];
        self.matmul(x, m, &mut y);
        let mut out = dims.to_vec();
        *out.last_mut().expect("k checked above") = self.n;
        Ok((CpuStorage::F32(y), Shape::from(out)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::quantized::{GgmlDType, QMatMul, QTensor};
    use candle_core::{Device, Module, Tensor};

    fn random_q8(n: usize, k: usize, seed: u64) -> (QTensor, Tensor) {
        let mut s = seed;
        let v: Vec<f32> = (0..n * k)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 2001) as f32 / 1000.0 - 1.0
            })
            .collect();
        let t = Tensor::from_vec(v, (n, k), &Device::Cpu).unwrap();
        (QTensor::quantize(&t, GgmlDType::Q8_0).unwrap(), t)
    }

    fn input(m: usize, k: usize) -> Vec<f32> {
        (0..m * k)
            .map(|i| ((i * 7919 % 211) as f32 / 50.0 - 2.1) * (1.0 + (i % 5) as f32))
            .collect()
    }

    #[test]
    fn selected_rows_are_bit_identical_to_the_full_product() {
        for &level in &Level::available() {
            // A padded last tile; rows repeated, unsorted, in one tile and across tiles.
            let (n, k) = (1000, 640);
            let (qt, _) = random_q8(n, k, 7);
            let w = Q8Matrix::from_q8_0(&qt.data().unwrap(), n, k, level).unwrap();
            let x = input(1, k);
            let mut full = vec![0f32; n];
            w.matmul(&x, 1, &mut full);
            let rows = [999u32, 0, 17, 16, 15, 500, 17, 998];
            let got = w.matmul_rows(&x, &rows).unwrap();
            for (&r, g) in rows.iter().zip(&got) {
                assert_eq!(g.to_bits(), full[r as usize].to_bits(), "{level:?} row {r}");
            }
            assert!(w.matmul_rows(&x, &[1000]).unwrap_err().contains("row 1000"));
            assert!(w.matmul_rows(&x[1..], &[0]).is_err());
        }
    }

    /// A speculative decoder takes the logits of drafted positions from one product over all
    /// their rows: each row must be what that row alone gives, whichever row group computed it.
    #[test]
    fn each_row_of_a_product_is_that_row_alone() {
        for &level in &Level::available() {
            let (n, k) = (100, 640);
            let (qt, _) = random_q8(n, k, 11);
            let w = Q8Matrix::from_q8_0(&qt.data().unwrap(), n, k, level).unwrap();
            let m = 15; // groups of 8, 4, 2 and 1
            let x = input(m, k);
            let mut all = vec![0f32; m * n];
            w.matmul(&x, m, &mut all);
            for i in 0..m {
                let mut one = vec![0f32; n];
                w.matmul(&x[i * k..(i + 1) * k], 1, &mut one);
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&all[i * n..(i + 1) * n]),
                    bits(&one),
                    "{level:?} row {i}"
                );
            }
        }
    }

    #[test]
    fn every_level_matches_candle_and_the_reference() {
        let levels = Level::available();
        if levels.is_empty() {
            eprintln!("no x86-64 AVX2 here: the packed Q8_0 kernels are not used on this CPU");
            return;
        }
        // n not a multiple of 16 (a padded last tile), m past the kernels' row groups.
        for (n, k, m) in [(37, 64, 1), (48, 640, 11), (16, 32, 3), (100, 96, 17)] {
            let (qt, _) = random_q8(n, k, n as u64 * 31 + k as u64);
            let bytes = qt.data().unwrap().into_owned();
            let x = input(m, k);
            let xt = Tensor::from_vec(x.clone(), (1, m, k), &Device::Cpu).unwrap();
            let want: Vec<f32> = QMatMul::from_qtensor(qt)
                .unwrap()
                .forward(&xt)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            for &level in &levels {
                let w = Q8Matrix::from_q8_0(&bytes, n, k, level).unwrap();
                let mut got = vec![0f32; m * n];
                w.matmul(&x, m, &mut got);
                let a = QuantRows::new(&x, m, k, level);
                let mut reference = vec![0f32; m * n];
                for t in 0..w.tiles {
                    unsafe { scalar_tile(&w, t, &a, reference.as_mut_ptr().add(t * TILE), n) };
                }
                for i in 0..m * n {
                    let tol = 1e-4 * want[i].abs().max(1.0);
                    assert!(
                        (got[i] - want[i]).abs() <= tol && (got[i] - reference[i]).abs() <= tol,
                        "{level:?} ({n},{k}) m={m} [{i}]: {} vs candle {} / reference {}",
                        got[i],
                        want[i],
                        reference[i]
                    );
                }
            }
        }
    }

    #[test]
    fn quantizing_here_gives_candles_bytes() {
        let Some(level) = Level::detect() else {
            return;
        };
        // Ties (x·id exactly k + 0.5) and zero blocks included.
        let mut v: Vec<f32> = input(40, 96);
        v[..32].fill(0.0);
        v[32] = 127.0;
        v[33] = 0.5;
        v[34] = -2.5;
        let t = Tensor::from_vec(v.clone(), (40, 96), &Device::Cpu).unwrap();
        let candle = QTensor::quantize(&t, GgmlDType::Q8_0).unwrap();
        let a = Q8Matrix::from_q8_0(&candle.data().unwrap(), 40, 96, level).unwrap();
        let b = Q8Matrix::from_f32(&v, 40, 96, level).unwrap();
        assert!(a.lines.iter().zip(&b.lines).all(|(x, y)| x.0 == y.0));
        assert_eq!(a.scales, b.scales);
        assert!(Q8Matrix::from_f32(&v, 40, 95, level).is_err());
    }

    #[test]
    fn kernels_parse_and_resolve() {
        assert_eq!(
            Kernels::parse("auto").unwrap().level().unwrap(),
            Level::detect()
        );
        assert_eq!(Kernels::parse("candle").unwrap().level().unwrap(), None);
        assert!(Kernels::parse("avx9").unwrap_err().contains("avx2"));
        for l in Level::available() {
            assert_eq!(Kernels::parse(l.name()).unwrap().level().unwrap(), Some(l));
        }
        assert!(Level::available().contains(&Level::Portable));
        for l in [Level::Avx512Vnni, Level::AvxVnni, Level::Avx2] {
            if !Level::available().contains(&l) {
                let e = Kernels::Level(l).level().unwrap_err();
                assert!(e.contains(l.name()), "{e}");
            }
        }
    }

    #[test]
    fn rows_are_the_dequantized_weights() {
        for level in Level::available() {
            let (qt, _) = random_q8(21, 64, 5);
            let deq: Vec<f32> = qt
                .dequantize(&Device::Cpu)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let w = Q8Matrix::from_q8_0(&qt.data().unwrap(), 21, 64, level).unwrap();
            let mut row = vec![0f32; 64];
            for r in 0..21 {
                w.row(r, &mut row);
                assert_eq!(row.as_slice(), &deq[r * 64..(r + 1) * 64], "row {r}");
            }
        }
    }

    /// Packing a few rows at a time from a reader gives the matrix of the whole bytes; a reader
    /// that ends early is an error naming the rows it lacked.
    #[test]
    fn packing_from_a_reader_in_chunks_is_packing_the_bytes() {
        for level in Level::available() {
            let (qt, _) = random_q8(70, 64, 9);
            let bytes = qt.data().unwrap();
            let whole = Q8Matrix::from_q8_0(&bytes, 70, 64, level).unwrap();
            for chunk_tiles in [1, 2, 3, 100] {
                let m = Q8Matrix::from_q8_0_chunks(&mut &bytes[..], 70, 64, level, chunk_tiles)
                    .unwrap();
                assert!(
                    m.lines == whole.lines && m.scales == whole.scales,
                    "{chunk_tiles}"
                );
            }
            let e = Q8Matrix::from_q8_0_chunks(&mut &bytes[..1588], 70, 64, level, 1)
                .err()
                .unwrap();
            assert!(e.contains("rows 16..32"), "{e}");
        }
    }

    #[test]
    fn bad_shapes_are_refused() {
        let Some(level) = Level::detect() else {
            return;
        };
        assert!(Q8Matrix::from_q8_0(&[0; 34], 1, 48, level).is_err());
        assert!(Q8Matrix::from_q8_0(&[0; 33], 1, 32, level).is_err());
        assert!(Q8Matrix::from_q8_0(&[0; 34], 1, 32, level).is_ok());
        // No rows: nothing to pack or multiply, and no panic.
        let empty = Q8Matrix::from_q8_0(&[], 0, 32, level).unwrap();
        empty.matmul(&[0.0; 64], 2, &mut []);
        assert!(Q8Matrix::from_f32(&[], 0, 32, level).is_ok());
        // A level this CPU lacks is refused (the SIMD ones exist on x86-64 only).
        #[cfg(not(target_arch = "x86_64"))]
        assert!(Q8Matrix::from_q8_0(&[0; 34], 1, 32, Level::Avx2).is_err());
    }

    #[test]
    fn custom_op_keeps_leading_dims() {
        let Some(level) = Level::detect() else {
            return;
        };
        let (qt, _) = random_q8(32, 64, 9);
        let w = Q8Matrix::from_q8_0(&qt.data().unwrap(), 32, 64, level).unwrap();
        let x = Tensor::from_vec(input(6, 64), (2, 3, 64), &Device::Cpu).unwrap();
        let y = x.apply_op1_no_bwd(&w).unwrap();
        assert_eq!(y.dims(), &[2, 3, 32]);
        let bad = Tensor::zeros((2, 48), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(bad.apply_op1_no_bwd(&w).is_err());
    }
}
