//! Binning: every finite point, in one pass over the source, to the bin its
//! grid cell belongs to (a tile of the first plan), buffered and spilled as
//! zstd level-1 blocks; and reading a bin back, through a small cache of
//! decoded bins.
//!
//! Bins are cut before k is known (k may come from the noise estimate,
//! which runs over the bins), for the largest automatic k; the processing
//! tiles are cut again once k is known and read the bins they overlap
//! ([`super::tiles`], [`super::halo`]).

use super::super::plan::Plan;
use super::super::scan::Scan;
use super::super::source::Input;
use super::super::spill::{codec, Blocks, TempDir};
use super::budget;
use crate::core::geom::{self, Vec3};
use crate::core::Aabb;
use crate::Result;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};

/// Bytes of one binned point: id and local xyz.
pub const RECORD: usize = 32;

/// Points binned by tile of the bin plan.
pub(super) struct Bins {
    blocks: Blocks,
    /// Bounds of each bin's points (local); `None` for an empty bin.
    pub bounds: Vec<Option<Aabb>>,
    counts: Vec<u64>,
    /// Bins decoded lately: a tile's load reads its bins and those around,
    /// and the next tile, its neighbour in the plan, reads most of them again.
    cache: Mutex<BinCache>,
}

/// A decoded bin: ids and local positions.
pub(super) type Decoded = Arc<(Vec<u64>, Vec<Vec3>)>;

/// The last bins decoded, up to a number of points (least recently used
/// out first).
struct BinCache {
    /// Points the cache may hold.
    capacity: usize,
    /// Points it holds.
    held: usize,
    /// Bins held, least recently used first.
    order: VecDeque<usize>,
    map: HashMap<usize, Decoded>,
}

impl BinCache {
    fn new(capacity: usize) -> BinCache {
        BinCache {
            capacity,
            held: 0,
            order: VecDeque::new(),
            map: HashMap::new(),
        }
    }

    /// Bin `t` if held; it becomes the most recently used.
    fn get(&mut self, t: usize) -> Option<Decoded> {
        let d = self.map.get(&t).cloned()?;
        if let Some(at) = self.order.iter().position(|&x| x == t) {
            self.order.remove(at);
        }
        self.order.push_back(t);
        Some(d)
    }

    /// Keeps `d` as bin `t`, dropping the least recently used bins to make
    /// room; a bin larger than the whole cache is not kept.
    fn insert(&mut self, t: usize, d: &Decoded) {
        let n = d.0.len();
        if n > self.capacity || self.map.contains_key(&t) {
            return;
        }
        while self.held + n > self.capacity {
            let Some(old) = self.order.pop_front() else {
                break;
            };
            if let Some(o) = self.map.remove(&old) {
                self.held -= o.0.len();
            }
        }
        self.held += n;
        self.order.push_back(t);
        self.map.insert(t, Arc::clone(d));
    }
}

impl Bins {
    /// Bin: every point of `source` that takes part to its bin of `plan`, in buffers
    /// flushed as blocks (to `temp`, else kept in memory).
    pub fn write(
        source: Input<'_>,
        scan: &Scan,
        plan: &Plan,
        temp: Option<&TempDir>,
        memory: u64,
    ) -> Result<Bins> {
        let nt = plan.tiles.len();
        let blocks = Blocks::new(temp.map(|t| t.path()), "bins", nt)?;
        let buf = budget::bin_buffer_bytes(memory, nt);
        let mut buffers: Vec<Vec<u8>> = vec![Vec::new(); nt];
        let mut bounds: Vec<Option<Aabb>> = vec![None; nt];
        let mut counts = vec![0u64; nt];
        let origin = scan.origin;
        source.for_each_chunk(&mut |start, chunk, takes| {
            for (j, p) in chunk.iter().enumerate() {
                if !takes[j] {
                    continue;
                }
                let l = geom::sub(*p, origin);
                let cell = scan.grid.index(scan.grid.cell_of(l));
                let t = plan.cell_tile[cell] as usize;
                let b = &mut buffers[t];
                if b.capacity() == 0 {
                    b.reserve_exact(buf);
                }
                codec::put_u64(b, start + j as u64);
                for v in l {
                    codec::put_f64(b, v);
                }
                counts[t] += 1;
                let bb = bounds[t].get_or_insert(Aabb { min: l, max: l });
                for a in 0..3 {
                    bb.min[a] = bb.min[a].min(l[a]);
                    bb.max[a] = bb.max[a].max(l[a]);
                }
                if b.len() + RECORD > buf {
                    let full = std::mem::replace(b, Vec::with_capacity(buf));
                    blocks.append(t, full)?;
                }
            }
            Ok(())
        })?;
        for (t, b) in buffers.into_iter().enumerate() {
            if !b.is_empty() {
                blocks.append(t, b)?;
            }
        }
        Ok(Bins {
            blocks,
            bounds,
            counts,
            cache: Mutex::new(BinCache::new(budget::bin_cache_points(memory))),
        })
    }

    /// Bytes binned: (raw, as stored).
    pub fn bytes(&self) -> (u64, u64) {
        (
            self.blocks.raw_bytes.load(Relaxed),
            self.blocks.stored_bytes.load(Relaxed),
        )
    }

    /// The ids and local positions of bin `t`.
    pub fn read(&self, t: usize) -> Result<Decoded> {
        let cached = self.cache.lock().unwrap_or_else(|p| p.into_inner()).get(t);
        if let Some(d) = cached {
            return Ok(d);
        }
        let n = self.counts[t] as usize;
        let mut ids = Vec::with_capacity(n);
        let mut pos = Vec::with_capacity(n);
        for block in self.blocks.read(t)? {
            let mut r = codec::Reader::new(&block);
            while !r.done() {
                ids.push(r.u64());
                pos.push([r.f64(), r.f64(), r.f64()]);
            }
        }
        let d: Decoded = Arc::new((ids, pos));
        self.cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(t, &d);
        Ok(d)
    }

    /// Empties the cache (its memory goes back to the sweeps).
    pub fn forget(&self) {
        let mut c = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        *c = BinCache::new(c.capacity);
    }

    /// Drops the bins themselves, once every region is built: their file
    /// leaves the temp directory before the sweeps' arrays are made.
    pub fn discard(&mut self) -> crate::Result<()> {
        self.forget();
        self.blocks = Blocks::new(None, "bins", 0)?;
        Ok(())
    }
}
