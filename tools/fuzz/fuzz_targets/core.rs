//! Fuzz target: `msdenoise::core::denoise` on a small point set and
//! parameters decoded from the bytes (see `decode.rs`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| msdenoise_fuzz::check_core(data));
