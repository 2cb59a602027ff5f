//! Streaming reads and writes, for clouds that do not fit in memory: the
//! out-of-core engine's input and its final output pass.
//!
//! The write is a single pass over the input file in point order, a chunk
//! of points at a time: each chunk is decoded as [`crate::io::read`] would
//! decode it, its positions replaced by the new ones (by original point
//! index) and the asked-for fields added, and it is encoded by the very
//! code [`crate::io::write`] uses, so the output is byte for byte what the
//! in-memory path writes. Memory: one chunk of records. What depends on the
//! whole set is settled before the first chunk: the header, the type of an
//! appended `segment` property (PLY: `uint` unless a label needs 64 bits),
//! and, for LAS, that every position fits the scale and offset.
//!
//! Streamed here: LAS/LAZ → LAS/LAZ, PLY → PLY, XYZ → XYZ. Cross-format
//! writes (and sets built in memory) go through [`crate::io::write`].

use super::column::{Col, ColView, ColumnData};
use super::interface::{ChunkFields, NewFields};
use super::{las, Format, InputFile, TempFile};
use crate::{Error, Result};
use std::io::{BufReader, Read};
use std::path::Path;

pub use super::interface::PositionSink;

/// Points per chunk of a streamed write.
pub const CHUNK: usize = 1 << 16;

/// New per-point fields of a streamed write, by original point index.
#[derive(Clone, Copy, Default)]
pub struct StreamFields<'a> {
    /// Written as `segment` (as [`crate::io::ExtraFields::segment`]).
    pub segment: Option<&'a [u64]>,
    /// Written as `nx`, `ny`, `nz`.
    pub normal: Option<&'a [[f64; 3]]>,
    /// Write `displacement`: the distance from the input position to the new one.
    pub displacement: bool,
    /// Written as `classification` (as [`crate::io::ExtraFields::classification`]).
    pub classification: Option<&'a [u8]>,
}

/// Where a streamed LAS/LAZ write takes the input's point records from.
pub enum LasRecords<'a> {
    /// Decode the input file again.
    Decode,
    /// A file of the input's raw records, in point order (what
    /// [`cache_las_records`] wrote: a LAZ input decoded once).
    Cached(&'a Path),
}

/// Whether [`write_streamed`] handles input format `from` to output `to`.
pub fn streams(from: Format, to: Format) -> bool {
    matches!(
        (from, to),
        (Format::Las | Format::Laz, Format::Las | Format::Laz)
            | (Format::Ply, Format::Ply)
            | (Format::Xyz, Format::Xyz)
    )
}

/// The new fields of rows `rows` as columns (for a chunk: its rows only),
/// in [`crate::io::ExtraFields`]'s order, split by [`NewFields::split`]: a
/// field the input has replaces it, the others are appended.
fn chunk_fields<'a>(
    fields: &StreamFields<'a>,
    rows: std::ops::Range<usize>,
    displacement: Option<&'a [f64]>,
    is_native: &dyn Fn(&str) -> bool,
) -> Result<NewFields<'a>> {
    let extras = super::ExtraFields {
        segment: fields.segment.map(|s| &s[rows.clone()]),
        normal: fields.normal.map(|s| &s[rows.clone()]),
        displacement,
        classification: fields.classification.map(|s| &s[rows.clone()]),
    };
    Ok(NewFields::split(extras.columns(rows.len())?, is_native))
}

/// The new fields' names and types (no values) for headers; an appended
/// `segment` is typed over all labels, as [`crate::io::write`] types it.
fn shape_fields<'a>(
    fields: &StreamFields<'a>,
    is_native: &dyn Fn(&str) -> bool,
) -> Result<NewFields<'a>> {
    let disp: Option<&[f64]> = fields.displacement.then_some(&[]);
    let mut nf = chunk_fields(
        &StreamFields {
            segment: fields.segment.map(|_| &[][..]),
            normal: fields.normal.map(|_| &[][..]),
            displacement: fields.displacement,
            classification: fields.classification.map(|_| &[][..]),
        },
        0..0,
        disp,
        is_native,
    )?;
    if let Some(seg) = fields.segment {
        for (name, col) in nf.appended.iter_mut().chain(nf.overrides.iter_mut()) {
            if name == "segment" {
                *col = Col::Borrowed(ColView::U64(seg));
            }
        }
    }
    Ok(nf)
}

