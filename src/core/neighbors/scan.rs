//! The inner loop of a block of queries: the squared distances of the
//! block's shared candidates to one query, and the sort keys of those
//! within a threshold, packed to the front.
//!
//! It runs once per query over every shared candidate, so it is most of a
//! block's work. The AVX2 build (`scan/avx2.rs`) does four candidates per
//! step and packs the kept keys with one permutation, where the portable
//! loop here spends about 20 instructions per candidate. Both compute each
//! distance by the same IEEE operations in the same order (no fused
//! multiply-add), so they give the same bits and keep the same candidates.
//!
//! Then the kept keys are sorted ([`sort_distinct`]): by a comparison sort,
//! by rank on AVX2 (`scan/avx2.rs`), or by a sorting network on AVX-512
//! (`scan/avx512.rs`), all exact on integers.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

use super::{sort_key, Block};
use crate::core::geom::Vec3;
use crate::core::simd::Isa;

/// Writes `b.d2` (the squared distance of every candidate to `q`) and, into
/// `keys[..m]`, the [`sort_key`]s of the candidates within `t` other than
/// the query `i` itself, in candidate order; returns `m`. `keys` must be
/// longer than the block by at least [`KEYS_SLACK`].
pub(super) fn scan(isa: Isa, b: &mut Block, q: Vec3, i: u32, t: f64, keys: &mut [u64]) -> usize {
    assert!(keys.len() >= b.x.len() + KEYS_SLACK);
    match isa {
        // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only ever detected (or
        // listed as available) on a CPU that has AVX2; `keys` has the room
        // checked above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::scan(b, q, i, t, keys) },
        _ => scan_from(b, q, i, t, keys, 0, 0),
    }
}

/// Room the vector path needs past the last key: it stores whole registers.
pub(super) const KEYS_SLACK: usize = 4;

/// The portable loop over candidates `from..`, appending to `keys[m..]`.
#[inline(always)]
pub(super) fn scan_from(
    b: &mut Block,
    q: Vec3,
    i: u32,
    t: f64,
    keys: &mut [u64],
    from: usize,
    mut m: usize,
) -> usize {
    let cols = b.x[from..].iter().zip(&b.y[from..]).zip(&b.z[from..]);
    for (d2, ((&x, &y), &z)) in b.d2[from..].iter_mut().zip(cols) {
        let (dx, dy, dz) = (x - q[0], y - q[1], z - q[2]);
        *d2 = dx * dx + dy * dy + dz * dz;
    }
    for (j, (&d2, &l)) in b.d2.iter().zip(&b.local).enumerate().skip(from) {
        keys[m] = sort_key(d2, j);
        m += (d2 <= t && l != i) as usize;
    }
    m
}

/// Up to this many keys, [`sort_distinct`] sorts by rank on a CPU with
/// AVX2 but not AVX-512 (which takes the network instead). Its cost grows
/// with the square of the count, a comparison sort's with a branch
/// mispredicted at about every other comparison. (The graph at k = 12 of a
/// 200 000-point noisy sphere, one thread, best of 12 alternating runs:
/// 0.178 s with `sort_unstable`, 0.139 s by rank. A limit of 96, which
/// took in the lists of about 85 keys at k = 68, made that graph slower.)
pub(super) const RANK_SORT_MAX: usize = 32;

/// Sorts `keys` ascending. They must be distinct and below 2^63 (the
/// [`sort_key`]s of one list are: each holds its own position, and a
/// non-negative distance leaves the top bit clear). `padded` is scratch.
///
/// With AVX-512 even short lists go to the network, in as few registers as
/// they fill (k = 12 keeps about 16 keys, two registers): the 1 M-point
/// sphere's graph at k = 12, one thread, 40 runs alternating in one
/// process, min 0.527 → 0.490 s and median 0.625 → 0.588 s against the rank
/// sort; at k = 24 (200 000 points) 0.125 → 0.115 s and 0.158 → 0.132 s.
pub(super) fn sort_distinct(isa: Isa, keys: &mut [u64], padded: &mut Vec<u64>) {
    match sorter(isa, keys.len()) {
        // SAFETY: `sorter` picks the network only for `Isa::Avx512`, which
        // is only ever detected (or listed as available) on a CPU that has
        // AVX-512F.
        #[cfg(target_arch = "x86_64")]
        Sorter::Network => unsafe { avx512::sort(keys) },
        // SAFETY: `sorter` picks the rank sort only for `Isa::Avx2` and
        // `Isa::Avx512`, which are only ever detected (or listed as
        // available) on a CPU that has AVX2.
        #[cfg(target_arch = "x86_64")]
        Sorter::Rank => unsafe { avx2::rank_sort(keys, padded) },
        Sorter::Comparison => keys.sort_unstable(),
    }
}

