//! Round trips through `msdenoise::io`: PLY (ascii / binary LE / BE), XYZ,
//! LAS point formats 0–10, LAZ, extra fields, cross-format writes, errors.
use crate::common;

use las::point::{Classification, Format as PointFormat, ScanDirection};
use las::raw::point::Waveform;
use las::{Builder, Color, Point, Reader, Vlr, Writer};
use msdenoise::io::{self, ExtraFields, Format, PointSet};
use msdenoise::Error;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------- helpers

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn moved(p: &[[f64; 3]], d: [f64; 3]) -> Vec<[f64; 3]> {
    p.iter()
        .map(|q| [q[0] + d[0], q[1] + d[1], q[2] + d[2]])
        .collect()
}

// ---------------------------------------------------------------- PLY

#[derive(Clone, Copy, PartialEq, Debug)]
enum Enc {
    Ascii,
    Le,
    Be,
}

struct Prop {
    name: &'static str,
    ty: &'static str,
    vals: Vec<f64>,
}

fn encode(ty: &str, v: f64, enc: Enc, out: &mut Vec<u8>) {
    macro_rules! e {
        ($t:ty) => {{
            let x = v as $t;
            assert_eq!(x as f64, v, "test value {v} not exact in {ty}");
            out.extend_from_slice(&if enc == Enc::Be {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            });
        }};
    }
    match ty {
        "char" | "int8" => e!(i8),
        "uchar" | "uint8" => e!(u8),
        "short" | "int16" => e!(i16),
        "ushort" | "uint16" => e!(u16),
        "int" | "int32" => e!(i32),
        "uint" | "uint32" => e!(u32),
        "float" | "float32" => e!(f32),
        "double" | "float64" => e!(f64),
        _ => panic!("{ty}"),
    }
}

fn text(ty: &str, v: f64) -> String {
    match ty {
        "float" | "float32" => format!("{}", v as f32),
        "double" | "float64" => format!("{v}"),
        _ => format!("{}", v as i64),
    }
}

/// A PLY file with the given vertex properties and a face element; returns
/// the bytes and the face section's bytes.
fn make_ply(enc: Enc, props: &[Prop], faces: &[Vec<i32>]) -> (Vec<u8>, Vec<u8>) {
    let n = props[0].vals.len();
    let mut h = String::from("ply\n");
    h += match enc {
        Enc::Ascii => "format ascii 1.0\n",
        Enc::Le => "format binary_little_endian 1.0\n",
        Enc::Be => "format binary_big_endian 1.0\n",
    };
    h += "comment made by the msdenoise tests\n";
    h += "obj_info scanner=none\n";
    h += &format!("element vertex {n}\n");
    for p in props {
        h += &format!("property {} {}\n", p.ty, p.name);
    }
    h += "comment between elements\n";
    h += &format!("element face {}\n", faces.len());
    h += "property list uchar int vertex_indices\n";
    h += "end_header\n";
    let mut body = Vec::new();
    let mut face_bytes = Vec::new();
    if enc == Enc::Ascii {
        let mut s = String::new();
        for i in 0..n {
            let line: Vec<String> = props.iter().map(|p| text(p.ty, p.vals[i])).collect();
            s += &line.join(" ");
            s += "\n";
        }
        body.extend_from_slice(s.as_bytes());
        let mut f = String::new();
        for face in faces {
            f += &face.len().to_string();
            for v in face {
                f += &format!(" {v}");
            }
            f += "\n";
        }
        face_bytes.extend_from_slice(f.as_bytes());
    } else {
        for i in 0..n {
            for p in props {
                encode(p.ty, p.vals[i], enc, &mut body);
            }
        }
        for face in faces {
            encode("uchar", face.len() as f64, enc, &mut face_bytes);
            for &v in face {
                encode("int", v as f64, enc, &mut face_bytes);
            }
        }
    }
    let mut bytes = h.into_bytes();
    bytes.extend_from_slice(&body);
    bytes.extend_from_slice(&face_bytes);
    (bytes, face_bytes)
}

fn ply_props(n: usize, coord: &'static str) -> Vec<Prop> {
    let f = |i: usize| i as f64;
    let p = |name, ty, g: &dyn Fn(f64) -> f64| Prop {
        name,
        ty,
        vals: (0..n).map(|i| g(f(i))).collect(),
    };
    vec![
        p("confidence", "float", &|i| (i as f32 * 0.1) as f64),
        p("x", coord, &|i| i * 0.5 + 0.25),
        p("y", coord, &|i| -i * 0.125),
        p("z", coord, &|i| 100.0 + i),
        p("red", "uchar", &|i| 20.0 * i + 5.0),
        p("green", "uint8", &|i| 255.0 - i),
        p("label", "int", &|i| -1000.0 * i + 7.0),
        p("s", "short", &|i| -300.0 * i),
        p("us", "ushort", &|i| 6000.0 * i),
        p("c", "char", &|i| -12.0 * i),
        p("u", "uint", &|i| 4e9 - i),
        p("d", "double", &|i| i / 3.0),
        p("i16", "int16", &|i| i - 5.0),
    ]
}

fn faces() -> Vec<Vec<i32>> {
    vec![vec![0, 1, 2], vec![2, 3, 4, 5], vec![9, 8, 7], vec![]]
}

