//! Writing LAS/LAZ: raw records through the `las` crate's writer
//! ([`RecordWriter`]); the same-format write ([`write_same`]: the input's
//! records with X, Y, Z and the replaced fields changed, new fields
//! appended as extra bytes) whole or chunk by chunk ([`SameWriter`], the
//! streamed pass), and the cross-format write ([`write_cross`]).

use super::coords::{check_positions, put_xyz, transform_for};
use super::data::LasData;
use super::fields::{add_extra_fields, parse_extra_dims, std_fields, ExtraDim, StdField};
use super::header::las_err;
use crate::io::column::{Col, ColView, Num, ScalarType};
use crate::io::interface::{unfit_value, NewFields};
use crate::{Error, Result};
use ::las::{point::Format as PointFormat, Builder, Header, PointDataBuilder, Transform, Vector};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// Points per block of [`write_records`].
const CHUNK: usize = 1 << 18;

/// A `las::Writer` fed with raw records. `las::Writer` panics in `Drop` if
/// closing fails, so an unfinished one is closed here, and leaked if that
/// fails too.
struct RecordWriter {
    writer: Option<::las::Writer<BufWriter<File>>>,
    format: PointFormat,
    transforms: Vector<Transform>,
}

impl RecordWriter {
    fn new(file: File, path: &Path, header: Header) -> Result<RecordWriter> {
        let format = *header.point_format();
        let transforms = *header.transforms();
        let writer = ::las::Writer::new(BufWriter::with_capacity(1 << 20, file), header)
            .map_err(las_err(path))?;
        Ok(RecordWriter {
            writer: Some(writer),
            format,
            transforms,
        })
    }

    /// Appends whole records (`buf` holds a multiple of the record length).
    fn write(&mut self, path: &Path, buf: Vec<u8>) -> Result<()> {
        let pd = PointDataBuilder::new()
            .with_format(self.format)
            .with_transforms(self.transforms)
            .build_from_bytes(buf)
            .map_err(las_err(path))?;
        match &mut self.writer {
            Some(w) => w.write_points(&pd).map_err(las_err(path)),
            None => Err(Error::io(
                path,
                std::io::Error::other("LAS writer already closed"),
            )),
        }
    }

    /// Closes the file (header counts and bounds, EVLRs) and hands it back.
    fn finish(mut self, path: &Path) -> Result<File> {
        let Some(mut w) = self.writer.take() else {
            return Err(Error::io(
                path,
                std::io::Error::other("LAS writer already closed"),
            ));
        };
        if let Err(e) = w.close() {
            std::mem::forget(w);
            return Err(las_err(path)(e));
        }
        let inner = w.into_inner().map_err(las_err(path))?;
        inner
            .into_inner()
            .map_err(|e| Error::io(path, e.into_error()))
    }
}

impl Drop for RecordWriter {
    fn drop(&mut self) {
        if let Some(mut w) = self.writer.take() {
            if w.close().is_err() {
                std::mem::forget(w);
            }
        }
    }
}

/// Writes records produced by `fill(rows, records)` to a new LAS/LAZ file.
fn write_records(
    file: File,
    path: &Path,
    header: Header,
    n: usize,
    mut fill: impl FnMut(std::ops::Range<usize>, &mut [u8]) -> Result<()>,
) -> Result<File> {
    let len = header.point_format().len() as usize;
    let mut w = RecordWriter::new(file, path, header)?;
    let mut start = 0;
    while start < n {
        let m = CHUNK.min(n - start);
        let mut buf = vec![0u8; m * len];
        fill(start..start + m, &mut buf)?;
        w.write(path, buf)?;
        start += m;
    }
    w.finish(path)
}

/// What a same-format write changes in the records: the output header's
/// layout, the new fields' offsets, and where replaced fields live.
struct SameLayout {
    t: Vector<Transform>,
    old_len: usize,
    new_len: usize,
    new_offsets: Vec<usize>,
    new_types: Vec<(String, ScalarType)>,
    std: Vec<StdField>,
    dims: Vec<ExtraDim>,
}

/// The output header of a same-format write of a file with header
/// `input` (laszip VLR dropped, compression by the output, extra-bytes
/// descriptors for the appended fields `new_types`).
fn same_layout(
    path: &Path,
    input: &Header,
    new_types: Vec<(String, ScalarType)>,
    compress: bool,
) -> Result<(Header, SameLayout)> {
    let format_id = input.point_format().to_u8().map_err(las_err(path))?;
    let std = std_fields(format_id);
    let dims = parse_extra_dims(input);
    let mut b = Builder::from(input.clone());
    b.vlrs.retain(|v| !::las::laz::is_laszip_vlr(v));
    b.evlrs.retain(|v| !::las::laz::is_laszip_vlr(v));
    b.point_format.is_compressed = compress;
    let new_offsets = if new_types.is_empty() {
        Vec::new()
    } else {
        add_extra_fields(path, &mut b, &dims, &new_types)?
    };
    let header = b.into_header().map_err(las_err(path))?;
    let layout = SameLayout {
        t: *header.transforms(),
        old_len: input.point_format().len() as usize,
        new_len: header.point_format().len() as usize,
        new_offsets,
        new_types,
        std,
        dims,
    };
    Ok((header, layout))
}