/// The fields of a streamed write, with the new positions (for
/// `displacement`).
struct Fields<'a> {
    fields: StreamFields<'a>,
    positions: &'a [[f64; 3]],
    chunk: usize,
}

impl<'a> ChunkFields<'a> for Fields<'a> {
    fn chunk_points(&self) -> usize {
        self.chunk
    }

    fn shape(&self, is_native: &dyn Fn(&str) -> bool) -> Result<NewFields<'a>> {
        shape_fields(&self.fields, is_native)
    }

    fn chunk(
        &self,
        rows: std::ops::Range<usize>,
        old: &[[f64; 3]],
        is_native: &dyn Fn(&str) -> bool,
    ) -> Result<NewFields<'a>> {
        let new = self
            .positions
            .get(rows.clone())
            .ok_or_else(|| Error::InvalidParameter {
                name: "positions",
                what: format!(
                    "{} positions, point {} asked",
                    self.positions.len(),
                    rows.end
                ),
            })?;
        if let Some(s) = self.fields.segment.filter(|s| s.len() < rows.end) {
            return Err(Error::InvalidParameter {
                name: "extras.segment",
                what: format!("{} values, point {} asked", s.len(), rows.end),
            });
        }
        if let Some(s) = self.fields.normal.filter(|s| s.len() < rows.end) {
            return Err(Error::InvalidParameter {
                name: "extras.normal",
                what: format!("{} values, point {} asked", s.len(), rows.end),
            });
        }
        if let Some(s) = self.fields.classification.filter(|s| s.len() < rows.end) {
            return Err(Error::InvalidParameter {
                name: "extras.classification",
                what: format!("{} values, point {} asked", s.len(), rows.end),
            });
        }
        let disp = if self.fields.displacement {
            let mut d = Vec::new();
            displacements(old, new, &mut d);
            Some(Col::Owned(ColumnData::F64(d)))
        } else {
            None
        };
        let mut nf = chunk_fields(&self.fields, rows, None, is_native)?;
        if let Some(d) = disp {
            nf.push("displacement".to_string(), d, is_native);
        }
        Ok(nf)
    }
}

/// Streams the positions of a text input (ASCII PLY or XYZ), parsed and
/// checked as [`crate::io::read`] does: `f(n, batch)` in point order, `n`
/// the number of points when the format says it up front (PLY), else 0.
/// Returns the number of points.
pub fn text_positions(path: &Path, f: &mut PositionSink<'_>) -> Result<u64> {
    text_positions_chunked(path, CHUNK, f)
}

pub(crate) fn text_positions_chunked(
    path: &Path,
    chunk: usize,
    f: &mut PositionSink<'_>,
) -> Result<u64> {
    let chunk = chunk.max(1);
    match Format::from_path(path)? {
        Format::Ply => super::ply::ascii_positions(path, chunk, f),
        Format::Xyz => super::xyz::positions(path, chunk, &mut |b| f(0, b)),
        _ => Err(Error::InvalidParameter {
            name: "path",
            what: format!("{} is not a text format (ASCII PLY, XYZ)", path.display()),
        }),
    }
}

/// Distances from `old` to `new`, as the CLI computes `displacement`.
fn displacements(old: &[[f64; 3]], new: &[[f64; 3]], out: &mut Vec<f64>) {
    use crate::core::geom;
    out.clear();
    out.extend(
        old.iter()
            .zip(new)
            .map(|(a, b)| geom::norm(geom::sub(*b, *a))),
    );
}

