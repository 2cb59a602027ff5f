//! The block scan and the rank sort on AVX2: four candidates' distances
//! per step, with the bits of the portable [`scan_from`](super::scan_from);
//! keys sorted by counting the keys below each, four comparisons per
//! instruction.

use crate::core::geom::Vec3;
use crate::core::neighbors::{Block, IDX_MASK};
use crate::core::simd::avx2::dot3_pd;
use std::arch::x86_64::*;

/// For each 4-bit mask of kept lanes, the 32-bit lane indices that move the
/// kept 64-bit lanes to the front, in order.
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

/// [`scan`](super::scan) four candidates at a time: the portable loop's
/// distances lane by lane, and its keys packed to the front.
///
/// # Safety
/// The CPU must have AVX2, and `keys.len() >= b.x.len() + KEYS_SLACK`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn scan(b: &mut Block, q: Vec3, i: u32, t: f64, keys: &mut [u64]) -> usize {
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
    let high = _mm256_set1_epi64x(!IDX_MASK as i64);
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
            let d2 = dot3_pd([dx, dy, dz], [dx, dy, dz]);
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
    super::scan_from(b, q, i, t, keys, j, m)
}

/// [`sort_distinct`](super::sort_distinct) by counting, for each key, the keys below it (four
/// comparisons per instruction, no branch on the data) and storing it at
/// that rank: the ranks of distinct keys are a permutation.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn rank_sort(keys: &mut [u64], padded: &mut Vec<u64>) {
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
