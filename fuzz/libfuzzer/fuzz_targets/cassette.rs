#![no_main]
// The `cassette` target: its body is instructnav_fuzz::text::cassette (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(|data: &[u8]| instructnav_fuzz::text::cassette(data));
