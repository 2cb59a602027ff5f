//! The inner loop of a block of queries: the squared distances of the
//! block's shared candidates to one query, and the sort keys of those
//! within a threshold, packed to the front.
//!
//! It runs once per query over every shared candidate, so it is most of a
//! block's work. The AVX2 build does four candidates per step and packs the
//! kept keys with one permutation, where the portable loop spends about 20
//! instructions per candidate. Both compute each distance by the same IEEE
//! operations in the same order (no fused multiply-add), so they give the
//! same bits and keep the same candidates.

use super::bitonic::{self, NETWORK_MAX};
use super::{sort_key, Block};
use crate::core::geom::{Isa, Vec3};

/// Writes `b.d2` (the squared distance of every candidate to `q`) and, into
/// `keys[..m]`, the [`sort_key`]s of the candidates within `t` other than
/// the query `i` itself, in candidate order; returns `m`. `keys` must be
/// longer than the block by at least [`KEYS_SLACK`].
pub(super) fn scan(isa: Isa, b: &mut Block, q: Vec3, i: u32, t: f64, keys: &mut [u64]) -> usize {
    assert!(keys.len() >= b.x.len() + KEYS_SLACK);
    match isa {
        // SAFETY: `Isa::Avx2` is only ever detected (or listed as
        // available) on a CPU that has AVX2; `keys` has the room checked
        // above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { scan_avx2(b, q, i, t, keys) },
        _ => scan_from(b, q, i, t, keys, 0, 0),
    }
}

/// Room the vector path needs past the last key: it stores whole registers.
pub(super) const KEYS_SLACK: usize = 4;

