//! See `microgrip_fuzz::checks::command`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| microgrip_fuzz::checks::command(data));
