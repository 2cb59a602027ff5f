//! # msdenoise-tools
//!
//! Test data and ground-truth evaluation for the `msdenoise` point-cloud
//! denoiser, kept independent of the root crate's algorithm so that the
//! measurements are a real check:
//!
//! - [`rng`]: a small seeded generator (xoshiro256++, Box–Muller normals), so
//!   a seed gives the same cloud on every platform and release.
//! - [`mesh`]: triangle meshes, OFF reading and writing, the unit-box
//!   transform, sharp-edge detection.
//! - [`shapes`]: analytic test shapes (plane, sphere, cube, terrain), each
//!   with a ground-truth triangle mesh.
//! - [`hard_shapes`]: shapes finer than a default neighbourhood (thin
//!   plate, fin, organic relief), as ground-truth meshes.
//! - [`sample`]: area-uniform sampling of a mesh.
//! - [`ply`]: a minimal PLY writer (binary, doubles) and a general reader.
//! - [`geom`]: exact closest points on triangles and segments.
//! - [`bvh`]: a bounding-volume hierarchy for exact nearest-primitive queries.
//! - [`eigen`]: a Jacobi eigen solver for symmetric 3×3 matrices, PCA normals.
//! - [`metrics`]: the figures `msdenoise-eval` reports.
//! - [`scene`]: a synthetic airborne LiDAR scene with ground truth per point.
//! - [`tiles`]: a LAS/LAZ file split into a grid of tiles (catalog tests).

pub mod bvh;
pub mod eigen;
pub mod geom;
pub mod hard_shapes;
pub mod mesh;
pub mod metrics;
pub mod ply;
pub mod rng;
pub mod sample;
pub mod scene;
pub mod shapes;
pub mod tiles;
