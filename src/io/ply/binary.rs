//! Binary PLY bodies: their layout checked ([`body_layout`]), vertex
//! records decoded ([`decode_vertices`]: fixed-stride records column by
//! column in parallel, records with a list property one by one) and encoded
//! ([`write_vertices`]). [`read_body`] is [`super::read`]'s binary half; the
//! memory-mapped [`super::PlyMap`] decodes chunks with the same code.

use super::header::{empty_vcols, fixed_stride, malformed, Encoding, PlyData, PropKind, VCol};
use super::props::{OutKind, OutProp};
use crate::io::column::{decode_strided, get_num, put_num, ColView, Num, ScalarType};
use crate::io::interface::{unfit_value, write_err};
use crate::{Error, Result};
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

/// Records per parallel task of the positions' decoding.
const DECODE_CHUNK: usize = 16_384;

fn truncated(path: &Path, element: &str, need: usize, at: usize, have: usize) -> Error {
    malformed(
        path,
        format!(
            "PLY body truncated: element '{element}' needs {need} more bytes at offset {at}, but \
             the file ends at {have}"
        ),
    )
}

/// The byte ranges of the elements of a binary body that starts at `pos`,
/// or the error for a truncated or damaged one: the first record (in file
/// order) that does not fit, named by its element or, in the vertex
/// element, its property.
pub(super) fn body_layout(
    path: &Path,
    bytes: &[u8],
    mut pos: usize,
    data: &PlyData,
) -> Result<Vec<(usize, usize)>> {
    let be = data.encoding == Encoding::BinaryBe;
    let mut ranges = Vec::with_capacity(data.elements.len());
    // As a run of `take`s of `size` bytes would fail: at the first that
    // does not fit.
    let skip_items = |pos: &mut usize, k: usize, size: usize, what: &str| -> Result<()> {
        let room = bytes.len() - *pos;
        match k.checked_mul(size).filter(|&l| l <= room) {
            Some(l) => {
                *pos += l;
                Ok(())
            }
            None => {
                *pos += room / size * size;
                Err(truncated(path, what, size, *pos, bytes.len()))
            }
        }
    };
    for (ei, el) in data.elements.iter().enumerate() {
        let n = el.count;
        let start = pos;
        if let Some(stride) = fixed_stride(&el.props) {
            let len = n
                .checked_mul(stride)
                .filter(|&l| l <= bytes.len() - pos)
                .ok_or_else(|| {
                    truncated(path, &el.name, n.saturating_mul(stride), pos, bytes.len())
                })?;
            pos += len;
        } else if ei == data.vertex {
            for _ in 0..n {
                for prop in &el.props {
                    match &prop.kind {
                        PropKind::Scalar(t, _) => skip_items(&mut pos, 1, t.size(), &prop.name)?,
                        PropKind::List { count, item, .. } => {
                            let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                            skip_items(&mut pos, k, item.size(), &prop.name)?;
                        }
                    }
                }
            }
        } else {
            for _ in 0..n {
                for prop in &el.props {
                    match prop.kind {
                        PropKind::Scalar(t, _) => skip(path, bytes, &mut pos, t.size(), &el.name)?,
                        PropKind::List { count, item, .. } => {
                            let k = list_len(path, bytes, &mut pos, count, be, &el.name)?;
                            let len = k.saturating_mul(item.size());
                            skip(path, bytes, &mut pos, len, &el.name)?;
                        }
                    }
                }
            }
        }
        ranges.push((start, pos));
    }
    Ok(ranges)
}

/// Decodes a binary body that starts at byte `body` of `bytes`, checked
/// first ([`body_layout`]): returns the positions, the other vertex
/// properties go to `data.vcols` and the other elements' bytes to their
/// bodies.
pub(super) fn read_body(
    path: &Path,
    bytes: &[u8],
    body: usize,
    data: &mut PlyData,
) -> Result<Vec<[f64; 3]>> {
    let ranges = body_layout(path, bytes, body, data)?;
    let mut positions = Vec::new();
    for (ei, &(start, end)) in ranges.iter().enumerate() {
        if ei == data.vertex {
            let mut cols = Vec::new();
            let n = data.elements[ei].count;
            decode_vertices(path, bytes, data, start, n, &mut positions, Some(&mut cols))?;
            data.vcols = cols;
        } else {
            data.elements[ei].body = bytes[start..end].to_vec();
        }
    }
    Ok(positions)
}

