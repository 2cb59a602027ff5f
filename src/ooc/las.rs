//! Memory-mapped LAS (placeholder).
