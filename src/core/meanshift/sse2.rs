//! The candidates' range parts gathered into columns, four at a time in
//! SSE registers (baseline x86-64: no detection needed).

use std::arch::x86_64::*;

/// Writes `table[nb[s]]` across the columns `cols` (`n_x`, `n_y`, `n_z`,
/// `H`) at slot `s` for the slots of every whole quad of `nb`: four rows
/// loaded, transposed into four columns (the SSE 4×4 transpose), stored.
/// Returns how many slots it wrote. Inlined into the mean shift, so that it
/// is compiled with the caller's instruction set (VEX three-operand forms
/// on the AVX2 path, no register copies).
///
/// # Safety
///
/// Each column must be at least `nb.len()` long.
#[inline(always)]
pub(super) unsafe fn gather_quads(table: &[[f32; 4]], nb: &[u32], cols: [&mut [f32]; 4]) -> usize {
    let [nx, ny, nz, h] = cols;
    let mut s = 0;
    // SAFETY: SSE2 is part of baseline x86-64; each row is a `[f32; 4]` of
    // `table` (indexed with a bounds check), each store writes slots
    // `s..s + 4 <= nb.len()` of a column at least that long (the caller's
    // promise).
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
    s
}
