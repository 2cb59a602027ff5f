//! Writes the seed corpus of the fuzz targets: small valid files of every
//! kind the readers know, and core inputs of every encoding.
//!
//! `cargo run --example make_seeds -- DIR` writes `DIR/{ply,xyz,las,core}/`.
//! `tools/fuzz.sh` runs it when the seed directory is missing.

use las::point::{Classification, Format as PointFormat};
use las::{Builder, Point, Vlr, Writer};
use std::path::Path;

fn put(dir: &Path, name: &str, bytes: &[u8]) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

#[derive(Clone, Copy, PartialEq)]
enum Enc {
    Ascii,
    Le,
    Be,
}

/// A PLY with coordinates of type `coord`, a property of each scalar type,
/// optionally a vertex list property, and a face element.
fn ply(enc: Enc, coord: &str, list_in_vertex: bool, n: usize) -> Vec<u8> {
    let format = match enc {
        Enc::Ascii => "ascii",
        Enc::Le => "binary_little_endian",
        Enc::Be => "binary_big_endian",
    };
    let types = [
        "char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int64", "uint64",
    ];
    let mut h =
        format!("ply\nformat {format} 1.0\ncomment seed\nobj_info fuzz\nelement vertex {n}\n");
    for a in ["x", "y", "z"] {
        h.push_str(&format!("property {coord} {a}\n"));
    }
    for t in types {
        h.push_str(&format!("property {t} p_{t}\n"));
    }
    if list_in_vertex {
        h.push_str("property list uchar int idx\n");
    }
    h.push_str("element face 2\nproperty list uchar uint vertex_indices\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n");
    let mut out = h.into_bytes();
    let mut text = String::new();
    macro_rules! bin {
        ($v:expr) => {
            if enc == Enc::Be {
                out.extend_from_slice(&$v.to_be_bytes())
            } else {
                out.extend_from_slice(&$v.to_le_bytes())
            }
        };
    }
    for i in 0..n {
        let p = [i as f64 * 0.5, (i % 3) as f64, 1.0 - i as f64 * 0.25];
        if enc == Enc::Ascii {
            text.push_str(&format!("{} {} {}", p[0], p[1], p[2]));
            text.push_str(&format!(
                " -{} {} -{} {} -{} {} {} {} -{} {}",
                i,
                200 + i,
                300 + i,
                60000 + i,
                70000 + i,
                80000 + i,
                i as f32 * 0.1,
                i as f64 / 3.0,
                1u64 << 40,
                u64::MAX - i as u64
            ));
            if list_in_vertex {
                text.push_str(&format!(" {} ", i % 3));
                for k in 0..i % 3 {
                    text.push_str(&format!("{k} "));
                }
            }
            text.push('\n');
        } else {
            for v in p {
                if coord == "float" {
                    bin!(v as f32);
                } else {
                    bin!(v);
                }
            }
            bin!(-(i as i8));
            bin!(200u8 + i as u8);
            bin!(-300i16 - i as i16);
            bin!(60000u16 + i as u16);
            bin!(-70000i32 - i as i32);
            bin!(80000u32 + i as u32);
            bin!(i as f32 * 0.1);
            bin!(i as f64 / 3.0);
            bin!(-(1i64 << 40));
            bin!(u64::MAX - i as u64);
            if list_in_vertex {
                out.push((i % 3) as u8);
                for k in 0..(i % 3) as i32 {
                    bin!(k);
                }
            }
        }
    }
    if enc == Enc::Ascii {
        text.push_str("3 0 1 2\n4 0 1 2 3\n0 1\n");
        out.extend_from_slice(text.as_bytes());
    } else {
        out.push(3);
        for k in [0u32, 1, 2] {
            bin!(k);
        }
        out.push(4);
        for k in [0u32, 1, 2, 3] {
            bin!(k);
        }
        bin!(0i32);
        bin!(1i32);
    }
    out
}

fn version_for(format: u8) -> (u8, u8) {
    match format {
        0 => (1, 0),
        1 => (1, 1),
        2 | 3 => (1, 2),
        4 | 5 => (1, 3),
        _ => (1, 4),
    }
}

