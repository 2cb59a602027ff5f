//! Step 2: the mean shift in the joint spatial–range domain (Eqs. 2, 3, 10, 11).
//!
//! The mean-shift point `M = (x, n, H)` of `p_i` starts at `p_i`. Its
//! candidates are the fixed spatial window `N_k(i) ∪ {i}`; each step weights
//! every candidate `q` by `g(rho(M^r, q^r))` — the kernel is evaluated at the
//! *current* mean-shift point, which is what makes it a mean shift — and
//! moves all seven components of `M` to the weighted mean of the candidates
//! (Eqs. 2, 3). The weights depend on the range part alone; the spatial part
//! follows along.

use super::geom::{self, Isa, Lanes, Vec3};
use super::neighbors::KnnGraph;
use super::params::Kernel;
use super::range::{Bandwidth, Range};
use rayon::prelude::*;

/// A local mode `M_conv(p_i) = (x_i*, n_i*, H_i*)` (Eq. 10).
///
/// One cache line, laid out for the loads of step 3's vectorised test
/// (`cluster`): the position in the first half, the range as one row of
/// four `f64` in the second. Step 3 reads each mode about k times in random
/// order; before this layout the modes were copied into such lines once
/// per pass (64 bytes a point, written and read once more).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct Mode {
    /// Spatial part `x_i*`.
    pub x: Vec3,
    /// Mean-shift steps taken.
    pub steps: u32,
    /// Range part: the filtered normal `n_i*` (Eq. 11) and `H_i*`.
    pub range: Range,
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
        let table = range_table(ranges);
        self.mode_on(Isa::detect(), positions, ranges, &table, i, nb, c)
    }

    /// [`MeanShift::mode_with`] compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn mode_on(
        &self,
        isa: Isa,
        positions: &[Vec3],
        ranges: &[Range],
        table: &[[f32; 4]],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        match isa {
            // SAFETY: `Isa::Avx2` is only ever detected (or listed as
            // available) on a CPU that has AVX2.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { self.mode_avx2(positions, ranges, table, i, nb, c) },
            // SAFETY: SSE2 is part of baseline x86-64.
            #[cfg(target_arch = "x86_64")]
            _ => unsafe { self.mode_with::<geom::Sse8>(positions, ranges, table, i, nb, c) },
            // SAFETY: `Scalar8` is plain Rust.
            #[cfg(not(target_arch = "x86_64"))]
            _ => unsafe { self.mode_with::<geom::Scalar8>(positions, ranges, table, i, nb, c) },
        }
    }

    /// [`MeanShift::mode_with`] on AVX registers, everything inlined into it
    /// compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn mode_avx2(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        table: &[[f32; 4]],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        self.mode_with::<geom::Avx8>(positions, ranges, table, i, nb, c)
    }

    /// The mode of point `i` with the weight loop on `V`'s eight lanes.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods ([`geom::Lanes`]).
    #[inline(always)]
    unsafe fn mode_with<V: Lanes>(
        &self,
        positions: &[Vec3],
        ranges: &[Range],
        table: &[[f32; 4]],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
    ) -> Mode {
        c.gather(table, ranges, i, nb);
        match self.kernel {
            Kernel::Gaussian => self.shift::<V, Gaussian>(positions, i, nb, c),
            Kernel::Epanechnikov => self.shift::<V, Epanechnikov>(positions, i, nb, c),
        }
    }

    /// The mean-shift iteration for one point with kernel profile `G`.
    #[inline(always)]
    unsafe fn shift<V: Lanes, G: Profile>(
        &self,
        positions: &[Vec3],
        i: usize,
        nb: &[u32],
        c: &mut Candidates,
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
            let (sw, sn, sh) = c.weigh::<V, G>(m, inv_n2_32, inv_h2_32);
            if sw <= 0.0 {
                empty_window = true;
                break; // No candidate in the window: M stays where it is.
            }
            // Eq. 3: M := M + M_v, i.e. M := the weighted mean; the normal
            // is re-normalised and keeps M's sign.
            let next = Range {
                n: renormalised_towards(sn, m.n),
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
                c.weigh::<V, G>(c.last, inv_n2_32, inv_h2_32);
            }
            let w = c.weights();
            #[cfg(target_arch = "x86_64")]
            let (sw, sx) = if V::AVX2 {
                // SAFETY: `V::AVX2` only for the AVX2 lanes, whose methods,
                // being called, already need a CPU with AVX2.
                spatial_sums_avx2(positions, o, nb, w)
            } else {
                spatial_sums(positions, o, nb, w)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let (sw, sx) = spatial_sums(positions, o, nb, w);
            let sw = c.w0 as f64 + sw;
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
        let table = range_table(ranges);
        (0..positions.len())
            .into_par_iter()
            .map_init(Candidates::default, |buf, i| {
                self.mode_on(isa, positions, ranges, &table, i, graph.of(i), buf)
            })
            .collect()
    }
}

