//! The x86-64 kernels of [`super::Q8Matrix`], one per [`Level`], each compiled for its own
//! instruction set (`#[target_feature]`) so that a portable build still runs them.
//!
//! A kernel multiplies `C` activation rows by one 16-row tile: per block, 8 lines of weights
//! against 4 broadcast activation bytes each give every lane (weight row) its block dot product
//! in an i32 accumulator; the block then adds `dw · (da · dot − ca)` to a float accumulator
//! (module docs of [`super`]). `C` is as large as the registers allow: the weight line is loaded
//! once for `C` rows.

use super::{quantize_blocks, quantize_gguf_blocks, Level, Q8Matrix, QuantRows, GROUPS, QK, TILE};
use std::arch::x86_64::*;

type Kernel = unsafe fn(&Q8Matrix, usize, &QuantRows, usize, *mut f32, usize);

/// All activation rows against tile `t`, in groups as large as the level's kernels take.
///
/// # Safety
/// `w.level` runs on this CPU; `y` points at tile `t`'s first output of row 0, rows `stride`
/// floats apart, with room for the tile's outputs of all `a.m` rows, which no other thread
/// writes.
pub(super) unsafe fn tile(w: &Q8Matrix, t: usize, a: &QuantRows, y: *mut f32, stride: usize) {
    let kernels: &[(usize, Kernel)] = match w.level {
        Level::Avx512Vnni => &[
            (8, avx512::<8>),
            (4, avx512::<4>),
            (2, avx512::<2>),
            (1, avx512::<1>),
        ],
        Level::AvxVnni => &[(2, avxvnni::<2>), (1, avxvnni::<1>)],
        Level::Avx2 => &[(2, avx2::<2>), (1, avx2::<1>)],
        Level::Portable => unreachable!("Portable runs scalar_tile (Q8Matrix::tile)"),
    };
    let mut i0 = 0;
    for &(c, kernel) in kernels {
        while i0 + c <= a.m {
            // SAFETY: rows i0..i0+c exist; the rest is the caller's contract.
            unsafe { kernel(w, t, a, i0, y, stride) };
            i0 += c;
        }
    }
}

/// [`quantize_blocks`] compiled for AVX2 (vectorized rounding and maxima).
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quantize(x: &[f32], r: &mut QuantRows, correct: bool) {
    quantize_blocks(x, r, correct)
}

/// [`quantize_gguf_blocks`] compiled for AVX2.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn quantize_gguf(x: &[f32], out: &mut [u8]) {
    quantize_gguf_blocks(x, out)
}

/// The activation's 4 bytes `4g..4g+4` of block `b` in row `i`, as one i32.
#[inline(always)]
unsafe fn act4(a: &QuantRows, i: usize, b: usize, g: usize) -> i32 {
    // SAFETY: i < m, b < k/32, g < 8 by the callers' loops.
    unsafe { (a.q.as_ptr().add(i * a.k + b * QK + g * 4) as *const i32).read_unaligned() }
}

/// Writes lanes `0..valid` of the tile's 16 outputs for row `i`.
#[inline(always)]
unsafe fn store16(w: &Q8Matrix, t: usize, i: usize, v: &[f32; TILE], y: *mut f32, stride: usize) {
    let valid = (w.n - t * TILE).min(TILE);
    // SAFETY: row i's `valid` outputs of this tile lie inside y (caller's contract).
    unsafe { std::ptr::copy_nonoverlapping(v.as_ptr(), y.add(i * stride), valid) };
}

#[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
unsafe fn avx512<const C: usize>(
    w: &Q8Matrix,
    t: usize,
    a: &QuantRows,
    i0: usize,
    y: *mut f32,
    stride: usize,
) {
    let kb = w.kb;
    let mut acc = [_mm512_setzero_ps(); C];
    for b in 0..kb {
        let slot = t * kb + b;
        // SAFETY: slot < tiles·kb, so its 8 lines and 16 scales are inside the matrix.
        let (lines, scales) = unsafe {
            (
                w.lines.as_ptr().add(slot * GROUPS) as *const __m512i,
                w.scales.as_ptr().add(slot * TILE) as *const __m256i,
            )
        };
        let mut dot = [_mm512_setzero_si512(); C];
        for g in 0..GROUPS {
            // SAFETY: lines are 64-byte aligned (`Line`).
            let wv = unsafe { _mm512_load_si512(lines.add(g)) };
            for (c, d) in dot.iter_mut().enumerate() {
                let av = _mm512_set1_epi32(unsafe { act4(a, i0 + c, b, g) });
                *d = _mm512_dpbusd_epi32(*d, wv, av);
            }
        }
        let dw = _mm512_cvtph_ps(unsafe { _mm256_loadu_si256(scales) });
        for (c, (s, d)) in acc.iter_mut().zip(dot).enumerate() {
            let j = (i0 + c) * kb + b;
            let v = _mm512_fmsub_ps(
                _mm512_cvtepi32_ps(d),
                _mm512_set1_ps(a.d[j]),
                _mm512_set1_ps(a.c[j]),
            );
            *s = _mm512_fmadd_ps(v, dw, *s);
        }
    }
    for (c, s) in acc.iter().enumerate() {
        let mut v = [0f32; TILE];
        unsafe {
            _mm512_storeu_ps(v.as_mut_ptr(), *s);
            store16(w, t, i0 + c, &v, y, stride);
        }
    }
}

