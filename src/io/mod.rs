//! Point-cloud files: PLY, XYZ/TXT and LAS/LAZ readers and writers that keep
//! every attribute.
//!
//! [`read()`] loads a file into a [`PointSet`]: `f64` positions plus the rest
//! of the file (attributes, header, comments, other elements) as an opaque
//! payload. [`write()`] writes a set back with only the positions replaced
//! (and, optionally, new per-point fields from [`ExtraFields`]).
//!
//! # Same-format writes keep everything
//!
//! | Format  | kept verbatim                                                                 |
//! |---------|-------------------------------------------------------------------------------|
//! | PLY     | encoding (ascii / binary LE / binary BE), version, comments and `obj_info` in order, every vertex property with its declared type (spelling kept, e.g. `uint8`), vertex list properties, every other element (faces, edges, ...) byte for byte (binary) or token for token (ascii). `x`,`y`,`z` keep their type (`float` stays `float`: a round trip through `f32` loses precision — that is the file's format). |
//! | XYZ/TXT | comment lines (`#`, `//`) and the header line where they were, the text of every column after `x y z` unchanged; blank lines are dropped. Positions are written with shortest round-trip precision. |
//! | LAS/LAZ | version, point format, scale and offset, header fields, VLRs, EVLRs (all of them), padding, extra bytes: every point record byte for byte except X, Y, Z. Header bounds and point counts are recomputed. LAS↔LAZ by the output extension. A coordinate that does not fit the header's scale/offset in an `i32` is an error, never wrapped. |
//!
//! New fields ([`PointSet::set_scalar`], [`ExtraFields`]) are appended: PLY
//! vertex properties (`double` for `set_scalar`, `float` for normals, `uint`
//! — `uint64` if a value needs it — for `segment`, `double` for
//! `displacement`); XYZ columns (a header line naming the columns is added if
//! the file had none); LAS extra-bytes fields (an `EXTRA_BYTES` VLR, user
//! `LASF_Spec`, record 4, one 192-byte descriptor per field: `double` (10),
//! `float` (9) for normals, `unsigned long long` (7) for `segment`). A field
//! whose name the file already has replaces the values of that field, in the
//! field's own type; a value that does not fit that type exactly is an
//! [`Error::InvalidParameter`].
//!
//! # Cross-format writes
//!
//! Positions plus what maps naturally:
//!
//! | from → to | mapping |
//! |-----------|---------|
//! | any → PLY | `binary_little_endian`, `double x,y,z`, every scalar attribute as a property of its type (LAS standard fields: see below; XYZ numeric columns: `double`; non-numeric XYZ columns are dropped). PLY comments and other elements are dropped. |
//! | any → XYZ | a header line `x y z name...` when there are attributes, then one line per point. |
//! | any → LAS | scale = a power of ten so that the half-extent spans at most 10⁹ steps (offset = centre of the bounds); attributes named like LAS standard fields become those fields when every value fits exactly (`red`/`green`/`blue` of type `uchar` are scaled ×257 to 16 bits), every other numeric attribute becomes an extra-bytes field of its type. Point format 0/1/2/3 (LAS 1.2) by presence of `gps_time` and colours, 6/7/8 (LAS 1.4) when `nir`, `overlap`, `scanner_channel`, return numbers > 7 or classes > 31 need it. |
//!
//! LAS standard fields are exposed (by [`PointSet::scalar`], and to other
//! formats) under these names and types: `intensity` (u16),
//! `return_number`, `number_of_returns`, `classification`, `synthetic`,
//! `key_point`, `withheld`, `overlap` (6–10), `scanner_channel` (6–10),
//! `scan_direction_flag`, `edge_of_flight_line`, `user_data` (u8),
//! `scan_angle` (degrees, f32), `point_source_id` (u16), `gps_time` (f64),
//! `red`, `green`, `blue`, `nir` (u16), and for waveform formats
//! `wave_packet_descriptor_index`, `byte_offset_to_waveform_data`,
//! `waveform_packet_size`, `return_point_waveform_location`, `x_t`, `y_t`,
//! `z_t`. Extra-bytes fields keep their name and type (`double` if the
//! descriptor has a scale or offset).
//!
//! # Safe writing
//!
//! [`write()`] writes to a temporary file next to the output
//! (`.<name>.tmp-<pid>-<n>`) and renames it over the output only when it is
//! complete and synced; on any error the temporary file is removed. Writing
//! over the file the set was read from is refused.

