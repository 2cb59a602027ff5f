//! Property tests of `msdenoise::io`: arbitrary attribute values of every
//! PLY scalar type round-trip through ascii, binary little- and big-endian
//! PLY; arbitrary `f64` positions and columns, and arbitrary text columns,
//! through XYZ; LAS standard and extra fields through LAS/LAZ. Also the
//! replay of the reader fuzz targets' crash inputs
//! (`tests/fixtures/regressions/{ply,xyz,las}-*`).

use msdenoise::io::{self, ExtraFields, PointSet};
use proptest::prelude::*;
use std::path::{Path, PathBuf};

type Vec3 = [f64; 3];

/// 64 cases (32 for LAS) from a fixed seed, so a run is repeatable;
/// `PROPTEST_CASES` and `PROPTEST_RNG_SEED` override either.
fn config(cases: u32) -> ProptestConfig {
    let env = ProptestConfig::default();
    ProptestConfig {
        cases: if std::env::var_os("PROPTEST_CASES").is_some() {
            env.cases
        } else {
            cases
        },
        rng_seed: if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
            env.rng_seed
        } else {
            proptest::test_runner::RngSeed::Fixed(0x6d73_696f_7072_6f70)
        },
        ..env
    }
}

/// The same value, NaN equal to NaN, `-0.0` different from `0.0`.
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

fn same_all(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(*x, *y))
}

fn same_points(a: &[Vec3], b: &[Vec3]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(p, q)| (0..3).all(|k| same(p[k], q[k])))
}

// ---------------------------------------------------------------- PLY

#[derive(Clone, Copy, Debug, PartialEq)]
enum Enc {
    Ascii,
    Le,
    Be,
}

/// One value of a PLY scalar type, kept exactly.
#[derive(Clone, Copy, Debug)]
enum V {
    I8(i8),
    U8(u8),
    I16(i16),
    U16(u16),
    I32(i32),
    U32(u32),
    F32(f32),
    F64(f64),
    I64(i64),
    U64(u64),
}

impl V {
    fn f64(self) -> f64 {
        match self {
            V::I8(v) => v.into(),
            V::U8(v) => v.into(),
            V::I16(v) => v.into(),
            V::U16(v) => v.into(),
            V::I32(v) => v.into(),
            V::U32(v) => v.into(),
            V::F32(v) => v.into(),
            V::F64(v) => v,
            V::I64(v) => v as f64,
            V::U64(v) => v as f64,
        }
    }

    fn text(self) -> String {
        match self {
            V::I8(v) => v.to_string(),
            V::U8(v) => v.to_string(),
            V::I16(v) => v.to_string(),
            V::U16(v) => v.to_string(),
            V::I32(v) => v.to_string(),
            V::U32(v) => v.to_string(),
            V::F32(v) => format!("{v:e}"),
            V::F64(v) => format!("{v:e}"),
            V::I64(v) => v.to_string(),
            V::U64(v) => v.to_string(),
        }
    }

    fn bytes(self, be: bool, out: &mut Vec<u8>) {
        macro_rules! b {
            ($v:expr) => {
                if be {
                    out.extend_from_slice(&$v.to_be_bytes())
                } else {
                    out.extend_from_slice(&$v.to_le_bytes())
                }
            };
        }
        match self {
            V::I8(v) => b!(v),
            V::U8(v) => b!(v),
            V::I16(v) => b!(v),
            V::U16(v) => b!(v),
            V::I32(v) => b!(v),
            V::U32(v) => b!(v),
            V::F32(v) => b!(v),
            V::F64(v) => b!(v),
            V::I64(v) => b!(v),
            V::U64(v) => b!(v),
        }
    }
}

/// PLY type names (both spellings) and a strategy for values of each.
const TYPES: [&str; 18] = [
    "char", "int8", "uchar", "uint8", "short", "int16", "ushort", "uint16", "int", "int32", "uint",
    "uint32", "float", "float32", "double", "float64", "int64", "uint64",
];