fn check_ply_roundtrip(enc: Enc, coord: &'static str) {
    let dir = tempfile::tempdir().unwrap();
    let props = ply_props(10, coord);
    let (bytes, face_bytes) = make_ply(enc, &props, &faces());
    let input = dir.path().join("in.ply");
    std::fs::write(&input, &bytes).unwrap();

    let set = io::read(&input).unwrap();
    assert_eq!(set.len(), 10);
    assert_eq!(set.source_format(), Some(Format::Ply));
    for p in &props {
        assert_eq!(
            set.scalar(p.name).unwrap(),
            p.vals,
            "{enc:?} {coord} {}",
            p.name
        );
    }

    // Unchanged positions: the file comes back byte for byte.
    let same = dir.path().join("same.ply");
    io::write(&same, &set, set.positions(), &ExtraFields::default()).unwrap();
    assert_eq!(std::fs::read(&same).unwrap(), bytes, "{enc:?} {coord}");

    // Moved positions: only x, y, z change.
    let new = moved(set.positions(), [1.5, -0.5, 2.0]);
    let out = dir.path().join("out.ply");
    io::write(&out, &set, &new, &ExtraFields::default()).unwrap();
    let back = io::read(&out).unwrap();
    assert_eq!(back.positions(), &new[..]);
    for p in &props {
        let v = back.scalar(p.name).unwrap();
        match p.name {
            "x" => assert_eq!(v, new.iter().map(|q| q[0]).collect::<Vec<_>>()),
            "y" => assert_eq!(v, new.iter().map(|q| q[1]).collect::<Vec<_>>()),
            "z" => assert_eq!(v, new.iter().map(|q| q[2]).collect::<Vec<_>>()),
            _ => assert_eq!(v, p.vals, "{}", p.name),
        }
    }
    let out_bytes = std::fs::read(&out).unwrap();
    let header_len = |b: &[u8]| {
        let k = b.windows(11).position(|w| w == b"end_header\n").unwrap();
        k + 11
    };
    assert_eq!(
        out_bytes[..header_len(&out_bytes)],
        bytes[..header_len(&bytes)],
        "header kept"
    );
    assert!(out_bytes.ends_with(&face_bytes), "faces kept verbatim");
    if enc != Enc::Ascii {
        assert_eq!(out_bytes.len(), bytes.len());
    }
    assert_eq!(files_in(dir.path()), ["in.ply", "out.ply", "same.ply"]);
}

#[test]
fn ply_ascii_float() {
    check_ply_roundtrip(Enc::Ascii, "float");
}
#[test]
fn ply_ascii_double() {
    check_ply_roundtrip(Enc::Ascii, "double");
}
#[test]
fn ply_binary_le_float() {
    check_ply_roundtrip(Enc::Le, "float");
}
#[test]
fn ply_binary_le_double() {
    check_ply_roundtrip(Enc::Le, "double");
}
#[test]
fn ply_binary_be_float() {
    check_ply_roundtrip(Enc::Be, "float");
}
#[test]
fn ply_binary_be_double() {
    check_ply_roundtrip(Enc::Be, "double");
}

#[test]
fn ply_float_coordinates_round_through_f32() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _) = make_ply(Enc::Le, &ply_props(3, "float"), &[]);
    let input = dir.path().join("in.ply");
    std::fs::write(&input, bytes).unwrap();
    let set = io::read(&input).unwrap();
    let new = moved(set.positions(), [0.1, 0.0, 0.0]);
    let out = dir.path().join("out.ply");
    io::write(&out, &set, &new, &ExtraFields::default()).unwrap();
    let back = io::read(&out).unwrap();
    for (b, n) in back.positions().iter().zip(&new) {
        assert_eq!(b[0], n[0] as f32 as f64);
    }
}

#[test]
fn ply_vertex_list_property_ascii() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty list uchar float w\n\
                property double y\nproperty double z\nproperty ushort q\nend_header\n\
                1 2 0.5 0.25 2 3 7\n4 0 5 6 8\n7 1 9 8 9 65535\n";
    let input = dir.path().join("in.ply");
    std::fs::write(&input, text).unwrap();
    let set = io::read(&input).unwrap();
    assert_eq!(
        set.positions(),
        &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]
    );
    assert_eq!(set.scalar("q").unwrap(), vec![7.0, 8.0, 65535.0]);
    assert!(set.scalar("w").is_none());
    let out = dir.path().join("out.ply");
    io::write(&out, &set, set.positions(), &ExtraFields::default()).unwrap();
    assert_eq!(std::fs::read_to_string(&out).unwrap(), text);
}

#[test]
fn ply_binary_vertex_list_property() {
    let dir = tempfile::tempdir().unwrap();
    for enc in [Enc::Le, Enc::Be] {
        let name = if enc == Enc::Le {
            "binary_little_endian"
        } else {
            "binary_big_endian"
        };
        let mut bytes = format!(
            "ply\nformat {name} 1.0\nelement vertex 3\nproperty double x\n\
             property list uchar float w\nproperty double y\nproperty double z\n\
             property ushort q\nend_header\n"
        )
        .into_bytes();
        let lists: [&[f64]; 3] = [&[0.5, 0.25], &[], &[9.0, 8.0, 7.0]];
        for (i, list) in lists.iter().enumerate() {
            encode("double", i as f64, enc, &mut bytes);
            encode("uchar", list.len() as f64, enc, &mut bytes);
            for &w in *list {
                encode("float", w, enc, &mut bytes);
            }
            encode("double", 10.0 + i as f64, enc, &mut bytes);
            encode("double", 20.0 + i as f64, enc, &mut bytes);
            encode("ushort", 100.0 * i as f64, enc, &mut bytes);
        }
        let input = dir.path().join(format!("in-{name}.ply"));
        std::fs::write(&input, &bytes).unwrap();
        let set = io::read(&input).unwrap();
        assert_eq!(set.positions()[2], [2.0, 12.0, 22.0]);
        assert_eq!(set.scalar("q").unwrap(), vec![0.0, 100.0, 200.0]);
        let out = dir.path().join(format!("out-{name}.ply"));
        io::write(&out, &set, set.positions(), &ExtraFields::default()).unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), bytes);
        // Truncated inside a list.
        let cut = dir.path().join(format!("cut-{name}.ply"));
        std::fs::write(&cut, &bytes[..bytes.len() - 20]).unwrap();
        assert!(matches!(io::read(&cut), Err(Error::Malformed { .. })));
    }
}

#[test]
fn point_sets_are_send_and_sync() {
    fn check<T: Send + Sync + Clone>() {}
    check::<PointSet>();
}

#[test]
fn tiny_fixture_reads() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny.ply");
    let set = io::read(&path).unwrap();
    assert_eq!(set.len(), 10);
    assert_eq!(set.positions()[1], [1.0, 0.0, 0.0]);
    assert_eq!(set.scalar("quality").unwrap()[9], 0.9f32 as f64);
}

