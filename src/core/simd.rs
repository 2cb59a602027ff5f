//! The instruction sets the hand-vectorised kernels are compiled for, and
//! what the kernels of every step share.
//!
//! Each step keeps its portable code, the loop that *is* the equation, in
//! its own file, and its vectorised forms beside it, one file per
//! instruction set (`range.rs` and `range/avx2.rs`, `cluster.rs` and
//! `cluster/avx2.rs`, ...), as kiddo keeps `dist/squared_euclidean/mod.rs`
//! beside its `avx2.rs` and `avx512.rs`: a child module sees the step's
//! private types, so no step opens its internals to the kernels, and the
//! reader of a step reads no intrinsics. A kernel does the portable loop's
//! IEEE operations in the portable loop's order, lane by lane (no fused
//! multiply-add, no approximation), so every instruction set gives the same
//! bits; which one runs is a matter of speed only, and the unit tests
//! compare them bit for bit.
//!
//! Here: [`Isa`], detected once and handed down to the steps, each of which
//! dispatches on it; `Lanes`, eight single-precision lanes on which the
//! mean-shift and trilateral weight loops are written once
//! (`meanshift/lanes.rs`, `filter/lanes.rs`) and which each instruction set
//! implements (`sse2.rs`, `avx2.rs`, `scalar.rs`); the exponential on them; and
//! the fixed order in which four-lane sums are folded. `avx2.rs` also holds
//! the four-lane `f64` helpers the AVX2 step kernels share (columns of
//! points, dot products, lane folds).

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;
pub(crate) mod scalar;
#[cfg(target_arch = "x86_64")]
pub(crate) mod sse2;

use super::geom::{EXP_LN2_HI, EXP_LN2_LO, EXP_MIN, EXP_ROUND};

/// The instruction set the kernels are compiled for. Each kernel exists
/// for the baseline (SSE2 on x86-64; plain Rust elsewhere) and with AVX2
/// enabled, picked at run time; the k-NN lists are also sorted by an
/// AVX-512 network where the CPU has one. All are the same IEEE operations
/// in the same order (AVX2 only, not FMA: no multiply-add is fused, so no
/// rounding changes), so they give the same bits; the lane count of every
/// sum is fixed in the source, not by the instruction set. Tests compare
/// them bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// What every x86-64 (and every other target) runs.
    Baseline,
    /// x86-64 with AVX2: the AVX2 kernels of every step.
    Avx2,
    /// x86-64 with AVX2 and AVX-512F: the AVX2 kernels, and the k-NN
    /// candidate lists sorted by the AVX-512 network
    /// (`neighbors/scan/avx512.rs`) instead of by rank.
    Avx512,
}

impl Isa {
    /// The best this machine runs, detected once. The environment variable
    /// `MSDENOISE_ISA=baseline` forces the baseline (for comparing the
    /// paths on a whole run).
    pub fn detect() -> Isa {
        static BEST: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| {
            if std::env::var_os("MSDENOISE_ISA").is_some_and(|v| v == "baseline") {
                return Isa::Baseline;
            }
            Isa::available().last().copied().unwrap_or(Isa::Baseline)
        })
    }

    /// Every instruction set this machine runs, baseline first.
    pub fn available() -> Vec<Isa> {
        let mut v = vec![Isa::Baseline];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            v.push(Isa::Avx2);
            if std::arch::is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }
}

/// Every instruction set this target has kernels for, baseline first.
#[cfg(all(test, target_arch = "x86_64"))]
const WITH_KERNELS: [Isa; 3] = [Isa::Baseline, Isa::Avx2, Isa::Avx512];
#[cfg(all(test, not(target_arch = "x86_64")))]
const WITH_KERNELS: [Isa; 1] = [Isa::Baseline];

