//! Masked min / max over a row, written so the compiler vectorises them. Without fast-math a float
//! `min`/`max` reduction cannot be reassociated and stays a scalar dependency chain, so each float
//! is mapped to an `i32` key with the same order (IEEE-754 bits, negatives flipped) and the
//! reduction runs on integers. NaN is treated as masked out: it never wins.

/// The order-preserving integer key of a non-NaN float.
#[inline]
fn key(x: f32) -> i32 {
    let b = x.to_bits() as i32;
    b ^ ((((b >> 31) as u32) >> 1) as i32)
}

/// Inverse of [`key`].
#[inline]
fn unkey(k: i32) -> f32 {
    f32::from_bits((k ^ ((((k >> 31) as u32) >> 1) as i32)) as u32)
}

/// Largest of `values` where `mask` holds; `-inf` when none does.
pub fn masked_max(values: &[f32], mask: &[bool]) -> f32 {
    let mut hi = key(f32::NEG_INFINITY);
    for (&x, &m) in values.iter().zip(mask) {
        let k = if m & !x.is_nan() { key(x) } else { i32::MIN };
        hi = hi.max(k);
    }
    unkey(hi)
}

/// Smallest and largest of `values` where `mask` holds; `(inf, -inf)` when none does.
pub fn masked_min_max(values: &[f32], mask: &[bool]) -> (f32, f32) {
    let (mut lo, mut hi) = (key(f32::INFINITY), key(f32::NEG_INFINITY));
    for (&x, &m) in values.iter().zip(mask) {
        let ok = m & !x.is_nan();
        let k = key(x);
        lo = lo.min(if ok { k } else { i32::MAX });
        hi = hi.max(if ok { k } else { i32::MIN });
    }
    (unkey(lo), unkey(hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn keys_keep_the_order_of_floats() {
        let xs = [
            f32::NEG_INFINITY,
            -3.5,
            -1e-30,
            -0.0,
            0.0,
            1e-30,
            0.25,
            7.0,
            f32::INFINITY,
        ];
        for w in xs.windows(2) {
            assert!(key(w[0]) <= key(w[1]), "{} {}", w[0], w[1]);
        }
        for x in xs {
            assert_eq!(unkey(key(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn empty_masks_and_nan() {
        assert_eq!(masked_max(&[1.0, 2.0], &[false, false]), f32::NEG_INFINITY);
        assert_eq!(
            masked_min_max(&[1.0, 2.0], &[false, false]),
            (f32::INFINITY, f32::NEG_INFINITY)
        );
        assert_eq!(masked_max(&[f32::NAN, 2.0, 1.0], &[true; 3]), 2.0);
        assert_eq!(
            masked_min_max(&[f32::NAN, 2.0, 1.0], &[true; 3]),
            (1.0, 2.0)
        );
    }

    proptest! {
        #[test]
        fn equals_a_plain_fold(v in proptest::collection::vec(-1e6f32..1e6, 0..40), bits in proptest::collection::vec(any::<bool>(), 40)) {
            let m = &bits[..v.len()];
            let sel = || v.iter().zip(m).filter(|(_, &m)| m).map(|(&x, _)| x);
            prop_assert_eq!(masked_max(&v, m), sel().fold(f32::NEG_INFINITY, f32::max));
            prop_assert_eq!(masked_min_max(&v, m), (sel().fold(f32::INFINITY, f32::min), sel().fold(f32::NEG_INFINITY, f32::max)));
        }
    }
}