pub mod las;
pub mod ply;
pub mod stream;
pub mod xyz;

mod column;
mod interface;

use crate::{Error, Result};
use column::{Col, ColView, ColumnData};
use interface::NewFields;
use std::fs::File;
use std::path::{Path, PathBuf};

/// The number of points in a file without reading its points: the LAS/LAZ
/// header's count, the PLY header's vertex count, and for XYZ an estimate
/// from the length of its first lines (the file is not parsed).
pub fn point_count_estimate(path: &Path) -> Result<u64> {
    match Format::from_path(path)? {
        Format::Las | Format::Laz => las::point_count(path),
        Format::Ply => ply::vertex_count(path),
        Format::Xyz => {
            use std::io::Read;
            let len = std::fs::metadata(path)
                .map_err(|e| Error::io(path, e))?
                .len();
            let mut head = Vec::with_capacity(1 << 20);
            File::open(path)
                .map_err(|e| Error::io(path, e))?
                .take(1 << 20)
                .read_to_end(&mut head)
                .map_err(|e| Error::io(path, e))?;
            let lines = head.iter().filter(|&&b| b == b'\n').count().max(1) as u64;
            Ok(len * lines / head.len().max(1) as u64)
        }
    }
}

/// What LiDAR selection rules read of a point: its ASPRS class, its return
/// number and the number of returns of its pulse, and the withheld flag.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PointClass {
    pub class: u8,
    pub return_number: u8,
    pub number_of_returns: u8,
    pub withheld: bool,
}

impl PointClass {
    /// A single return of class `c` (a PLY class value; out of 0–255:
    /// 255, never selected by a class list of ASPRS codes).
    fn of_class(c: f64) -> PointClass {
        PointClass {
            class: if (0.0..=255.0).contains(&c) {
                c as u8
            } else {
                255
            },
            return_number: 1,
            number_of_returns: 1,
            withheld: false,
        }
    }
}

/// The class fields of every point of a set read in memory, as the tiled
/// path streams them from the file ([`for_each_class_chunk`]): LAS/LAZ
/// class, returns and withheld flag; a PLY class property
/// ([`ply::CLASS_PROPERTIES`]) as the class; `None` for XYZ and PLY files
/// without one.
pub fn classes_of(set: &PointSet) -> Option<Vec<PointClass>> {
    let n = set.len();
    let column = |name: &str| set.scalar(name).filter(|v| v.len() == n);
    match set.source_format()? {
        Format::Las | Format::Laz => {
            let class = column("classification")?;
            let r = column("return_number")?;
            let nr = column("number_of_returns")?;
            let w = column("withheld")?;
            Some(
                (0..n)
                    .map(|i| PointClass {
                        class: class[i] as u8,
                        return_number: r[i] as u8,
                        number_of_returns: nr[i] as u8,
                        withheld: w[i] != 0.0,
                    })
                    .collect(),
            )
        }
        Format::Ply => {
            let class = ply::CLASS_PROPERTIES.iter().find_map(|p| column(p))?;
            Some(class.iter().map(|&c| PointClass::of_class(c)).collect())
        }
        Format::Xyz => None,
    }
}

/// Streams the class fields of a PLY file's points (its class property
/// as the class) in chunks: `f(start, classes)`. `Ok(false)` when it has
/// none. LAS and LAZ inputs stream theirs from their records.
pub fn for_each_ply_class_chunk(
    path: &Path,
    f: &mut dyn FnMut(u64, &[PointClass]) -> Result<()>,
) -> Result<bool> {
    let mut buf = Vec::new();
    let found = ply::for_each_property_chunk(
        path,
        &ply::CLASS_PROPERTIES,
        stream::CHUNK,
        &mut |start, v| {
            buf.clear();
            buf.extend(v.iter().map(|&c| PointClass::of_class(c)));
            f(start, &buf)
        },
    )?;
    Ok(found.is_some())
}

