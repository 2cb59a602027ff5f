//! Uncompressed LAS as the tiled engine's input: [`LasMap`] and
//! [`write_patched`] live in `crate::io::las` (re-exported here for the
//! paths `crate::ooc::las::...`); here the map becomes a [`PointSource`].

pub use crate::io::las::{write_patched, LasMap};

use super::source::{PointSource, CHUNK};
use crate::core::geom::Vec3;
use crate::Result;

impl PointSource for LasMap {
    fn len(&self) -> u64 {
        LasMap::len(self)
    }

    fn for_each_chunk(&self, f: &mut dyn FnMut(u64, &[Vec3]) -> Result<()>) -> Result<()> {
        self.for_each_position_chunk(CHUNK, f)
    }
}