/// Whether [`sort_distinct`] sorts `len` keys with no branch on the data
/// (by rank, or by a network on AVX-512): then sorting all of a query's
/// candidates costs less than selecting the k smallest first.
pub(super) fn sorts_without_branches(isa: Isa, len: usize) -> bool {
    sorter(isa, len) != Sorter::Comparison
}

/// How [`sort_distinct`] sorts a list.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sorter {
    /// The network of `scan/avx512.rs`, on AVX-512: every list it takes.
    #[cfg(target_arch = "x86_64")]
    Network,
    /// By rank (`scan/avx2.rs`), on AVX2 but not AVX-512.
    #[cfg(target_arch = "x86_64")]
    Rank,
    /// `sort_unstable`.
    Comparison,
}

/// The sort [`sort_distinct`] gives `len` keys on `isa`.
#[inline(always)]
fn sorter(isa: Isa, len: usize) -> Sorter {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 if len <= avx512::NETWORK_MAX => Sorter::Network,
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 if len <= RANK_SORT_MAX => Sorter::Rank,
        _ => Sorter::Comparison,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::simd::isas_under_test;

    #[test]
    fn every_path_sorts_distinct_keys() {
        // Lengths around multiples of four and the rank-sort limit, keys
        // up to 2^63 - 2 (the largest a sort key can be).
        let mut bits = crate::core::test_rng::bits(5);
        let mut padded = Vec::new();
        for n in [0usize, 1, 2, 3, 4, 5, 7, 16, 17, 31, 32, 33, 200] {
            let mut keys: Vec<u64> = (0..n)
                .map(|j| (bits() >> 1) & !super::super::IDX_MASK | j as u64)
                .collect();
            if n > 1 {
                keys[1] = (i64::MAX as u64 - 1) & !super::super::IDX_MASK | 1;
            }
            let mut want = keys.clone();
            want.sort_unstable();
            // `Isa::Avx2` sorts up to RANK_SORT_MAX keys by rank,
            // `Isa::Avx512` up to 128 by the network.
            for isa in isas_under_test() {
                let mut got = keys.clone();
                sort_distinct(isa, &mut got, &mut padded);
                assert_eq!(got, want, "{isa:?} n={n}");
            }
        }
    }

    #[test]
    fn every_path_keeps_the_same_keys_and_distances() {
        // Lengths around multiples of four, the query among the candidates
        // or not, thresholds that keep none, some, all, or tie exactly.
        let mut rnd = crate::core::test_rng::unit(11);
        for n in [0usize, 1, 3, 4, 5, 8, 13, 64, 67] {
            let mut b = Block::default();
            let pts: Vec<Vec3> = (0..n).map(|_| [rnd(), rnd(), rnd()]).collect();
            let items: Vec<u32> = (0..n as u32).map(|v| v * 3).collect();
            let mut all = vec![[0.0; 3]; 3 * n.max(1)];
            for (&it, p) in items.iter().zip(&pts) {
                all[it as usize] = *p;
            }
            let ids: Vec<u64> = (0..all.len() as u64).collect();
            b.fill(n, items.iter().copied(), &all, &ids);
            let q = [0.5, 0.5, 0.5];
            let exact = pts.first().map_or(0.0, |p| {
                (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum::<f64>()
            });
            for t in [-1.0, 0.1, 0.3, exact, 10.0, f64::INFINITY] {
                for me in [0u32, 3, 7] {
                    let mut want = None;
                    for isa in isas_under_test() {
                        let mut keys = vec![0u64; n + KEYS_SLACK];
                        let m = scan(isa, &mut b, q, me, t, &mut keys);
                        let got = (keys[..m].to_vec(), b.d2.clone());
                        match &want {
                            None => want = Some(got),
                            Some(w) => assert_eq!(&got, w, "{isa:?} n={n} t={t}"),
                        }
                    }
                    let (keys, d2) = want.unwrap();
                    let brute: Vec<u64> = (0..n)
                        .filter(|&j| d2[j] <= t && items[j] != me)
                        .map(|j| sort_key(d2[j], j))
                        .collect();
                    assert_eq!(keys, brute, "n={n} t={t}");
                }
            }
        }
    }
}
