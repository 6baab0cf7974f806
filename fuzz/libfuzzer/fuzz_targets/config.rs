#![no_main]
// The `config` target: its body is instructnav_fuzz::text::config (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::text::config(data));