/// Finite floats for ascii (text NaN/inf is not PLY), any bits for binary.
fn value(ty: &str, ascii: bool) -> BoxedStrategy<V> {
    let f32s = if ascii {
        proptest::num::f32::NORMAL
            | proptest::num::f32::SUBNORMAL
            | proptest::num::f32::ZERO
            | proptest::num::f32::NEGATIVE
            | proptest::num::f32::POSITIVE
    } else {
        proptest::num::f32::ANY
    };
    let f64s = if ascii {
        proptest::num::f64::NORMAL
            | proptest::num::f64::SUBNORMAL
            | proptest::num::f64::ZERO
            | proptest::num::f64::NEGATIVE
            | proptest::num::f64::POSITIVE
    } else {
        proptest::num::f64::ANY
    };
    match ty {
        "char" | "int8" => any::<i8>().prop_map(V::I8).boxed(),
        "uchar" | "uint8" => any::<u8>().prop_map(V::U8).boxed(),
        "short" | "int16" => any::<i16>().prop_map(V::I16).boxed(),
        "ushort" | "uint16" => any::<u16>().prop_map(V::U16).boxed(),
        "int" | "int32" => any::<i32>().prop_map(V::I32).boxed(),
        "uint" | "uint32" => any::<u32>().prop_map(V::U32).boxed(),
        "float" | "float32" => f32s.prop_map(V::F32).boxed(),
        "double" | "float64" => f64s.prop_map(V::F64).boxed(),
        "int64" => any::<i64>().prop_map(V::I64).boxed(),
        _ => any::<u64>().prop_map(V::U64).boxed(),
    }
}

#[derive(Clone, Debug)]
struct PlyCase {
    enc: Enc,
    /// `float` or `double` (either spelling).
    coord: &'static str,
    positions: Vec<[V; 3]>,
    /// Name, type and one value per point.
    props: Vec<(String, &'static str, Vec<V>)>,
    /// New positions for the write back.
    moved: Vec<[V; 3]>,
}

fn coord_value(coord: &str, ascii: bool) -> BoxedStrategy<V> {
    value(coord, ascii)
}

fn ply_case() -> impl Strategy<Value = PlyCase> {
    (
        prop_oneof![Just(Enc::Ascii), Just(Enc::Le), Just(Enc::Be)],
        prop_oneof![
            Just("float"),
            Just("double"),
            Just("float32"),
            Just("float64")
        ],
        0..40usize,
        prop::collection::vec(prop::sample::select(&TYPES[..]), 0..6),
    )
        .prop_flat_map(|(enc, coord, n, types)| {
            let ascii = enc == Enc::Ascii;
            let pos = prop::collection::vec(
                [
                    coord_value(coord, ascii),
                    coord_value(coord, ascii),
                    coord_value(coord, ascii),
                ],
                n,
            );
            let moved = prop::collection::vec(
                [
                    coord_value(coord, ascii),
                    coord_value(coord, ascii),
                    coord_value(coord, ascii),
                ],
                n,
            );
            let props: Vec<_> = types
                .iter()
                .enumerate()
                .map(|(i, &ty)| {
                    prop::collection::vec(value(ty, ascii), n)
                        .prop_map(move |v| (format!("p{i}_{ty}"), ty, v))
                })
                .collect();
            (Just(enc), Just(coord), pos, props, moved)
        })
        .prop_map(|(enc, coord, positions, props, moved)| PlyCase {
            enc,
            coord,
            positions,
            props,
            moved,
        })
}

impl PlyCase {
    /// The positions of `set` read from this case's file. Ascii `float`
    /// coordinates are read as the f64 their text says, not as f32 (see
    /// `ply_ascii_float_positions_round_trip`): they are compared in f32.
    fn read_positions(&self, set: &PointSet) -> Vec<Vec3> {
        if self.enc == Enc::Ascii && matches!(self.coord, "float" | "float32") {
            set.positions()
                .iter()
                .map(|p| p.map(|v| f64::from(v as f32)))
                .collect()
        } else {
            set.positions().to_vec()
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let format = match self.enc {
            Enc::Ascii => "ascii",
            Enc::Le => "binary_little_endian",
            Enc::Be => "binary_big_endian",
        };
        let n = self.positions.len();
        let mut h = format!("ply\nformat {format} 1.0\ncomment prop_io\nelement vertex {n}\n");
        for a in ["x", "y", "z"] {
            h.push_str(&format!("property {} {a}\n", self.coord));
        }
        for (name, ty, _) in &self.props {
            h.push_str(&format!("property {ty} {name}\n"));
        }
        h.push_str("element face 1\nproperty list uchar int vertex_indices\nend_header\n");
        let mut out = h.into_bytes();
        for i in 0..n {
            let vals: Vec<V> = self.positions[i]
                .iter()
                .copied()
                .chain(self.props.iter().map(|p| p.2[i]))
                .collect();
            match self.enc {
                Enc::Ascii => {
                    let line: Vec<String> = vals.iter().map(|v| v.text()).collect();
                    out.extend_from_slice(line.join(" ").as_bytes());
                    out.push(b'\n');
                }
                _ => {
                    for v in vals {
                        v.bytes(self.enc == Enc::Be, &mut out);
                    }
                }
            }
        }
        match self.enc {
            Enc::Ascii => out.extend_from_slice(b"3 0 1 2\n"),
            Enc::Le => {
                out.push(3);
                for k in [0i32, 1, 2] {
                    out.extend_from_slice(&k.to_le_bytes());
                }
            }
            Enc::Be => {
                out.push(3);
                for k in [0i32, 1, 2] {
                    out.extend_from_slice(&k.to_be_bytes());
                }
            }
        }
        out
    }
}

fn to_points(v: &[[V; 3]]) -> Vec<Vec3> {
    v.iter().map(|p| p.map(V::f64)).collect()
}

/// Checks that `set` has the case's properties, exactly.
fn check_props(set: &PointSet, case: &PlyCase) -> Result<(), TestCaseError> {
    for (name, ty, vals) in &case.props {
        let want: Vec<f64> = vals.iter().map(|v| v.f64()).collect();
        let got = set
            .scalar(name)
            .ok_or_else(|| TestCaseError::fail(format!("no property {name}")))?;
        prop_assert!(
            same_all(&got, &want),
            "{} ({}): {:?} vs {:?}",
            name,
            ty,
            got,
            want
        );
    }
    Ok(())
}

// ---------------------------------------------------------------- XYZ

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => proptest::num::f64::ANY,
        1 => prop_oneof![Just(-0.0), Just(1e-320), Just(f64::MAX), Just(f64::MIN_POSITIVE), Just(0.1)],
    ]
}

