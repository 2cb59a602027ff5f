//! Sorting networks on AVX-512 for candidate lists of up to 128 keys: the
//! sort of [`sort_distinct`](super::sort_distinct) on `Isa::Avx512`.
//!
//! At k = 68 a query keeps about 85 candidate keys and needs them sorted;
//! a comparison sort mispredicts a branch at about every other comparison
//! (the selection and sort were 14 % of a whole fandisk run). A bitonic
//! network has no branch on the data: 1 to 16 registers of eight `u64`,
//! unsigned min and max per instruction. Exact on integers, so the order is
//! the same on every instruction set.

use std::arch::x86_64::*;

/// The most keys [`sort`] takes.
pub(super) const NETWORK_MAX: usize = 128;

/// Sorts `keys` ascending, `keys.len() <= NETWORK_MAX`, by a bitonic
/// network over the fewest registers that hold them: 1, 2, 3, 4, 6, 8, 12
/// or 16 (up to 8, 16, 24, 32, 48, 64, 96 or 128 keys), padded with
/// `u64::MAX`.
///
/// # Safety
///
/// The CPU must have AVX-512F (`Isa::Avx512`).
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn sort(keys: &mut [u64]) {
    assert!(keys.len() <= NETWORK_MAX, "at most {NETWORK_MAX} keys");
    match keys.len() {
        0..=8 => sort_in::<1>(keys),
        9..=16 => sort_in::<2>(keys),
        17..=24 => sort_in::<3>(keys),
        25..=32 => sort_in::<4>(keys),
        33..=48 => sort_in::<6>(keys),
        49..=64 => sort_in::<8>(keys),
        65..=96 => sort_in::<12>(keys),
        _ => sort_in::<16>(keys),
    }
}

/// [`sort`] in `R` registers (`8 R >= keys.len()`).
#[target_feature(enable = "avx512f")]
#[inline]
fn sort_in<const R: usize>(keys: &mut [u64]) {
    let n = keys.len();
    // The keys register r holds: lanes `0..held` (the rest load u64::MAX,
    // which sorts last: it is above every key, and padding stays in the
    // padding).
    let held = |r: usize| n.saturating_sub(8 * r).min(8);
    let mask = |r: usize| ((1u32 << held(r)) - 1) as __mmask8;
    let pad = _mm512_set1_epi64(-1);
    let mut v: [__m512i; R] = std::array::from_fn(|r| {
        if held(r) == 0 {
            // Not even a pointer past the keys.
            return pad;
        }
        // SAFETY: keys `8 r .. 8 r + held` of `keys` (8 r < n); the masked
        // lanes are not read.
        unsafe { _mm512_mask_loadu_epi64(pad, mask(r), keys.as_ptr().add(8 * r) as *const i64) }
    });
    // A power of two, or three quarters of one (see `split_network`). The
    // split is spelled out per size: the networks need their register
    // counts as constants to be unrolled, and stable Rust cannot derive
    // `A` and `B` from `R` in const generics. (`network` over slices, with
    // the split computed from the length, made the fandisk graph 6 %
    // slower: medians 0.138 → 0.146 s in 10 alternating `--report` runs.)
    if let Ok(v) = <&mut [__m512i; 12]>::try_from(&mut v[..]) {
        split_network::<8, 4, 12>(v)
    } else if let Ok(v) = <&mut [__m512i; 6]>::try_from(&mut v[..]) {
        split_network::<4, 2, 6>(v)
    } else if let Ok(v) = <&mut [__m512i; 3]>::try_from(&mut v[..]) {
        split_network::<2, 1, 3>(v)
    } else {
        network(&mut v)
    }
    for (r, v) in v.iter().enumerate() {
        if held(r) > 0 {
            // SAFETY: as for the loads.
            unsafe {
                _mm512_mask_storeu_epi64(keys.as_mut_ptr().add(8 * r) as *mut i64, mask(r), *v)
            };
        }
    }
}

/// The bitonic sort of the `8 R` keys of `v` (key `8 r + l` in lane `l` of
/// register `r`), ascending, in the form with no descending runs: merging
/// blocks of `b` keys compares each key of a block's lower half with its
/// mirror image in the upper half (`i` with `i ^ (b - 1)`), then each with
/// the key at distance `j = b / 4, ..., 1` (`i` with `i ^ j`); the lower
/// index takes the minimum.
#[target_feature(enable = "avx512f")]
#[inline]
fn network<const R: usize>(v: &mut [__m512i; R]) {
    // Blocks of 2, 4 and 8 keys: inside each register.
    for b in [2usize, 4, 8] {
        for x in std::iter::once(b - 1).chain(halvings(b / 4, 1)) {
            for v in v.iter_mut() {
                *v = in_register(*v, x);
            }
        }
    }
    // Blocks of 16 keys and more: whole registers (see `merge_blocks`).
    let mut block = 2;
    while block <= R {
        merge_blocks(v, block);
        block *= 2;
    }
}

