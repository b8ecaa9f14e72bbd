//! See `microgrip_fuzz::checks::wire`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| microgrip_fuzz::checks::wire(data));
