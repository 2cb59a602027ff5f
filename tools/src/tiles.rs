//! Splitting one LAS/LAZ file into a grid of tiles, as LiDAR is delivered:
//! an N×M grid over the header's x/y bounds, each tile a file of its own
//! with the input's header (scale, offset, VLRs and EVLRs, CRS, point
//! format) and the records of the points that fall in it, in input order.
//! Without overlap every point goes to exactly one tile; with an overlap
//! DIST a point also goes to every tile whose cell it is within DIST of
//! (in x and in y, so corners too), as neighbouring flight lines or
//! buffered tiles overlap. Optionally every other tile is written in
//! another point format and a finer scale, the mixed catalogs real
//! deliveries are. [`check`] proves a split: it re-reads the input and
//! every tile and finds each tile holding exactly its points.
//!
//! The catalog tests (tests/catalog.rs) and tools/bench_catalog.sh use it;
//! `msdenoise-tiles` is its command line.

use anyhow::{bail, ensure, Context, Result};
use las::point::Format;
use las::{Builder, Header, Point, PointData, PointDataBuilder, Reader, Writer};
use std::path::{Path, PathBuf};

/// Records read at a time: bounded memory whatever the file's size.
const CHUNK: u64 = 1 << 20;

/// A grid of `rows` (along y, row 0 at the lowest y) by `cols` (along x,
/// column 0 at the lowest x) cells.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid {
    pub rows: usize,
    pub cols: usize,
}

impl std::str::FromStr for Grid {
    type Err = anyhow::Error;

    /// `ROWSxCOLS`, e.g. `3x3` or `2x4`.
    fn from_str(s: &str) -> Result<Grid> {
        let (r, c) = s
            .split_once(['x', 'X'])
            .with_context(|| format!("grid {s:?}: expected ROWSxCOLS, e.g. 3x3"))?;
        let rows: usize = r
            .trim()
            .parse()
            .with_context(|| format!("grid {s:?}: rows"))?;
        let cols: usize = c
            .trim()
            .parse()
            .with_context(|| format!("grid {s:?}: columns"))?;
        ensure!(
            rows > 0 && cols > 0,
            "grid {s:?}: rows and columns must be at least 1"
        );
        Ok(Grid { rows, cols })
    }
}

/// How to split.
#[derive(Clone, Debug)]
pub struct Options {
    pub grid: Grid,
    /// A point within this distance (in x and in y) of a cell also goes to
    /// that cell's tile; 0 for a partition.
    pub overlap: f64,
    /// Tiles whose row + column is odd are converted (see [`converted`]).
    pub format_mix: bool,
    /// Take each point's cell from this file's point of the same index
    /// (and the grid from its bounds) instead of the input's: a denoised
    /// output split exactly as its input was, whatever the points moved.
    pub assign_by: Option<PathBuf>,
}

/// The file name of the tile at `row`, `col`: `tile_r{row}_c{col}.{ext}`.
pub fn tile_name(row: usize, col: usize, ext: &str) -> String {
    format!("tile_r{row}_c{col}.{ext}")
}

/// The tiles' paths in `dir` for `input` split by `grid`, row by row (the
/// order their points concatenate in for a catalog run).
pub fn tile_paths(input: &Path, dir: &Path, grid: Grid) -> Result<Vec<PathBuf>> {
    let ext = extension(input)?;
    Ok((0..grid.rows)
        .flat_map(|r| (0..grid.cols).map(move |c| (r, c)))
        .map(|(r, c)| dir.join(tile_name(r, c, &ext)))
        .collect())
}

/// `las` or `laz`, from the input's name; anything else is refused.
fn extension(input: &Path) -> Result<String> {
    let ext = input
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    ensure!(
        ext == "las" || ext == "laz",
        "{}: only LAS and LAZ files can be split (by the extension .las or .laz)",
        input.display()
    );
    Ok(ext)
}