/// A token of an extra text column: no whitespace, not a comment start.
fn token() -> impl Strategy<Value = String> {
    "[a-zA-Z0-9_.:;,+*=/#-]{1,8}|é[a-z]{0,3}|0x[0-9a-f]{1,4}"
}

// ---------------------------------------------------------------- properties

proptest! {
    #![proptest_config(config(64))]

    /// Every vertex property of every scalar type reads back exactly; a
    /// write back with the same positions is byte-identical (binary) and,
    /// with new positions, keeps every property and stores the positions
    /// exactly; a scalar added with `set_scalar` round-trips as `double`.
    #[test]
    fn ply_attributes_round_trip(case in ply_case(), added in prop::collection::vec(any_f64(), 40)) {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.ply");
        let bytes = case.bytes();
        std::fs::write(&input, &bytes).unwrap();
        let set = io::read(&input).unwrap();
        prop_assert_eq!(set.len(), case.positions.len());
        prop_assert!(same_points(&case.read_positions(&set), &to_points(&case.positions)));
        check_props(&set, &case)?;

        // Same positions: a binary file comes back byte for byte.
        let same_out = dir.path().join("same.ply");
        io::write(&same_out, &set, set.positions(), &ExtraFields::default()).unwrap();
        if case.enc != Enc::Ascii {
            prop_assert!(std::fs::read(&same_out).unwrap() == bytes, "binary write back changed bytes");
        }
        let again = io::read(&same_out).unwrap();
        prop_assert!(same_points(&case.read_positions(&again), &case.read_positions(&set)));
        check_props(&again, &case)?;

        // New positions, plus an added double scalar.
        let moved = to_points(&case.moved);
        let mut set2 = set.clone();
        let extra: Vec<f64> = added[..case.positions.len()].to_vec();
        set2.set_scalar("added", extra.clone()).unwrap();
        let out = dir.path().join("out.ply");
        io::write(&out, &set2, &moved, &ExtraFields::default()).unwrap();
        let back = io::read(&out).unwrap();
        prop_assert!(same_points(&case.read_positions(&back), &moved), "{:?} vs {:?}", back.positions(), moved);
        check_props(&back, &case)?;
        let got = back.scalar("added").unwrap();
        prop_assert!(same_all(&got, &extra), "{:?} vs {:?}", got, extra);
    }

    /// Positions and added columns of any `f64` value (NaN, ±∞, -0,
    /// subnormals, extremes) round-trip exactly through XYZ, and so do
    /// ExtraFields (segment, normal as f32, displacement).
    #[test]
    fn xyz_values_round_trip(
        rows in prop::collection::vec(([any_f64(), any_f64(), any_f64()], any_f64(), any::<u64>(), [any::<f32>(), any::<f32>(), any::<f32>()]), 0..60),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let positions: Vec<Vec3> = rows.iter().map(|r| r.0).collect();
        let mut set = PointSet::from_positions(positions.clone());
        let col: Vec<f64> = rows.iter().map(|r| r.1).collect();
        set.set_scalar("value", col.clone()).unwrap();
        // Segments as u64: f64 shows them exactly below 2^53 only.
        let seg: Vec<u64> = rows.iter().map(|r| r.2).collect();
        let normals: Vec<Vec3> = rows.iter().map(|r| r.3.map(f64::from)).collect();
        let disp: Vec<f64> = rows.iter().map(|r| r.1 * 0.5).collect();
        let extras = ExtraFields { segment: Some(&seg), normal: Some(&normals), displacement: Some(&disp), ..Default::default() };
        for name in ["a.xyz", "b.txt"] {
            let path = dir.path().join(name);
            io::write(&path, &set, &positions, &extras).unwrap();
            let back = io::read(&path).unwrap();
            prop_assert!(same_points(back.positions(), &positions), "{:?}", back.positions());
            prop_assert!(same_all(&back.scalar("value").unwrap(), &col));
            prop_assert!(same_all(&back.scalar("displacement").unwrap(), &disp));
            let s = back.scalar("segment").unwrap();
            prop_assert!(s.iter().zip(&seg).all(|(a, &b)| *a == b as f64));
            // Normals are `float`: XYZ text holds the shortest f32 digits,
            // which read as f64 give the same f32.
            for (a, axis) in ["nx", "ny", "nz"].iter().enumerate() {
                let v: Vec<f64> = back.scalar(axis).unwrap().iter().map(|&x| f64::from(x as f32)).collect();
                let want: Vec<f64> = normals.iter().map(|n| n[a]).collect();
                prop_assert!(same_all(&v, &want), "{}: {:?} vs {:?}", axis, v, want);
            }
            // Reading what was written and writing it again changes nothing.
            let path2 = dir.path().join(format!("again-{name}"));
            io::write(&path2, &back, back.positions(), &ExtraFields::default()).unwrap();
            prop_assert_eq!(std::fs::read(&path2).unwrap(), std::fs::read(&path).unwrap());
        }
    }

    /// Text columns after x y z come back verbatim, whatever their tokens,
    /// with comments where they were; new positions are stored exactly.
    #[test]
    fn xyz_text_columns_kept(
        lines in prop::collection::vec(
            ([any_f64(), any_f64(), any_f64()], [any_f64(), any_f64(), any_f64()]),
            1..40,
        ),
        cols in prop::collection::vec(prop::collection::vec(token(), 3), 40),
        ncols in 0..4usize,
        comment_at in any::<prop::sample::Index>(),
        header in any::<bool>(),
        crlf in any::<bool>(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let eol = if crlf { "\r\n" } else { "\n" };
        let c = comment_at.index(lines.len());
        let mut text = String::new();
        if header {
            text.push_str("x y z");
            for k in 0..ncols {
                text.push_str(&format!(" c{k}"));
            }
            text.push_str(eol);
        }
        for (i, (p, _)) in lines.iter().enumerate() {
            if i == c {
                text.push_str(&format!("# comment before {i}{eol}"));
            }
            text.push_str(&format!("{:e}\t{} {:?}", p[0], p[1], p[2]));
            for tok in &cols[i][..ncols] {
                text.push(' ');
                text.push_str(tok);
            }
            text.push_str(eol);
        }
        let input = dir.path().join("in.xyz");
        std::fs::write(&input, &text).unwrap();
        let set = io::read(&input).unwrap();
        let positions: Vec<Vec3> = lines.iter().map(|l| l.0).collect();
        prop_assert!(same_points(set.positions(), &positions));
        let moved: Vec<Vec3> = lines.iter().map(|l| l.1).collect();
        let out = dir.path().join("out.xyz");
        io::write(&out, &set, &moved, &ExtraFields::default()).unwrap();
        let back = io::read(&out).unwrap();
        prop_assert!(same_points(back.positions(), &moved));
        let out_text = std::fs::read_to_string(&out).unwrap();
        let data: Vec<&str> = out_text
            .lines()
            .filter(|l| !(l.starts_with('#') || header && l.starts_with("x y z")))
            .collect();
        prop_assert_eq!(data.len(), lines.len());
        for (i, l) in data.iter().enumerate() {
            let toks: Vec<&str> = l.split_ascii_whitespace().collect();
            prop_assert_eq!(&toks[3..], &cols[i][..ncols], "line {}", i);
        }
        let comment = format!("# comment before {c}");
        prop_assert!(out_text.lines().any(|l| l.trim_end() == comment), "{}", out_text);
        if header {
            prop_assert!(out_text.starts_with("x y z"));
        }
    }
}

proptest! {
    #![proptest_config(config(32))]

    /// LAS standard fields and an extra-bytes `double` round-trip through
    /// LAS and LAZ; positions to within half the chosen scale.
    #[test]
    fn las_fields_round_trip(
        rows in prop::collection::vec(
            ([-1e6..1e6f64, -1e6..1e6f64, -1e3..1e3f64], any::<u16>(), 0..32u8, -1e9..1e9f64, any_f64()),
            1..40,
        ),
        laz in any::<bool>(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let positions: Vec<Vec3> = rows.iter().map(|r| r.0).collect();
        let mut set = PointSet::from_positions(positions.clone());
        let intensity: Vec<f64> = rows.iter().map(|r| f64::from(r.1)).collect();
        let class: Vec<f64> = rows.iter().map(|r| f64::from(r.2)).collect();
        // Of both signs: the laz crate's GPS-time compressor subtracts their
        // bit patterns and must wrap (see the CLI test
        // `laz_output_with_gps_times_of_both_signs`).
        let gps: Vec<f64> = rows.iter().map(|r| r.3).collect();
        let extra: Vec<f64> = rows.iter().map(|r| r.4).collect();
        set.set_scalar("intensity", intensity.clone()).unwrap();
        set.set_scalar("classification", class.clone()).unwrap();
        set.set_scalar("gps_time", gps.clone()).unwrap();
        set.set_scalar("extra_value", extra.clone()).unwrap();
        let path = dir.path().join(if laz { "a.laz" } else { "a.las" });
        io::write(&path, &set, &positions, &ExtraFields::default()).unwrap();
        let back = io::read(&path).unwrap();
        prop_assert_eq!(back.len(), positions.len());
        prop_assert!(same_all(&back.scalar("intensity").unwrap(), &intensity));
        prop_assert!(same_all(&back.scalar("classification").unwrap(), &class));
        prop_assert!(same_all(&back.scalar("gps_time").unwrap(), &gps));
        prop_assert!(same_all(&back.scalar("extra_value").unwrap(), &extra));
        // The scale is a power of ten with the half-extent at most 1e9 steps.
        let ext = (0..3)
            .map(|a| {
                let (lo, hi) = positions.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p[a]), h.max(p[a])));
                hi - lo
            })
            .fold(0.0, f64::max);
        let tol = (ext / 2e9).max(1e-9) * 10.0;
        for (p, q) in positions.iter().zip(back.positions()) {
            for a in 0..3 {
                prop_assert!((p[a] - q[a]).abs() <= tol, "{:?} vs {:?} (tol {})", p, q, tol);
            }
        }
        // Written back as read, the same-format writer keeps every record.
        let path2 = dir.path().join(if laz { "b.laz" } else { "b.las" });
        io::write(&path2, &back, back.positions(), &ExtraFields::default()).unwrap();
        let again = io::read(&path2).unwrap();
        prop_assert!(same_points(again.positions(), back.positions()));
        prop_assert!(same_all(&again.scalar("extra_value").unwrap(), &extra));
    }
}