/// `sum` scaled to unit length with the sign that agrees with `reference`
/// (`reference` when `sum` has no length): `aligned(normalized(sum))` with
/// the sign taken from `sum · reference` itself. The sign and the root are
/// then computed side by side, and a step of the mean shift, which waits on
/// this, no longer waits on a dot product after the root.
#[inline(always)]
fn renormalised_towards(sum: Vec3, reference: Vec3) -> Vec3 {
    let l = geom::norm(sum);
    if !(l > 1e-300 && l.is_finite()) {
        return reference;
    }
    let s = if geom::dot(sum, reference) < 0.0 {
        -1.0 / l
    } else {
        1.0 / l
    };
    geom::scale(sum, s)
}

/// A kernel profile `g(rho²)`, in single precision and on eight lanes (the
/// same operations). Types, not closures: a closure is a function of its
/// own, compiled without AVX2, and the AVX lane operations it calls would
/// not be inlined into it.
///
/// The weight is taken from the parts of `rho²` (Eq. 8 with the
/// per-component bandwidths of [`Bandwidth::rho2`]): for unit normals `|M_n - (±n_q)|² = 2 m` with
/// `m = max(1 - |M_n · n_q|, 0)`, so `rho² = 2 m / h_n² + dH² / h_H²`; each
/// profile folds its constant factors into the two factors it is given
/// (exact: they are powers of two), which saves two operations per lane
/// and step in the loop that is most of the mean shift.
trait Profile {
    /// The factors of `m` and `dH²` in the weight's argument, from
    /// `1 / h_n²` and `1 / h_H²`.
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32);
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32;
    /// # Safety
    ///
    /// As for `V`'s methods.
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V;
}

/// `g(t) = exp(-t / 2)`: the argument is `-m / h_n² - dH² / (2 h_H²)`,
/// bit for bit `-rho² / 2` (halving is exact).
struct Gaussian;

impl Profile for Gaussian {
    #[inline(always)]
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32) {
        (-inv_n2, -0.5 * inv_h2)
    }
    #[inline(always)]
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32 {
        geom::exp_weight_f32(m * f.0 + dh2 * f.1)
    }
    #[inline(always)]
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V {
        geom::exp_weight_lanes_nonpositive(m.mul(f.0).add(dh2.mul(f.1)))
    }
}

/// `g(t) = 1` inside the window `t < 1`, else 0.
struct Epanechnikov;

impl Profile for Epanechnikov {
    #[inline(always)]
    fn factors(inv_n2: f32, inv_h2: f32) -> (f32, f32) {
        (inv_n2, inv_h2)
    }
    #[inline(always)]
    fn weight(m: f32, dh2: f32, f: (f32, f32)) -> f32 {
        if (m + m) * f.0 + dh2 * f.1 < 1.0 {
            1.0
        } else {
            0.0
        }
    }
    #[inline(always)]
    unsafe fn weight_lanes<V: Lanes>(m: V, dh2: V, f: (V, V)) -> V {
        let rho2 = m.add(m).mul(f.0).add(dh2.mul(f.1));
        rho2.lt(V::splat(1.0)).and(V::splat(1.0))
    }
}

/// The range parts in single precision, `[n_x, n_y, n_z, H]` per point,
/// made once per pass: each point is a candidate of about k others, and
/// gathering 16 bytes already converted is cheaper than converting 32 each
/// time (mean shift 3.5 % of the instructions of a fandisk run in the
/// conversion alone).
fn range_table(ranges: &[Range]) -> Vec<[f32; 4]> {
    ranges
        .par_iter()
        .map(|r| [r.n[0] as f32, r.n[1] as f32, r.n[2] as f32, r.h as f32])
        .collect()
}