/// A point-cloud file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Ply,
    Xyz,
    Las,
    Laz,
}

impl Format {
    /// From the extension: `.ply`, `.xyz` / `.txt`, `.las`, `.laz`
    /// (case-insensitive). [`Error::UnknownFormat`] otherwise.
    pub fn from_path(path: &Path) -> Result<Format> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("ply") => Ok(Format::Ply),
            Some("xyz") | Some("txt") => Ok(Format::Xyz),
            Some("las") => Ok(Format::Las),
            Some("laz") => Ok(Format::Laz),
            _ => Err(Error::UnknownFormat {
                path: path.to_path_buf(),
            }),
        }
    }
}

/// What a set was read from, beyond its positions.
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
pub(crate) enum Source {
    None,
    Ply(ply::PlyData),
    Xyz(xyz::XyzData),
    Las(las::LasData),
}

/// Identity of the file a set was read from, to refuse overwriting it.
#[derive(Clone, Debug)]
struct InputFile {
    path: PathBuf,
    canonical: Option<PathBuf>,
    #[cfg(unix)]
    dev_ino: Option<(u64, u64)>,
}

impl InputFile {
    fn new(path: &Path) -> InputFile {
        InputFile {
            path: path.to_path_buf(),
            canonical: std::fs::canonicalize(path).ok(),
            #[cfg(unix)]
            dev_ino: dev_ino(path),
        }
    }

    /// Whether `other` names this file (or, on Unix, a hard link to it).
    fn is(&self, other: &Path) -> bool {
        #[cfg(unix)]
        if let (Some(a), Some(b)) = (self.dev_ino, dev_ino(other)) {
            return a == b;
        }
        if let (Some(a), Ok(b)) = (&self.canonical, std::fs::canonicalize(other)) {
            return *a == b;
        }
        self.path == other
    }
}

#[cfg(unix)]
fn dev_ino(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// One point cloud as read from a file: `f64` positions plus everything else
/// needed to write the file back with only the positions changed.
#[derive(Clone)]
pub struct PointSet {
    positions: Vec<[f64; 3]>,
    source: Source,
    /// Scalars added by [`PointSet::set_scalar`] that the source did not have.
    added: Vec<(String, Vec<f64>)>,
    input: Option<InputFile>,
}

impl std::fmt::Debug for PointSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointSet")
            .field("len", &self.positions.len())
            .field("source_format", &self.source_format())
            .field("scalars", &self.scalar_names())
            .field("input", &self.input.as_ref().map(|i| &i.path))
            .finish()
    }
}

impl PointSet {
    /// A set with positions only (no other attributes), e.g. for generators.
    pub fn from_positions(positions: Vec<[f64; 3]>) -> PointSet {
        PointSet {
            positions,
            source: Source::None,
            added: Vec::new(),
            input: None,
        }
    }

