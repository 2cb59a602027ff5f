//! Step 2: the mean shift in the joint spatial–range domain (Eqs. 2, 3, 10, 11).
//!
//! The mean-shift point `M = (x, n, H)` of `p_i` starts at `p_i`. Its
//! candidates are the fixed spatial window `N_k(i) ∪ {i}`; each step weights
//! every candidate `q` by `g(rho(M^r, q^r))` — the kernel is evaluated at the
//! *current* mean-shift point, which is what makes it a mean shift — and
//! moves all seven components of `M` to the weighted mean of the candidates
//! (Eqs. 2, 3). The weights depend on the range part alone; the spatial part
//! follows along.

use super::geom::{self, Isa, Vec3};
use super::neighbors::KnnGraph;
use super::params::Kernel;
use super::range::{Bandwidth, Range};
use rayon::prelude::*;

/// A local mode `M_conv(p_i) = (x_i*, n_i*, H_i*)` (Eq. 10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mode {
    /// Spatial part `x_i*`.
    pub x: Vec3,
    /// Range part: the filtered normal `n_i*` (Eq. 11) and `H_i*`.
    pub range: Range,
    /// Mean-shift steps taken.
    pub steps: u32,
}

/// Settings of the mean-shift procedure.
#[derive(Clone, Copy, Debug)]
pub struct MeanShift {
    pub kernel: Kernel,
    pub bandwidth: Bandwidth,
    pub max_steps: usize,
    /// Convergence threshold on the range shift, in bandwidth units.
    pub epsilon: f64,
}

impl MeanShift {
    /// The local mode of point `i`.
    pub fn mode_of(&self, positions: &[Vec3], ranges: &[Range], i: usize, nb: &[u32]) -> Mode {
        let c = &mut Candidates::default();
        self.mode_on(Isa::detect(), positions, ranges, i, nb, c)
    }

    /// [`MeanShift::mode_with`] compiled for `isa`.
    #[inline]
    fn mode_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        match isa {
            // SAFETY: `Isa::Avx2` is only ever detected (or listed as
            // available) on a CPU that has AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.mode_avx2(positions, ranges, i, nb, c) },
            _ => self.mode_with(positions, ranges, i, nb, c),
        }
    }

    /// [`MeanShift::mode_with`], everything inlined into it compiled with
    /// AVX2: the element-wise weight loop runs eight lanes at a time.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn mode_avx2(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        self.mode_with(positions, ranges, i, nb, c)
    }

    #[inline(always)]
    fn mode_with(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        c.gather(ranges, i, nb);
        match self.kernel {
            Kernel::Gaussian => self.shift(positions, i, nb, c, |rho2| {
                geom::exp_weight_f32(-0.5 * rho2)
            }),
            Kernel::Epanechnikov => {
                self.shift(
                    positions,
                    i,
                    nb,
                    c,
                    |rho2| if rho2 < 1.0 { 1.0 } else { 0.0 },
                )
            }
        }
    }

    /// The mean-shift iteration for one point with kernel profile `g`.
    #[inline(always)]
    fn shift(
        &self,
        positions: &[Vec3],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
        g: impl Fn(f32) -> f32,
    ) -> Mode {
        let (inv_n2, inv_h2) = (
            1.0 / (self.bandwidth.normal * self.bandwidth.normal),
            1.0 / (self.bandwidth.curvature * self.bandwidth.curvature),
        );
        // Single-precision factors for the weights, finite so that a zero
        // difference never meets an infinite factor.
        let (inv_n2_32, inv_h2_32) = ((inv_n2 as f32).min(f32::MAX), (inv_h2 as f32).min(f32::MAX));
        let mut m = c.first;
        let mut steps = 0;
        let mut empty_window = false;
        let eps2 = self.epsilon * self.epsilon;
        while steps < self.max_steps {
            // Eq. 2: weights at the current mean-shift point M, for every
            // candidate at once, and their weighted sums.
            let (sw, sn, sh) = c.weigh(m, inv_n2_32, inv_h2_32, &g);
            if sw <= 0.0 {
                empty_window = true;
                break; // No candidate in the window: M stays where it is.
            }
            // Eq. 3: M := M + M_v, i.e. M := the weighted mean; the normal
            // is re-normalised and keeps M's sign.
            let next = Range {
                n: geom::normalized(sn).map_or(m.n, |n| geom::aligned(n, m.n)),
                h: sh / sw,
            };
            let dh = next.h - m.h;
            let shift2 = geom::dist2(next.n, m.n) * inv_n2 + dh * dh * inv_h2;
            c.last = m;
            m = next;
            steps += 1;
            if shift2 < eps2 {
                break;
            }
        }
        // The spatial part of M moves with the same weights as the range
        // part: it is the candidates' mean under the weights of the last
        // step (taken at the M before the last update), which `c.w` still
        // holds unless the loop ended on an empty window.
        let o = positions[i];
        let x = if steps == 0 {
            o
        } else {
            if empty_window {
                c.weigh(c.last, inv_n2_32, inv_h2_32, &g);
            }
            let (mut sw, mut sx) = (c.w0 as f64, [0.0; 3]);
            for (slot, &j) in nb.iter().enumerate() {
                let w = c.w[slot] as f64;
                let d = geom::sub(positions[j as usize], o);
                sw += w;
                sx = geom::add(sx, geom::scale(d, w));
            }
            if sw > 0.0 {
                geom::add(o, geom::scale(sx, 1.0 / sw))
            } else {
                o
            }
        };
        Mode {
            x,
            range: m,
            steps: steps as u32,
        }
    }

    /// The local modes of every point of the region.
    pub fn modes(&self, positions: &[Vec3], ranges: &[Range], graph: &KnnGraph) -> Vec<Mode> {
        self.modes_on(Isa::detect(), positions, ranges, graph)
    }

    /// [`MeanShift::modes`] with the kernel loops compiled for `isa`, which
    /// must be one of [`Isa::available`]. The result is the same for every
    /// `isa`.
    pub fn modes_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        graph: &KnnGraph,
    ) -> Vec<Mode> {
        assert!(Isa::available().contains(&isa), "{isa:?} not available");
        (0..positions.len())
            .into_par_iter()
            .map_init(Candidates::default, |buf, i| {
                self.mode_on(isa, positions, ranges, i, graph.of(i), buf)
            })
            .collect()
    }
}

