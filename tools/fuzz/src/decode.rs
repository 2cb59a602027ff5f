//! Decoding of fuzz bytes into a small point set and parameters for
//! `msdenoise::core::denoise`, and the properties every run must have.
//!
//! Shared by the `core` fuzz target and by the regression tests of the main
//! crate (`tests/prop_core.rs` includes this file with `#[path]`), so a
//! crash input replays exactly.
//!
//! Layout: 4 header bytes, then points.
//! - byte 0: bits 0–1 method (meanshift, trilateral, bilateral, laplacian),
//!   bit 2 Epanechnikov kernel, bit 3 octree clustering, bits 4–5 the
//!   coordinate encoding (below), bit 6 `h_normal`/`h_curvature` given,
//!   bit 7 few mean-shift steps.
//! - byte 1: `k` (0: automatic, else `1 + b % 48`).
//! - byte 2: `iterations` (`b % 5`: 0 automatic, else `b % 5 - 1`, so 0–3).
//! - byte 3: low nibble `mode_radius`, high nibble `sigma_spatial`.
//! - points, at most [`MAX_POINTS`], by encoding: 0: one byte per
//!   coordinate on a grid of step 1/8 (duplicates, collinear and coplanar
//!   sets come easily); 1: `i16` LE / 1024; 2: raw `f64` LE (any value:
//!   NaN, infinities, 1e308, subnormals); 3: raw `f32` LE.

use msdenoise::core::{Clustering, Kernel, Method, Params};

/// Largest point set decoded.
pub const MAX_POINTS: usize = 300;

/// One decoded case.
#[derive(Clone, Debug)]
pub struct CoreCase {
    pub points: Vec<[f64; 3]>,
    pub params: Params,
    /// Whether every finite input is small enough that finite outputs are
    /// required (encodings 0, 1, 3; raw `f64` may be near `f64::MAX`).
    pub bounded: bool,
}

/// Decodes a case; `None` for fewer than 4 bytes.
pub fn decode(data: &[u8]) -> Option<CoreCase> {
    if data.len() < 4 {
        return None;
    }
    let (h, rest) = data.split_at(4);
    let method = [
        Method::MeanShift,
        Method::Trilateral,
        Method::Bilateral,
        Method::Laplacian,
    ][(h[0] & 3) as usize];
    let kernel = if h[0] & 4 != 0 {
        Kernel::Epanechnikov
    } else {
        Kernel::Gaussian
    };
    let clustering = if h[0] & 8 != 0 {
        Clustering::Octree
    } else {
        Clustering::Pairwise
    };
    let encoding = (h[0] >> 4) & 3;
    let given_bandwidth = h[0] & 64 != 0;
    let k = (h[1] != 0).then(|| 1 + h[1] as usize % 48);
    let iterations = match h[2] % 5 {
        0 => None,
        x => Some(x as usize - 1),
    };
    let params = Params {
        method,
        k,
        iterations,
        kernel,
        clustering,
        h_normal: given_bandwidth.then_some(0.05 + f64::from(h[3] & 7) * 0.1),
        h_curvature: given_bandwidth.then_some(0.001 + f64::from(h[3] >> 5) * 0.01),
        max_shift_steps: if h[0] & 128 != 0 { 1 } else { 20 },
        mode_radius: 0.25 + f64::from(h[3] & 15) * 0.25,
        sigma_spatial: 0.25 + f64::from(h[3] >> 4) * 0.25,
        ..Params::default()
    };
    let (size, bounded) = match encoding {
        0 => (3, true),
        1 => (6, true),
        2 => (24, false),
        _ => (12, true),
    };
    let points = rest
        .chunks_exact(size)
        .take(MAX_POINTS)
        .map(|c| {
            let mut p = [0.0; 3];
            for (a, v) in p.iter_mut().enumerate() {
                *v = match encoding {
                    0 => (f64::from(c[a]) - 128.0) * 0.125,
                    1 => f64::from(i16::from_le_bytes([c[2 * a], c[2 * a + 1]])) / 1024.0,
                    2 => f64::from_le_bytes(c[8 * a..8 * a + 8].try_into().unwrap()),
                    _ => f64::from(f32::from_le_bytes(c[4 * a..4 * a + 4].try_into().unwrap())),
                };
            }
            p
        })
        .collect();
    Some(CoreCase {
        points,
        params,
        bounded,
    })
}

fn finite(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// Runs `denoise` on a case and checks what every run must satisfy: `Ok`
/// (the parameters are valid), one position, normal and label per input,
/// non-finite inputs left bit for bit, finite inputs giving finite outputs
/// and unit or zero normals (for bounded cases).
pub fn check(case: &CoreCase) -> Result<(), String> {
    let n = case.points.len();
    let out = msdenoise::core::denoise(&case.points, &case.params, &msdenoise::core::Silent)
        .map_err(|e| format!("denoise failed on valid parameters: {e}"))?;
    if out.positions.len() != n || out.normals.len() != n {
        return Err(format!(
            "{n} inputs gave {} positions and {} normals",
            out.positions.len(),
            out.normals.len()
        ));
    }
    if let Some(l) = &out.labels {
        if l.len() != n {
            return Err(format!("{n} inputs gave {} labels", l.len()));
        }
    }
    for (i, (p, q)) in case.points.iter().zip(&out.positions).enumerate() {
        if !finite(p) {
            if p.map(f64::to_bits) != q.map(f64::to_bits) {
                return Err(format!("non-finite point {i} {p:?} moved to {q:?}"));
            }
        } else if case.bounded && !finite(q) {
            return Err(format!("finite point {i} {p:?} became {q:?}"));
        }
        if case.bounded && finite(p) {
            let m = &out.normals[i];
            let len = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            if !(len == 0.0 || (len - 1.0).abs() < 1e-6) {
                return Err(format!("point {i}: normal {m:?} is neither unit nor zero"));
            }
        }
    }
    Ok(())
}