    fn from_source(path: &Path, positions: Vec<[f64; 3]>, source: Source) -> PointSet {
        PointSet {
            positions,
            source,
            added: Vec::new(),
            input: Some(InputFile::new(path)),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the set has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The positions, as read.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.positions
    }

    /// The format the set was read from; `None` for [`PointSet::from_positions`].
    pub fn source_format(&self) -> Option<Format> {
        match &self.source {
            Source::None => None,
            Source::Ply(_) => Some(Format::Ply),
            Source::Xyz(_) => Some(Format::Xyz),
            Source::Las(d) => Some(if d.is_compressed() {
                Format::Laz
            } else {
                Format::Las
            }),
        }
    }

    /// The file the set was read from, if any.
    pub fn input_path(&self) -> Option<&Path> {
        self.input.as_ref().map(|i| i.path.as_path())
    }

    /// Adds (or replaces) a per-point scalar property: a PLY vertex property,
    /// an XYZ column, a LAS extra-bytes field (`double`). If the file already
    /// has an attribute of that name, its values are replaced in its own type
    /// (a value that does not fit exactly is an error).
    ///
    /// [`Error::InvalidParameter`] if `values` does not have one value per
    /// point, if `name` is `x`, `y` or `z`, empty or contains whitespace.
    pub fn set_scalar(&mut self, name: &str, values: Vec<f64>) -> Result<()> {
        if values.len() != self.len() {
            return Err(Error::InvalidParameter {
                name: "values",
                what: format!(
                    "scalar '{name}' has {} values for {} points",
                    values.len(),
                    self.len()
                ),
            });
        }
        validate_field_name(name)?;
        if let Some(slot) = self.added.iter_mut().find(|(n, _)| n == name) {
            slot.1 = values;
            return Ok(());
        }
        let native = match &mut self.source {
            Source::None => None,
            Source::Ply(d) => d.set_scalar(name, &values),
            Source::Xyz(d) => d.set_scalar(name, &values),
            Source::Las(d) => d.set_scalar(name, &values),
        };
        match native {
            Some(Ok(())) => Ok(()),
            Some(Err(what)) => Err(Error::InvalidParameter {
                name: "values",
                what: format!("scalar '{name}': {what}"),
            }),
            None => {
                self.added.push((name.to_string(), values));
                Ok(())
            }
        }
    }

    /// Reads back a per-point scalar attribute by name, as `f64`: PLY vertex
    /// properties, XYZ named columns (named by the header line if the file
    /// had one, else `col3`, `col4`, ... by 0-based column index), LAS
    /// standard fields by lower-case name (`intensity`, `classification`,
    /// `gps_time`, `return_number`, `user_data`, `point_source_id`, `red`,
    /// `green`, `blue`, ...; see the module docs) and LAS extra-bytes fields
    /// by their name; scalars added by [`PointSet::set_scalar`]. `x`, `y`,
    /// `z` give the positions. `None` if there is no such attribute (or, for
    /// XYZ, if the column is not numeric on every line).
    pub fn scalar(&self, name: &str) -> Option<Vec<f64>> {
        let axis = match name {
            "x" => Some(0),
            "y" => Some(1),
            "z" => Some(2),
            _ => None,
        };
        if let Some(a) = axis {
            return Some(self.positions.iter().map(|p| p[a]).collect());
        }
        if let Some((_, v)) = self.added.iter().find(|(n, _)| n == name) {
            return Some(v.clone());
        }
        match &self.source {
            Source::None => None,
            Source::Ply(d) => d.scalar(name),
            Source::Xyz(d) => d.scalar(name),
            Source::Las(d) => d.scalar(name),
        }
    }

    /// Names of the scalar attributes [`PointSet::scalar`] knows (not
    /// `x`,`y`,`z`), in file order, then the added ones.
    pub fn scalar_names(&self) -> Vec<String> {
        let mut names = match &self.source {
            Source::None => Vec::new(),
            Source::Ply(d) => d.scalar_names(),
            Source::Xyz(d) => d.scalar_names(),
            Source::Las(d) => d.scalar_names(),
        };
        names.extend(self.added.iter().map(|(n, _)| n.clone()));
        names
    }

    /// Every numeric attribute as a typed column, for cross-format writes.
    fn export_columns(&self) -> Vec<(String, Col<'_>)> {
        let mut cols: Vec<(String, Col<'_>)> = match &self.source {
            Source::None => Vec::new(),
            Source::Ply(d) => d.export(),
            Source::Xyz(d) => d.export(),
            Source::Las(d) => d
                .export()
                .into_iter()
                .map(|(n, c)| (n, Col::Owned(c)))
                .collect(),
        };
        for (n, v) in &self.added {
            cols.push((n.clone(), Col::Borrowed(ColView::F64(v))));
        }
        cols
    }
}

fn validate_field_name(name: &str) -> Result<()> {
    if matches!(name, "x" | "y" | "z") {
        return Err(Error::InvalidParameter {
            name: "name",
            what: format!("'{name}' is a coordinate; pass new positions to io::write instead"),
        });
    }
    if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(Error::InvalidParameter {
            name: "name",
            what: format!("field name {name:?} must be non-empty and contain no whitespace"),
        });
    }
    Ok(())
}