/// `(Σ w, Σ w (p_j - o))` over the candidates `nb` with weights `w` (in
/// the order of `nb`): the spatial part of the mode, in double precision.
///
/// The candidate in slot `s` goes to lane `s % 4` of each sum and the lanes
/// are added as `(l0 + l1) + (l2 + l3)`: a fixed order given by the slots
/// alone, which [`spatial_sums_avx2`] follows four slots at a time (one
/// sequential sum per component took 17 instructions per candidate, a
/// fifth of the mean shift at k = 68).
#[inline(always)]
fn spatial_sums(positions: &[Vec3], o: Vec3, nb: &[u32], w: &[f32]) -> (f64, Vec3) {
    let mut l = [[0.0f64; 4]; 4];
    for (s, (&j, &w)) in nb.iter().zip(w).enumerate() {
        let w = w as f64;
        let d = geom::sub(positions[j as usize], o);
        let lane = s % 4;
        l[0][lane] += w;
        l[1][lane] += w * d[0];
        l[2][lane] += w * d[1];
        l[3][lane] += w * d[2];
    }
    let [sw, x, y, z] = geom::sum_lanes(l);
    (sw, [x, y, z])
}

/// [`spatial_sums`] four candidates at a time, the same operations lane by
/// lane. A last, partial quad is filled with the centre itself and weight
/// 0: every term `+0` (`0 · 0`), which leaves a sum unchanged (a lane sum
/// that starts at `+0` is never `-0`).
///
/// # Safety
///
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn spatial_sums_avx2(positions: &[Vec3], o: Vec3, nb: &[u32], w: &[f32]) -> (f64, Vec3) {
    use std::arch::x86_64::*;
    let len = nb.len().min(w.len());
    let (nb, w) = (&nb[..len], &w[..len]);
    let [ox, oy, oz] = o.map(|v| _mm256_set1_pd(v));
    let mut acc = [_mm256_setzero_pd(); 4];
    let mut quad = |p: [&Vec3; 4], w: __m256d| {
        let [x, y, z] = geom::columns3(p);
        let d = [
            _mm256_sub_pd(x, ox),
            _mm256_sub_pd(y, oy),
            _mm256_sub_pd(z, oz),
        ];
        acc[0] = _mm256_add_pd(acc[0], w);
        for c in 0..3 {
            acc[c + 1] = _mm256_add_pd(acc[c + 1], _mm256_mul_pd(w, d[c]));
        }
    };
    let quads = nb.chunks_exact(4);
    let rest = quads.remainder();
    for (q, wq) in quads.zip(w.chunks_exact(4)) {
        // SAFETY: four floats of a chunk of four.
        let wq = _mm256_cvtps_pd(_mm_loadu_ps(wq.as_ptr()));
        quad([q[0], q[1], q[2], q[3]].map(|j| &positions[j as usize]), wq);
    }
    if !rest.is_empty() {
        let base = len - rest.len();
        let wq: [f32; 4] = std::array::from_fn(|l| if l < rest.len() { w[base + l] } else { 0.0 });
        // SAFETY: four floats of a `[f32; 4]`.
        let wq = _mm256_cvtps_pd(_mm_loadu_ps(wq.as_ptr()));
        quad(
            std::array::from_fn(|l| rest.get(l).map_or(&o, |&j| &positions[j as usize])),
            wq,
        );
    }
    let [sw, x, y, z] = geom::sum_lanes_pd(acc);
    (sw, [x, y, z])
}

/// Lanes of the weight sums: one AVX register of f32, two SSE registers.
const LANES: usize = 8;

/// Columns of [`Candidates::cols`].
const COLUMNS: usize = 5;