/// Decodes the `m` vertex records that start at byte `at` of `bytes` (a
/// body [`body_layout`] accepted, so every record is there): their
/// positions into `positions`, and when `cols` is given every other
/// property into it. Returns the byte after the last record.
#[allow(clippy::too_many_arguments)]
pub(super) fn decode_vertices(
    path: &Path,
    bytes: &[u8],
    data: &PlyData,
    at: usize,
    m: usize,
    positions: &mut Vec<[f64; 3]>,
    mut cols: Option<&mut Vec<VCol>>,
) -> Result<usize> {
    let be = data.encoding == Encoding::BinaryBe;
    let props = data.vprops();
    let stride = fixed_stride(props);
    positions.clear();
    if let Some(c) = cols.as_deref_mut() {
        // Fixed-stride columns are decoded whole below: no room needed.
        *c = empty_vcols(data, if stride.is_some() { 0 } else { m });
    }
    if let Some(stride) = stride {
        let block = &bytes[at..at + m * stride];
        positions.resize(m, [0.0; 3]);
        // Each property's type and offset in the record.
        let fields: Vec<(ScalarType, usize)> = props
            .iter()
            .scan(0, |off, p| {
                let PropKind::Scalar(t, _) = p.kind else {
                    unreachable!("fixed stride implies scalars")
                };
                *off += t.size();
                Some((t, *off - t.size()))
            })
            .collect();
        let axes: Vec<(usize, ScalarType, usize)> = (data.vcols.iter().zip(&fields))
            .filter_map(|(col, &(t, off))| match col {
                VCol::Pos(a) => Some((*a, t, off)),
                _ => None,
            })
            .collect();
        // The positions by blocks of records and every other property by
        // column, in parallel: each pass over the body reads all of it (a
        // record is longer than a cache line).
        rayon::join(
            || {
                positions
                    .par_chunks_mut(DECODE_CHUNK)
                    .zip(block.par_chunks(DECODE_CHUNK * stride))
                    .for_each(|(p, b)| {
                        for &(a, t, off) in &axes {
                            decode_axis(b, stride, off, t, be, a, p);
                        }
                    })
            },
            || {
                if let Some(c) = cols {
                    c.par_iter_mut().zip(&fields).for_each(|(col, &(t, off))| {
                        if let VCol::Scalar(c) = col {
                            *c = decode_strided(block, m, stride, off, t, be);
                        }
                    })
                }
            },
        );
        return Ok(at + m * stride);
    }
    let mut pos = at;
    for _ in 0..m {
        let mut p = [0.0f64; 3];
        for (k, prop) in props.iter().enumerate() {
            let col = cols.as_deref_mut().map(|c| &mut c[k]);
            match (&prop.kind, &data.vcols[k], col) {
                (PropKind::Scalar(t, _), VCol::Pos(a), _) => {
                    p[*a] = take(path, bytes, &mut pos, *t, be, &prop.name)?.to_f64();
                }
                (PropKind::Scalar(t, _), _, Some(VCol::Scalar(c))) => {
                    c.push_num(take(path, bytes, &mut pos, *t, be, &prop.name)?);
                }
                (PropKind::Scalar(t, _), _, _) => {
                    skip(path, bytes, &mut pos, t.size(), &prop.name)?;
                }
                (PropKind::List { count, item, .. }, _, Some(VCol::List { starts, items })) => {
                    let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                    for _ in 0..k {
                        items.push_num(take(path, bytes, &mut pos, *item, be, &prop.name)?);
                    }
                    starts.push(items.len());
                }
                (PropKind::List { count, item, .. }, _, _) => {
                    let k = list_len(path, bytes, &mut pos, *count, be, &prop.name)?;
                    skip(
                        path,
                        bytes,
                        &mut pos,
                        k.saturating_mul(item.size()),
                        &prop.name,
                    )?;
                }
            }
        }
        positions.push(p);
    }
    Ok(pos)
}

