//! LAS/LAZ: the header, the CRS and per-point counts, streamed.
//!
//! The file is first validated by [`crate::io::las::point_count`] (the
//! header against the file's length, the EVLRs, the laszip VLR and chunk
//! table), so that the `las` crate is only handed files it can read without
//! a huge allocation. Points are then decoded a batch at a time and counted
//! from their raw records; only their positions are kept, and only while
//! they fit [`NOISE_MAX_POINTS`], for the noise estimate.

use super::{write_counts, FileInfo};
use crate::core::{self, noise::NoiseEstimate, Aabb};
use crate::io::Format;
use crate::{Error, Result};
use ::las::{raw, LazParallelism, Reader, ReaderOptions, Vlr};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Seek, SeekFrom};
use std::path::Path;

/// Points decoded per batch.
const BATCH: u64 = 1 << 20;

/// Up to this many points, positions are kept for the noise estimate
/// (24 bytes each: 1.2 GB at the limit). A larger file is counted but not
/// estimated; `msdenoise denoise` estimates it out of core.
pub const NOISE_MAX_POINTS: u64 = 50_000_000;

/// The coordinate reference system a LAS file declares.
#[derive(Clone, Debug, PartialEq)]
pub enum Crs {
    None,
    /// OGC WKT from the WKT (E)VLR (`LASF_Projection`, record 2112).
    Wkt(String),
    /// GeoTIFF keys: the EPSG code of the projected (key 3072) or else the
    /// geodetic (2048) CRS, and the projected linear unit (key 3076).
    GeoTiff {
        epsg: Option<u16>,
        linear_unit: Option<u16>,
    },
}

impl Crs {
    /// The length unit's symbol, if the CRS names a known one.
    pub fn length_unit(&self) -> Option<&'static str> {
        match self {
            Crs::None => None,
            Crs::Wkt(wkt) => wkt_length_unit(wkt),
            Crs::GeoTiff { linear_unit, epsg } => match linear_unit {
                Some(9001) => Some("m"),
                Some(9002) => Some("ft"),
                Some(9003) => Some("ftUS"),
                // UTM zones on WGS 84 (326xx north, 327xx south) are in metres.
                None if epsg.is_some_and(|c| (32601..=32760).contains(&c)) => Some("m"),
                _ => None,
            },
        }
    }

    /// The EPSG code: of the GeoTIFF keys, or the WKT's last (outermost)
    /// `AUTHORITY["EPSG","…"]` / `ID["EPSG",…]`.
    pub fn epsg(&self) -> Option<u32> {
        match self {
            Crs::None => None,
            Crs::GeoTiff { epsg, .. } => epsg.map(u32::from),
            Crs::Wkt(wkt) => {
                let at = wkt.rfind("\"EPSG\",")? + "\"EPSG\",".len();
                let digits: String = wkt[at..]
                    .trim_start_matches([' ', '"'])
                    .chars()
                    .take_while(char::is_ascii_digit)
                    .collect();
                digits.parse().ok()
            }
        }
    }
}

/// The unit of the last length `UNIT[...]` / `LENGTHUNIT[...]` of a WKT
/// (the projected CRS's, after its geographic base's angular unit).
fn wkt_length_unit(wkt: &str) -> Option<&'static str> {
    let lower = wkt.to_ascii_lowercase();
    lower
        .match_indices("unit[\"")
        .filter_map(|(i, m)| {
            let name = lower[i + m.len()..].split('"').next()?;
            if name.contains("metre") || name.contains("meter") {
                Some("m")
            } else if name.contains("us survey foot") {
                Some("ftUS")
            } else if name.contains("foot") || name.contains("feet") {
                Some("ft")
            } else {
                None
            }
        })
        .last()
}

/// The header's global-encoding bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GlobalEncoding(pub u16);

impl GlobalEncoding {
    /// Names of the bits set (LAS 1.4 R15, table 5).
    pub fn names(self) -> Vec<&'static str> {
        let bits = [
            (0, "GPS standard time"),
            (1, "waveform data internal"),
            (2, "waveform data external"),
            (3, "synthetic return numbers"),
            (4, "WKT CRS"),
        ];
        bits.iter()
            .filter(|&&(b, _)| self.0 & (1 << b) != 0)
            .map(|&(_, n)| n)
            .collect()
    }
}