/// Lanes of the weight sums: one SSE register of f32, so that the five
/// partial sums stay in registers on baseline x86-64 (8 lanes spilled them:
/// mean shift 14 % slower on fandisk at k = 68).
const LANES: usize = 4;

/// The columns are padded to a multiple of this: whole AVX2 registers, so
/// the element-wise loop has no scalar remainder. Padding slots have weight
/// 0 and add exactly +0 to every lane's sum (a lane's sum is never -0), so
/// the padding does not change any result.
const PAD: usize = 8;
const _: () = assert!(PAD % LANES == 0);

/// The candidates `N_k(i) ∪ {i}` of one mean shift, their range parts in
/// single-precision columns padded to a whole number of lanes, so that the
/// weights and weighted sums of all candidates are computed in one
/// vectorised loop. Padding slots have `h = f32::MAX`: their range distance
/// is infinite and their weight 0 under either kernel.
#[derive(Default)]
struct Candidates {
    nx: Vec<f32>,
    ny: Vec<f32>,
    nz: Vec<f32>,
    h: Vec<f32>,
    /// Weight of each candidate at the current step, and the same with the
    /// sign that aligns its normal to `M`'s.
    w: Vec<f32>,
    ws: Vec<f32>,
    /// `p_i^r` in full precision: where M starts. The point itself is kept
    /// out of the columns and its terms are added in double precision, so
    /// that a point alone in its window stays exactly where it is.
    first: Range,
    /// Its weight at the current step.
    w0: f32,
    /// `M` before the last update.
    last: Range,
}

impl Candidates {
    fn gather(&mut self, ranges: &[Range], i: usize, nb: &[u32]) {
        let padded = nb.len().div_ceil(PAD) * PAD;
        for (v, pad) in [
            (&mut self.nx, 0.0),
            (&mut self.ny, 0.0),
            (&mut self.nz, 0.0),
            (&mut self.h, f32::MAX),
        ] {
            v.clear();
            v.resize(padded, pad);
        }
        // Filled by index into columns already at length: no capacity
        // check per element, as `push` had.
        let cols = self
            .nx
            .iter_mut()
            .zip(self.ny.iter_mut())
            .zip(self.nz.iter_mut())
            .zip(self.h.iter_mut());
        for ((((x, y), z), h), &q) in cols.zip(nb) {
            let r = &ranges[q as usize];
            (*x, *y, *z, *h) = (r.n[0] as f32, r.n[1] as f32, r.n[2] as f32, r.h as f32);
        }
        self.w.resize(padded, 0.0);
        self.ws.resize(padded, 0.0);
        self.first = ranges[i];
    }