/// Optional new per-point fields a user asked to write.
#[derive(Default, Clone, Copy)]
pub struct ExtraFields<'a> {
    /// Written as `segment` (PLY `uint`/`uint64` property, LAS extra bytes u64).
    pub segment: Option<&'a [u64]>,
    /// Written as `nx`, `ny`, `nz` (`float`).
    pub normal: Option<&'a [[f64; 3]]>,
    /// Written as `displacement` (`double`).
    pub displacement: Option<&'a [f64]>,
    /// Written as `classification`: the file's own field where it has one
    /// (LAS always; a PLY `classification` property), else a new `uchar`
    /// property / column. For noise flags.
    pub classification: Option<&'a [u8]>,
}

impl<'a> ExtraFields<'a> {
    /// The fields as named columns, checking their lengths.
    fn columns(&self, n: usize) -> Result<Vec<(String, Col<'a>)>> {
        let check = |name: &'static str, len: usize| {
            if len == n {
                Ok(())
            } else {
                Err(Error::InvalidParameter {
                    name,
                    what: format!("{len} values for {n} points"),
                })
            }
        };
        let mut cols = Vec::new();
        if let Some(s) = self.segment {
            check("extras.segment", s.len())?;
            cols.push(("segment".to_string(), Col::Borrowed(ColView::U64(s))));
        }
        if let Some(nrm) = self.normal {
            check("extras.normal", nrm.len())?;
            for (a, name) in ["nx", "ny", "nz"].iter().enumerate() {
                let v: Vec<f32> = nrm.iter().map(|p| p[a] as f32).collect();
                cols.push((name.to_string(), Col::Owned(ColumnData::F32(v))));
            }
        }
        // Before displacement: a streamed write computes that one last.
        if let Some(c) = self.classification {
            check("extras.classification", c.len())?;
            cols.push(("classification".to_string(), Col::Borrowed(ColView::U8(c))));
        }
        if let Some(d) = self.displacement {
            check("extras.displacement", d.len())?;
            cols.push(("displacement".to_string(), Col::Borrowed(ColView::F64(d))));
        }
        Ok(cols)
    }
}

/// The new fields of a same-format write of `set`: its added scalars
/// not among `extras` (appended), then `extras`, each replacing the field
/// of its name if `is_native` says the input has one.
fn new_fields<'a>(
    set: &'a PointSet,
    extras: Vec<(String, Col<'a>)>,
    is_native: impl Fn(&str) -> bool,
) -> NewFields<'a> {
    let mut nf = NewFields::split(extras, is_native);
    let added = set
        .added
        .iter()
        .filter(|(name, _)| {
            !nf.appended
                .iter()
                .chain(&nf.overrides)
                .any(|(n, _)| n == name)
        })
        .map(|(name, v)| (name.clone(), Col::Borrowed(ColView::F64(v))));
    nf.appended.splice(0..0, added.collect::<Vec<_>>());
    nf
}

/// All attributes of `set` for a cross-format write, `extras` replacing
/// same-named ones.
fn cross_fields<'a>(set: &'a PointSet, extras: Vec<(String, Col<'a>)>) -> Vec<(String, Col<'a>)> {
    let mut cols = set.export_columns();
    for (name, col) in extras {
        if let Some(slot) = cols.iter_mut().find(|(n, _)| *n == name) {
            slot.1 = col;
        } else {
            cols.push((name, col));
        }
    }
    cols
}

