#![no_main]
// The `remote` target: its body is instructnav_fuzz::text::remote (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::text::remote(data));