/// Points with each of the classification flags set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FlagCounts {
    pub withheld: u64,
    pub synthetic: u64,
    pub key_point: u64,
    /// `None` for point formats 0–5, which have no overlap flag.
    pub overlap: Option<u64>,
}

/// What a LAS/LAZ header and its points say.
#[derive(Clone, Debug, PartialEq)]
pub struct LasInfo {
    pub version: (u8, u8),
    /// 0–10 (without the compression bits).
    pub point_format: u8,
    pub record_length: u16,
    pub compressed: bool,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    pub global_encoding: GlobalEncoding,
    pub crs: Crs,
    pub system_identifier: String,
    pub generating_software: String,
    /// (class code, points), for the codes present, ascending.
    pub classes: Vec<(u8, u64)>,
    /// (return number, points), for the numbers present.
    pub return_numbers: Vec<(u8, u64)>,
    /// (number of returns, points), for the numbers present.
    pub numbers_of_returns: Vec<(u8, u64)>,
    pub flags: FlagCounts,
    /// What `msdenoise denoise` selects by default: the rule in words and
    /// the points it selects (the others are written as they are).
    pub default_selection: (String, u64),
}

/// A validated LAS/LAZ file, opened: its raw header, a reader at the first
/// point, every VLR and EVLR, and the point count.
struct Opened {
    raw: raw::Header,
    reader: Reader,
    vlrs: Vec<Vlr>,
    points: u64,
}

fn open(path: &Path) -> Result<Opened> {
    let points = crate::io::las::point_count(path)?;
    let las_err = |source| Error::Las {
        path: path.to_path_buf(),
        source,
    };
    let mut f = BufReader::new(File::open(path).map_err(|e| Error::io(path, e))?);
    let raw_header = raw::Header::read_from(&mut f).map_err(las_err)?;
    // The `las` crate takes bit 7 of the point format for "compressed" and
    // then reads a chunk table: only one the validation has checked (which
    // it does when there is a laszip VLR) may be read.
    if raw_header.point_data_record_format & 0x80 != 0 {
        f.seek(SeekFrom::Start(u64::from(raw_header.header_size)))
            .map_err(|e| Error::io(path, e))?;
        let mut laszip = false;
        for _ in 0..raw_header.number_of_variable_length_records {
            let v = raw::Vlr::read_from(&mut f, false).map_err(las_err)?;
            laszip |= v.user_id.starts_with(b"laszip encoded") && v.record_id == 22204;
        }
        if !laszip {
            return Err(Error::malformed(
                path,
                "compressed point data without a valid laszip VLR",
            ));
        }
    }
    // The `las` crate reads only the first EVLR; a WKT may be in a later one.
    let mut vlrs: Vec<Vlr> = Vec::new();
    if let Some(e) = raw_header.evlr {
        f.seek(SeekFrom::Start(e.start_of_first_evlr))
            .map_err(|e| Error::io(path, e))?;
        for _ in 0..e.number_of_evlrs {
            vlrs.push(Vlr::new(
                raw::Vlr::read_from(&mut f, true).map_err(las_err)?,
            ));
        }
    }
    f.rewind().map_err(|e| Error::io(path, e))?;
    // Sequential LAZ decoding: the parallel decoder allocates by chunk
    // counts the validation does not check.
    let options = ReaderOptions::default().with_laz_parallelism(LazParallelism::No);
    let reader = Reader::with_options(f, options).map_err(las_err)?;
    let mut all = reader.header().vlrs().clone();
    all.extend(vlrs);
    Ok(Opened {
        raw: raw_header,
        reader,
        vlrs: all,
        points,
    })
}

/// The CRS of a LAS/LAZ file (header and VLRs only; no point is read).
pub fn read_crs(path: &Path) -> Result<Crs> {
    let o = open(path)?;
    crs_of(path, &o.reader, &o.vlrs)
}