/// The portable loop over candidates `from..`, appending to `keys[m..]`.
#[inline(always)]
fn scan_from(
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

/// For each 4-bit mask of kept lanes, the 32-bit lane indices that move the
/// kept 64-bit lanes to the front, in order.
#[cfg(target_arch = "x86_64")]
const PACK: [[u32; 8]; 16] = {
    let mut table = [[0u32; 8]; 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut lane, mut out) = (0, 0);
        while lane < 4 {
            if mask & (1 << lane) != 0 {
                table[mask][2 * out] = 2 * lane as u32;
                table[mask][2 * out + 1] = 2 * lane as u32 + 1;
                out += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    table
};

/// [`scan`] four candidates at a time.
///
/// # Safety
/// The CPU must have AVX2, and `keys.len() >= b.x.len() + KEYS_SLACK`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scan_avx2(b: &mut Block, q: Vec3, i: u32, t: f64, keys: &mut [u64]) -> usize {
    use std::arch::x86_64::*;
    let n = b.x.len();
    let (x, y, z, local) = (b.x.as_ptr(), b.y.as_ptr(), b.z.as_ptr(), b.local.as_ptr());
    let (d2_out, keys_out) = (b.d2.as_mut_ptr(), keys.as_mut_ptr());
    let (qx, qy, qz) = (
        _mm256_set1_pd(q[0]),
        _mm256_set1_pd(q[1]),
        _mm256_set1_pd(q[2]),
    );
    let tv = _mm256_set1_pd(t);
    let me = _mm_set1_epi32(i as i32);
    let high = _mm256_set1_epi64x(!super::IDX_MASK as i64);
    let mut pos = _mm256_setr_epi64x(0, 1, 2, 3);
    let four = _mm256_set1_epi64x(4);
    let (mut j, mut m) = (0, 0);
    while j + 4 <= n {
        // SAFETY: lanes j..j + 4 are inside every column (j + 4 <= n), and
        // the store at keys[m..m + 4] is inside `keys` (m <= j and
        // keys.len() >= n + 4).
        unsafe {
            let dx = _mm256_sub_pd(_mm256_loadu_pd(x.add(j)), qx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(y.add(j)), qy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(z.add(j)), qz);
            let d2 = crate::core::geom::dot3_pd([dx, dy, dz], [dx, dy, dz]);
            _mm256_storeu_pd(d2_out.add(j), d2);
            let inside = _mm256_cmp_pd::<_CMP_LE_OQ>(d2, tv);
            let l = _mm_loadu_si128(local.add(j) as *const __m128i);
            let is_me = _mm256_castsi256_pd(_mm256_cvtepi32_epi64(_mm_cmpeq_epi32(l, me)));
            let kept = _mm256_movemask_pd(_mm256_andnot_pd(is_me, inside)) as usize;
            let key = _mm256_or_si256(_mm256_and_si256(_mm256_castpd_si256(d2), high), pos);
            let order = _mm256_loadu_si256(PACK[kept].as_ptr() as *const __m256i);
            let packed = _mm256_permutevar8x32_epi32(key, order);
            _mm256_storeu_si256(keys_out.add(m) as *mut __m256i, packed);
            m += kept.count_ones() as usize;
        }
        pos = _mm256_add_epi64(pos, four);
        j += 4;
    }
    scan_from(b, q, i, t, keys, j, m)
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
        // SAFETY: `sorter` picks the network only where
        // `bitonic::available` has checked the CPU.
        #[cfg(target_arch = "x86_64")]
        Sorter::Network => unsafe { bitonic::sort(keys) },
        // SAFETY: `sorter` picks the rank sort only for `Isa::Avx2`, which
        // is only ever detected (or listed as available) on a CPU that has
        // AVX2.
        #[cfg(target_arch = "x86_64")]
        Sorter::Rank => unsafe { rank_sort_avx2(keys, padded) },
        _ => keys.sort_unstable(),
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
    /// [`bitonic::sort`], on a CPU with AVX-512: every list it takes.
    Network,
    /// [`rank_sort_avx2`], on a CPU with AVX2 but not AVX-512.
    Rank,
    /// `sort_unstable`.
    Comparison,
}

/// The sort [`sort_distinct`] gives `len` keys on `isa`.
#[inline(always)]
fn sorter(isa: Isa, len: usize) -> Sorter {
    if isa != Isa::Avx2 {
        Sorter::Comparison
    } else if len <= NETWORK_MAX && bitonic::available() {
        Sorter::Network
    } else if len <= RANK_SORT_MAX {
        Sorter::Rank
    } else {
        Sorter::Comparison
    }
}

/// [`sort_distinct`] by counting, for each key, the keys below it (four
/// comparisons per instruction, no branch on the data) and storing it at
/// that rank: the ranks of distinct keys are a permutation.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rank_sort_avx2(keys: &mut [u64], padded: &mut Vec<u64>) {
    use std::arch::x86_64::*;
    let n = keys.len();
    let quads = n.div_ceil(4);
    // Padding no key is above (every key is at most i64::MAX).
    padded.clear();
    padded.extend_from_slice(keys);
    padded.resize(4 * quads, i64::MAX as u64);
    for &key in padded[..n].iter() {
        let k = _mm256_set1_epi64x(key as i64);
        let mut below = _mm256_setzero_si256();
        for quad in padded.chunks_exact(4) {
            // SAFETY: four u64 of a chunk of four.
            let q = unsafe { _mm256_loadu_si256(quad.as_ptr() as *const __m256i) };
            // Each lane below `key` adds -1 (all bits set), subtracted.
            below = _mm256_sub_epi64(below, _mm256_cmpgt_epi64(k, q));
        }
        let two = _mm_add_epi64(
            _mm256_castsi256_si128(below),
            _mm256_extracti128_si256::<1>(below),
        );
        let rank = _mm_cvtsi128_si64(_mm_add_epi64(two, _mm_unpackhi_epi64(two, two)));
        keys[rank as usize] = key;
    }
    // Equal keys would have shared a rank and left a slot stale.
    debug_assert!(keys.windows(2).all(|w| w[0] < w[1]), "distinct keys");
}

#[cfg(test)]
mod tests {
    use super::*;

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
            for isa in Isa::available() {
                let mut got = keys.clone();
                sort_distinct(isa, &mut got, &mut padded);
                assert_eq!(got, want, "{isa:?} n={n}");
            }
            // The rank sort, which `sort_distinct` leaves aside on a CPU
            // with AVX-512.
            #[cfg(target_arch = "x86_64")]
            if n <= RANK_SORT_MAX && Isa::available().contains(&Isa::Avx2) {
                let mut got = keys.clone();
                // SAFETY: the CPU has AVX2.
                unsafe { rank_sort_avx2(&mut got, &mut padded) };
                assert_eq!(got, want, "rank sort n={n}");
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
                    for isa in Isa::available() {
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