#[target_feature(enable = "avx2,fma,f16c,avxvnni")]
unsafe fn avxvnni<const C: usize>(
    w: &Q8Matrix,
    t: usize,
    a: &QuantRows,
    i0: usize,
    y: *mut f32,
    stride: usize,
) {
    let kb = w.kb;
    let mut acc = [[_mm256_setzero_ps(); 2]; C];
    for b in 0..kb {
        // SAFETY: b < kb and t < tiles by the callers' loops.
        let (lines, dw) = unsafe { block256(w, t, b) };
        let mut dot = [[_mm256_setzero_si256(); 2]; C];
        for g in 0..GROUPS {
            let (w0, w1) = unsafe {
                (
                    _mm256_load_si256(lines.add(2 * g)),
                    _mm256_load_si256(lines.add(2 * g + 1)),
                )
            };
            for (c, d) in dot.iter_mut().enumerate() {
                let av = _mm256_set1_epi32(unsafe { act4(a, i0 + c, b, g) });
                d[0] = _mm256_dpbusd_avx_epi32(d[0], w0, av);
                d[1] = _mm256_dpbusd_avx_epi32(d[1], w1, av);
            }
        }
        for (c, (s, d)) in acc.iter_mut().zip(dot).enumerate() {
            let j = (i0 + c) * kb + b;
            let (da, ca) = (_mm256_set1_ps(a.d[j]), _mm256_set1_ps(a.c[j]));
            for h in 0..2 {
                let v = _mm256_fmsub_ps(_mm256_cvtepi32_ps(d[h]), da, ca);
                s[h] = _mm256_fmadd_ps(v, dw[h], s[h]);
            }
        }
    }
    unsafe { store_halves(w, t, i0, &acc, y, stride) };
}

/// AVX2 without VNNI: `vpmaddubsw` multiplies unsigned by signed bytes (and `q + 128` would
/// overflow its 16-bit sums), so the weights are stored signed and the activation's sign moves
/// onto them: `|x| · (q·sign x)`, the exact signed product, `|x|` once per broadcast. The
/// activations are quantized without the correction (`ca = 0`).
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn avx2<const C: usize>(
    w: &Q8Matrix,
    t: usize,
    a: &QuantRows,
    i0: usize,
    y: *mut f32,
    stride: usize,
) {
    let kb = w.kb;
    let ones = _mm256_set1_epi16(1);
    let mut acc = [[_mm256_setzero_ps(); 2]; C];
    for b in 0..kb {
        // SAFETY: b < kb and t < tiles by the callers' loops.
        let (lines, dw) = unsafe { block256(w, t, b) };
        let mut dot = [[_mm256_setzero_si256(); 2]; C];
        for g in 0..GROUPS {
            let ws = unsafe {
                [
                    _mm256_load_si256(lines.add(2 * g)),
                    _mm256_load_si256(lines.add(2 * g + 1)),
                ]
            };
            for (c, d) in dot.iter_mut().enumerate() {
                let av = _mm256_set1_epi32(unsafe { act4(a, i0 + c, b, g) });
                let aa = _mm256_abs_epi8(av);
                for h in 0..2 {
                    let p = _mm256_maddubs_epi16(aa, _mm256_sign_epi8(ws[h], av));
                    d[h] = _mm256_add_epi32(d[h], _mm256_madd_epi16(p, ones));
                }
            }
        }
        for (c, (s, d)) in acc.iter_mut().zip(dot).enumerate() {
            let da = _mm256_set1_ps(a.d[(i0 + c) * kb + b]);
            for h in 0..2 {
                s[h] = _mm256_fmadd_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(d[h]), da), dw[h], s[h]);
            }
        }
    }
    unsafe { store_halves(w, t, i0, &acc, y, stride) };
}

/// Block `b` of tile `t` for the 256-bit kernels: its lines (two halves of 8 rows each) and its
/// 16 scales as two vectors.
///
/// # Safety
/// `t < tiles`, `b < kb`.
#[target_feature(enable = "avx2,f16c")]
#[inline]
unsafe fn block256(w: &Q8Matrix, t: usize, b: usize) -> (*const __m256i, [__m256; 2]) {
    let slot = t * w.kb + b;
    // SAFETY: slot < tiles·kb, so its 8 lines and 16 scales are inside the matrix.
    unsafe {
        let scales = w.scales.as_ptr().add(slot * TILE) as *const __m128i;
        (
            w.lines.as_ptr().add(slot * GROUPS) as *const __m256i,
            [
                _mm256_cvtph_ps(_mm_loadu_si128(scales)),
                _mm256_cvtph_ps(_mm_loadu_si128(scales.add(1))),
            ],
        )
    }
}

/// # Safety
/// As [`store16`].
#[target_feature(enable = "avx2")]
unsafe fn store_halves<const C: usize>(
    w: &Q8Matrix,
    t: usize,
    i0: usize,
    acc: &[[__m256; 2]; C],
    y: *mut f32,
    stride: usize,
) {
    for (c, s) in acc.iter().enumerate() {
        let mut v = [0f32; TILE];
        // SAFETY: `v` holds 16 floats; `store16` is within the callers' contract.
        unsafe {
            _mm256_storeu_ps(v.as_mut_ptr(), s[0]);
            _mm256_storeu_ps(v.as_mut_ptr().add(8), s[1]);
            store16(w, t, i0 + c, &v, y, stride);
        }
    }
}
