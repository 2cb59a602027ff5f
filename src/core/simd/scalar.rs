//! [`Lanes`] as a plain array of eight floats: the portable form, for
//! targets other than x86-64 and for the tests; each method is the scalar
//! operation per lane.

use super::Lanes;
use crate::core::geom::EXP_ROUND;

/// [`Lanes`] as a plain array: targets other than x86-64 (and the tests).
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[derive(Clone, Copy)]
pub(crate) struct Scalar8([f32; 8]);

#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
impl Scalar8 {
    #[inline(always)]
    fn map2(self, b: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        Scalar8(std::array::from_fn(|l| f(self.0[l], b.0[l])))
    }
}

impl Lanes for Scalar8 {
    #[inline(always)]
    unsafe fn splat(v: f32) -> Self {
        Scalar8([v; 8])
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        Scalar8(std::ptr::read_unaligned(p as *const [f32; 8]))
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        std::ptr::write_unaligned(p as *mut [f32; 8], self.0)
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        self.map2(b, |a, b| a + b)
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        self.map2(b, |a, b| a - b)
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        self.map2(b, |a, b| a * b)
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        self.map2(b, |a, b| if a > b { a } else { b })
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        self.map2(b, |a, b| if a < b { a } else { b })
    }
    #[inline(always)]
    unsafe fn lt(self, b: Self) -> Self {
        self.map2(b, |a, b| f32::from_bits(if a < b { u32::MAX } else { 0 }))
    }
    #[inline(always)]
    unsafe fn and(self, b: Self) -> Self {
        self.map2(b, |a, b| f32::from_bits(a.to_bits() & b.to_bits()))
    }
    #[inline(always)]
    unsafe fn xor(self, b: Self) -> Self {
        self.map2(b, |a, b| f32::from_bits(a.to_bits() ^ b.to_bits()))
    }
    #[inline(always)]
    unsafe fn pow2_of_shifted(self) -> Self {
        let bias = 127u32.wrapping_sub(EXP_ROUND.to_bits());
        Scalar8(
            self.0
                .map(|v| f32::from_bits(v.to_bits().wrapping_add(bias) << 23)),
        )
    }
    #[inline(always)]
    unsafe fn to_array(self) -> [f32; 8] {
        self.0
    }
    #[inline(always)]
    unsafe fn from_flags(p: *const bool) -> Self {
        let f = std::ptr::read_unaligned(p as *const [bool; 8]);
        Scalar8(f.map(|b| f32::from_bits(if b { u32::MAX } else { 0 })))
    }
    #[inline(always)]
    unsafe fn select(mask: Self, a: Self, b: Self) -> Self {
        Scalar8(std::array::from_fn(|l| {
            if mask.0[l].to_bits() != 0 {
                a.0[l]
            } else {
                b.0[l]
            }
        }))
    }
    #[inline(always)]
    unsafe fn sum_f64(self) -> f64 {
        let l = self.0.map(|v| v as f64);
        ((l[0] + l[4]) + (l[2] + l[6])) + ((l[1] + l[5]) + (l[3] + l[7]))
    }
}
