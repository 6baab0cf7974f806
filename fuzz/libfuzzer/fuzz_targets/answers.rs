#![no_main]
// The `answers` target: its body is instructnav_fuzz::text::answers (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::text::answers(data));