/// Reads any supported file (format from the extension).
pub fn read(path: &Path) -> Result<PointSet> {
    let format = Format::from_path(path)?;
    match format {
        Format::Ply => {
            let (positions, data) = ply::read(path)?;
            Ok(PointSet::from_source(path, positions, Source::Ply(data)))
        }
        Format::Xyz => {
            let (positions, data) = xyz::read(path)?;
            Ok(PointSet::from_source(path, positions, Source::Xyz(data)))
        }
        Format::Las | Format::Laz => {
            let (positions, data) = las::read(path)?;
            Ok(PointSet::from_source(path, positions, Source::Las(data)))
        }
    }
}

/// Writes `set` with its positions replaced by `positions` (same length as
/// the set, else [`Error::InvalidParameter`]) to `path`, in the format of
/// `path`'s extension, adding `extras`.
///
/// The output is written to a temporary file in the same directory
/// (`.<name>.tmp-<pid>-<n>`) and renamed over `path` only when complete; on
/// any error the temporary file is removed. Writing to the file the set was
/// read from is refused ([`Error::OverwritesInput`]).
pub fn write(
    path: &Path,
    set: &PointSet,
    positions: &[[f64; 3]],
    extras: &ExtraFields,
) -> Result<()> {
    if positions.len() != set.len() {
        return Err(Error::InvalidParameter {
            name: "positions",
            what: format!(
                "{} positions for a set of {} points",
                positions.len(),
                set.len()
            ),
        });
    }
    let format = Format::from_path(path)?;
    let extra_cols = extras.columns(set.len())?;
    if let Some(input) = &set.input {
        if input.is(path) {
            return Err(Error::OverwritesInput {
                path: path.to_path_buf(),
            });
        }
    }
    let tmp = TempFile::create(path)?;
    let file = tmp.file.try_clone().map_err(|e| Error::io(path, e))?;
    let file = match (format, &set.source) {
        (Format::Ply, Source::Ply(d)) => {
            let nf = new_fields(set, extra_cols, |n| d.has_scalar(n));
            ply::write_same(file, path, d, positions, &nf)?
        }
        (Format::Ply, _) => {
            ply::write_cross(file, path, positions, &cross_fields(set, extra_cols))?
        }
        (Format::Xyz, Source::Xyz(d)) => {
            let nf = new_fields(set, extra_cols, |n| d.column_index(n).is_some());
            xyz::write_same(file, path, d, positions, &nf)?
        }
        (Format::Xyz, _) => {
            xyz::write_cross(file, path, positions, &cross_fields(set, extra_cols))?
        }
        (Format::Las | Format::Laz, Source::Las(d)) => {
            let nf = new_fields(set, extra_cols, |n| d.has_field(n));
            las::write_same(file, path, d, positions, &nf, format == Format::Laz)?
        }
        (Format::Las | Format::Laz, _) => las::write_cross(
            file,
            path,
            positions,
            &cross_fields(set, extra_cols),
            format == Format::Laz,
        )?,
    };
    drop(file);
    tmp.commit(path)
}

/// A temporary output file, removed on drop unless committed.
pub(crate) struct TempFile {
    path: PathBuf,
    file: File,
    committed: bool,
    _registered: crate::cleanup::Registered,
}

impl TempFile {
    fn create(target: &Path) -> Result<TempFile> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let name = target
            .file_name()
            .ok_or_else(|| {
                Error::io(
                    target,
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        "output path has no file name",
                    ),
                )
            })?
            .to_string_lossy();
        let dir = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = dir.join(format!(".{name}.tmp-{}-{n}", std::process::id()));
        let file = std::fs::OpenOptions::new()
            .write(true)
            .read(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .map_err(|e| Error::io(target, e))?;
        Ok(TempFile {
            _registered: crate::cleanup::register(path.clone()),
            path,
            file,
            committed: false,
        })
    }

    fn commit(mut self, target: &Path) -> Result<()> {
        self.file.sync_all().map_err(|e| Error::io(target, e))?;
        std::fs::rename(&self.path, target).map_err(|e| Error::io(target, e))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}