#[test]
fn ply_extra_fields_and_set_scalar() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, face_bytes) = make_ply(Enc::Be, &ply_props(10, "double"), &faces());
    let input = dir.path().join("in.ply");
    std::fs::write(&input, bytes).unwrap();
    let mut set = io::read(&input).unwrap();
    let gt: Vec<f64> = (0..10).map(|i| i as f64 * 1.25).collect();
    set.set_scalar("gt_x", gt.clone()).unwrap();
    // Replacing an existing int property keeps its type.
    set.set_scalar("label", (0..10).map(|i| i as f64).collect())
        .unwrap();
    let err = set.set_scalar("label", vec![0.5; 10]).unwrap_err();
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err}");
    assert!(set.set_scalar("x", vec![0.0; 10]).is_err());
    assert!(set.set_scalar("short", vec![0.0; 3]).is_err());

    let segment: Vec<u64> = (0..10).map(|i| i * 3).collect();
    let normal: Vec<[f64; 3]> = (0..10).map(|i| [0.0, 0.6, i as f64 * 0.125]).collect();
    let disp: Vec<f64> = (0..10).map(|i| i as f64 * 0.001).collect();
    let extras = ExtraFields {
        segment: Some(&segment),
        normal: Some(&normal),
        displacement: Some(&disp),
        ..Default::default()
    };
    let out = dir.path().join("out.ply");
    io::write(&out, &set, set.positions(), &extras).unwrap();
    let back = io::read(&out).unwrap();
    assert_eq!(back.scalar("gt_x").unwrap(), gt);
    assert_eq!(
        back.scalar("label").unwrap(),
        (0..10).map(|i| i as f64).collect::<Vec<_>>()
    );
    assert_eq!(
        back.scalar("segment").unwrap(),
        segment.iter().map(|&s| s as f64).collect::<Vec<_>>()
    );
    assert_eq!(
        back.scalar("ny").unwrap(),
        normal
            .iter()
            .map(|n| n[1] as f32 as f64)
            .collect::<Vec<_>>()
    );
    assert_eq!(
        back.scalar("nz").unwrap(),
        normal.iter().map(|n| n[2]).collect::<Vec<_>>()
    );
    assert_eq!(back.scalar("displacement").unwrap(), disp);
    let out_bytes = std::fs::read(&out).unwrap();
    let head = String::from_utf8_lossy(&out_bytes[..600]);
    assert!(head.contains("property int label\n"), "{head}");
    assert!(head.contains("property double gt_x\n"));
    assert!(head.contains("property uint segment\n"));
    assert!(head.contains("property float nx\n"));
    assert!(head.contains("property double displacement\n"));
    assert!(out_bytes.ends_with(&face_bytes));
}

#[test]
fn ply_truncated_is_malformed() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, face_bytes) = make_ply(Enc::Le, &ply_props(10, "float"), &faces());
    for cut in [3, face_bytes.len() + 5] {
        let path = dir.path().join(format!("cut{cut}.ply"));
        std::fs::write(&path, &bytes[..bytes.len() - cut]).unwrap();
        match io::read(&path) {
            Err(Error::Malformed { path: p, what }) => {
                assert_eq!(p, path);
                assert!(what.contains("truncated"), "{what}");
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn ply_header_errors_say_what_was_expected() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n", "expected a type"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n", "'property float|double z'"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header"),
        ("plx\n", "expected 'ply'"),
        ("ply\nformat text 1.0\nend_header\n", "expected 'format ascii|binary_little_endian|binary_big_endian"),
        ("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n", "found the end of the file"),
        ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 q\n", "line 8"),
    ];
    for (i, (text, expect)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("h{i}.ply"));
        std::fs::write(&path, text).unwrap();
        let err = io::read(&path).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Malformed { .. }), "{msg}");
        assert!(msg.contains(expect), "{msg} should contain {expect}");
        assert!(msg.contains(&format!("h{i}.ply")), "{msg}");
    }
}

// ---------------------------------------------------------------- XYZ

const XYZ: &str = "# scanned somewhere\nx y z intensity label\n1.0 2.0 3.0 0001 tree\n// a comment in the middle\n\
                   4.5\t5.5 6.5  17   bush\n-1e3 0.1 0.2 42 rock  \n\n7 8 9 3 grass\n";

#[test]
fn xyz_roundtrip_keeps_columns_and_comments() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.xyz");
    std::fs::write(&input, XYZ).unwrap();
    let set = io::read(&input).unwrap();
    assert_eq!(set.source_format(), Some(Format::Xyz));
    assert_eq!(
        set.positions(),
        &[
            [1.0, 2.0, 3.0],
            [4.5, 5.5, 6.5],
            [-1000.0, 0.1, 0.2],
            [7.0, 8.0, 9.0]
        ]
    );
    assert_eq!(set.scalar("intensity").unwrap(), vec![1.0, 17.0, 42.0, 3.0]);
    assert!(set.scalar("label").is_none());
    assert_eq!(set.scalar_names(), ["intensity", "label"]);

    let new = moved(set.positions(), [0.1, 0.2, 1.0 / 3.0]);
    let out = dir.path().join("out.txt");
    io::write(&out, &set, &new, &ExtraFields::default()).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# scanned somewhere");
    assert_eq!(lines[1], "x y z intensity label");
    assert_eq!(lines[3], "// a comment in the middle");
    let data: Vec<&str> = lines
        .iter()
        .copied()
        .filter(|l| !l.starts_with(['#', '/', 'x']))
        .collect();
    let extras = ["0001 tree", "17   bush", "42 rock", "3 grass"];
    for (l, (e, p)) in data.iter().zip(extras.iter().zip(&new)) {
        let toks: Vec<&str> = l.splitn(4, ' ').collect();
        assert_eq!(toks[3], *e);
        for a in 0..3 {
            assert_eq!(toks[a].parse::<f64>().unwrap(), p[a], "full precision");
        }
    }
    let back = io::read(&out).unwrap();
    assert_eq!(back.positions(), &new[..]);
}