fn check_lengths(n: u64, positions: usize, fields: &StreamFields<'_>) -> Result<()> {
    let bad = |name: &'static str, len: usize| Error::InvalidParameter {
        name,
        what: format!("{len} values for {n} points"),
    };
    if positions as u64 != n {
        return Err(bad("positions", positions));
    }
    if let Some(s) = fields.segment.filter(|s| s.len() as u64 != n) {
        return Err(bad("extras.segment", s.len()));
    }
    if let Some(s) = fields.normal.filter(|s| s.len() as u64 != n) {
        return Err(bad("extras.normal", s.len()));
    }
    if let Some(s) = fields.classification.filter(|s| s.len() as u64 != n) {
        return Err(bad("extras.classification", s.len()));
    }
    Ok(())
}

/// Writes `output` from the file `input` with the positions replaced by
/// `positions` (by point index) and `fields` added, in one streaming pass
/// over the input; the same bytes as [`crate::io::read`] then
/// [`crate::io::write`]. Only the pairs [`streams`] accepts
/// ([`Error::Unsupported`] otherwise). Written to a temporary name and
/// renamed when complete; writing over the input is refused.
pub fn write_streamed(
    input: &Path,
    output: &Path,
    positions: &[[f64; 3]],
    fields: &StreamFields<'_>,
    records: LasRecords<'_>,
) -> Result<()> {
    write_chunked(input, output, positions, fields, records, CHUNK)
}

/// [`write_streamed`] in chunks of `chunk` points (tests use small ones).
pub(crate) fn write_chunked(
    input: &Path,
    output: &Path,
    positions: &[[f64; 3]],
    fields: &StreamFields<'_>,
    records: LasRecords<'_>,
    chunk: usize,
) -> Result<()> {
    let chunk = chunk.max(1);
    let from = Format::from_path(input)?;
    let to = Format::from_path(output)?;
    if !streams(from, to) {
        return Err(Error::Unsupported {
            path: output.to_path_buf(),
            what: format!("a streamed write from {from:?} to {to:?}"),
        });
    }
    if InputFile::new(input).is(output) {
        return Err(Error::OverwritesInput {
            path: output.to_path_buf(),
        });
    }
    let chunked = Fields {
        fields: *fields,
        positions,
        chunk,
    };
    let tmp = TempFile::create(output)?;
    let file = tmp.file.try_clone().map_err(|e| Error::io(output, e))?;
    let file = match to {
        Format::Ply => super::ply::write_streamed(input, output, file, positions, &chunked)?,
        Format::Xyz => super::xyz::write_streamed(input, output, file, positions, &chunked)?,
        Format::Las | Format::Laz => las_streamed(
            input,
            output,
            file,
            positions,
            fields,
            records,
            to == Format::Laz,
            chunk,
        )?,
    };
    drop(file);
    tmp.commit(output)
}

#[allow(clippy::too_many_arguments)]
fn las_streamed(
    input: &Path,
    output: &Path,
    file: std::fs::File,
    positions: &[[f64; 3]],
    fields: &StreamFields<'_>,
    records: LasRecords<'_>,
    compress: bool,
    chunk_points: usize,
) -> Result<std::fs::File> {
    let mut stream = las::PointStream::open(input)?.with_batch(chunk_points as u64);
    let header = stream.header().clone();
    let n = stream.len();
    check_lengths(n, positions.len(), fields)?;
    let native = |name: &str| las::header_has_field(&header, name);
    let shape = shape_fields(fields, &native)?;
    let legacy = las::LegacyCounts::of(input)?;
    let mut w = las::SameWriter::new(file, output, &header, &shape, positions, compress, legacy)?;
    let mut old = Vec::new();
    let mut disp = Vec::new();
    let mut at = 0usize;
    let mut chunk = |src: &[u8], w: &mut las::SameWriter| -> Result<()> {
        las::record_positions(&header, src, &mut old);
        let m = old.len();
        let new = positions.get(at..at + m).ok_or_else(|| {
            Error::malformed(
                input,
                format!("more than the {n} points the header announces"),
            )
        })?;
        if fields.displacement {
            displacements(&old, new, &mut disp);
        }
        let nf = chunk_fields(
            fields,
            at..at + m,
            fields.displacement.then_some(&disp[..]),
            &native,
        )?;
        w.write_chunk(output, src, new, &nf)?;
        at += m;
        Ok(())
    };
    match records {
        LasRecords::Decode => {
            while let Some(pts) = stream.next_batch()? {
                chunk(pts.raw_bytes(), &mut w)?;
            }
        }
        LasRecords::Cached(path) => {
            drop(stream);
            let len = header.point_format().len() as usize;
            let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
            let mut r = BufReader::with_capacity(1 << 20, f);
            let mut buf = vec![0u8; chunk_points * len];
            let mut left = n as usize;
            while left > 0 {
                let m = chunk_points.min(left);
                r.read_exact(&mut buf[..m * len])
                    .map_err(|e| Error::io(path, e))?;
                chunk(&buf[..m * len], &mut w)?;
                left -= m;
            }
        }
    }
    if at as u64 != n {
        return Err(Error::malformed(
            input,
            format!("LAS header announces {n} points, read {at}"),
        ));
    }
    w.finish(output)
}

