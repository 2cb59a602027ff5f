//! The cross-tile label merge: segment labels of the whole cloud from the
//! regions' own.
//!
//! Within a region a label is the smallest global id of a component in that
//! region's view. Every edge of the whole-cloud mode-similarity graph is
//! seen in the region where its first point is interior; two regions'
//! components that share a point are the same segment. So the last sweep
//! stores each interior point's label in its region and, for each halo
//! point, a pair (its id, its label here) ([`PairWriter`]); the merge then
//! unites, for each pair, the label here with the label the point's owner
//! gave it, in a union-find over labels that keeps the smallest as root
//! ([`LabelSets`]). The root of a point's label is the smallest id of its
//! whole-cloud component: the label the in-memory path gives.

use super::super::spill::{codec, Blocks};
use crate::Result;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::Path;

/// Disjoint sets of labels (a union-find over `u64` labels), in the spirit
/// of PDAL's `DisjointSet`: the root of a set is its smallest label (so the
/// result does not depend on the order of the unions), and finding a root
/// compresses the path to it. Only labels that were united with a smaller
/// one are held: a label never seen is its own root.
#[derive(Debug, Default)]
pub struct LabelSets {
    /// Each held label's parent, a smaller label.
    parent: HashMap<u64, u64>,
}

impl LabelSets {
    /// The root (smallest label) of `a`'s set; every label on the way
    /// points to it afterwards.
    pub fn find(&mut self, mut a: u64) -> u64 {
        let mut path = Vec::new();
        while let Some(&p) = self.parent.get(&a) {
            if p == a {
                break;
            }
            path.push(a);
            a = p;
        }
        for x in path {
            self.parent.insert(x, a);
        }
        a
    }

    /// Unites the sets of `a` and `b`; the smaller root becomes the root.
    pub fn union(&mut self, a: u64, b: u64) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            self.parent.insert(hi, lo);
        }
    }

    /// Points every held label straight at its root, so that [`root`]
    /// is one lookup (and can be shared between threads).
    ///
    /// [`root`]: LabelSets::root
    pub fn flatten(&mut self) {
        let keys: Vec<u64> = self.parent.keys().copied().collect();
        for key in keys {
            self.find(key);
        }
    }

    /// The root of `a`'s set, after [`LabelSets::flatten`].
    pub fn root(&self, a: u64) -> u64 {
        self.parent.get(&a).copied().unwrap_or(a)
    }

    pub fn is_empty(&self) -> bool {
        self.parent.is_empty()
    }
}

/// The (id, label here) pairs of halo points, spilled by the last sweep.
pub(super) struct LabelPairs {
    blocks: Blocks,
}

impl LabelPairs {
    /// Pairs stored in `dir`, else in memory.
    pub fn new(dir: Option<&Path>) -> Result<LabelPairs> {
        Ok(LabelPairs {
            blocks: Blocks::new(dir, "pairs", 1)?,
        })
    }

    pub fn writer(&self) -> PairWriter<'_> {
        PairWriter {
            blocks: &self.blocks,
            buf: Vec::new(),
        }
    }

    /// The merge: `labels` holds each point's label in its own region; on
    /// return, the root of that label over all pairs. The pairs are
    /// dropped.
    pub fn merge_into(&self, labels: &mut [u64]) -> Result<()> {
        let mut sets = LabelSets::default();
        self.blocks.for_each_block(0, |block| {
            let mut r = codec::Reader::new(block);
            while !r.done() {
                let id = r.u64();
                let here = r.u64();
                sets.union(here, labels[id as usize]);
            }
            Ok(())
        })?;
        self.blocks.clear(0)?;
        if !sets.is_empty() {
            // Flattened once, the per-point lookups are single steps.
            sets.flatten();
            labels.par_iter_mut().for_each(|l| *l = sets.root(*l));
        }
        Ok(())
    }
}

/// Buffers pairs and spills them a MiB at a time.
pub(super) struct PairWriter<'p> {
    blocks: &'p Blocks,
    buf: Vec<u8>,
}

impl PairWriter<'_> {
    /// Halo point `id` has label `label` in the region at hand.
    pub fn add(&mut self, id: u64, label: u64) {
        codec::put_u64(&mut self.buf, id);
        codec::put_u64(&mut self.buf, label);
    }

    /// At a region's end: spills the buffer once it holds a MiB.
    pub fn end_region(&mut self) -> Result<()> {
        if self.buf.len() >= 1 << 20 {
            self.blocks.append(0, std::mem::take(&mut self.buf))?;
        }
        Ok(())
    }

    /// Spills what is left.
    pub fn finish(self) -> Result<()> {
        if !self.buf.is_empty() {
            self.blocks.append(0, self.buf)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_is_the_smallest_label_whatever_the_order_of_unions() {
        let pairs = [(9, 4), (4, 7), (12, 9), (30, 31), (7, 2), (31, 12)];
        for rotate in 0..pairs.len() {
            let mut sets = LabelSets::default();
            let mut order = pairs.to_vec();
            order.rotate_left(rotate);
            for &(a, b) in &order {
                sets.union(a, b);
            }
            sets.flatten();
            for l in [2, 4, 7, 9, 12, 30, 31] {
                assert_eq!(sets.root(l), 2, "label {l}, rotation {rotate}");
            }
            // Labels never united are their own roots.
            assert_eq!(sets.root(5), 5);
        }
    }

    #[test]
    fn separate_sets_keep_their_own_roots() {
        let mut sets = LabelSets::default();
        sets.union(10, 3);
        sets.union(8, 6);
        sets.union(8, 10);
        sets.union(20, 21);
        assert_eq!(sets.find(6), 3);
        assert_eq!(sets.find(21), 20);
        sets.flatten();
        assert_eq!(sets.root(10), 3);
        assert_eq!(sets.root(21), 20);
    }

    #[test]
    fn merging_pairs_gives_every_point_its_components_smallest_label() {
        // Points 0..6; two regions: {0, 1, 2} labelled 0, {3, 4, 5}
        // labelled 3; region 2 saw points 2 and 3 in one component it
        // labelled 2 (its smallest id there).
        let pairs = LabelPairs::new(None).unwrap();
        let mut w = pairs.writer();
        w.add(2, 2);
        w.add(3, 2);
        w.end_region().unwrap();
        w.finish().unwrap();
        let mut labels = vec![0, 0, 0, 3, 3, 3];
        pairs.merge_into(&mut labels).unwrap();
        assert_eq!(labels, vec![0; 6]);
    }
}
