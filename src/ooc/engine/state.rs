//! A region as stored between sweeps ([`RegionState`]) and its codec.
//!
//! Each region's k-NN graph is built once, on the input positions, and
//! stored compressed; every sweep decodes it and takes the current
//! positions from the per-point arrays ([`super::arrays`]). The layout is
//! chosen for zstd's fastest levels: byte planes of small numbers
//! (neighbours as zigzag deltas in a spatially sorted order) are long runs
//! of zeros.

use super::super::spill::codec;
use crate::core::geom::Vec3;
use crate::core::neighbors::KnnGraph;
use crate::core::{Aabb, Region};
use crate::{Error, Result};
use rayon::prelude::*;

/// The loaded box of stored regions: every row's completeness is decided
/// when the region is built and written into its radius (infinite = not
/// complete), so the core's box test only has to pass finite radii.
const UNBOUNDED: Aabb = Aabb {
    min: [-f64::MAX; 3],
    max: [f64::MAX; 3],
};

/// One region as stored between sweeps.
///
/// Stored: the global ids, the interior count, the hop ends and the graph, whose rows the
/// engine has already judged (a trusted row has a finite radius, an
/// untrusted one an infinite radius, and the region's loaded box is
/// [`UNBOUNDED`]), so one flag per row is all the radii say. Not stored: the
/// input positions, which a sweep replaces by the current ones anyway.
pub(super) struct RegionState {
    pub ids: Vec<u64>,
    /// Input positions (local), while the region is being built; empty
    /// when decoded.
    pub pos0: Vec<Vec3>,
    pub n_interior: usize,
    /// `hop_ends[d]`: the points (a prefix) within `d` graph hops of the
    /// interior as built (failed interior points included), so each step
    /// of a sweep runs only as far out as it is read
    /// ([`Region::set_hop_ends`]).
    pub hop_ends: Vec<usize>,
    pub graph: KnnGraph,
}

/// The memory of a region a sweep is done with, which the next region's
/// state decodes into ([`RegionState::decode_into`]): at k = 128 a region's
/// graph is about 100 MB, and fresh memory of that size costs a page fault
/// and a zeroing per page, every region of every sweep.
#[derive(Default)]
pub(super) struct Spare {
    ids: Vec<u64>,
    neighbors: Vec<u32>,
    radius2: Vec<f64>,
}

impl Spare {
    /// The buffers of a region's ids and graph.
    pub fn from_parts(ids: Vec<u64>, graph: KnnGraph) -> Spare {
        Spare {
            ids,
            neighbors: graph.neighbors,
            radius2: graph.radius2,
        }
    }
}

/// Appends `v` as `W` byte planes (all first bytes, then all second bytes,
/// ...): the high bytes of small numbers are runs of zeros that zstd's
/// fastest levels compress to almost nothing.
fn put_planes<const W: usize>(out: &mut Vec<u8>, v: impl ExactSizeIterator<Item = [u8; W]>) {
    let n = v.len();
    let at = out.len();
    out.resize(at + n * W, 0);
    let (_, planes) = out.split_at_mut(at);
    for (i, bytes) in v.enumerate() {
        for (b, &x) in bytes.iter().enumerate() {
            planes[b * n + i] = x;
        }
    }
}

/// The `n` values of `W` byte planes at the front of `buf`.
fn get_planes<const W: usize>(buf: &[u8], n: usize) -> impl Iterator<Item = [u8; W]> + '_ {
    (0..n).map(move |i| std::array::from_fn(|b| buf[b * n + i]))
}

/// The graph's neighbours (rows of `k`) as four byte planes of their
/// zigzag deltas ([`zigzag`]): [`put_planes`] for the graph, row by row so
/// that no index is divided by `k` (a region's graph is tens of millions of
/// entries, encoded once and decoded every sweep).
fn put_neighbor_planes(out: &mut Vec<u8>, neighbors: &[u32], k: usize) {
    let m = neighbors.len();
    let at = out.len();
    out.resize(at + 4 * m, 0);
    if k == 0 {
        return;
    }
    let (p0, rest) = out[at..].split_at_mut(m);
    let (p1, rest) = rest.split_at_mut(m);
    let (p2, p3) = rest.split_at_mut(m);
    let rows = neighbors
        .chunks_exact(k)
        .zip(p0.chunks_exact_mut(k))
        .zip(p1.chunks_exact_mut(k))
        .zip(p2.chunks_exact_mut(k))
        .zip(p3.chunks_exact_mut(k));
    for (i, ((((row, a), b), c), d)) in rows.enumerate() {
        let planes = a
            .iter_mut()
            .zip(b.iter_mut())
            .zip(c.iter_mut())
            .zip(d.iter_mut());
        for (&j, (((a, b), c), d)) in row.iter().zip(planes) {
            [*a, *b, *c, *d] = zigzag(i, j).to_le_bytes();
        }
    }
}

