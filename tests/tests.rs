//! The integration tests, in one binary: each file of `tests/` is a module
//! of it (`cli::…`, `ooc_io::…`), so the library and the test dependencies
//! are linked once, not once per file. Run one module with
//! `cargo test --test integration cli::`.
//!
//! None of them passes by skipping: a test that needs something the
//! machine lacks (an instruction set beyond the baseline, say) fails and
//! says what is missing.

mod common;

mod catalog;
mod cli;
mod core_invariants;
mod core_quality;
mod disk_full;
mod io_roundtrip;
mod isa;
mod lidar;
mod look;
mod memory_limit;
mod ooc_cli;
mod ooc_identity;
mod ooc_io;
mod ooc_las;
mod ooc_laz;
mod points;
mod prop_core;
mod prop_io;
mod signals;