fn las_file(path: &Path, format: u8, n: usize, extra: bool) {
    let mut b = Builder::from(version_for(format));
    b.point_format = PointFormat::new(format).unwrap();
    b.transforms = las::Vector {
        x: las::Transform {
            scale: 0.01,
            offset: 500_000.0,
        },
        y: las::Transform {
            scale: 0.01,
            offset: 4_000_000.0,
        },
        z: las::Transform {
            scale: 0.001,
            offset: 0.0,
        },
    };
    b.vlrs.push(Vlr {
        user_id: "seed".into(),
        record_id: 42,
        description: "a vlr".into(),
        data: b"hello".to_vec(),
    });
    if extra {
        let mut data = Vec::new();
        for (name, code, opts) in [("a_u8", 1u8, 0u8), ("b_f64", 10, 0), ("c_i32s", 6, 0b11000)] {
            let mut d = [0u8; 192];
            d[2] = code;
            d[3] = opts;
            d[4..4 + name.len()].copy_from_slice(name.as_bytes());
            if opts != 0 {
                // scale at 112 (3 doubles), offset at 136.
                d[112..120].copy_from_slice(&0.5f64.to_le_bytes());
                d[136..144].copy_from_slice(&10.0f64.to_le_bytes());
            }
            data.extend_from_slice(&d);
        }
        b.vlrs.push(Vlr {
            user_id: "LASF_Spec".into(),
            record_id: 4,
            description: "Extra Bytes Record".into(),
            data,
        });
        b.point_format.extra_bytes = 1 + 8 + 4;
    }
    if format >= 6 {
        b.evlrs.push(Vlr {
            user_id: "seed".into(),
            record_id: 43,
            description: "an evlr".into(),
            data: vec![1, 2, 3],
        });
    }
    let header = b.into_header().unwrap();
    let f = *header.point_format();
    let mut w = Writer::from_path(path, header).unwrap();
    for i in 0..n {
        let mut p = Point {
            x: 500_000.0 + i as f64 * 0.25,
            y: 4_000_000.0 - i as f64 * 0.5,
            z: 100.0 + i as f64 * 0.01,
            intensity: 1000 + i as u16,
            return_number: 1,
            number_of_returns: 2,
            classification: Classification::new(2).unwrap(),
            extra_bytes: vec![i as u8; f.extra_bytes as usize],
            ..Default::default()
        };
        if f.has_gps_time {
            p.gps_time = Some(1e8 + i as f64);
        }
        if f.has_color {
            p.color = Some(las::Color::new(1, 2, 3));
        }
        if f.has_nir {
            p.nir = Some(4);
        }
        if f.has_waveform {
            p.waveform = Some(Default::default());
        }
        w.write_point(p).unwrap();
    }
    w.close().unwrap();
}

fn main() {
    let root = std::path::PathBuf::from(std::env::args().nth(1).expect("usage: make_seeds DIR"));

    let d = root.join("ply");
    for (enc, e) in [(Enc::Ascii, "ascii"), (Enc::Le, "le"), (Enc::Be, "be")] {
        for coord in ["float", "double"] {
            put(&d, &format!("{e}-{coord}.ply"), &ply(enc, coord, false, 5));
            put(
                &d,
                &format!("{e}-{coord}-list.ply"),
                &ply(enc, coord, true, 4),
            );
        }
        put(&d, &format!("{e}-empty.ply"), &ply(enc, "float", false, 0));
    }
    put(
        &d,
        "tiny.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
    );

    let d = root.join("xyz");
    put(&d, "plain.xyz", b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n");
    put(
        &d,
        "header.xyz",
        b"# comment\nx y z intensity label\n1.0 2.0 3.0 0001 tree\n// mid\n4.5\t5.5 6.5  17   bush\n-1e3 0.1 0.2 42 rock  \n\n7 8 9 3 grass\n",
    );
    put(&d, "crlf.txt", b"x y z a\r\n1 2 3 4\r\n5 6 7 8\r\n");
    put(
        &d,
        "special.xyz",
        b"nan inf -inf 1\n1e308 -0.0 5e-324 2\n1 +1 .5 3\n",
    );
    put(&d, "cols.xyz", b"1 2 3 4 5 6 7 8 9\n1 2 3 4 5 6 7 8 9\n");

    let d = root.join("las");
    std::fs::create_dir_all(&d).unwrap();
    for format in 0..=10u8 {
        las_file(&d.join(format!("f{format}.las")), format, 3, false);
    }
    las_file(&d.join("f1-extra.las"), 1, 3, true);
    las_file(&d.join("f6-extra.las"), 6, 3, true);
    las_file(&d.join("f0-empty.las"), 0, 0, false);
    for format in [0u8, 3, 6, 8] {
        las_file(&d.join(format!("f{format}.laz")), format, 5, format == 3);
    }

    let d = root.join("core");
    let mut bytes = Vec::new();
    for enc in 0..4u8 {
        for method in 0..4u8 {
            let mut s = vec![
                method | (enc << 4) | if method == 0 { 8 } else { 0 },
                9,
                2,
                0x35,
            ];
            for i in 0..40u32 {
                let p = [
                    (i % 7) as f64 * 0.5,
                    (i / 7) as f64 * 0.5,
                    ((i * 5) % 3) as f64 * 0.05,
                ];
                for v in p {
                    match enc {
                        0 => s.push((128.0 + v * 8.0) as u8),
                        1 => s.extend_from_slice(&((v * 1024.0) as i16).to_le_bytes()),
                        2 => s.extend_from_slice(&v.to_le_bytes()),
                        _ => s.extend_from_slice(&(v as f32).to_le_bytes()),
                    }
                }
            }
            bytes.push(s);
        }
    }
    for (i, s) in bytes.iter().enumerate() {
        put(&d, &format!("seed{i:02}"), s);
    }
}