/// The inverse of [`put_neighbor_planes`]: `n` rows of `k` from the front
/// of `buf`, appended to `out`.
fn get_neighbor_planes(buf: &[u8], n: usize, k: usize, out: &mut Vec<u32>) {
    let m = n * k;
    if k == 0 {
        return;
    }
    let (p0, rest) = buf.split_at(m);
    let (p1, rest) = rest.split_at(m);
    let (p2, p3) = rest.split_at(m);
    let rows = p0
        .chunks_exact(k)
        .zip(p1.chunks_exact(k))
        .zip(p2.chunks_exact(k))
        .zip(p3[..m].chunks_exact(k));
    for (i, (((a, b), c), d)) in rows.enumerate() {
        out.extend(
            a.iter()
                .zip(b)
                .zip(c)
                .zip(d)
                .map(|(((&a, &b), &c), &d)| unzigzag(i, u32::from_le_bytes([a, b, c, d]))),
        );
    }
}

/// Neighbour `j` of row `i` as a zigzag delta: rows are in spatial order,
/// so neighbours are near in index and the deltas small.
#[inline]
fn zigzag(i: usize, j: u32) -> u32 {
    let d = j as i64 - i as i64;
    ((d << 1) ^ (d >> 63)) as u32
}

#[inline]
fn unzigzag(i: usize, z: u32) -> u32 {
    let d = (z >> 1) as i64 ^ -((z & 1) as i64);
    (i as i64 + d) as u32
}

impl RegionState {
    /// A region state from loaded points and their graph, in the local
    /// order `order` (new → old); the first `n_interior` of the new order
    /// are interior.
    /// The order must keep every hop ring in place: it may only reorder
    /// the points within `hop_ends[0]` (the interior as built).
    pub fn permuted(
        ids: Vec<u64>,
        pos: Vec<Vec3>,
        graph: KnnGraph,
        order: &[u32],
        n_interior: usize,
        hop_ends: Vec<usize>,
    ) -> RegionState {
        let n = order.len();
        let mut inv = vec![0u32; n];
        for (new, &old) in order.iter().enumerate() {
            inv[old as usize] = new as u32;
        }
        let k = graph.k;
        let mut neighbors = vec![0u32; n * k];
        if k > 0 {
            neighbors
                .par_chunks_mut(k)
                .zip(order.par_iter())
                .for_each(|(row, &old)| {
                    for (x, &j) in row.iter_mut().zip(graph.of(old as usize)) {
                        *x = inv[j as usize];
                    }
                });
        }
        let radius2 = order.iter().map(|&o| graph.radius2[o as usize]).collect();
        RegionState {
            ids: order.iter().map(|&o| ids[o as usize]).collect(),
            pos0: order.iter().map(|&o| pos[o as usize]).collect(),
            n_interior,
            hop_ends,
            graph: KnnGraph {
                k,
                neighbors,
                radius2,
            },
        }
    }