/// The instruction sets a test that compares the kernels runs: every one
/// this target has kernels for. Panics on a CPU that lacks one ([`require`]):
/// on it the comparison would check the baseline against itself and pass
/// without checking the kernels it exists to check.
#[cfg(test)]
pub(crate) fn isas_under_test() -> Vec<Isa> {
    WITH_KERNELS.iter().for_each(|&isa| require(isa));
    WITH_KERNELS.to_vec()
}

/// Panics, saying which kernels cannot be checked, unless this CPU runs
/// `isa`: for the tests of one instruction set's kernels.
#[cfg(test)]
pub(crate) fn require(isa: Isa) {
    let (kernels, features) = match isa {
        Isa::Baseline => return,
        Isa::Avx2 => ("AVX2", "AVX2"),
        Isa::Avx512 => ("AVX-512", "AVX2 and AVX-512F"),
    };
    assert!(
        Isa::available().contains(&isa),
        "this CPU cannot check the {kernels} kernels (they need {features}): \
         run the tests on a CPU that has them"
    );
}

/// Eight single-precision lanes for the hand-vectorised kernel loops, one
/// implementation per instruction set ([`sse2::Sse8`]: two SSE registers,
/// [`avx2::Avx8`]: one AVX register, [`scalar::Scalar8`]: an array, for
/// other targets). Every method is one IEEE operation per lane (no fused
/// multiply-add, no approximation), so all implementations give the same
/// bits; which one runs is a matter of speed only.
///
/// # Safety
///
/// The methods of [`avx2::Avx8`] need a CPU with AVX2; `load`/`store` read
/// or write eight floats at the pointer.
pub(crate) trait Lanes: Copy {
    unsafe fn splat(v: f32) -> Self;
    unsafe fn load(p: *const f32) -> Self;
    unsafe fn store(self, p: *mut f32);
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    /// Per lane `self > b ? self : b` (so `b` for NaN), as `maxps`.
    unsafe fn max(self, b: Self) -> Self;
    /// Per lane `self < b ? self : b` (so `b` for NaN), as `minps`.
    unsafe fn min(self, b: Self) -> Self;
    /// All ones where `self < b`, else zero (false for NaN).
    unsafe fn lt(self, b: Self) -> Self;
    unsafe fn and(self, b: Self) -> Self;
    unsafe fn xor(self, b: Self) -> Self;
    /// `2^k` for lanes whose bits are `k + EXP_ROUND.to_bits()` (the shifted
    /// integer of [`exp_weight_f32`](super::geom::exp_weight_f32)), `k` in
    /// `-126..=0`.
    unsafe fn pow2_of_shifted(self) -> Self;
    unsafe fn to_array(self) -> [f32; 8];
    /// All ones in the lanes of the eight flags at `p` that are `true`.
    unsafe fn from_flags(p: *const bool) -> Self;
    /// Per lane `mask ? a : b`, for a `mask` of all ones or zeros.
    unsafe fn select(mask: Self, a: Self, b: Self) -> Self;
    /// The sum of the lanes `l0..l7` in double precision, as the tree
    /// `((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7))`.
    unsafe fn sum_f64(self) -> f64;
    /// Whether the lane operations are AVX2's (for loops beside them that
    /// have an AVX2 form too).
    const AVX2: bool = false;
}

/// [`exp_weight_f32`](super::geom::exp_weight_f32) on eight lanes: the same
/// operations, so the same bits as the scalar function in every lane (a
/// test holds this).
///
/// # Safety
///
/// As for `V`'s methods.
#[inline(always)]
pub(crate) unsafe fn exp_weight_lanes<V: Lanes>(x: V) -> V {
    // `if x > 0 { 0 } else { x }`: minps(0, x) keeps -0 as the scalar does.
    exp_weight_lanes_nonpositive(V::splat(0.0).min(x))
}

