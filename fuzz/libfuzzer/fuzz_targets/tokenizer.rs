#![no_main]
// The `tokenizer` target: its body is instructnav_fuzz::models::tokenizer (also run on stable by fuzz/tests).
libfuzzer_sys::fuzz_target!(
    init: instructnav_fuzz::models::tokenizer_init(),
    |data: &[u8]| instructnav_fuzz::models::tokenizer(data)
);