    #[cfg(test)]
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::new();
        self.encode_into(&mut b);
        b
    }

    /// The stored bytes of the state into `b` (emptied first; its memory
    /// reused: see [`Spare`]).
    pub fn encode_into(&self, b: &mut Vec<u8>) {
        let n = self.ids.len();
        let k = self.graph.k;
        let head = 32 + 8 * self.hop_ends.len();
        b.clear();
        b.reserve(head + n * (9 + 4 * k));
        codec::put_u64(b, n as u64);
        codec::put_u64(b, self.n_interior as u64);
        codec::put_u64(b, k as u64);
        codec::put_u64(b, self.hop_ends.len() as u64);
        for &e in &self.hop_ends {
            codec::put_u64(b, e as u64);
        }
        put_planes(b, self.ids.iter().map(|id| id.to_le_bytes()));
        b.extend(self.graph.radius2.iter().map(|r| r.is_finite() as u8));
        put_neighbor_planes(b, &self.graph.neighbors, k);
    }

    #[cfg(test)]
    pub fn decode(buf: &[u8]) -> Result<RegionState> {
        RegionState::decode_into(buf, Spare::default())
    }

    /// The points and the k of a stored state, from its head (zeros when
    /// it is too short to have one; decoding then says it is corrupt).
    pub fn size_of(buf: &[u8]) -> (usize, usize) {
        if buf.len() < 32 {
            return (0, 0);
        }
        let mut r = codec::Reader::new(buf);
        let n = r.u64() as usize;
        let _interior = r.u64();
        (n, r.u64() as usize)
    }

    /// [`RegionState::decode`] into the memory of a region done with.
    pub fn decode_into(buf: &[u8], spare: Spare) -> Result<RegionState> {
        let bad = || Error::InvalidParameter {
            name: "tmp-dir",
            what: "a region state file in the temp directory is corrupt".into(),
        };
        if buf.len() < 32 {
            return Err(bad());
        }
        let mut r = codec::Reader::new(buf);
        let n = r.u64() as usize;
        let n_interior = r.u64() as usize;
        let k = r.u64() as usize;
        let rings = r.u64() as usize;
        let head = rings
            .checked_mul(8)
            .and_then(|x| x.checked_add(32))
            .filter(|&h| h <= buf.len())
            .ok_or_else(bad)?;
        let hop_ends: Vec<usize> = (0..rings).map(|_| r.u64() as usize).collect();
        let need = n
            .checked_mul(9 + 4 * k)
            .and_then(|x| x.checked_add(head))
            .ok_or_else(bad)?;
        let ordered = hop_ends.windows(2).all(|w| w[0] <= w[1]);
        if buf.len() != need
            || n_interior > n
            || !ordered
            || hop_ends.last().is_some_and(|&e| e > n)
        {
            return Err(bad());
        }
        let Spare {
            mut ids,
            mut neighbors,
            mut radius2,
        } = spare;
        // Exactly, and fallibly: the spare's buffers are as large as the
        // largest region they held, and growing them by doubling would
        // take up to twice a region's graph past its lease.
        let short = || Error::OutOfMemory {
            what: format!("decoding a stored region of {n} points and k = {k}"),
        };
        ids.clear();
        neighbors.clear();
        radius2.clear();
        ids.try_reserve_exact(n).map_err(|_| short())?;
        radius2.try_reserve_exact(n).map_err(|_| short())?;
        neighbors.try_reserve_exact(n * k).map_err(|_| short())?;
        let body = &buf[head..];
        ids.extend(get_planes(body, n).map(u64::from_le_bytes));
        let body = &body[8 * n..];
        radius2.extend(
            body[..n]
                .iter()
                .map(|&f| if f != 0 { 0.0 } else { f64::INFINITY }),
        );
        let body = &body[n..];
        get_neighbor_planes(body, n, k, &mut neighbors);
        if neighbors.iter().any(|&j| j as usize >= n) {
            return Err(bad());
        }
        Ok(RegionState {
            ids,
            pos0: Vec::new(),
            n_interior,
            hop_ends,
            graph: KnnGraph {
                k,
                neighbors,
                radius2,
            },
        })
    }

    /// The core's region over the state at the given positions (local
    /// order), consuming the state.
    pub fn into_region(self, positions: Vec<Vec3>) -> Region {
        let mut r = Region::with_graph(
            positions,
            self.ids,
            self.n_interior,
            Some(UNBOUNDED),
            self.graph,
        );
        r.set_hop_ends(self.hop_ends);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> RegionState {
        // Three points, k = 2; the last row untrusted (infinite radius).
        RegionState {
            ids: vec![7, 1 << 40, 3],
            pos0: vec![[0.0; 3]; 3],
            n_interior: 2,
            hop_ends: vec![2, 3],
            graph: KnnGraph {
                k: 2,
                neighbors: vec![1, 2, 0, 2, 1, 0],
                radius2: vec![0.5, 2.0, f64::INFINITY],
            },
        }
    }

    #[test]
    fn a_state_decodes_to_what_was_encoded_but_positions_and_radii() {
        let st = sample();
        let back = RegionState::decode(&st.encode()).unwrap();
        assert_eq!(back.ids, st.ids);
        assert_eq!(back.n_interior, st.n_interior);
        assert_eq!(back.hop_ends, st.hop_ends);
        assert_eq!(back.graph.k, st.graph.k);
        assert_eq!(back.graph.neighbors, st.graph.neighbors);
        // Radii keep only whether the row is trusted.
        assert_eq!(back.graph.radius2, vec![0.0, 0.0, f64::INFINITY]);
        assert!(back.pos0.is_empty());
    }

    #[test]
    fn corrupt_states_are_errors() {
        let bytes = sample().encode();
        assert!(RegionState::decode(&bytes[..bytes.len() - 1]).is_err());
        assert!(RegionState::decode(&bytes[..10]).is_err());
        // A neighbour index past the region.
        let mut bad = bytes.clone();
        let last = bad.len() - 1;
        bad[last] = 0xff;
        assert!(RegionState::decode(&bad).is_err());
    }

    #[test]
    fn permuting_keeps_every_edge() {
        let st = sample();
        let order = [2u32, 0, 1];
        let p = RegionState::permuted(
            st.ids.clone(),
            vec![[0.0; 3], [1.0; 3], [2.0; 3]],
            st.graph.clone(),
            &order,
            1,
            st.hop_ends.clone(),
        );
        assert_eq!(p.ids, vec![3, 7, 1 << 40]);
        assert_eq!(p.pos0, vec![[2.0; 3], [0.0; 3], [1.0; 3]]);
        for (new, &old) in order.iter().enumerate() {
            let ids_now: Vec<u64> = p.graph.of(new).iter().map(|&j| p.ids[j as usize]).collect();
            let ids_then: Vec<u64> = st
                .graph
                .of(old as usize)
                .iter()
                .map(|&j| st.ids[j as usize])
                .collect();
            assert_eq!(ids_now, ids_then);
            assert_eq!(p.graph.radius2[new], st.graph.radius2[old as usize]);
        }
    }
}
