//! The number of threads candle's and our kernels split work into, fixed once per process.
//!
//! candle 0.11.1 looks the count up at every operation (`candle_core::utils::get_num_threads`,
//! and its barrier pool's size). When `RAYON_NUM_THREADS` is unset it counts physical cores by
//! reading and parsing `/proc/cpuinfo` each time (`num_cpus::get_physical`): ~9 000 reads in
//! one `debug llm-bench`, a fifth of a Gemma 3 270M decoding step on 2 cores. [`pin`] resolves
//! the count once and writes it to `RAYON_NUM_THREADS`, after which candle parses an integer;
//! [`count`] is the same number for our own kernels without the environment lookup.
//!
//! Contract: a `RAYON_NUM_THREADS` that is a positive integer is the user's and is kept; an
//! unset, empty, zero or malformed one is replaced by candle's default (physical cores, or the
//! preferred / masked set it detects). Call [`pin`] early in `main`, before other threads
//! start: writing the environment while C code of another thread reads it is not safe. The
//! loaders call it too (for library users); there it is a no-op once `main` has.

use std::sync::OnceLock;

static COUNT: OnceLock<usize> = OnceLock::new();

/// A positive integer thread count, as `RAYON_NUM_THREADS` is read by rayon and candle.
fn parse(v: Option<&str>) -> Option<usize> {
    v.and_then(|s| s.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
}

/// Fixes the thread count (see the module docs) and returns it.
pub fn pin() -> usize {
    *COUNT.get_or_init(|| {
        let set = std::env::var("RAYON_NUM_THREADS").ok();
        if let Some(n) = parse(set.as_deref()) {
            return n;
        }
        let n = candle_core::utils::get_num_threads().max(1);
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        n
    })
}

/// The pinned thread count ([`pin`] on first use).
pub fn count() -> usize {
    pin()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_positive_integers_are_a_count() {
        assert_eq!(parse(Some("3")), Some(3));
        assert_eq!(parse(Some(" 2 ")), Some(2));
        for bad in [
            None,
            Some(""),
            Some("0"),
            Some("-1"),
            Some("two"),
            Some("2.5"),
        ] {
            assert_eq!(parse(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn after_pin_candle_reads_the_same_count_from_the_environment() {
        let n = pin();
        assert!(n >= 1);
        assert_eq!(count(), n);
        assert_eq!(candle_core::utils::get_num_threads(), n);
        assert_eq!(
            parse(std::env::var("RAYON_NUM_THREADS").ok().as_deref()),
            Some(n)
        );
    }
}