#[test]
fn xyz_without_header_names_columns_and_adds_fields() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.xyz");
    std::fs::write(&input, "1 2 3 10 a\n4 5 6 20 b\n").unwrap();
    let mut set = io::read(&input).unwrap();
    assert_eq!(set.scalar("col3").unwrap(), vec![10.0, 20.0]);
    set.set_scalar("col3", vec![11.0, 21.5]).unwrap();
    let seg = [5u64, 6];
    let out = dir.path().join("out.xyz");
    let extras = ExtraFields {
        segment: Some(&seg),
        ..Default::default()
    };
    io::write(&out, &set, set.positions(), &extras).unwrap();
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "x y z col3 col4 segment\n1 2 3 11 a 5\n4 5 6 21.5 b 6\n"
    );
    let back = io::read(&out).unwrap();
    assert_eq!(back.scalar("segment").unwrap(), vec![5.0, 6.0]);
    assert_eq!(back.scalar("col3").unwrap(), vec![11.0, 21.5]);
}

#[test]
fn xyz_malformed_line_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("1 2 3\n# c\n4 five 6\n", "line 3"),
        ("1 2 3 4\n5 6 7\n", "line 2"),
        ("1 2\n", "line 1"),
        ("x y z\n1 2 3\nx y z\n", "line 3"),
    ];
    for (i, (text, expect)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.xyz"));
        std::fs::write(&path, text).unwrap();
        let err = io::read(&path).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Malformed { .. }), "{msg}");
        assert!(msg.contains(expect), "{msg} should contain {expect}");
        assert!(msg.contains(&format!("bad{i}.xyz")), "{msg}");
    }
}

// ---------------------------------------------------------------- LAS

fn version_for(format: u8) -> (u8, u8) {
    match format {
        0 => (1, 0),
        1 => (1, 1),
        2 | 3 => (1, 2),
        4 | 5 => (1, 3),
        _ => (1, 4),
    }
}

fn las_point(format: u8, i: usize, extra: usize) -> Point {
    let f = PointFormat::new(format).unwrap();
    let ext = f.is_extended;
    let i16 = i as u16;
    Point {
        x: 500_000.0 + i as f64 * 0.25,
        y: 4_000_000.0 - i as f64 * 0.5,
        z: 100.0 + i as f64 * 0.01,
        intensity: 1000 + i16,
        return_number: 1 + (i % 3) as u8,
        number_of_returns: 3 + u8::from(ext) * 9,
        scan_direction: if i % 2 == 1 {
            ScanDirection::LeftToRight
        } else {
            ScanDirection::RightToLeft
        },
        is_edge_of_flight_line: i.is_multiple_of(2),
        classification: Classification::new(2 + (i % 3) as u8).unwrap(),
        is_synthetic: i.is_multiple_of(3),
        is_key_point: i.is_multiple_of(4),
        is_withheld: i.is_multiple_of(5),
        is_overlap: ext && i % 2 == 1,
        scanner_channel: if ext { (i % 4) as u8 } else { 0 },
        scan_angle: if ext {
            12.0 + i as f32 * 0.6
        } else {
            -15.0 + i as f32
        },
        user_data: 7 + i as u8,
        point_source_id: 300 + i16,
        gps_time: f.has_gps_time.then_some(1e8 + i as f64 * 0.001),
        color: f
            .has_color
            .then(|| Color::new(100 * i16, 200 * i16 + 1, 65535 - i16)),
        waveform: f.has_waveform.then_some(Waveform {
            wave_packet_descriptor_index: 1 + i as u8,
            byte_offset_to_waveform_data: 1000 + i as u64 * 64,
            waveform_packet_size_in_bytes: 64,
            return_point_waveform_location: 12.5,
            x_t: 0.1,
            y_t: 0.2,
            z_t: -0.3 * i as f32,
        }),
        nir: f.has_nir.then_some(5000 + i16),
        extra_bytes: (0..extra).map(|k| (i * 7 + k) as u8).collect(),
    }
}

/// Writes a LAS/LAZ test file (by extension) of `n` points.
fn make_las(path: &Path, format: u8, n: usize, extra: &[(&str, u8)]) -> Vec<Point> {
    let mut b = Builder::from(version_for(format));
    b.point_format = PointFormat::new(format).unwrap();
    b.transforms = common::las_transforms([0.01, 0.01, 0.001], 500_000.0, 4_000_000.0);
    b.vlrs.push(common::test_vlr());
    let mut extra_len = 0;
    if !extra.is_empty() {
        let mut data = Vec::new();
        for (name, code) in extra {
            let mut d = [0u8; 192];
            d[2] = *code;
            d[4..4 + name.len()].copy_from_slice(name.as_bytes());
            data.extend_from_slice(&d);
            extra_len += match code {
                1 | 2 => 1,
                3 | 4 => 2,
                5 | 6 | 9 => 4,
                _ => 8,
            };
        }
        b.vlrs.push(Vlr {
            user_id: "LASF_Spec".into(),
            record_id: 4,
            description: "Extra Bytes Record".into(),
            data,
        });
        b.point_format.extra_bytes = extra_len as u16;
    }
    if format >= 6 {
        b.evlrs = common::test_evlrs();
    }
    let header = b.into_header().unwrap();
    let mut w = Writer::from_path(path, header).unwrap();
    let points: Vec<Point> = (0..n).map(|i| las_point(format, i, extra_len)).collect();
    for p in &points {
        w.write_point(p.clone()).unwrap();
    }
    w.close().unwrap();
    points
}

fn read_las(path: &Path) -> (las::Header, Vec<Point>, Vec<u8>) {
    let mut r = Reader::from_path(path).unwrap();
    let header = r.header().clone();
    let pd = r.read_all().unwrap();
    let points = pd.points().map(|p| p.unwrap()).collect();
    (header, points, pd.raw_bytes().to_vec())
}

/// All EVLRs of a file (`las::Reader` only reads the first one).
fn all_evlrs(path: &Path) -> Vec<Vlr> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let raw = las::raw::Header::read_from(&mut f).unwrap();
    let Some(e) = raw.evlr else { return Vec::new() };
    f.seek(SeekFrom::Start(e.start_of_first_evlr)).unwrap();
    (0..e.number_of_evlrs)
        .map(|_| Vlr::new(las::raw::Vlr::read_from(&mut f, true).unwrap()))
        .collect()
}