fn crs_of(path: &Path, reader: &Reader, vlrs: &[Vlr]) -> Result<Crs> {
    if let Some(v) = vlrs.iter().find(|v| v.is_wkt_crs()) {
        let text = String::from_utf8_lossy(&v.data);
        return Ok(Crs::Wkt(text.trim_end_matches('\0').trim().to_string()));
    }
    let keys = reader
        .header()
        .get_geotiff_crs()
        .map_err(|source| Error::Las {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(match keys {
        None => Crs::None,
        Some(k) => Crs::GeoTiff {
            epsg: k
                .get_projected_crs_geo_key_value()
                .or_else(|| k.get_geodetic_crs_geo_key_value())
                .filter(|c| (1024..=32766).contains(c)),
            linear_unit: k
                .entries
                .iter()
                .find(|e| e.id == 3076)
                .and_then(|e| match e.data {
                    ::las::crs::GeoTiffData::U16(u) => Some(u),
                    _ => None,
                }),
        },
    })
}

/// Per-point tallies over the raw records.
struct Tally {
    classes: [u64; 256],
    withheld_by_class: [u64; 256],
    return_numbers: [u64; 16],
    numbers_of_returns: [u64; 16],
    flags: FlagCounts,
}

impl Tally {
    /// Counts one batch of records (`extended`: point formats 6–10).
    fn add(&mut self, records: &[u8], record_len: usize, extended: bool) {
        for rec in records.chunks_exact(record_len) {
            let (returns, flags, class) = if extended {
                (rec[14], rec[15], rec[16])
            } else {
                (rec[14], rec[15] >> 5, rec[15] & 0x1f)
            };
            let (rn, nr) = if extended {
                (returns & 0x0f, returns >> 4)
            } else {
                (returns & 0x07, (returns >> 3) & 0x07)
            };
            self.classes[usize::from(class)] += 1;
            self.return_numbers[usize::from(rn)] += 1;
            self.numbers_of_returns[usize::from(nr)] += 1;
            // Flag bits, from bit 0: synthetic, key-point, withheld, overlap
            // (formats 0–5 keep the first three in bits 5–7 of the class byte).
            self.flags.synthetic += u64::from(flags & 1);
            self.flags.key_point += u64::from((flags >> 1) & 1);
            self.flags.withheld += u64::from((flags >> 2) & 1);
            self.withheld_by_class[usize::from(class)] += u64::from((flags >> 2) & 1);
            if let Some(o) = self.flags.overlap.as_mut() {
                *o += u64::from((flags >> 3) & 1);
            }
        }
    }
}

/// The default rule of [`crate::job::select`] on the tallied classes.
fn default_selection(t: &Tally) -> (String, u64) {
    let rule = crate::job::select::Selection::default().rule(&t.classes);
    let selected = (0..256)
        .filter(|&c| {
            rule.selects(&crate::io::PointClass {
                class: c as u8,
                return_number: 1,
                number_of_returns: 1,
                withheld: false,
            })
        })
        .map(|c| t.classes[c] - t.withheld_by_class[c])
        .sum();
    (rule.description, selected)
}

fn present<const N: usize>(counts: &[u64; N]) -> Vec<(u8, u64)> {
    (0..N)
        .filter(|&i| counts[i] > 0)
        .map(|i| (i as u8, counts[i]))
        .collect()
}

/// The CRS a LAS/LAZ file declares, from its header and (E)VLRs alone.
pub fn header_crs(path: &Path) -> Result<Crs> {
    let o = open(path)?;
    crs_of(path, &o.reader, &o.vlrs)
}

/// Describes a LAS/LAZ file, streaming its points.
pub fn describe(path: &Path, format: Format) -> Result<FileInfo> {
    let Opened {
        raw: raw_header,
        mut reader,
        vlrs,
        points: n,
    } = open(path)?;
    let crs = crs_of(path, &reader, &vlrs)?;
    let point_format = raw_header.point_data_record_format & 0x3f;
    let extended = reader.header().point_format().is_extended;
    let mut tally = Tally {
        classes: [0; 256],
        withheld_by_class: [0; 256],
        return_numbers: [0; 16],
        numbers_of_returns: [0; 16],
        flags: FlagCounts {
            overlap: extended.then_some(0),
            ..FlagCounts::default()
        },
    };
    let keep = n <= NOISE_MAX_POINTS;
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut bounds: Option<Aabb> = None;
    let mut batch = ::las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let mut got = 0u64;
    while got < n {
        let want = BATCH.min(n - got);
        // A damaged LAZ chunk can make the decoder panic; that is an error
        // in the file, not in msdenoise.
        let read = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            reader.fill_points(want, &mut batch)
        }));
        let k = match read {
            Ok(Ok(k)) => k,
            Ok(Err(source)) => {
                return Err(Error::Las {
                    path: path.to_path_buf(),
                    source,
                })
            }
            Err(_) => {
                return Err(Error::malformed(
                    path,
                    format!("corrupt point data at point {got} of {n}"),
                ))
            }
        };
        if k == 0 {
            return Err(Error::malformed(
                path,
                format!("the header announces {n} points, read {got}"),
            ));
        }
        got += k;
        tally.add(batch.raw_bytes(), batch.record_len(), extended);
        let xyz = batch.x().zip(batch.y()).zip(batch.z());
        let start = positions.len();
        positions.extend(xyz.map(|((x, y), z)| [x, y, z]));
        if let Some(b) = Aabb::of(positions[start..].iter().copied()) {
            bounds = Some(match bounds {
                None => b,
                Some(a) => Aabb::of([a.min, a.max, b.min, b.max]).unwrap_or(a),
            });
        }
        if !keep {
            positions.clear();
        }
    }
    let (noise, noise_skipped): (Option<NoiseEstimate>, Option<String>) = if keep {
        (core::estimate_noise(&positions), None)
    } else {
        let why = format!(
            "{n} points, more than the {NOISE_MAX_POINTS} info holds in memory \
             (msdenoise denoise estimates it out of core)"
        );
        (None, Some(why))
    };
    let text = |b: &[u8]| {
        String::from_utf8_lossy(b)
            .trim_end_matches('\0')
            .trim()
            .to_string()
    };
    let las = LasInfo {
        version: (raw_header.version.major, raw_header.version.minor),
        point_format,
        record_length: raw_header.point_data_record_length,
        compressed: reader.header().point_format().is_compressed,
        scale: [
            raw_header.x_scale_factor,
            raw_header.y_scale_factor,
            raw_header.z_scale_factor,
        ],
        offset: [
            raw_header.x_offset,
            raw_header.y_offset,
            raw_header.z_offset,
        ],
        global_encoding: GlobalEncoding(raw_header.global_encoding),
        crs,
        system_identifier: text(&raw_header.system_identifier),
        generating_software: text(&raw_header.generating_software),
        classes: present(&tally.classes),
        return_numbers: present(&tally.return_numbers),
        numbers_of_returns: present(&tally.numbers_of_returns),
        flags: tally.flags,
        default_selection: default_selection(&tally),
    };
    Ok(FileInfo {
        path: path.to_path_buf(),
        format,
        points: n,
        bounds,
        // LAS positions are scaled integers: always finite.
        non_finite: 0,
        noise,
        noise_skipped,
        attributes: Vec::new(),
        las: Some(las),
        ply: None,
    })
}