impl SameLayout {
    /// Fills the output records `buf` of the points `rows` from their input
    /// records `src` and new `positions` (both for `rows` only); the
    /// columns of `nf` are indexed from `col_base` (0 for whole columns,
    /// `rows.start` for columns of just these rows).
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &self,
        path: &Path,
        src: &[u8],
        positions: &[[f64; 3]],
        nf: &NewFields<'_>,
        rows: std::ops::Range<usize>,
        col_base: usize,
        buf: &mut [u8],
    ) -> Result<()> {
        enum Target<'a> {
            Dim(&'a ExtraDim),
            Std(StdField),
        }
        let overrides: Vec<(&str, Target<'_>, &Col<'_>)> = nf
            .overrides
            .iter()
            .filter_map(|(name, col)| {
                let target = match self.dims.iter().find(|d| d.name == *name && d.ty.is_some()) {
                    Some(d) => Target::Dim(d),
                    None => Target::Std(*self.std.iter().find(|f| f.name == name.as_str())?),
                };
                Some((name.as_str(), target, col))
            })
            .collect();
        let (old_len, new_len) = (self.old_len, self.new_len);
        for (k, rec) in buf.chunks_exact_mut(new_len).enumerate() {
            let i = rows.start + k;
            rec[..old_len].copy_from_slice(&src[k * old_len..(k + 1) * old_len]);
            put_xyz(rec, &positions[k], &self.t);
            for (name, target, col) in &overrides {
                let v = col.view().num(i - col_base);
                let ok = match target {
                    Target::Dim(d) => d.set(rec, v),
                    Target::Std(f) => f.set(rec, v),
                };
                if !ok {
                    return Err(unfit_value(
                        path,
                        name,
                        i,
                        v.to_f64(),
                        "the LAS field's type",
                    ));
                }
            }
        }
        let local = rows.start - col_base..rows.end - col_base;
        for ((name, col), (off, (_, ty))) in nf
            .appended
            .iter()
            .zip(self.new_offsets.iter().zip(&self.new_types))
        {
            let v = col.view();
            v.encode_strided(*ty, local.clone(), buf, new_len, *off, false)
                .map_err(|i| {
                    unfit_value(path, name, i + col_base, v.num(i).to_f64(), "extra bytes")
                })?;
        }
        Ok(())
    }
}

fn appended_types(nf: &NewFields<'_>) -> Vec<(String, ScalarType)> {
    nf.appended
        .iter()
        .map(|(n, c)| (n.clone(), c.view().scalar_type()))
        .collect()
}

/// Writes a LAS/LAZ read from a LAS/LAZ file back with new positions.
pub(crate) fn write_same(
    file: File,
    path: &Path,
    data: &LasData,
    positions: &[[f64; 3]],
    nf: &NewFields<'_>,
    compress: bool,
) -> Result<File> {
    let (header, lay) = same_layout(path, &data.header, appended_types(nf), compress)?;
    check_positions(path, positions, &lay.t)?;
    let old_len = lay.old_len;
    let src = data.points.raw_bytes();
    let file = write_records(file, path, header, positions.len(), |rows, buf| {
        lay.fill(
            path,
            &src[rows.start * old_len..rows.end * old_len],
            &positions[rows.clone()],
            nf,
            rows,
            0,
            buf,
        )
    })?;
    data.legacy.write_into(&file, path)?;
    Ok(file)
}

/// A same-format LAS/LAZ write fed with the input's records chunk by chunk,
/// in point order (the out-of-core writer): the same bytes as
/// [`write_same`] on the whole set.
pub(crate) struct SameWriter {
    lay: SameLayout,
    w: RecordWriter,
    done: usize,
    legacy: super::header::LegacyCounts,
}

impl SameWriter {
    /// Starts the output: `input` is the input's header (every EVLR),
    /// `shape` new fields with the names and types (any length) of those
    /// every chunk will bring, `positions` all new positions (checked
    /// against the output's scale and offset before anything is written,
    /// as [`write_same`] does).
    pub(crate) fn new(
        file: File,
        path: &Path,
        input: &Header,
        shape: &NewFields<'_>,
        positions: &[[f64; 3]],
        compress: bool,
        legacy: super::header::LegacyCounts,
    ) -> Result<SameWriter> {
        let (header, lay) = same_layout(path, input, appended_types(shape), compress)?;
        check_positions(path, positions, &lay.t)?;
        Ok(SameWriter {
            w: RecordWriter::new(file, path, header)?,
            lay,
            done: 0,
            legacy,
        })
    }