/// Decodes a LAS/LAZ file once (validated as [`crate::io::read`]
/// validates it) and appends its raw point records to `records`, in point
/// order: what [`LasRecords::Cached`] reads, and a body whose positions
/// [`record_positions`] gives. Returns the number of points and the
/// header.
pub fn cache_las_records(
    input: &Path,
    records: &mut dyn std::io::Write,
    records_path: &Path,
) -> Result<(u64, ::las::Header)> {
    las::for_each_record_batch(input, &mut |_, raw| {
        records
            .write_all(raw)
            .map_err(|e| Error::io(records_path, e))
    })
}

/// The positions of raw LAS records of a file with header `header` (the
/// `las` crate's arithmetic: scale times the integer plus offset), into
/// `out`.
pub fn record_positions(header: &::las::Header, records: &[u8], out: &mut Vec<[f64; 3]>) {
    las::record_positions(header, records, out)
}

#[cfg(test)]
mod tests {
    //! Streamed writes in chunks of every awkward size against the
    //! in-memory writer, on inputs of every format (the CLI tests in
    //! `tests/ooc_io.rs` run the whole program with the default chunk).
    use super::*;
    use crate::io::{self, ExtraFields, PointSet};

    fn pts(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.37;
                [
                    100.0 + t.sin() * 3.0,
                    200.0 + (t * 0.5).cos(),
                    0.01 * i as f64,
                ]
            })
            .collect()
    }

    fn moved(p: &[[f64; 3]]) -> Vec<[f64; 3]> {
        p.iter()
            .enumerate()
            .map(|(i, q)| [q[0] + 0.001 * (i % 5) as f64, q[1] - 0.002, q[2] + 0.0005])
            .collect()
    }

    fn binary_ply(path: &Path, p: &[[f64; 3]], be: bool, list: bool) {
        let mut b =
            format!(
            "ply\nformat {} 1.0\ncomment c\nelement vertex {}\nproperty uchar k\nproperty float \
             x\nproperty float y\n{}property double z\nelement face 1\nproperty list uchar int \
             vi\nend_header\n",
            if be { "binary_big_endian" } else { "binary_little_endian" },
            p.len(),
            if list { "property list uchar short w\n" } else { "" }
        )
            .into_bytes();
        let put = |b: &mut Vec<u8>, x: &[u8]| {
            if be {
                b.extend(x.iter().rev())
            } else {
                b.extend_from_slice(x)
            }
        };
        for (i, q) in p.iter().enumerate() {
            b.push(i as u8);
            put(&mut b, &(q[0] as f32).to_le_bytes());
            put(&mut b, &(q[1] as f32).to_le_bytes());
            if list {
                b.push((i % 3) as u8);
                for j in 0..i % 3 {
                    put(&mut b, &(j as i16 - 1).to_le_bytes());
                }
            }
            put(&mut b, &q[2].to_le_bytes());
        }
        b.push(2);
        put(&mut b, &5i32.to_le_bytes());
        put(&mut b, &6i32.to_le_bytes());
        std::fs::write(path, b).unwrap();
    }

    /// `seg`: the type of its `segment` property.
    fn ascii_ply(path: &Path, p: &[[f64; 3]], seg: &str) {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float \
             y\nproperty float z\nproperty list uchar int l\nproperty {seg} segment\nelement e \
             2\nproperty int a\nend_header\n",
            p.len()
        );
        for (i, q) in p.iter().enumerate() {
            s.push_str(&format!(
                "{} {}\n{} 1 {} {}\n",
                q[0],
                q[1],
                q[2],
                i,
                i % 100
            ));
        }
        s.push_str("7\n  8 \n");
        std::fs::write(path, s).unwrap();
    }

    fn xyz(path: &Path, p: &[[f64; 3]], header: bool) {
        let mut s = String::new();
        if header {
            s.push_str("# hi\nx y z nx tag\n");
        }
        for (i, q) in p.iter().enumerate() {
            if i % 9 == 4 {
                s.push_str("// note\n\n");
            }
            s.push_str(&format!("{} {} {} {} t{}\r\n", q[0], q[1], q[2], i % 4, i));
        }
        s.push_str("# end");
        std::fs::write(path, s).unwrap();
    }

    fn las(path: &Path, p: &[[f64; 3]]) {
        let mut set = PointSet::from_positions(p.to_vec());
        set.set_scalar(
            "intensity",
            (0..p.len()).map(|i| (i % 300) as f64).collect(),
        )
        .unwrap();
        set.set_scalar("gps_time", (0..p.len()).map(|i| i as f64 * 0.5).collect())
            .unwrap();
        set.set_scalar("nz", (0..p.len()).map(|i| i as f64).collect())
            .unwrap();
        io::write(path, &set, p, &ExtraFields::default()).unwrap();
    }

    /// In memory and streamed in chunks of several sizes, with and without
    /// fields: the same bytes.
    fn check(dir: &Path, input: &Path, out_ext: &str) {
        let set = io::read(input).unwrap();
        let n = set.len();
        let new = moved(set.positions());
        // One label beyond 32 bits, late: the whole column is uint64 then.
        let mut seg: Vec<u64> = (0..n as u64).map(|i| i / 3).collect();
        if n > 10 {
            seg[n - 2] = u64::MAX;
        }
        let nrm: Vec<[f64; 3]> = (0..n).map(|i| [0.0, (i as f64).sin(), 1.0]).collect();
        // Noise flags: the LAS field is replaced, PLY and XYZ get a column.
        let cls: Vec<u8> = (0..n).map(|i| if i % 5 == 0 { 7 } else { 2 }).collect();
        let disp: Vec<f64> = set
            .positions()
            .iter()
            .zip(&new)
            .map(|(a, b)| crate::core::geom::norm(crate::core::geom::sub(*b, *a)))
            .collect();
        for with in [false, true] {
            let mem = dir.join(format!("mem.{out_ext}"));
            let extras = if with {
                ExtraFields {
                    segment: Some(&seg),
                    normal: Some(&nrm),
                    displacement: Some(&disp),
                    classification: Some(&cls),
                }
            } else {
                ExtraFields::default()
            };
            let _ = std::fs::remove_file(&mem);
            let want = io::write(&mem, &set, &new, &extras)
                .map(|()| std::fs::read(&mem).unwrap())
                .map_err(|e| e.to_string());
            let fields = if with {
                StreamFields {
                    segment: Some(&seg),
                    normal: Some(&nrm),
                    displacement: true,
                    classification: Some(&cls),
                }
            } else {
                StreamFields::default()
            };
            for chunk in [1, 7, 64, 1 << 20] {
                let out = dir.join(format!("s{chunk}.{out_ext}"));
                let _ = std::fs::remove_file(&out);
                let got = write_chunked(input, &out, &new, &fields, LasRecords::Decode, chunk)
                    .map(|()| std::fs::read(&out).unwrap())
                    .map_err(|e| {
                        let m = mem.display().to_string();
                        e.to_string().replace(&out.display().to_string(), &m)
                    });
                if got.is_err() {
                    assert!(!out.exists());
                }
                assert!(
                    got == want,
                    "{} -> {out_ext}, fields {with}, chunk {chunk}: {:?}, want {:?}",
                    input.display(),
                    got.as_ref().map(|b| b.len()),
                    want.as_ref().map(|b| b.len())
                );
            }
        }
    }

    #[test]
    fn streamed_writes_equal_in_memory_writes() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for n in [0usize, 1, 50, 130] {
            let p = pts(n);
            for (be, list) in [(false, false), (true, false), (false, true)] {
                let f = d.join(format!("b-{n}-{be}-{list}.ply"));
                binary_ply(&f, &p, be, list);
                check(d, &f, "ply");
            }
            for seg in ["short", "double"] {
                let f = d.join(format!("a-{n}-{seg}.ply"));
                ascii_ply(&f, &p, seg);
                check(d, &f, "ply");
            }
            for header in [false, true] {
                let f = d.join(format!("x-{n}-{header}.xyz"));
                xyz(&f, &p, header);
                check(d, &f, "xyz");
            }
            for ext in ["las", "laz"] {
                let f = d.join(format!("l-{n}.{ext}"));
                las(&f, &p);
                check(d, &f, "las");
                check(d, &f, "laz");
            }
        }
    }

    #[test]
    fn cached_las_records_give_the_same_output() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let p = pts(300);
        let f = d.join("in.laz");
        las(&f, &p);
        let rec = d.join("records");
        let mut w = std::fs::File::create(&rec).unwrap();
        let (n, h) = cache_las_records(&f, &mut w, &rec).unwrap();
        assert_eq!(n, 300);
        drop(w);
        let mut pos = Vec::new();
        record_positions(&h, &std::fs::read(&rec).unwrap(), &mut pos);
        assert_eq!(pos, io::read(&f).unwrap().positions());
        let new = moved(&pos);
        let seg: Vec<u64> = (0..300).collect();
        let fields = StreamFields {
            segment: Some(&seg),
            displacement: true,
            ..Default::default()
        };
        let a = d.join("a.laz");
        let b = d.join("b.laz");
        write_chunked(&f, &a, &new, &fields, LasRecords::Decode, 1000).unwrap();
        write_chunked(&f, &b, &new, &fields, LasRecords::Cached(&rec), 37).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    }

    /// The streaming readers give [`io::read`]'s positions.
    #[test]
    fn streamed_positions_equal_read_positions() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let p = pts(200);
        for chunk in [1usize, 13, 1000] {
            let f = d.join("b.ply");
            binary_ply(&f, &p, true, true);
            let m = crate::io::ply::PlyMap::open(&f).unwrap().unwrap();
            let mut got = Vec::new();
            m.for_each_position_chunk(chunk, &mut |start, b| {
                assert_eq!(start as usize, got.len());
                got.extend_from_slice(b);
                Ok(())
            })
            .unwrap();
            assert_eq!(got, io::read(&f).unwrap().positions());
            for (f, text) in [(d.join("a.ply"), true), (d.join("x.xyz"), false)] {
                if text {
                    ascii_ply(&f, &p, "short");
                } else {
                    xyz(&f, &p, true);
                }
                let mut got = Vec::new();
                let n = text_positions_chunked(&f, chunk, &mut |_, b| {
                    got.extend_from_slice(b);
                    Ok(())
                })
                .unwrap();
                assert_eq!(n as usize, got.len());
                assert_eq!(got, io::read(&f).unwrap().positions());
            }
        }
    }

    #[test]
    fn streamed_write_refuses_the_input_and_other_pairs() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("in.xyz");
        xyz(&f, &pts(20), false);
        let p = io::read(&f).unwrap().positions().to_vec();
        let r = write_streamed(&f, &f, &p, &StreamFields::default(), LasRecords::Decode);
        assert!(matches!(r, Err(Error::OverwritesInput { .. })), "{r:?}");
        let out = dir.path().join("out.ply");
        let r = write_streamed(&f, &out, &p, &StreamFields::default(), LasRecords::Decode);
        assert!(matches!(r, Err(Error::Unsupported { .. })), "{r:?}");
        let out = dir.path().join("out.xyz");
        let r = write_streamed(
            &f,
            &out,
            &p[1..],
            &StreamFields::default(),
            LasRecords::Decode,
        );
        assert!(matches!(r, Err(Error::InvalidParameter { .. })), "{r:?}");
        assert!(!out.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
