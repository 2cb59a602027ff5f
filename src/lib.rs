//! # msdenoise
//!
//! Mean shift denoising of point-sampled surfaces (Hu, Peng, Forrest), as a
//! library: PCA normals and surface variation as the range (step 1), a mean
//! shift in the joint spatial–range domain (step 2), clustering of similar
//! modes (step 3), and a trilateral filter along the filtered normal (step 4).
//!
//! Module map:
//! - [`core`]: the algorithm on one *region* — a set of points of which the
//!   first `n_interior` are interior and the rest halo. The whole cloud in
//!   memory is the region whose points are all interior.
//! - [`io`]: PLY, XYZ and LAS/LAZ readers and writers that keep every
//!   attribute.
//! - [`job`]: the one driver: file in, file out, in memory or in tiles.
//! - [`ooc`]: the tiled (out-of-core) engine, bit for bit the in-memory result.
//! - [`info`]: what `msdenoise info` says about a file, as a value.
//! - [`look`]: quick-look pictures (top view, cross-section, before/after).
//! - [`progress`]: the progress trait the library reports through.
//! - [`cleanup`]: temporary paths removed on interruption.
//! - [`error`]: typed errors.

// Loops over the three axes index several arrays at once, as the equations
// do; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod cleanup;
pub mod core;
pub mod error;
pub mod info;
pub mod io;
pub mod job;
pub mod look;
pub mod ooc;
pub mod progress;

pub use error::{Error, Result};