/// The grid's cells over a header's x/y bounds. A point outside the bounds
/// (a header that understates them) goes to the nearest edge cell, so every
/// point has a cell.
struct Cells {
    min: [f64; 2],
    size: [f64; 2],
    count: [usize; 2],
    overlap: f64,
}

impl Cells {
    fn new(h: &Header, o: &Options) -> Cells {
        let b = h.bounds();
        let count = [o.grid.cols, o.grid.rows];
        let extent = [b.max.x - b.min.x, b.max.y - b.min.y];
        Cells {
            min: [b.min.x, b.min.y],
            size: [0, 1].map(|a| extent[a].max(0.0) / count[a] as f64),
            count,
            overlap: o.overlap,
        }
    }

    /// The cell index of `v` along axis `a` (0: x, columns; 1: y, rows).
    fn index(&self, v: f64, a: usize) -> usize {
        if self.size[a] <= 0.0 {
            return 0;
        }
        let i = ((v - self.min[a]) / self.size[a]).floor();
        // NaN and below the bounds go to the first cell.
        if i.is_nan() || i < 0.0 {
            0
        } else {
            (i as usize).min(self.count[a] - 1)
        }
    }

    /// The tiles (`row * cols + col`) the point at `x`, `y` goes to, into
    /// `out`, in increasing order.
    fn tiles(&self, x: f64, y: f64, out: &mut Vec<usize>) {
        out.clear();
        let d = self.overlap;
        let (c0, c1) = (self.index(x - d, 0), self.index(x + d, 0));
        let (r0, r1) = (self.index(y - d, 1), self.index(y + d, 1));
        for r in r0..=r1 {
            for c in c0..=c1 {
                out.push(r * self.count[0] + c);
            }
        }
    }
}

/// The point format a converted tile is written in: LAS 1.4's formats
/// (6–10) become the legacy format with the same fields (6 → 1, 7 and 8 →
/// 3, 9 → 4, 10 → 5; NIR is dropped), the legacy ones become LAS 1.4's
/// (0 and 1 → 6, 2 and 3 → 7, 4 → 9, 5 → 10; a GPS time of 0 where there
/// was none). X, Y, Z, intensity, returns, classification, flags, scan
/// angle, user data, point source, GPS time, colour, waveform and extra
/// bytes are kept (a legacy format holds classes up to 31 and returns up
/// to 7: others are an error when written).
pub fn converted(f: &Format) -> Result<Format> {
    let to = match f.to_u8()? {
        6 => 1,
        7 | 8 => 3,
        9 => 4,
        10 => 5,
        0 | 1 => 6,
        2 | 3 => 7,
        4 => 9,
        5 => 10,
        n => bail!("point format {n} has no conversion"),
    };
    let mut g = Format::new(to)?;
    g.extra_bytes = f.extra_bytes;
    g.is_compressed = f.is_compressed;
    Ok(g)
}

/// `p` with the optional fields `to` has and no others.
fn convert_point(mut p: Point, to: &Format) -> Point {
    p.gps_time = to.has_gps_time.then(|| p.gps_time.unwrap_or(0.0));
    p.color = to.has_color.then(|| p.color.unwrap_or_default());
    p.nir = to.has_nir.then(|| p.nir.unwrap_or(0));
    p.waveform = if to.has_waveform {
        Some(p.waveform.unwrap_or_default())
    } else {
        None
    };
    p
}