/// An ascii PLY with `float` coordinates gives back the positions written
/// to it when they are exact in `f32` (as a binary one does): the reader
/// must parse a `float` coordinate as `f32`.
#[test]
fn ply_ascii_float_positions_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    std::fs::write(
        &input,
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
         property float z\nproperty float q\nend_header\n0.1 0.2 0.3 0.1\n1 1 1 1\n",
    )
    .unwrap();
    let set = io::read(&input).unwrap();
    // The scalar `q` is read as f32; the coordinates should be too.
    assert_eq!(set.scalar("q").unwrap()[0], f64::from(0.1f32));
    let moved: Vec<Vec3> = vec![
        [
            f64::from(-7.626_256e-39f32),
            f64::from(0.3f32),
            f64::from(1.1f32),
        ],
        [
            f64::from(2.5e-5f32),
            f64::from(123_456.79f32),
            f64::from(-0.7f32),
        ],
    ];
    let out = dir.path().join("out.ply");
    io::write(&out, &set, &moved, &ExtraFields::default()).unwrap();
    let back = io::read(&out).unwrap();
    assert_eq!(back.positions(), &moved[..], "written {:?}", moved);
    assert_eq!(
        set.positions()[0][0],
        f64::from(0.1f32),
        "'0.1' as a PLY float"
    );
}