    /// Writes the next points: their input records, new positions, and
    /// new-field columns of just these points.
    pub(crate) fn write_chunk(
        &mut self,
        path: &Path,
        src: &[u8],
        positions: &[[f64; 3]],
        nf: &NewFields<'_>,
    ) -> Result<()> {
        let m = positions.len();
        if src.len() != m * self.lay.old_len {
            return Err(Error::InvalidParameter {
                name: "records",
                what: format!("{} bytes of records for {m} points", src.len()),
            });
        }
        let mut buf = vec![0u8; m * self.lay.new_len];
        let rows = self.done..self.done + m;
        self.lay
            .fill(path, src, positions, nf, rows, self.done, &mut buf)?;
        self.w.write(path, buf)?;
        self.done += m;
        Ok(())
    }

    /// Closes the output.
    pub(crate) fn finish(self, path: &Path) -> Result<File> {
        let file = self.w.finish(path)?;
        self.legacy.write_into(&file, path)?;
        Ok(file)
    }
}

/// Writes a LAS/LAZ from another format's set.
pub(crate) fn write_cross(
    file: File,
    path: &Path,
    positions: &[[f64; 3]],
    fields: &[(String, Col<'_>)],
    compress: bool,
) -> Result<File> {
    let n = positions.len();
    let field = |name: &str| {
        fields
            .iter()
            .find(|(f, _)| f == name)
            .map(|(_, c)| c.view())
    };
    let max_of = |name: &str| {
        field(name).map_or(0.0, |v| {
            (0..v.len()).map(|i| v.num(i).to_f64()).fold(0.0, f64::max)
        })
    };
    let has_rgb = ["red", "green", "blue"].iter().all(|c| field(c).is_some());
    let has_nir = has_rgb && field("nir").is_some();
    let has_gps = field("gps_time").is_some();
    let extended = has_nir
        || field("overlap").is_some()
        || field("scanner_channel").is_some()
        || max_of("return_number") > 7.0
        || max_of("number_of_returns") > 7.0
        || max_of("classification") > 31.0;
    let format_id: u8 = if extended {
        match (has_rgb, has_nir) {
            (true, true) => 8,
            (true, false) => 7,
            _ => 6,
        }
    } else {
        u8::from(has_gps) + 2 * u8::from(has_rgb)
    };
    let std = std_fields(format_id);
    let colour = |name: &str| matches!(name, "red" | "green" | "blue" | "nir");
    let value = |name: &str, c: &Col<'_>, i: usize| {
        let v = c.view();
        match (colour(name), v) {
            (true, ColView::U8(s)) => Num::I(s[i] as i128 * 257),
            _ => v.num(i),
        }
    };
    // Standard fields where every value fits, extra bytes for the rest.
    let base_len = PointFormat::new(format_id).map_err(las_err(path))?.len() as usize;
    let mut scratch = vec![0u8; base_len];
    let mut std_map: Vec<(StdField, &str, &Col<'_>)> = Vec::new();
    let mut extra: Vec<(String, ScalarType, &Col<'_>)> = Vec::new();
    for (name, col) in fields {
        let target = std.iter().find(|f| f.name == name.as_str()).copied();
        let fits = target.is_some_and(|f| (0..n).all(|i| f.set(&mut scratch, value(name, col, i))));
        match target {
            Some(f) if fits => std_map.push((f, name, col)),
            _ => extra.push((name.clone(), col.view().scalar_type(), col)),
        }
    }
    let mut b = Builder::from((1, if extended { 4 } else { 2 }));
    b.point_format = PointFormat::new(format_id).map_err(las_err(path))?;
    b.point_format.is_compressed = compress;
    b.generating_software = "msdenoise".to_string();
    b.system_identifier = "msdenoise".to_string();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (i, p) in positions.iter().enumerate() {
        for a in 0..3 {
            if !p[a].is_finite() {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: format!("point {i}: coordinate {} is not finite", p[a]),
                });
            }
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if n > 0 {
        b.transforms = Vector {
            x: transform_for(lo[0], hi[0]),
            y: transform_for(lo[1], hi[1]),
            z: transform_for(lo[2], hi[2]),
        };
    }
    let types: Vec<(String, ScalarType)> = extra.iter().map(|(n, t, _)| (n.clone(), *t)).collect();
    let offsets = if types.is_empty() {
        Vec::new()
    } else {
        add_extra_fields(path, &mut b, &[], &types)?
    };
    let header = b.into_header().map_err(las_err(path))?;
    let t = *header.transforms();
    check_positions(path, positions, &t)?;
    let len = header.point_format().len() as usize;
    write_records(file, path, header, n, |rows, buf| {
        for (k, rec) in buf.chunks_exact_mut(len).enumerate() {
            let i = rows.start + k;
            put_xyz(rec, &positions[i], &t);
            for (f, name, col) in &std_map {
                f.set(rec, value(name, col, i));
            }
        }
        for ((name, ty, col), off) in extra.iter().zip(&offsets) {
            let v = col.view();
            v.encode_strided(*ty, rows.clone(), buf, len, *off, false)
                .map_err(|i| unfit_value(path, name, i, v.num(i).to_f64(), "extra bytes"))?;
        }
        Ok(())
    })
}
