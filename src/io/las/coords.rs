//! Positions and the raw X, Y, Z integers of LAS records: decoded as the
//! `las` crate decodes them (`Transform::direct`: scale times the integer
//! plus offset), encoded with a check that each fits an `i32`, and the
//! scale and offset chosen for a new file.

use crate::{Error, Result};
use ::las::{Header, Transform, Vector};
use std::path::Path;

/// The positions of raw records, as the `las` crate computes them
/// (`Transform::direct`: scale times the integer plus offset).
pub(crate) fn record_positions(h: &Header, records: &[u8], out: &mut Vec<[f64; 3]>) {
    positions_of(
        records,
        h.point_format().len() as usize,
        h.transforms(),
        out,
    )
}

/// The positions of raw records of `len` bytes with the transforms `t`
/// (X, Y, Z: an `i32` each at offsets 0, 4, 8), into `out`.
pub(super) fn positions_of(
    records: &[u8],
    len: usize,
    t: &Vector<Transform>,
    out: &mut Vec<[f64; 3]>,
) {
    out.clear();
    out.extend(records.chunks_exact(len).map(|r| {
        let at = |o: usize| i32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
        [t.x.direct(at(0)), t.y.direct(at(4)), t.z.direct(at(8))]
    }));
}

/// Converts a coordinate to the raw integer of `t`, if it fits.
pub(super) fn to_raw(v: f64, t: &Transform) -> Option<i32> {
    let r = ((v - t.offset) / t.scale).round();
    (r.is_finite() && r >= i32::MIN as f64 && r <= i32::MAX as f64).then_some(r as i32)
}

/// Checks that every position fits the transforms.
pub(super) fn check_positions(
    path: &Path,
    positions: &[[f64; 3]],
    t: &Vector<Transform>,
) -> Result<()> {
    for (i, p) in positions.iter().enumerate() {
        for (a, (name, tr)) in [("x", &t.x), ("y", &t.y), ("z", &t.z)]
            .into_iter()
            .enumerate()
        {
            if to_raw(p[a], tr).is_none() {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: format!(
                        "point {i}: {name} = {} cannot be represented with the header's scale {} \
                         and offset {} (the scaled value does not fit in a 32-bit integer); \
                         write to another format or move the points less",
                        p[a], tr.scale, tr.offset
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Writes the raw X, Y, Z of `p` into the record `rec`.
pub(super) fn put_xyz(rec: &mut [u8], p: &[f64; 3], t: &Vector<Transform>) {
    // Checked by `check_positions`.
    let r = [
        to_raw(p[0], &t.x).unwrap_or(0),
        to_raw(p[1], &t.y).unwrap_or(0),
        to_raw(p[2], &t.z).unwrap_or(0),
    ];
    rec[0..4].copy_from_slice(&r[0].to_le_bytes());
    rec[4..8].copy_from_slice(&r[1].to_le_bytes());
    rec[8..12].copy_from_slice(&r[2].to_le_bytes());
}

/// Scale and offset for one axis: a power of ten such that the half-extent
/// spans at most 1e9 steps, offset at the centre.
pub(super) fn transform_for(min: f64, max: f64) -> Transform {
    let half = (max - min) / 2.0;
    let centre = min + half;
    let exp = (half.max(1e-300) / 1e9).log10().ceil().max(-9.0);
    let scale = 10f64.powi(exp as i32);
    Transform {
        scale,
        offset: (centre / scale).round() * scale,
    }
}