// ---------------------------------------------------------------- fuzz regressions

/// Reader crash inputs kept under `tests/fixtures/regressions/` when these
/// tests were written (without and with `-oom-`): fewer fixtures there
/// means some went missing.
const READER_FIXTURES_KNOWN: usize = 13;
const READER_OOM_FIXTURES_KNOWN: usize = 1;

/// The reader fixtures, sorted: named `ply-*`, `xyz-*` or `las-*`, with
/// `-oom-` in the name or without as `oom` says.
fn reader_fixtures(oom: bool) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/regressions");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            ["ply-", "xyz-", "las-"]
                .iter()
                .any(|pre| n.starts_with(pre))
                && !n.ends_with(".md")
                && n.contains("-oom-") == oom
        })
        .collect();
    v.sort();
    v
}

/// Runs `msdenoise info` on each file, in its own process (an allocation
/// failure aborts the process), and asserts that each ends in an error
/// naming the file (exit code 1), and that at least `known` were replayed.
fn replay_readers(files: &[PathBuf], known: usize) {
    let mut failures = Vec::new();
    let mut replayed = 0;
    for path in files {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_msdenoise"))
            .arg("info")
            .arg(path)
            .env("RAYON_NUM_THREADS", "1")
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        replayed += 1;
        let err = String::from_utf8_lossy(&o.stderr);
        // The first message line, and for a panic the line after it too.
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        let first = match lines.iter().position(|l| l.contains("panicked")) {
            Some(i) => lines[i..(i + 2).min(lines.len())].join(" "),
            None => lines.first().copied().unwrap_or("").to_string(),
        };
        if o.status.code() != Some(1) || err.contains("panicked") || !err.contains("error") {
            failures.push(format!("{name}: {:?}: {first}", o.status));
        } else if !err.contains(&name) {
            failures.push(format!("{name}: the error does not name the file: {first}"));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} inputs fail:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
    assert!(
        replayed >= known,
        "{replayed} fixtures replayed, {known} known: some are missing from \
         tests/fixtures/regressions"
    );
}

/// Every reader crash input under `tests/fixtures/regressions/` (named
/// `ply-*`, `xyz-*`, `las-*`, with the extension it was read with; see the
/// README there) is an error that names the file: never a panic, an abort
/// on a huge allocation or a signal. Inputs named `-oom-` are left to
/// `reader_fuzz_regressions_heavy`.
#[test]
fn reader_fuzz_regressions() {
    replay_readers(&reader_fixtures(false), READER_FIXTURES_KNOWN);
}

/// The `-oom-` reader inputs: each must be an error, rejected from the
/// header before anything is allocated (it once took gigabytes and
/// seconds; now it is an early error).
#[test]
fn reader_fuzz_regressions_heavy() {
    replay_readers(&reader_fixtures(true), READER_OOM_FIXTURES_KNOWN);
}
