#![no_main]
// The `mcap` target: its body is instructnav_fuzz::streams::mcap (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::streams::mcap(data));