fn decode_axis(
    block: &[u8],
    stride: usize,
    off: usize,
    t: ScalarType,
    be: bool,
    axis: usize,
    positions: &mut [[f64; 3]],
) {
    let recs = block.chunks_exact(stride);
    match (t, be) {
        (ScalarType::F32, false) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                p[axis] = f32::from_le_bytes([r[off], r[off + 1], r[off + 2], r[off + 3]]) as f64;
            }
        }
        (ScalarType::F32, true) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                p[axis] = f32::from_be_bytes([r[off], r[off + 1], r[off + 2], r[off + 3]]) as f64;
            }
        }
        (_, false) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                let mut b = [0u8; 8];
                b.copy_from_slice(&r[off..off + 8]);
                p[axis] = f64::from_le_bytes(b);
            }
        }
        (_, true) => {
            for (p, r) in positions.iter_mut().zip(recs) {
                let mut b = [0u8; 8];
                b.copy_from_slice(&r[off..off + 8]);
                p[axis] = f64::from_be_bytes(b);
            }
        }
    }
}

fn skip(path: &Path, bytes: &[u8], pos: &mut usize, len: usize, element: &str) -> Result<()> {
    if len > bytes.len() - *pos {
        return Err(truncated(path, element, len, *pos, bytes.len()));
    }
    *pos += len;
    Ok(())
}

fn take(
    path: &Path,
    bytes: &[u8],
    pos: &mut usize,
    t: ScalarType,
    be: bool,
    what: &str,
) -> Result<Num> {
    let s = t.size();
    if s > bytes.len() - *pos {
        return Err(truncated(path, what, s, *pos, bytes.len()));
    }
    let v = get_num(&bytes[*pos..*pos + s], t, be);
    *pos += s;
    Ok(v)
}

fn list_len(
    path: &Path,
    bytes: &[u8],
    pos: &mut usize,
    t: ScalarType,
    be: bool,
    what: &str,
) -> Result<usize> {
    let at = *pos;
    let n = take(path, bytes, pos, t, be, what)?;
    n.to_int()
        .and_then(|i| usize::try_from(i).ok())
        .ok_or_else(|| {
            malformed(
                path,
                format!("PLY body: negative list length {n} at offset {at}"),
            )
        })
}

/// Vertices encoded per block of [`write_vertices`].
const CHUNK: usize = 1 << 16;

/// Encodes vertices (`positions` and the columns of `props`, rows from 0)
/// as binary records; `base` is the index of the first, for error
/// messages.
pub(super) fn write_vertices(
    out: &mut impl Write,
    path: &Path,
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    be: bool,
    base: usize,
) -> Result<()> {
    let n = positions.len();
    let stride: Option<usize> = props
        .iter()
        .map(|p| match &p.kind {
            OutKind::Pos(_, t, _) | OutKind::Scalar(t, _, _) => Some(t.size()),
            OutKind::List { .. } => None,
        })
        .sum();
    if let Some(stride) = stride {
        let mut buf = vec![0u8; CHUNK.min(n.max(1)) * stride];
        let mut start = 0;
        while start < n {
            let m = CHUNK.min(n - start);
            let block = &mut buf[..m * stride];
            // Runs of records encoded in parallel; the error is the first
            // value that does not fit, in (row, property) order.
            let unfit = block
                .par_chunks_mut(ENCODE_RUN * stride)
                .enumerate()
                .filter_map(|(r, run)| {
                    let first = start + r * ENCODE_RUN;
                    let rows = first..first + run.len() / stride;
                    encode_records(props, positions, rows, run, stride, be)
                })
                .min();
            if let Some((i, pi)) = unfit {
                let p = &props[pi];
                let OutKind::Scalar(t, _, v) = &p.kind else {
                    unreachable!("only scalar columns can hold values that do not fit")
                };
                return Err(unfit_scalar(path, &p.name, *t, v, i, base));
            }
            out.write_all(block).map_err(write_err(path))?;
            start += m;
        }
        return Ok(());
    }
    // Slow path: a vertex list property.
    let mut buf = Vec::with_capacity(1 << 20);
    for (i, pos) in positions.iter().enumerate() {
        for p in props {
            match &p.kind {
                OutKind::Pos(a, t, _) => {
                    push(&mut buf, *t, Num::F(pos[*a]), be);
                }
                OutKind::Scalar(t, _, v) => {
                    if !push(&mut buf, *t, v.num(i), be) {
                        return Err(unfit_scalar(path, &p.name, *t, v, i, base));
                    }
                }
                OutKind::List {
                    count,
                    item,
                    starts,
                    items,
                    ..
                } => {
                    let (s, e) = (starts[i], starts[i + 1]);
                    if !push(&mut buf, *count, Num::I((e - s) as i128), be) {
                        return Err(unfit_value(
                            path,
                            &p.name,
                            base + i,
                            (e - s) as f64,
                            count.ply_name(),
                        ));
                    }
                    for k in s..e {
                        push(&mut buf, *item, items.num(k), be);
                    }
                }
            }
        }
        if buf.len() >= 1 << 20 {
            out.write_all(&buf).map_err(write_err(path))?;
            buf.clear();
        }
    }
    out.write_all(&buf).map_err(write_err(path))
}