    /// Weights at `m` into `self.w`, and the sums `Σ w`, `Σ w ±n_q` (each
    /// normal with the sign that aligns it to `M_n`) and `Σ w H_q`.
    ///
    /// For unit normals, `|M_n - (±n_q)|² = 2 - 2 |M_n · n_q|`. The sums are
    /// kept per lane and the lanes added in a fixed order at the end, so the
    /// result does not depend on anything but the candidates.
    #[inline(always)]
    fn weigh(
        &mut self,
        m: Range,
        inv_n2: f32,
        inv_h2: f32,
        g: &impl Fn(f32) -> f32,
    ) -> (f64, Vec3, f64) {
        let (mx, my, mz, mh) = (m.n[0] as f32, m.n[1] as f32, m.n[2] as f32, m.h as f32);
        // The point itself, by the same formula as the columns below.
        let weight = |nx: f32, ny: f32, nz: f32, h: f32| {
            let d = mx * nx + my * ny + mz * nz;
            let dh = mh - h;
            let dn2 = 2.0 - 2.0 * d.abs();
            let dn2 = if dn2 > 0.0 { dn2 } else { 0.0 };
            let wl = g(dn2 * inv_n2 + dh * dh * inv_h2);
            (wl, if d < 0.0 { -wl } else { wl })
        };
        let f = &self.first;
        let (w0, ws0) = weight(f.n[0] as f32, f.n[1] as f32, f.n[2] as f32, f.h as f32);
        self.w0 = w0;
        let n = self.h.len();
        let (nx, ny, nz, h) = (&self.nx[..n], &self.ny[..n], &self.nz[..n], &self.h[..n]);
        let (w, ws) = (&mut self.w[..n], &mut self.ws[..n]);
        // Element-wise first (this loop vectorises), sums second.
        for j in 0..n {
            (w[j], ws[j]) = weight(nx[j], ny[j], nz[j], h[j]);
        }
        let [a0, a1, a2, a3, a4] = lane_sums(w, ws, nx, ny, nz, h);
        let sum = |a: &[f32; LANES]| a.iter().map(|&v| v as f64).sum::<f64>();
        let (w0, ws0) = (w0 as f64, ws0 as f64);
        (
            w0 + sum(&a0),
            [
                ws0 * f.n[0] + sum(&a1),
                ws0 * f.n[1] + sum(&a2),
                ws0 * f.n[2] + sum(&a3),
            ],
            w0 * f.h + sum(&a4),
        )
    }
}