fn non_laz_vlrs(h: &las::Header) -> Vec<Vlr> {
    h.vlrs()
        .iter()
        .filter(|v| !las::laz::is_laszip_vlr(v))
        .cloned()
        .collect()
}

/// Compares input and output LAS files: everything equal except x, y, z,
/// which must be `new`.
fn compare_las(input: &Path, output: &Path, new: &[[f64; 3]]) {
    let (hi, pi, ri) = read_las(input);
    let (ho, po, ro) = read_las(output);
    assert_eq!(hi.version(), ho.version());
    assert_eq!(
        hi.point_format().to_u8().unwrap(),
        ho.point_format().to_u8().unwrap()
    );
    assert_eq!(hi.point_format().extra_bytes, ho.point_format().extra_bytes);
    assert_eq!(hi.transforms(), ho.transforms());
    assert_eq!(hi.system_identifier(), ho.system_identifier());
    assert_eq!(hi.generating_software(), ho.generating_software());
    assert_eq!(hi.guid(), ho.guid());
    assert_eq!(non_laz_vlrs(&hi), non_laz_vlrs(&ho));
    assert_eq!(all_evlrs(input), all_evlrs(output));
    assert_eq!(pi.len(), po.len());
    let len = hi.point_format().len() as usize;
    for (k, (a, b)) in pi.iter().zip(&po).enumerate() {
        let strip = |p: &Point| Point {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            ..p.clone()
        };
        assert_eq!(strip(a), strip(b), "point {k}");
        assert_eq!(
            ri[k * len + 12..(k + 1) * len],
            ro[k * len + 12..(k + 1) * len]
        );
        for (got, want) in [b.x, b.y, b.z].iter().zip(new[k]) {
            assert!((got - want).abs() < 1e-6, "point {k}: {got} vs {want}");
        }
    }
    let bounds = ho.bounds();
    let min = |a: usize| {
        po.iter()
            .map(|p| [p.x, p.y, p.z][a])
            .fold(f64::INFINITY, f64::min)
    };
    let max = |a: usize| {
        po.iter()
            .map(|p| [p.x, p.y, p.z][a])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    assert_eq!(
        [bounds.min.x, bounds.min.y, bounds.min.z],
        [min(0), min(1), min(2)]
    );
    assert_eq!(
        [bounds.max.x, bounds.max.y, bounds.max.z],
        [max(0), max(1), max(2)]
    );
    // The moved bounds really differ from the input ones.
    assert_ne!(hi.bounds(), ho.bounds());
    assert_eq!(ho.number_of_points(), hi.number_of_points());
}

#[test]
fn las_all_point_formats_roundtrip() {
    let dir = tempfile::tempdir().unwrap();
    for format in 0..=10u8 {
        let input = dir.path().join(format!("in{format}.las"));
        let points = make_las(&input, format, 20, &[]);
        let set = io::read(&input).unwrap();
        assert_eq!(set.source_format(), Some(Format::Las));
        assert_eq!(set.len(), 20);
        assert_eq!(
            set.scalar("intensity").unwrap(),
            points
                .iter()
                .map(|p| p.intensity as f64)
                .collect::<Vec<_>>()
        );
        assert_eq!(
            set.scalar("classification").unwrap(),
            points
                .iter()
                .map(|p| u8::from(p.classification) as f64)
                .collect::<Vec<_>>()
        );
        assert_eq!(
            set.scalar("return_number").unwrap(),
            points
                .iter()
                .map(|p| p.return_number as f64)
                .collect::<Vec<_>>()
        );
        assert_eq!(
            set.scalar("point_source_id").unwrap(),
            points
                .iter()
                .map(|p| p.point_source_id as f64)
                .collect::<Vec<_>>()
        );
        assert_eq!(
            set.scalar("user_data").unwrap(),
            points
                .iter()
                .map(|p| p.user_data as f64)
                .collect::<Vec<_>>()
        );
        if let Some(g) = points[0].gps_time {
            assert_eq!(set.scalar("gps_time").unwrap()[0], g);
        } else {
            assert!(set.scalar("gps_time").is_none());
        }
        if let Some(c) = points[3].color {
            assert_eq!(set.scalar("green").unwrap()[3], c.green as f64);
        }
        if let Some(n) = points[3].nir {
            assert_eq!(set.scalar("nir").unwrap()[3], n as f64);
        }
        let new = moved(set.positions(), [1.0, -2.5, 0.75]);
        let output = dir.path().join(format!("out{format}.las"));
        io::write(&output, &set, &new, &ExtraFields::default()).unwrap();
        compare_las(&input, &output, &new);
        if format >= 6 {
            assert_eq!(all_evlrs(&output), common::test_evlrs(), "both EVLRs kept");
        }
    }
}

#[test]
fn laz_roundtrip() {
    let dir = tempfile::tempdir().unwrap();
    for format in [1u8, 3, 6, 7, 8] {
        let input = dir.path().join(format!("in{format}.las"));
        make_las(&input, format, 30, &[]);
        let set = io::read(&input).unwrap();
        let new = moved(set.positions(), [-3.0, 0.5, 0.125]);
        // LAS -> LAZ.
        let laz = dir.path().join(format!("out{format}.laz"));
        io::write(&laz, &set, &new, &ExtraFields::default()).unwrap();
        let (h, _, _) = read_las(&laz);
        assert!(h.point_format().is_compressed);
        assert_eq!(
            h.vlrs()
                .iter()
                .filter(|v| las::laz::is_laszip_vlr(v))
                .count(),
            1
        );
        compare_las(&input, &laz, &new);
        // LAZ -> LAZ and LAZ -> LAS.
        let set2 = io::read(&laz).unwrap();
        assert_eq!(set2.source_format(), Some(Format::Laz));
        let new2 = moved(set2.positions(), [1.0, 1.0, 1.0]);
        let laz2 = dir.path().join(format!("again{format}.LAZ"));
        io::write(&laz2, &set2, &new2, &ExtraFields::default()).unwrap();
        compare_las(&laz, &laz2, &new2);
        assert_eq!(
            read_las(&laz2)
                .0
                .vlrs()
                .iter()
                .filter(|v| las::laz::is_laszip_vlr(v))
                .count(),
            1
        );
        let las_out = dir.path().join(format!("back{format}.las"));
        io::write(&las_out, &set2, &new2, &ExtraFields::default()).unwrap();
        let (h, _, _) = read_las(&las_out);
        assert!(!h.point_format().is_compressed);
        assert!(h.vlrs().iter().all(|v| !las::laz::is_laszip_vlr(v)));
        compare_las(&laz, &las_out, &new2);
    }
}

#[test]
fn las_unrepresentable_coordinate_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.las");
    make_las(&input, 1, 5, &[]);
    let set = io::read(&input).unwrap();
    let mut new = set.positions().to_vec();
    new[3][2] = 1e7; // z scale 0.001: 1e10 does not fit in i32
    let out = dir.path().join("out.las");
    let err = io::write(&out, &set, &new, &ExtraFields::default()).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, Error::Unsupported { .. }), "{msg}");
    assert!(
        msg.contains("out.las") && msg.contains("point 3") && msg.contains("z = 10000000"),
        "{msg}"
    );
    new[3][2] = f64::NAN;
    assert!(io::write(&out, &set, &new, &ExtraFields::default()).is_err());
    assert_eq!(
        files_in(dir.path()),
        ["in.las"],
        "no output and no temp file"
    );
}

