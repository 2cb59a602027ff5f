//! The sums of Eq. 13 on eight lanes: the trilateral weights `g_q` of every
//! neighbour (one exponential of Eq. 14's exponent each) and the weighted
//! offsets. Written once on [`Lanes`] and compiled for each instruction set
//! by the caller that picks `V`: the exponentials are most of step 4.

use super::{Terms, LANES};
use crate::core::simd::{exp_weight_lanes, Lanes};

impl Terms {
    /// `(Σ g_q t_q, Σ g_q)` over the members of `Q_i` among the terms
    /// [`Terms::fill`] left: `g_q` is the exponential of the exponent in
    /// single precision (a non-member's exponent is taken as `-∞`, a weight
    /// of exactly 0, and its offset as 0). Each sum is kept per lane
    /// (neighbour `s` in lane `s % LANES`) and its lanes added in double
    /// precision, lane 0 first.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods.
    #[inline(always)]
    pub(super) unsafe fn weighted_sums<V: Lanes>(&self) -> (f64, f64) {
        let (mut num, mut den) = (V::splat(0.0), V::splat(0.0));
        let (pa, pt, pm) = (self.arg.as_ptr(), self.t.as_ptr(), self.member.as_ptr());
        let neg_inf = V::splat(f32::NEG_INFINITY);
        let mut c = 0;
        // SAFETY: `fill` left the three columns at one whole number of
        // lanes; each load reads LANES elements at `c + LANES <= len`.
        while c < self.arg.len() {
            let member = V::from_flags(pm.add(c));
            let arg = V::select(member, V::load(pa.add(c)), neg_inf);
            let g = exp_weight_lanes(arg);
            num = num.add(g.mul(V::load(pt.add(c)).and(member)));
            den = den.add(g);
            c += LANES;
        }
        let num: f64 = num.to_array().iter().map(|&v| v as f64).sum();
        let den: f64 = den.to_array().iter().map(|&v| v as f64).sum();
        (num, den)
    }
}