/// The header of a tile: the input's without its laszip VLR (a LAZ writer
/// adds the one for its own point format, after those it is given; the
/// reader finds the first). A converted tile's is in the [`converted`]
/// format (version 1.4 for LAS 1.4's formats), at half the scale on every
/// axis with the same offset. Half the scale is a power of two finer, so
/// every input coordinate is a whole number of new steps (twice the old
/// integer) and decodes to the very same double: the converted tile holds
/// the same positions, as the catalog's exactness check needs. (A new
/// offset would not: scale × integer + offset rounds differently for
/// another offset, and the catalog would see points moved by a bit.)
fn tile_header(h: &Header, convert: bool) -> Result<Header> {
    let mut b = Builder::from(h.clone());
    b.vlrs.retain(|v| !las::laz::is_laszip_vlr(v));
    if convert {
        b.point_format = converted(h.point_format())?;
        if b.point_format.is_extended && b.version < las::Version::new(1, 4) {
            b.version = las::Version::new(1, 4);
        }
        for t in [
            &mut b.transforms.x,
            &mut b.transforms.y,
            &mut b.transforms.z,
        ] {
            t.scale /= 2.0;
        }
    }
    Ok(b.into_header()?)
}

/// Where one tile's points go.
enum Sink {
    /// Same format and transforms: the input's records, byte for byte.
    Copy {
        writer: Writer<std::io::BufWriter<std::fs::File>>,
        bytes: Vec<u8>,
    },
    /// Converted: decoded and re-encoded point by point.
    Convert {
        writer: Writer<std::io::BufWriter<std::fs::File>>,
        format: Format,
    },
}

/// What [`split`] wrote: per tile, row by row, its path, point count and
/// whether it was converted.
#[derive(Clone, Debug)]
pub struct Written {
    pub path: PathBuf,
    pub points: u64,
    pub converted: bool,
}

/// Whether the tile at `row`, `col` is converted under `o`.
fn is_converted(o: &Options, row: usize, col: usize) -> bool {
    o.format_mix && (row + col) % 2 == 1
}

/// Reads `path`'s records a chunk at a time into `into`; false at the end.
fn next_chunk(r: &mut Reader, into: &mut PointData, path: &Path) -> Result<bool> {
    let n = r
        .fill_points(CHUNK, into)
        .with_context(|| format!("{}: reading points", path.display()))?;
    Ok(n > 0)
}

/// The points of `chunk` decoded into `out` when `wanted` (a converted
/// tile re-encodes them), else `out` emptied.
fn decode(chunk: &PointData, wanted: bool, out: &mut Vec<Point>, path: &Path) -> Result<()> {
    out.clear();
    if wanted {
        for p in chunk.points() {
            out.push(p.with_context(|| format!("{}: decoding a point", path.display()))?);
        }
    }
    Ok(())
}

/// The cells `assign` gives: from the input itself, or from the point of
/// the same index in the [`Options::assign_by`] file, read in step.
struct Assigner {
    cells: Cells,
    by: Option<(Reader, PathBuf, PointData, usize)>,
}

impl Assigner {
    fn new(input: &Header, o: &Options) -> Result<Assigner> {
        Ok(match &o.assign_by {
            None => Assigner {
                cells: Cells::new(input, o),
                by: None,
            },
            Some(p) => {
                let r = Reader::from_path(p).with_context(|| format!("{}", p.display()))?;
                ensure!(
                    r.header().number_of_points() == input.number_of_points(),
                    "{} has {} points, the input {}: --assign-by needs the same points in the same order",
                    p.display(),
                    r.header().number_of_points(),
                    input.number_of_points()
                );
                let cells = Cells::new(r.header(), o);
                let data = PointDataBuilder::new().for_header(r.header()).build();
                Assigner {
                    cells,
                    by: Some((r, p.clone(), data, 0)),
                }
            }
        })
    }

    /// The tiles of every point of `chunk` (the input's next records), as
    /// a list per point.
    fn assign(&mut self, chunk: &PointData, tiles: &mut Vec<Vec<usize>>) -> Result<()> {
        tiles.resize_with(chunk.len(), Vec::new);
        tiles.truncate(chunk.len());
        match &mut self.by {
            None => {
                for ((x, y), t) in chunk.x().zip(chunk.y()).zip(tiles.iter_mut()) {
                    self.cells.tiles(x, y, t);
                }
            }
            Some((r, path, data, used)) => {
                // The other file's chunks need not line up with the input's.
                let mut i = 0;
                while i < chunk.len() {
                    if *used == data.len() {
                        ensure!(
                            next_chunk(r, data, path)?,
                            "{}: fewer points than its header says",
                            path.display()
                        );
                        *used = 0;
                    }
                    let take = (data.len() - *used).min(chunk.len() - i);
                    let xs = data.x().skip(*used).take(take);
                    let ys = data.y().skip(*used).take(take);
                    for ((x, y), t) in xs.zip(ys).zip(&mut tiles[i..i + take]) {
                        self.cells.tiles(x, y, t);
                    }
                    *used += take;
                    i += take;
                }
            }
        }
        Ok(())
    }
}

