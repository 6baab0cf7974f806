//! This process's resident memory, from Linux's `/proc/self/status` (`None` elsewhere): what
//! benchmarks and soak runs report.

/// Peak resident memory (VmHWM), MiB.
pub fn peak_rss_mib() -> Option<f64> {
    status_mib("VmHWM:")
}

/// Resident memory now (VmRSS), MiB.
pub fn rss_mib() -> Option<f64> {
    status_mib("VmRSS:")
}

/// The lowest and highest of memory samples (MiB), `None` for none: a soak's band.
pub fn band(samples: &[f64]) -> Option<(f64, f64)> {
    let first = *samples.first()?;
    Some(
        samples
            .iter()
            .fold((first, first), |(lo, hi), &m| (lo.min(m), hi.max(m))),
    )
}

fn status_mib(key: &str) -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = s
        .lines()
        .find_map(|l| l.strip_prefix(key))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    #[test]
    fn resident_memory_is_read_and_the_peak_bounds_it() {
        let now = super::rss_mib().expect("VmRSS on Linux");
        let peak = super::peak_rss_mib().expect("VmHWM on Linux");
        assert!(now > 0.0 && peak >= now, "{now} {peak}");
        assert_eq!(super::band(&[3.0, 1.0, 2.0]), Some((1.0, 3.0)));
        assert_eq!(super::band(&[]), None);
    }
}