impl fmt::Display for LasInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "LAS:     version {}.{}", self.version.0, self.version.1)?;
        writeln!(
            f,
            "         point format {} ({} bytes per record){}",
            self.point_format,
            self.record_length,
            if self.compressed {
                ", compressed (LAZ)"
            } else {
                ""
            }
        )?;
        writeln!(f, "         scale  {:?}", self.scale)?;
        writeln!(f, "         offset {:?}", self.offset)?;
        let names = self.global_encoding.names();
        writeln!(
            f,
            "         global encoding 0x{:04x}{}",
            self.global_encoding.0,
            if names.is_empty() {
                String::new()
            } else {
                format!(": {}", names.join(", "))
            }
        )?;
        if !self.system_identifier.is_empty() || !self.generating_software.is_empty() {
            writeln!(
                f,
                "         system \"{}\", software \"{}\"",
                self.system_identifier, self.generating_software
            )?;
        }
        let epsg = self.crs.epsg().map(|c| format!("EPSG:{c}"));
        match &self.crs {
            Crs::None => writeln!(f, "crs:     none")?,
            Crs::Wkt(wkt) => {
                writeln!(
                    f,
                    "crs:     WKT{}",
                    epsg.map(|e| format!(" ({e})")).unwrap_or_default()
                )?;
                writeln!(f, "         {wkt}")?;
            }
            Crs::GeoTiff { .. } => writeln!(
                f,
                "crs:     GeoTIFF keys, {}",
                epsg.unwrap_or_else(|| "no EPSG code".to_string())
            )?,
        }
        let as_i64 = |v: &[(u8, u64)]| -> Vec<(i64, u64)> {
            v.iter().map(|&(c, n)| (i64::from(c), n)).collect()
        };
        write_counts(f, "classes:", &as_i64(&self.classes), true)?;
        let total: u64 = self.classes.iter().map(|c| c.1).sum();
        let (rule, selected) = &self.default_selection;
        writeln!(
            f,
            "denoised by default: {selected} points ({rule}); kept as they are: {}",
            total - selected
        )?;
        write_counts(f, "return number:", &as_i64(&self.return_numbers), false)?;
        write_counts(
            f,
            "number of returns:",
            &as_i64(&self.numbers_of_returns),
            false,
        )?;
        let fl = &self.flags;
        writeln!(
            f,
            "flags:   withheld {}, synthetic {}, key point {}, overlap {}",
            fl.withheld,
            fl.synthetic,
            fl.key_point,
            fl.overlap.map_or(
                "n/a (point formats 0-5 have no overlap flag)".to_string(),
                |o| o.to_string()
            )
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wkt_unit_and_code_are_the_projected_crs_ones() {
        let wkt = r#"PROJCS["WGS 84 / UTM zone 33N",GEOGCS["WGS 84",UNIT["degree",0.0174532925199433]],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","32633"]]"#;
        let crs = Crs::Wkt(wkt.to_string());
        assert_eq!(crs.length_unit(), Some("m"));
        assert_eq!(crs.epsg(), Some(32633));
        let ft = Crs::Wkt(r#"PROJCS["x",UNIT["US survey foot",0.3048006]]"#.into());
        assert_eq!((ft.length_unit(), ft.epsg()), (Some("ftUS"), None));
        let utm = Crs::GeoTiff {
            epsg: Some(32633),
            linear_unit: None,
        };
        assert_eq!(utm.length_unit(), Some("m"));
    }

    #[test]
    fn flags_and_returns_from_both_record_layouts() {
        let mut legacy = [0u8; 20];
        legacy[14] = 2 | (3 << 3); // return 2 of 3
        legacy[15] = 6 | (1 << 7); // building, withheld
        let mut extended = [0u8; 30];
        extended[14] = 1 | (2 << 4); // return 1 of 2
        extended[15] = 1 | (1 << 3); // synthetic, overlap
        extended[16] = 2; // ground
        let mut t = Tally {
            classes: [0; 256],
            withheld_by_class: [0; 256],
            return_numbers: [0; 16],
            numbers_of_returns: [0; 16],
            flags: FlagCounts::default(),
        };
        t.add(&legacy, 20, false);
        assert_eq!(
            (t.classes[6], t.return_numbers[2], t.numbers_of_returns[3]),
            (1, 1, 1)
        );
        assert_eq!((t.flags.withheld, t.flags.synthetic), (1, 0));
        t.flags.overlap = Some(0);
        t.add(&extended, 30, true);
        assert_eq!(
            (t.classes[2], t.return_numbers[1], t.numbers_of_returns[2]),
            (1, 1, 1)
        );
        assert_eq!((t.flags.synthetic, t.flags.overlap), (1, Some(1)));
        assert_eq!(
            GlobalEncoding(0x11).names(),
            vec!["GPS standard time", "WKT CRS"]
        );
    }
}
