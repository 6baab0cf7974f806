#![no_main]
// The `cdr` target: its body is instructnav_fuzz::streams::cdr (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::streams::cdr(data));