/// Per lane `l`, over the groups of LANES candidates in order: `Σ w`,
/// `Σ ws nx`, `Σ ws ny`, `Σ ws nz`, `Σ w h` (all slices of one length, a
/// multiple of LANES). Written with SSE intrinsics on x86-64, one register
/// per sum, because LLVM left this loop scalar; every lane is the same
/// IEEE multiply and add in the same order as the portable loop, so both
/// give the same bits, and the SSE code runs as it is (VEX-encoded) inside
/// the AVX2 functions.
#[inline(always)]
fn lane_sums(
    w: &[f32],
    ws: &[f32],
    nx: &[f32],
    ny: &[f32],
    nz: &[f32],
    h: &[f32],
) -> [[f32; LANES]; 5] {
    let n = w.len();
    assert!(
        n % LANES == 0 && [ws, nx, ny, nz, h].iter().all(|v| v.len() == n),
        "columns of one whole-lane length"
    );
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::*;
        const _: () = assert!(LANES == 4);
        // SAFETY: SSE is part of baseline x86-64; every load reads
        // `LANES` floats at `c < n`, `c + LANES <= n`, from slices of
        // length `n` (asserted above).
        unsafe {
            let mut a = [_mm_setzero_ps(); 5];
            let mut c = 0;
            while c < n {
                let ld = |v: &[f32]| _mm_loadu_ps(v.as_ptr().add(c));
                let (wv, wsv) = (ld(w), ld(ws));
                a[0] = _mm_add_ps(a[0], wv);
                a[1] = _mm_add_ps(a[1], _mm_mul_ps(wsv, ld(nx)));
                a[2] = _mm_add_ps(a[2], _mm_mul_ps(wsv, ld(ny)));
                a[3] = _mm_add_ps(a[3], _mm_mul_ps(wsv, ld(nz)));
                a[4] = _mm_add_ps(a[4], _mm_mul_ps(wv, ld(h)));
                c += LANES;
            }
            let mut out = [[0.0f32; LANES]; 5];
            for (o, v) in out.iter_mut().zip(a) {
                _mm_storeu_ps(o.as_mut_ptr(), v);
            }
            out
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut a = [[0.0f32; LANES]; 5];
        for c in (0..n).step_by(LANES) {
            for l in 0..LANES {
                let j = c + l;
                a[0][l] += w[j];
                a[1][l] += ws[j] * nx[j];
                a[2][l] += ws[j] * ny[j];
                a[3][l] += ws[j] * nz[j];
                a[4][l] += w[j] * h[j];
            }
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range(n: Vec3, h: f64) -> Range {
        Range {
            n: geom::normalized(n).unwrap(),
            h,
        }
    }

    #[test]
    fn converges_to_the_dominant_mode_not_the_mean() {
        // A point whose normal is a blend, among 8 neighbours near +Z and 3
        // near +X: the mode is near +Z, far from the weighted mean of all.
        let mut ranges = vec![range([0.5, 0.0, 1.0], 0.05)];
        for i in 0..8 {
            ranges.push(range([0.02 * (i as f64 - 4.0), 0.01, 1.0], 0.01));
        }
        for i in 0..3 {
            ranges.push(range([1.0, 0.02 * i as f64, 0.0], 0.01));
        }
        let positions: Vec<Vec3> = (0..ranges.len()).map(|i| [i as f64, 0.0, 0.0]).collect();
        let nb: Vec<u32> = (1..ranges.len() as u32).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 50,
            epsilon: 1e-6,
        };
        let m = ms.mode_of(&positions, &ranges, 0, &nb);
        assert!(
            m.range.n[2].abs() > 0.99,
            "mode normal {:?} after {}",
            m.range.n,
            m.steps
        );
        assert!(m.steps > 1 && m.steps < 50);
        // The spatial part is pulled towards the +Z points (indices 1..=8).
        assert!(m.x[0] > 3.0 && m.x[0] < 6.0, "{:?}", m.x);
        // Epanechnikov: a flat window; with this bandwidth the +Z points are
        // inside it and the +X points outside, so the mode ignores +X.
        let e = MeanShift {
            kernel: Kernel::Epanechnikov,
            bandwidth: Bandwidth {
                normal: 0.6,
                curvature: 0.2,
            },
            ..ms
        };
        let m = e.mode_of(&positions, &ranges, 0, &nb);
        assert!(m.range.n[2].abs() > 0.99, "{:?}", m.range.n);
        assert!(m.x[0] <= 8.0);
        // With a window too narrow to reach any neighbour, the point stays.
        let narrow = MeanShift {
            kernel: Kernel::Epanechnikov,
            ..ms
        };
        let m = narrow.mode_of(&positions, &ranges, 0, &nb);
        assert!(geom::dist2(m.range.n, ranges[0].n) < 1e-24 && m.range.h == ranges[0].h);
        assert_eq!(m.x, positions[0]);
    }

    #[test]
    fn a_point_at_its_mode_stays() {
        let ranges = vec![range([0.0, 0.0, 1.0], 0.0); 5];
        let positions: Vec<Vec3> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 20,
            epsilon: 1e-3,
        };
        let m = ms.mode_of(&positions, &ranges, 0, &[1, 2, 3, 4]);
        assert_eq!(m.steps, 1);
        assert_eq!(m.range.n, [0.0, 0.0, 1.0]);
        assert!((m.x[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn sign_of_neighbour_normals_does_not_matter() {
        let mut ranges = vec![range([0.1, 0.0, 1.0], 0.01)];
        for i in 0..6 {
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            ranges.push(range([s * 0.01 * i as f64, 0.0, s], 0.01));
        }
        let flipped: Vec<Range> = ranges
            .iter()
            .map(|r| Range {
                n: geom::scale(r.n, -1.0),
                h: r.h,
            })
            .collect();
        let positions: Vec<Vec3> = (0..7).map(|i| [i as f64, 0.0, 0.0]).collect();
        let nb: Vec<u32> = (1..7).collect();
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: Bandwidth {
                normal: 0.3,
                curvature: 0.05,
            },
            max_steps: 20,
            epsilon: 1e-9,
        };
        let a = ms.mode_of(&positions, &ranges, 0, &nb);
        let mut b_in = ranges.clone();
        b_in[1..].copy_from_slice(&flipped[1..]);
        let b = ms.mode_of(&positions, &b_in, 0, &nb);
        assert_eq!(a.range.n, b.range.n);
        assert_eq!(a.x, b.x);
    }
}