#[test]
fn las_extra_bytes_read_kept_and_added() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.las");
    // float (9) "amplitude", ushort (3) "flags2"
    let points = make_las(&input, 3, 10, &[("amplitude", 9), ("flags2", 3)]);
    let mut set = io::read(&input).unwrap();
    let amp: Vec<f64> = points
        .iter()
        .map(|p| f32::from_le_bytes(p.extra_bytes[0..4].try_into().unwrap()) as f64)
        .collect();
    let amp_bits: Vec<u64> = amp.iter().map(|a| a.to_bits()).collect();
    let got_bits: Vec<u64> = set
        .scalar("amplitude")
        .unwrap()
        .iter()
        .map(|a| a.to_bits())
        .collect();
    assert_eq!(got_bits, amp_bits);
    assert_eq!(
        set.scalar("flags2").unwrap(),
        points
            .iter()
            .map(|p| u16::from_le_bytes([p.extra_bytes[4], p.extra_bytes[5]]) as f64)
            .collect::<Vec<_>>()
    );
    let gt: Vec<f64> = (0..10).map(|i| 0.5 + i as f64).collect();
    set.set_scalar("gt_z", gt.clone()).unwrap();
    set.set_scalar("intensity", (0..10).map(|i| 9.0 * i as f64).collect())
        .unwrap();
    assert!(set.set_scalar("intensity", vec![70000.0; 10]).is_err());
    set.set_scalar("flags2", vec![3.0; 10]).unwrap();

    let segment: Vec<u64> = (0..10).map(|i| 1 << (i * 5)).collect();
    let normal: Vec<[f64; 3]> = (0..10).map(|i| [1.0, 0.5, -(i as f64) / 8.0]).collect();
    let disp: Vec<f64> = (0..10).map(|i| i as f64 / 7.0).collect();
    let extras = ExtraFields {
        segment: Some(&segment),
        normal: Some(&normal),
        displacement: Some(&disp),
        ..Default::default()
    };
    for ext in ["las", "laz"] {
        let out = dir.path().join(format!("out.{ext}"));
        io::write(&out, &set, set.positions(), &extras).unwrap();
        let back = io::read(&out).unwrap();
        let got_bits: Vec<u64> = back
            .scalar("amplitude")
            .unwrap()
            .iter()
            .map(|a| a.to_bits())
            .collect();
        assert_eq!(got_bits, amp_bits);
        assert_eq!(back.scalar("flags2").unwrap(), vec![3.0; 10]);
        assert_eq!(back.scalar("gt_z").unwrap(), gt);
        assert_eq!(
            back.scalar("intensity").unwrap(),
            (0..10).map(|i| 9.0 * i as f64).collect::<Vec<_>>()
        );
        assert_eq!(
            back.scalar("segment").unwrap(),
            segment.iter().map(|&s| s as f64).collect::<Vec<_>>()
        );
        assert_eq!(back.scalar("nx").unwrap(), vec![1.0; 10]);
        assert_eq!(
            back.scalar("nz").unwrap(),
            normal.iter().map(|n| n[2]).collect::<Vec<_>>()
        );
        assert_eq!(back.scalar("displacement").unwrap(), disp);
        let (h, p, _) = read_las(&out);
        assert_eq!(h.point_format().extra_bytes, 6 + 8 + 8 + 3 * 4 + 8);
        assert_eq!(p[4].gps_time, points[4].gps_time);
        assert_eq!(p[4].color, points[4].color);
        let eb = h
            .vlrs()
            .iter()
            .find(|v| v.user_id == "LASF_Spec" && v.record_id == 4)
            .unwrap();
        assert_eq!(eb.data.len(), 8 * 192);
        assert_eq!(eb.data[2 * 192 + 2], 10, "gt_z is a double");
        assert_eq!(&eb.data[2 * 192 + 4..2 * 192 + 8], b"gt_z");
        assert_eq!(eb.data[3 * 192 + 2], 7, "segment is an unsigned long long");
        assert_eq!(eb.data[4 * 192 + 2], 9, "normals are floats");
    }
}