/// The error for row `i` of the column `v` of property `name`, whose value
/// does not fit type `t` (the row is point `base + i` of the file).
fn unfit_scalar(
    path: &Path,
    name: &str,
    t: ScalarType,
    v: &ColView<'_>,
    i: usize,
    base: usize,
) -> Error {
    unfit_value(path, name, base + i, v.num(i).to_f64(), t.ply_name())
}

/// Records per parallel task of [`write_vertices`].
const ENCODE_RUN: usize = 4096;

/// Encodes the fixed-size records of the vertices `rows` into `run`; the
/// first value that does not fit its type, as (row, property index).
fn encode_records(
    props: &[OutProp<'_>],
    positions: &[[f64; 3]],
    rows: std::ops::Range<usize>,
    run: &mut [u8],
    stride: usize,
    be: bool,
) -> Option<(usize, usize)> {
    let mut off = 0;
    let mut unfit = None;
    for (pi, p) in props.iter().enumerate() {
        match &p.kind {
            OutKind::Pos(a, t, _) => {
                encode_axis(&positions[rows.clone()], *a, *t, be, run, stride, off);
                off += t.size();
            }
            OutKind::Scalar(t, _, v) => {
                if let Err(i) = v.encode_strided(*t, rows.clone(), run, stride, off, be) {
                    unfit = Some(unfit.map_or((i, pi), |u: (usize, usize)| u.min((i, pi))));
                }
                off += t.size();
            }
            OutKind::List { .. } => unreachable!("fixed stride implies scalars"),
        }
    }
    unfit
}

fn push(buf: &mut Vec<u8>, t: ScalarType, n: Num, be: bool) -> bool {
    let at = buf.len();
    buf.resize(at + t.size(), 0);
    put_num(&mut buf[at..], t, n, be)
}

fn encode_axis(
    pos: &[[f64; 3]],
    axis: usize,
    t: ScalarType,
    be: bool,
    block: &mut [u8],
    stride: usize,
    off: usize,
) {
    let recs = block.chunks_exact_mut(stride);
    match (t, be) {
        (ScalarType::F32, false) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 4].copy_from_slice(&(p[axis] as f32).to_le_bytes());
            }
        }
        (ScalarType::F32, true) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 4].copy_from_slice(&(p[axis] as f32).to_be_bytes());
            }
        }
        (_, false) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 8].copy_from_slice(&p[axis].to_le_bytes());
            }
        }
        (_, true) => {
            for (r, p) in recs.zip(pos) {
                r[off..off + 8].copy_from_slice(&p[axis].to_be_bytes());
            }
        }
    }
}