/// [`exp_weight_lanes`] for lanes that are `<= 0` or NaN, where the clamp
/// at 0 does nothing.
///
/// # Safety
///
/// As for `V`'s methods.
#[inline(always)]
pub(crate) unsafe fn exp_weight_lanes_nonpositive<V: Lanes>(x: V) -> V {
    let lim = V::splat(EXP_MIN);
    // `x >= -87` ⇔ `x >` the float just below -87 (false for NaN).
    let valid = V::splat(f32::from_bits(EXP_MIN.to_bits() + 1)).lt(x);
    // `if valid { x } else { -87 }`: maxps gives -87 for NaN too.
    let x = x.max(lim);
    let shifted = x
        .mul(V::splat(std::f32::consts::LOG2_E))
        .add(V::splat(EXP_ROUND));
    let k = shifted.sub(V::splat(EXP_ROUND));
    let r = x
        .sub(k.mul(V::splat(EXP_LN2_HI)))
        .sub(k.mul(V::splat(EXP_LN2_LO)));
    // Estrin's scheme, term by term as in `exp_weight_f32`.
    let r2 = r.mul(r);
    let r4 = r2.mul(r2);
    let c = |v: f32| V::splat(v);
    let q0 = r.add(c(1.0));
    let q1 = r.mul(c(1.0 / 6.0)).add(c(0.5));
    let q2 = r.mul(c(1.0 / 120.0)).add(c(1.0 / 24.0));
    let q3 = r.mul(c(1.0 / 5_040.0)).add(c(1.0 / 720.0));
    let s0 = q1.mul(r2).add(q0);
    let s1 = q3.mul(r2).add(q2);
    let p = s1.mul(r4).add(s0);
    let v = p.mul(shifted.pow2_of_shifted());
    valid.and(v)
}

/// Each of `N` four-lane sums added up as `(l0 + l1) + (l2 + l3)`: the
/// fixed order in which the kernels that sum into lane `s % 4` (slot `s`)
/// finish, in scalar and vector form alike, so that both give the same bits.
#[inline(always)]
pub(crate) fn sum_lanes<const N: usize>(lanes: [[f64; 4]; N]) -> [f64; N] {
    lanes.map(|v| (v[0] + v[1]) + (v[2] + v[3]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geom::exp_weight_f32;

    /// [`exp_weight_lanes`] gives the bits of [`exp_weight_f32`] in every
    /// lane, on every implementation of [`Lanes`].
    #[test]
    fn exp_weight_lanes_is_the_scalar_function() {
        let mut xs: Vec<f32> = (0..400_000)
            .map(|i| -(i as f32) * 100.0 / 400_000.0)
            .collect();
        xs.extend([
            0.0,
            -0.0,
            1.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -87.0,
            f32::from_bits((-87.0f32).to_bits() + 1),
            f32::from_bits((-87.0f32).to_bits() - 1),
            -f32::MIN_POSITIVE,
            -1e-45,
            f32::MAX,
            f32::MIN,
        ]);
        while !xs.len().is_multiple_of(8) {
            xs.push(-1.5);
        }
        let want: Vec<u32> = xs.iter().map(|&x| exp_weight_f32(x).to_bits()).collect();
        fn run<V: Lanes>(xs: &[f32]) -> Vec<u32> {
            xs.chunks(8)
                .flat_map(|c| unsafe { exp_weight_lanes(V::load(c.as_ptr())).to_array() })
                .map(f32::to_bits)
                .collect()
        }
        assert!(run::<scalar::Scalar8>(&xs) == want, "Scalar8");
        #[cfg(target_arch = "x86_64")]
        {
            assert!(run::<sse2::Sse8>(&xs) == want, "Sse8");
            #[target_feature(enable = "avx2")]
            unsafe fn avx(xs: &[f32]) -> Vec<u32> {
                run::<avx2::Avx8>(xs)
            }
            require(Isa::Avx2);
            // SAFETY: the CPU has AVX2 (required above).
            assert!(unsafe { avx(&xs) } == want, "Avx8");
        }
    }
}
