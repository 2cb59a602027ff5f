//! Fuzz target: `msdenoise::io::read` on arbitrary bytes as a `.ply` file,
//! and a same-format write back of whatever it accepts.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| msdenoise_fuzz::check_io("ply", data));