/// One merge of [`network`], of blocks of `block` registers (`8 block`
/// keys): each register of a block's lower half against the mirror image
/// of its partner in the upper half, then at distances of `block / 4, ...,
/// 1` registers, then inside the registers. Over the registers of `v`;
/// the ones a block would need beyond them are taken as padding
/// (`u64::MAX`): a step that pairs a key with padding changes neither, so
/// it is left out.
#[target_feature(enable = "avx512f")]
#[inline]
fn merge_blocks(v: &mut [__m512i], block: usize) {
    let live = v.len();
    for r in (0..live).filter(|r| r & (block / 2) == 0) {
        let r2 = r ^ (block - 1);
        if r2 >= live {
            continue;
        }
        let mirrored = reversed(v[r2]);
        let (lo, hi) = (
            _mm512_min_epu64(v[r], mirrored),
            _mm512_max_epu64(v[r], mirrored),
        );
        v[r] = lo;
        v[r2] = reversed(hi);
    }
    for d in halvings(block / 4, 1) {
        for r in (0..live).filter(|r| r & d == 0 && (r | d) < live) {
            let (lo, hi) = (
                _mm512_min_epu64(v[r], v[r | d]),
                _mm512_max_epu64(v[r], v[r | d]),
            );
            v[r] = lo;
            v[r | d] = hi;
        }
    }
    for x in [4, 2, 1] {
        for v in v.iter_mut() {
            *v = in_register(*v, x);
        }
    }
}

/// [`network`] over `2 A` registers whose last `A - B` hold only padding
/// (`u64::MAX`), computed on the `R = A + B` others (`B <= A`, both powers
/// of two): a step that pairs a key with padding leaves both as they are
/// (the minimum is the key), so the padding stays in place and those steps
/// are left out. Up to blocks of `8 A` keys the network sorts each block
/// on its own: registers `0..A` as `8 A` keys, `A..R` as `8 B` (the stage
/// over all of `A..2 A` would find them sorted and the rest padding). Then
/// the last merge, of blocks of `16 A` keys. For 65–96 keys (k = 68 keeps
/// about 85) about 30 % fewer operations than the 16-register network.
#[target_feature(enable = "avx512f")]
#[inline]
fn split_network<const A: usize, const B: usize, const R: usize>(v: &mut [__m512i; R]) {
    assert!(A + B == R && B <= A && A.is_power_of_two() && B.is_power_of_two());
    let (low, high) = v.split_at_mut(A);
    network::<A>(low.try_into().expect("A registers (asserted above)"));
    network::<B>(high.try_into().expect("B registers (asserted above)"));
    // The last merge, of blocks of `2 A` registers.
    merge_blocks(v, 2 * A);
}

/// `from, from / 2, ...` down to `to` (none when `from < to`).
fn halvings(from: usize, to: usize) -> impl Iterator<Item = usize> {
    std::iter::successors(Some(from), |&j| Some(j / 2)).take_while(move |&j| j >= to && j > 0)
}

/// One compare-exchange step inside a register: lane `l` against lane
/// `l ^ x` (`x` in 1..8), the lower lane of each pair keeping the minimum.
#[target_feature(enable = "avx512f")]
#[inline]
fn in_register(v: __m512i, x: usize) -> __m512i {
    let partner: [i64; 8] = std::array::from_fn(|l| (l ^ x) as i64);
    let keep_min = (0..8).filter(|&l| l < l ^ x).fold(0u8, |m, l| m | 1 << l);
    // SAFETY: eight i64 of an `[i64; 8]`.
    let idx = unsafe { _mm512_loadu_si512(partner.as_ptr() as *const __m512i) };
    let p = _mm512_permutexvar_epi64(idx, v);
    _mm512_mask_blend_epi64(keep_min, _mm512_max_epu64(v, p), _mm512_min_epu64(v, p))
}

/// The lanes of `v` in reverse order.
#[target_feature(enable = "avx512f")]
#[inline]
fn reversed(v: __m512i) -> __m512i {
    _mm512_permutexvar_epi64(_mm512_set_epi64(0, 1, 2, 3, 4, 5, 6, 7), v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::simd::{require, Isa};

    #[test]
    fn sorts_every_length_as_sort_unstable_does() {
        require(Isa::Avx512);
        let mut rnd = crate::core::test_rng::bits(17);
        for n in 0..=NETWORK_MAX {
            for round in 0..20 {
                // Keys of few distinct high bits (the d² part of the k-NN
                // keys clusters), distinct low bits, below 2^63; some
                // repeated, which a network sorts as well.
                let mut keys: Vec<u64> = (0..n)
                    .map(|i| match round % 3 {
                        0 => rnd() >> 1,
                        1 => ((rnd() % 5) << 40) | i as u64,
                        _ => rnd() % 7,
                    })
                    .collect();
                let mut want = keys.clone();
                want.sort_unstable();
                // SAFETY: the CPU has AVX-512F (required above).
                unsafe { sort(&mut keys) };
                assert_eq!(keys, want, "n = {n}, round {round}");
            }
        }
    }
}