#[test]
fn las_failed_override_leaves_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.las");
    make_las(&input, 6, 10, &[("segment", 1)]); // uchar segment
    let set = io::read(&input).unwrap();
    let segment: Vec<u64> = (0..10).map(|i| i * 100).collect();
    let out = dir.path().join("out.laz");
    let err = io::write(
        &out,
        &set,
        set.positions(),
        &ExtraFields {
            segment: Some(&segment),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(matches!(err, Error::InvalidParameter { .. }), "{err}");
    assert!(err.to_string().contains("segment"), "{err}");
    assert_eq!(files_in(dir.path()), ["in.las"]);
    // Values that fit are written into the existing field.
    let segment: Vec<u64> = (0..10).map(|i| i * 20).collect();
    io::write(
        &out,
        &set,
        set.positions(),
        &ExtraFields {
            segment: Some(&segment),
            ..Default::default()
        },
    )
    .unwrap();
    let back = io::read(&out).unwrap();
    assert_eq!(
        back.scalar("segment").unwrap(),
        segment.iter().map(|&s| s as f64).collect::<Vec<_>>()
    );
    assert_eq!(read_las(&out).0.point_format().extra_bytes, 1);
}

#[test]
fn ply_failed_write_leaves_no_temp_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    std::fs::write(
        &input,
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar segment\nend_header\n0 0 0 1\n1 1 1 2\n",
    )
    .unwrap();
    let set = io::read(&input).unwrap();
    let out = dir.path().join("out.ply");
    let err = io::write(
        &out,
        &set,
        set.positions(),
        &ExtraFields {
            segment: Some(&[1, 300]),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("segment"), "{err}");
    assert_eq!(files_in(dir.path()), ["in.ply"]);
}

/// Enough vertices that the binary reader and writer split them into
/// several parallel runs (of 16 384 and 4 096 records), the last one short:
/// every record must still come back in its place.
#[test]
fn ply_binary_many_vertices_roundtrip() {
    let n = 40_123;
    let col = |name, ty, g: fn(usize) -> f64| Prop {
        name,
        ty,
        vals: (0..n).map(g).collect(),
    };
    for enc in [Enc::Le, Enc::Be] {
        let props = vec![
            col("x", "double", |i| i as f64 * 0.5),
            col("red", "uchar", |i| (i % 251) as f64),
            col("y", "float", |i| (i % 1000) as f64 * 0.25),
            col("label", "int", |i| -(i as f64)),
            col("z", "double", |i| (i * 7 % 10_007) as f64),
            col("d", "double", |i| i as f64 / 3.0),
        ];
        let (bytes, _) = make_ply(enc, &props, &faces());
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.ply");
        std::fs::write(&input, &bytes).unwrap();
        let set = io::read(&input).unwrap();
        let want: Vec<[f64; 3]> = (0..n)
            .map(|i| [props[0].vals[i], props[2].vals[i], props[4].vals[i]])
            .collect();
        assert_eq!(set.positions(), &want[..], "{enc:?}");
        for p in &props {
            assert_eq!(set.scalar(p.name).unwrap(), p.vals, "{enc:?} {}", p.name);
        }
        let same = dir.path().join("same.ply");
        io::write(&same, &set, set.positions(), &ExtraFields::default()).unwrap();
        assert_eq!(std::fs::read(&same).unwrap(), bytes, "{enc:?}");
        let new = moved(set.positions(), [1.0, 2.0, -3.0]);
        let out = dir.path().join("out.ply");
        io::write(&out, &set, &new, &ExtraFields::default()).unwrap();
        let back = io::read(&out).unwrap();
        assert_eq!(back.positions(), &new[..], "{enc:?}");
        assert_eq!(back.scalar("label").unwrap(), props[3].vals, "{enc:?}");
    }
}

/// With values that do not fit in two properties, in different parallel
/// runs of the writer, the error names the first point that has one.
#[test]
fn ply_unfit_value_error_names_the_first_point() {
    let dir = tempfile::tempdir().unwrap();
    let n = 10_000;
    let mut text = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n\
         property float y\nproperty float z\nproperty uchar segment\n\
         property uchar displacement\nend_header\n"
    )
    .into_bytes();
    for i in 0..n {
        for v in [i as f32, 0.0, 1.0] {
            text.extend_from_slice(&v.to_le_bytes());
        }
        text.extend_from_slice(&[1, 2]);
    }
    let input = dir.path().join("in.ply");
    std::fs::write(&input, &text).unwrap();
    let set = io::read(&input).unwrap();
    let mut segment = vec![1u64; n];
    segment[9_000] = 300;
    let mut displacement = vec![2.0; n];
    displacement[5_000] = 0.5;
    let err = io::write(
        &dir.path().join("out.ply"),
        &set,
        set.positions(),
        &ExtraFields {
            segment: Some(&segment),
            displacement: Some(&displacement),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("'displacement'") && err.contains("point 5000"),
        "{err}"
    );
    assert_eq!(files_in(dir.path()), ["in.ply"]);
}

/// A PLY that cannot be mapped (a named pipe) is read all the same.
#[cfg(unix)]
#[test]
fn ply_from_a_pipe_reads() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.ply");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let body = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                property float z\nend_header\n0 1 2\n3 4 5\n";
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::write(fifo, body).unwrap())
    };
    let set = io::read(&fifo).unwrap();
    writer.join().unwrap();
    assert_eq!(set.positions(), &[[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]);
}

// ---------------------------------------------------------------- cross-format

#[test]
fn from_positions_with_scalars_to_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let pos: Vec<[f64; 3]> = (0..50)
        .map(|i| [i as f64 * 0.1, (i as f64).sin(), 1.0 / (1.0 + i as f64)])
        .collect();
    let mut set = PointSet::from_positions(pos.clone());
    assert_eq!(set.source_format(), None);
    let gt: Vec<f64> = pos.iter().map(|p| p[0] * 3.0).collect();
    set.set_scalar("gt_x", gt.clone()).unwrap();
    let seg: Vec<u64> = (0..50).collect();
    let extras = ExtraFields {
        segment: Some(&seg),
        ..Default::default()
    };
    for ext in ["ply", "xyz", "las", "laz"] {
        let out = dir.path().join(format!("gen.{ext}"));
        io::write(&out, &set, &pos, &extras).unwrap();
        let back = io::read(&out).unwrap();
        assert_eq!(back.len(), 50);
        assert_eq!(back.scalar("gt_x").unwrap(), gt, "{ext}");
        assert_eq!(
            back.scalar("segment").unwrap(),
            seg.iter().map(|&s| s as f64).collect::<Vec<_>>()
        );
        if ext == "ply" || ext == "xyz" {
            assert_eq!(back.positions(), &pos[..], "{ext}");
        } else {
            for (b, p) in back.positions().iter().zip(&pos) {
                for a in 0..3 {
                    assert!((b[a] - p[a]).abs() < 1e-8, "{ext}: {b:?} vs {p:?}");
                }
            }
        }
    }
    let ply = std::fs::read(dir.path().join("gen.ply")).unwrap();
    assert!(ply.starts_with(
        b"ply\nformat binary_little_endian 1.0\nelement vertex 50\nproperty double x\n"
    ));
}

