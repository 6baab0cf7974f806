#![no_main]
// The `gguf` target: its body is instructnav_fuzz::models::gguf (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::models::gguf(data));
