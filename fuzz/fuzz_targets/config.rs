//! See `microgrip_fuzz::checks::config`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| microgrip_fuzz::checks::config(data));
