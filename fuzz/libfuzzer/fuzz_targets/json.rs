#![no_main]
// The `json` target: its body is instructnav_fuzz::text::json (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::text::json(data));