/// Splits `input` into `dir` (created if missing) by `o`: every tile of
/// the grid is written, an empty one too, so the names are predictable.
pub fn split(input: &Path, dir: &Path, o: &Options) -> Result<Vec<Written>> {
    let paths = tile_paths(input, dir, o.grid)?;
    std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    let mut reader = Reader::from_path(input).with_context(|| format!("{}", input.display()))?;
    let header = reader.header().clone();
    let mut assigner = Assigner::new(&header, o)?;
    let mut sinks = Vec::with_capacity(paths.len());
    for (i, path) in paths.iter().enumerate() {
        let (row, col) = (i / o.grid.cols, i % o.grid.cols);
        let h = tile_header(&header, is_converted(o, row, col))?;
        let format = *h.point_format();
        let writer = Writer::from_path(path, h).with_context(|| format!("{}", path.display()))?;
        sinks.push(if is_converted(o, row, col) {
            Sink::Convert { writer, format }
        } else {
            Sink::Copy {
                writer,
                bytes: Vec::new(),
            }
        });
    }
    let mut counts = vec![0u64; paths.len()];
    let mut chunk = PointDataBuilder::new().for_header(&header).build();
    let mut tiles = Vec::new();
    let len = header.point_format().len() as usize;
    let mut seen = 0u64;
    let mut decoded = Vec::new();
    while next_chunk(&mut reader, &mut chunk, input)? {
        assigner.assign(&chunk, &mut tiles)?;
        decode(&chunk, o.format_mix, &mut decoded, input)?;
        let records = chunk.raw_bytes().chunks_exact(len);
        for (k, (rec, ts)) in records.zip(&tiles).enumerate() {
            for &t in ts {
                counts[t] += 1;
                match &mut sinks[t] {
                    Sink::Copy { bytes, .. } => bytes.extend_from_slice(rec),
                    Sink::Convert { writer, format } => {
                        let p = convert_point(decoded[k].clone(), format);
                        writer.write_point(p).with_context(|| {
                            format!(
                                "{}: point {} (input point {})",
                                paths[t].display(),
                                counts[t] - 1,
                                seen + k as u64
                            )
                        })?;
                    }
                }
            }
        }
        seen += chunk.len() as u64;
        for s in &mut sinks {
            if let Sink::Copy { writer, bytes } = s {
                let data = PointDataBuilder::new()
                    .for_header(&header)
                    .build_from_bytes(std::mem::take(bytes))?;
                writer.write_points(&data)?;
            }
        }
    }
    ensure!(
        seen == header.number_of_points(),
        "{}: {seen} points read, the header says {}",
        input.display(),
        header.number_of_points()
    );
    for (s, p) in sinks.iter_mut().zip(&paths) {
        let w = match s {
            Sink::Copy { writer, .. } | Sink::Convert { writer, .. } => writer,
        };
        w.close().with_context(|| format!("{}", p.display()))?;
    }
    Ok(paths
        .into_iter()
        .enumerate()
        .map(|(i, path)| Written {
            path,
            points: counts[i],
            converted: is_converted(o, i / o.grid.cols, i % o.grid.cols),
        })
        .collect())
}

/// What [`check`] found: the input's points and the points in all tiles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Checked {
    pub input_points: u64,
    pub tile_points: u64,
}

