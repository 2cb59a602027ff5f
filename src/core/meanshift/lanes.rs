//! The weights of Eq. 2 on eight lanes: every candidate of a step weighed
//! at the current mean-shift point, and the weighted sums. Written once on
//! [`Lanes`] and compiled for each instruction set by the caller that picks
//! `V` (`Sse8` on baseline x86-64, `Avx8` inside the AVX2 entry of
//! `meanshift/avx2.rs`, `Scalar8` elsewhere): it is most of the mean shift.

use super::{candidate_weight, Candidates, Profile, COLUMNS, LANES};
use crate::core::geom::Vec3;
use crate::core::range::Range;
use crate::core::simd::Lanes;

impl Candidates {
    /// Weights at `m` into the weight column, and the sums of Eq. 2:
    /// `Σ w`, `Σ w ±n_q` (each normal with the sign that aligns it to
    /// `M_n`) and `Σ w H_q`, over the point itself and every candidate.
    ///
    /// The point's terms are [`candidate_weight`]'s, added in double
    /// precision (see [`Candidates::first`]). Each lane does
    /// [`candidate_weight`]'s operations in its order for one candidate
    /// (`maxps(m, 0)` is `if m > 0 { m } else { 0 }`; the sign of `d` moved
    /// onto `w` by a xor), so each weight has the bits of the scalar
    /// formula. The sums are kept per lane (candidate `s` in lane
    /// `s % LANES`) and the lanes added in a fixed order at the end
    /// ([`Lanes::sum_f64`]), so the result does not depend on anything but
    /// the candidates.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods.
    #[inline(always)]
    pub(super) unsafe fn weigh<V: Lanes, G: Profile>(
        &mut self,
        m: Range,
        inv_n2: f32,
        inv_h2: f32,
    ) -> (f64, Vec3, f64) {
        let (mx, my, mz, mh) = (m.n[0] as f32, m.n[1] as f32, m.n[2] as f32, m.h as f32);
        let (fn_, fh) = G::factors(inv_n2, inv_h2);
        // The point itself, by the scalar formula.
        let f = &self.first;
        let (w0, ws0) = candidate_weight::<G>(
            [mx, my, mz, mh],
            [f.n[0] as f32, f.n[1] as f32, f.n[2] as f32, f.h as f32],
            (fn_, fh),
        );
        self.w0 = w0;
        let n = self.padded;
        assert!(
            n.is_multiple_of(LANES) && self.cols.len() == COLUMNS * n,
            "columns of one whole-lane length"
        );
        // Weights and sums in one loop, each lane the scalar formula.
        let (vmx, vmy, vmz, vmh) = (V::splat(mx), V::splat(my), V::splat(mz), V::splat(mh));
        let (one, zero) = (V::splat(1.0), V::splat(0.0));
        let (abs, sign) = (V::splat(f32::from_bits(!(1 << 31))), V::splat(-0.0));
        let factors = (V::splat(fn_), V::splat(fh));
        let mut a = [zero; 5];
        let mut c = 0;
        // Raw pointers taken once: through `self` they were reloaded at
        // every store to `w`, which might have aliased the vectors.
        let pnx = self.cols.as_mut_ptr();
        // SAFETY: offsets of whole columns inside `cols` (asserted above).
        let (pny, pnz, ph, pw) = (pnx.add(n), pnx.add(2 * n), pnx.add(3 * n), pnx.add(4 * n));
        let (pnx, pny, pnz, ph) = (
            pnx as *const f32,
            pny as *const f32,
            pnz as *const f32,
            ph as *const f32,
        );
        // SAFETY: every load and store is of LANES floats at `c`,
        // `c + LANES <= n`, in columns of length `n` (asserted above).
        while c < n {
            let nx = V::load(pnx.add(c));
            let ny = V::load(pny.add(c));
            let nz = V::load(pnz.add(c));
            let h = V::load(ph.add(c));
            let d = vmx.mul(nx).add(vmy.mul(ny)).add(vmz.mul(nz));
            let dh = vmh.sub(h);
            let m1 = one.sub(d.and(abs)).max(zero);
            let w = G::weight_lanes(m1, dh.mul(dh), factors);
            let ws = w.xor(d.and(sign));
            w.store(pw.add(c));
            a[0] = a[0].add(w);
            a[1] = a[1].add(ws.mul(nx));
            a[2] = a[2].add(ws.mul(ny));
            a[3] = a[3].add(ws.mul(nz));
            a[4] = a[4].add(w.mul(h));
            c += LANES;
        }
        let a = a.map(|a| a.sum_f64());
        let (w0, ws0) = (w0 as f64, ws0 as f64);
        (
            w0 + a[0],
            [
                ws0 * f.n[0] + a[1],
                ws0 * f.n[1] + a[2],
                ws0 * f.n[2] + a[3],
            ],
            w0 * f.h + a[4],
        )
    }
}