#[test]
fn las_to_ply_and_xyz_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.las");
    let points = make_las(&input, 3, 12, &[]);
    let set = io::read(&input).unwrap();
    for ext in ["ply", "xyz"] {
        let out = dir.path().join(format!("out.{ext}"));
        io::write(&out, &set, set.positions(), &ExtraFields::default()).unwrap();
        let back = io::read(&out).unwrap();
        assert_eq!(back.positions(), set.positions());
        for name in [
            "intensity",
            "classification",
            "gps_time",
            "red",
            "green",
            "blue",
            "user_data",
            "point_source_id",
            "return_number",
            "scan_angle",
            "synthetic",
        ] {
            assert_eq!(back.scalar(name), set.scalar(name), "{ext}: {name}");
        }
        // ... and back to LAS: standard fields map back.
        let las_out = dir.path().join(format!("from_{ext}.las"));
        io::write(&las_out, &back, back.positions(), &ExtraFields::default()).unwrap();
        let (h, p, _) = read_las(&las_out);
        assert_eq!(h.point_format().to_u8().unwrap(), 3);
        assert_eq!(h.point_format().extra_bytes, 0);
        for (a, b) in points.iter().zip(&p) {
            assert_eq!(a.intensity, b.intensity);
            assert_eq!(a.gps_time, b.gps_time);
            assert_eq!(a.color, b.color);
            assert_eq!(a.classification, b.classification);
            assert_eq!(a.is_synthetic, b.is_synthetic);
            assert_eq!(a.scan_angle, b.scan_angle);
            assert!(
                (a.x - b.x).abs() < 1e-6 && (a.y - b.y).abs() < 1e-6 && (a.z - b.z).abs() < 1e-6
            );
        }
    }
}

#[test]
fn ply_to_las_maps_colours_and_keeps_the_rest_as_extra_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let mut props = ply_props(10, "double");
    props.push(Prop {
        name: "blue",
        ty: "uchar",
        vals: (0..10).map(|i| i as f64).collect(),
    });
    let (bytes, _) = make_ply(Enc::Le, &props, &faces());
    let input = dir.path().join("in.ply");
    std::fs::write(&input, bytes).unwrap();
    let set = io::read(&input).unwrap();
    let out = dir.path().join("out.las");
    io::write(&out, &set, set.positions(), &ExtraFields::default()).unwrap();
    let back = io::read(&out).unwrap();
    assert_eq!(read_las(&out).0.point_format().to_u8().unwrap(), 2);
    let red = set.scalar("red").unwrap();
    assert_eq!(
        back.scalar("red").unwrap(),
        red.iter().map(|r| r * 257.0).collect::<Vec<_>>()
    );
    for name in ["confidence", "label", "s", "us", "c", "u", "d", "i16"] {
        assert_eq!(back.scalar(name), set.scalar(name), "{name}");
    }
}

// ---------------------------------------------------------------- errors

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["missing.ply", "missing.xyz", "missing.las", "missing.laz"] {
        let path = dir.path().join(name);
        match io::read(&path) {
            Err(Error::Io { path: p, source }) => {
                assert_eq!(p, path);
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("{other:?}"),
        }
    }
    let obj = dir.path().join("mesh.obj");
    std::fs::write(&obj, "v 1 2 3\n").unwrap();
    assert!(matches!(io::read(&obj), Err(Error::UnknownFormat { path }) if path == obj));
    assert!(matches!(
        Format::from_path(Path::new("a.PLY")),
        Ok(Format::Ply)
    ));
    assert!(matches!(
        Format::from_path(Path::new("a.Txt")),
        Ok(Format::Xyz)
    ));
    assert!(matches!(
        Format::from_path(Path::new("a.LAZ")),
        Ok(Format::Laz)
    ));
    assert!(Format::from_path(Path::new("noext")).is_err());

    let set = PointSet::from_positions(vec![[0.0; 3]]);
    let err = io::write(
        &dir.path().join("x.obj"),
        &set,
        set.positions(),
        &ExtraFields::default(),
    );
    assert!(matches!(err, Err(Error::UnknownFormat { .. })));
    let err = io::write(
        &dir.path().join("x.ply"),
        &set,
        &[],
        &ExtraFields::default(),
    );
    assert!(matches!(err, Err(Error::InvalidParameter { .. })));
    let err = io::write(
        &dir.path().join("x.ply"),
        &set,
        set.positions(),
        &ExtraFields {
            displacement: Some(&[1.0, 2.0]),
            ..Default::default()
        },
    );
    assert!(matches!(err, Err(Error::InvalidParameter { .. })));
    let bad_las = dir.path().join("bad.las");
    std::fs::write(&bad_las, b"not a las file at all, really").unwrap();
    assert!(matches!(io::read(&bad_las), Err(Error::Las { path, .. }) if path == bad_las));
}

#[test]
fn refuses_to_overwrite_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.xyz");
    std::fs::write(&input, "1 2 3\n").unwrap();
    let set = io::read(&input).unwrap();
    let same_spelled_differently: PathBuf = dir.path().join(".").join("in.xyz");
    for p in [&input, &same_spelled_differently] {
        let err = io::write(p, &set, set.positions(), &ExtraFields::default()).unwrap_err();
        assert!(matches!(err, Error::OverwritesInput { .. }), "{err}");
    }
    assert_eq!(std::fs::read_to_string(&input).unwrap(), "1 2 3\n");
    assert_eq!(files_in(dir.path()), ["in.xyz"]);
    // Overwriting some other existing file is fine, and atomic.
    let other = dir.path().join("other.xyz");
    std::fs::write(&other, "old").unwrap();
    io::write(&other, &set, &[[4.0, 5.0, 6.0]], &ExtraFields::default()).unwrap();
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "4 5 6\n");
    assert_eq!(files_in(dir.path()), ["in.xyz", "other.xyz"]);
}