/// Checks a split: re-reads `input` and every tile `split` wrote in `dir`
/// and finds, point for point in input order, each tile holding exactly
/// the input's points assigned to it, in order, and nothing more: the same
/// record bytes in a tile of the input's format, the same positions (as
/// doubles), intensity, returns, classification and GPS time in a
/// converted one. Without overlap the tiles' points are then the input's,
/// each once.
pub fn check(input: &Path, dir: &Path, o: &Options) -> Result<Checked> {
    let paths = tile_paths(input, dir, o.grid)?;
    let mut reader = Reader::from_path(input).with_context(|| format!("{}", input.display()))?;
    let header = reader.header().clone();
    let mut assigner = Assigner::new(&header, o)?;
    /// A tile being read in step with the input; `points` holds its
    /// chunk decoded when it is not in the input's format.
    struct Open {
        reader: Reader,
        data: PointData,
        points: Vec<Point>,
        used: usize,
        read: u64,
        same: bool,
    }
    let mut open = Vec::with_capacity(paths.len());
    for p in &paths {
        let r = Reader::from_path(p).with_context(|| format!("{}", p.display()))?;
        let same = r.header().point_format() == header.point_format()
            && r.header().transforms() == header.transforms();
        let data = PointDataBuilder::new().for_header(r.header()).build();
        open.push(Open {
            reader: r,
            data,
            points: Vec::new(),
            used: 0,
            read: 0,
            same,
        });
    }
    let mut chunk = PointDataBuilder::new().for_header(&header).build();
    let mut tiles = Vec::new();
    let len = header.point_format().len() as usize;
    let mut seen = 0u64;
    let any_converted = open.iter().any(|f| !f.same);
    let mut decoded = Vec::new();
    while next_chunk(&mut reader, &mut chunk, input)? {
        assigner.assign(&chunk, &mut tiles)?;
        decode(&chunk, any_converted, &mut decoded, input)?;
        for (k, (rec, ts)) in chunk.raw_bytes().chunks_exact(len).zip(&tiles).enumerate() {
            let i = seen + k as u64;
            for &t in ts {
                let f = &mut open[t];
                if f.used == f.data.len() {
                    ensure!(
                        next_chunk(&mut f.reader, &mut f.data, &paths[t])?,
                        "{} ends after {} points; input point {i} belongs to it",
                        paths[t].display(),
                        f.read
                    );
                    decode(&f.data, !f.same, &mut f.points, &paths[t])?;
                    f.used = 0;
                }
                let tl = f.data.record_len();
                let got = &f.data.raw_bytes()[f.used * tl..(f.used + 1) * tl];
                let ok = if f.same {
                    got == rec
                } else {
                    same_point(&decoded[k], &f.points[f.used])
                };
                ensure!(
                    ok,
                    "{} point {} is not input point {i}",
                    paths[t].display(),
                    f.read
                );
                f.used += 1;
                f.read += 1;
            }
        }
        seen += chunk.len() as u64;
    }
    let mut tile_points = 0;
    for (f, p) in open.iter_mut().zip(&paths) {
        ensure!(
            f.used == f.data.len() && !next_chunk(&mut f.reader, &mut f.data, p)?,
            "{} has points beyond the {} of the input that belong to it",
            p.display(),
            f.read
        );
        ensure!(
            f.read == f.reader.header().number_of_points(),
            "{}: {} points, the header says {}",
            p.display(),
            f.read,
            f.reader.header().number_of_points()
        );
        tile_points += f.read;
    }
    if o.overlap == 0.0 {
        ensure!(
            tile_points == seen,
            "{tile_points} points in the tiles, {seen} in the input"
        );
    }
    Ok(Checked {
        input_points: seen,
        tile_points,
    })
}

