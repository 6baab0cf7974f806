//! Command implementations behind `main.rs`'s argument parsing.

#[cfg(feature = "sim")]
pub mod bench;
#[cfg(feature = "sim")]
pub mod distil;
pub mod keystore;
#[cfg(feature = "local-models")]
pub mod llm_bench;
pub mod planner;
pub mod replay;
pub mod robot;
#[cfg(feature = "sim")]
pub mod sim;

#[cfg_attr(
    not(any(feature = "sim", feature = "local-models")),
    allow(unused_imports)
)]
pub use instructnav_agent::io::process::{peak_rss_mib, rss_mib};

/// The CPU's model name and the widest int8 instruction set it has, for figures.
#[cfg_attr(not(feature = "sim"), allow(dead_code))]
pub fn cpu_description() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, m)| m.trim().to_string())
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let flags = info
        .lines()
        .find_map(|l| l.strip_prefix("flags"))
        .unwrap_or("");
    let has = |f: &str| flags.split_whitespace().any(|x| x == f);
    let isa = if has("avx512_vnni") {
        "AVX-512 VNNI"
    } else if has("avx_vnni") {
        "AVX-VNNI"
    } else if has("avx2") {
        "AVX2"
    } else {
        "no AVX2"
    };
    format!("{model}, {isa}")
}