/// The candidates `N_k(i) ∪ {i}` of one mean shift, their range parts in
/// single-precision columns padded to a whole number of lanes, so that the
/// weights and weighted sums of all candidates are computed in one
/// vectorised loop. Padding slots have `h = f32::MAX`: their range distance
/// is infinite and their weight 0 under either kernel, and they add
/// exactly +0 to every lane's sum (a lane's sum is never -0), so the
/// padding does not change any result.
#[derive(Default)]
struct Candidates {
    /// Five columns of `padded` floats one after the other: `n_x`, `n_y`,
    /// `n_z`, `H`, and the weight of each candidate at the current step.
    /// One buffer, so one length to resize and check per point (five were
    /// 5 % of the mean shift's instructions at k = 12).
    cols: Vec<f32>,
    /// The length of each column: the candidates padded to whole lanes.
    padded: usize,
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
    // Inlined into the kernel: compiled with its instruction set (VEX
    // three-operand forms on the AVX2 path, no register copies).
    #[inline(always)]
    fn gather(&mut self, table: &[[f32; 4]], ranges: &[Range], i: usize, nb: &[u32]) {
        let len = nb.len();
        let padded = len.div_ceil(LANES) * LANES;
        // Only resized (the buffer is reused from point to point): every
        // slot of the four range columns is written below, and the weights
        // before they are read.
        self.cols.resize(COLUMNS * padded, 0.0);
        self.padded = padded;
        let (nx, rest) = self.cols.split_at_mut(padded);
        let (ny, rest) = rest.split_at_mut(padded);
        let (nz, rest) = rest.split_at_mut(padded);
        let h = &mut rest[..padded];
        let mut s = 0;
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::*;
            // Four candidates at a time: four rows loaded, transposed into
            // four columns (the SSE 4×4 transpose), stored.
            // SAFETY: SSE2 is part of baseline x86-64; each row is a
            // `[f32; 4]` of `table` (indexed with a bounds check), each
            // store writes slots `s..s + 4 <= len` of a column of length
            // `padded >= len`.
            unsafe {
                for q in nb.chunks_exact(4) {
                    let row = |k: usize| _mm_loadu_ps(table[q[k] as usize].as_ptr());
                    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
                    let (t0, t1) = (_mm_unpacklo_ps(r0, r1), _mm_unpacklo_ps(r2, r3));
                    let (t2, t3) = (_mm_unpackhi_ps(r0, r1), _mm_unpackhi_ps(r2, r3));
                    _mm_storeu_ps(nx.as_mut_ptr().add(s), _mm_movelh_ps(t0, t1));
                    _mm_storeu_ps(ny.as_mut_ptr().add(s), _mm_movehl_ps(t1, t0));
                    _mm_storeu_ps(nz.as_mut_ptr().add(s), _mm_movelh_ps(t2, t3));
                    _mm_storeu_ps(h.as_mut_ptr().add(s), _mm_movehl_ps(t3, t2));
                    s += 4;
                }
            }
        }
        for (s, &q) in nb.iter().enumerate().skip(s) {
            [nx[s], ny[s], nz[s], h[s]] = table[q as usize];
        }
        for s in len..padded {
            (nx[s], ny[s], nz[s], h[s]) = (0.0, 0.0, 0.0, f32::MAX);
        }
        self.first = ranges[i];
    }

    /// The weights of the candidates at the last [`Candidates::weigh`], in
    /// the order of `nb`, padding included.
    #[inline(always)]
    fn weights(&self) -> &[f32] {
        &self.cols[4 * self.padded..COLUMNS * self.padded]
    }

    /// Weights at `m` into the weight column, and the sums `Σ w`, `Σ w ±n_q` (each
    /// normal with the sign that aligns it to `M_n`) and `Σ w H_q`.
    ///
    /// For unit normals, `|M_n - (±n_q)|² = 2 - 2 |M_n · n_q|`. The sums are
    /// kept per lane (candidate `s` in lane `s % LANES`) and the lanes added
    /// in a fixed order at the end, so the result does not depend on
    /// anything but the candidates.
    ///
    /// # Safety
    ///
    /// As for `V`'s methods.
    #[inline(always)]
    unsafe fn weigh<V: Lanes, G: Profile>(
        &mut self,
        m: Range,
        inv_n2: f32,
        inv_h2: f32,
    ) -> (f64, Vec3, f64) {
        let (mx, my, mz, mh) = (m.n[0] as f32, m.n[1] as f32, m.n[2] as f32, m.h as f32);
        let (fn_, fh) = G::factors(inv_n2, inv_h2);
        // The point itself, by the same formula as the lanes below.
        let f = &self.first;
        let (w0, ws0) = {
            let (nx, ny, nz, h) = (f.n[0] as f32, f.n[1] as f32, f.n[2] as f32, f.h as f32);
            let d = mx * nx + my * ny + mz * nz;
            let dh = mh - h;
            let m1 = 1.0 - d.abs();
            let m1 = if m1 > 0.0 { m1 } else { 0.0 };
            let wl = G::weight(m1, dh * dh, (fn_, fh));
            (wl, f32::from_bits(wl.to_bits() ^ (d.to_bits() & (1 << 31))))
        };
        self.w0 = w0;
        let n = self.padded;
        assert!(
            n.is_multiple_of(LANES) && self.cols.len() == COLUMNS * n,
            "columns of one whole-lane length"
        );
        // Weights and sums in one loop: each lane the scalar formula above
        // (`maxps(m, 0)` is `if m > 0 { m } else { 0 }`; the sign of `d`
        // moved onto `w`).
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