/// The fields a converted tile keeps, bit for bit.
fn same_point(a: &Point, b: &Point) -> bool {
    a.x.to_bits() == b.x.to_bits()
        && a.y.to_bits() == b.y.to_bits()
        && a.z.to_bits() == b.z.to_bits()
        && a.intensity == b.intensity
        && a.return_number == b.return_number
        && a.number_of_returns == b.number_of_returns
        && a.classification == b.classification
        && a.is_withheld == b.is_withheld
        && a.gps_time.unwrap_or(0.0).to_bits() == b.gps_time.unwrap_or(0.0).to_bits()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch directory of this test's own.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("msdenoise-tiles-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A 10 m × 10 m LAS 1.4 format-6 file: a point every 0.5 m, numbered
    /// by its GPS time.
    fn grid_file(path: &Path) {
        let mut b = Builder::from((1, 4));
        b.point_format = Format::new(6).unwrap();
        b.transforms.x.scale = 0.001;
        b.transforms.y.scale = 0.001;
        b.transforms.z.scale = 0.001;
        let mut w = Writer::from_path(path, b.into_header().unwrap()).unwrap();
        for i in 0..400 {
            w.write_point(Point {
                x: 0.5 * (i % 20) as f64 + 0.25,
                y: 0.5 * (i / 20) as f64 + 0.25,
                z: 1.0,
                return_number: 1,
                number_of_returns: 1,
                gps_time: Some(i as f64),
                ..Default::default()
            })
            .unwrap();
        }
        w.close().unwrap();
    }

    fn options(overlap: f64, format_mix: bool) -> Options {
        Options {
            grid: Grid { rows: 2, cols: 2 },
            overlap,
            format_mix,
            assign_by: None,
        }
    }

    #[test]
    fn a_grid_partitions_and_an_overlap_reaches_the_corners() {
        let d = scratch("grid");
        grid_file(&d.join("in.las"));
        let w = split(&d.join("in.las"), &d.join("t"), &options(0.0, false)).unwrap();
        assert_eq!(
            w.iter().map(|w| w.points).collect::<Vec<_>>(),
            [100, 100, 100, 100]
        );
        assert_eq!(
            check(&d.join("in.las"), &d.join("t"), &options(0.0, false))
                .unwrap()
                .tile_points,
            400
        );
        // 1 m of overlap: two more columns of 20 each side, and the corner
        // block of 2 × 2 points reaches into the diagonal tile.
        let o = options(1.0, true);
        let w = split(&d.join("in.las"), &d.join("o"), &o).unwrap();
        assert_eq!(
            w.iter().map(|w| w.points).collect::<Vec<_>>(),
            [144, 144, 144, 144]
        );
        assert_eq!(
            w.iter().map(|w| w.converted).collect::<Vec<_>>(),
            [false, true, true, false]
        );
        assert_eq!(
            check(&d.join("in.las"), &d.join("o"), &o)
                .unwrap()
                .tile_points,
            576
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn check_finds_a_missing_or_changed_point() {
        let d = scratch("check");
        grid_file(&d.join("in.las"));
        let o = options(0.0, false);
        split(&d.join("in.las"), &d.join("t"), &o).unwrap();
        let tile = d.join("t").join(tile_name(1, 0, "las"));
        let data = Reader::from_path(&tile).unwrap().read_all().unwrap();
        let points: Vec<Point> = data.points().map(|p| p.unwrap()).collect();
        let rewrite = |points: &[Point]| {
            let h = Reader::from_path(d.join("in.las"))
                .unwrap()
                .header()
                .clone();
            let mut w = Writer::from_path(&tile, h).unwrap();
            for p in points {
                w.write_point(p.clone()).unwrap();
            }
            w.close().unwrap();
        };
        rewrite(&points[..points.len() - 1]);
        let e = check(&d.join("in.las"), &d.join("t"), &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tile_r1_c0.las ends after 99 points"), "{e}");
        let mut moved = points.clone();
        moved[7].z += 0.001;
        rewrite(&moved);
        let e = check(&d.join("in.las"), &d.join("t"), &o)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("tile_r1_c0.las point 7 is not input point"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
