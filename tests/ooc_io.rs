//! The out-of-core path's readers and writers: for every format pair, the
//! file `msdenoise denoise --out-of-core` writes (mapped or streamed input,
//! streamed output, small tiles) is byte for byte the one the in-memory
//! path writes, with and without new fields; bad input is still an error
//! naming the file, with nothing left behind.

use crate::common;

use las::point::{Classification, Format as PointFormat};
use las::{Builder, Point, Writer};
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(args)
        .output()
        .expect("msdenoise runs")
}

fn ok(args: &[&str]) {
    let o = run(args);
    assert!(
        o.status.success(),
        "msdenoise {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A noisy box surface with sharp edges, a few thousand points.
fn cloud(n: usize) -> Vec<[f64; 3]> {
    common::cube(n, 0.004, 21)
        .noisy
        .into_iter()
        .map(|p| [p[0] * 10.0 + 500.0, p[1] * 10.0 + 300.0, p[2] * 10.0])
        .collect()
}

const N: usize = 3000;

/// Denoises `input` to `<stem>-mem.<ext>` in memory and to
/// `<stem>-ooc.<ext>` out of core with small tiles, with `extra` options,
/// and asserts the two files are the same bytes; returns the out-of-core
/// output and its report.
fn same_both_ways(dir: &Path, input: &Path, ext: &str, extra: &[&str]) -> PathBuf {
    let tag = format!(
        "{}-{}{}",
        input
            .file_name()
            .unwrap()
            .to_string_lossy()
            .replace('.', "_"),
        ext,
        extra.join("").replace("--write-", "_")
    );
    let mem = dir.join(format!("{tag}-mem.{ext}"));
    let ooc = dir.join(format!("{tag}-ooc.{ext}"));
    let report = dir.join(format!("{tag}.json"));
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    let common_args = ["denoise", "-q", "--k", "8", "--iterations", "2"];
    let mut a: Vec<&str> = common_args.to_vec();
    a.extend([input.to_str().unwrap(), "-o", mem.to_str().unwrap()]);
    a.extend(extra);
    ok(&a);
    let mut b: Vec<&str> = common_args.to_vec();
    b.extend([
        input.to_str().unwrap(),
        "-o",
        ooc.to_str().unwrap(),
        "--out-of-core",
        "--tile-points",
        "700",
        "--tmp-dir",
        tmp.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    b.extend(extra);
    ok(&b);
    let (x, y) = (std::fs::read(&mem).unwrap(), std::fs::read(&ooc).unwrap());
    assert!(
        x == y,
        "{}: out-of-core output differs from in-memory ({} vs {} bytes)",
        ooc.display(),
        y.len(),
        x.len()
    );
    assert_eq!(
        std::fs::read_dir(&tmp).unwrap().count(),
        0,
        "temp files left"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temp outputs left: {leftovers:?}");
    ooc
}

fn written_by(dir: &Path, ooc: &Path) -> String {
    let _ = dir;
    let report = ooc.with_file_name(
        ooc.file_name()
            .unwrap()
            .to_string_lossy()
            .replace("-ooc.", ".")
            .rsplit_once('.')
            .map(|(a, _)| format!("{a}.json"))
            .unwrap(),
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    r["output_written_by"].as_str().unwrap().to_string()
}

const FIELD_SETS: [&[&str]; 2] = [
    &[],
    &["--write-segment", "--write-normal", "--write-displacement"],
];

/// A binary PLY with other vertex properties (one a list), a face element
/// and comments, written by hand: `float` or `double` coordinates, either
/// byte order.
fn write_binary_ply(path: &Path, pts: &[[f64; 3]], double: bool, be: bool) {
    let ct = if double { "double" } else { "float" };
    let mut h = format!(
        "ply\nformat {} 1.0\ncomment made by ooc_io\nelement vertex {}\nproperty uchar \
         intensity\nproperty {ct} x\nproperty {ct} y\nproperty {ct} z\nproperty int16 \
         tag\nobj_info scanner 7\nelement face 2\nproperty list uchar int vertex_indices\n\
         end_header\n",
        if be {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        },
        pts.len()
    );
    let _ = &mut h;
    let mut b = h.into_bytes();
    let put = |b: &mut Vec<u8>, bytes: &[u8]| {
        if be {
            b.extend(bytes.iter().rev())
        } else {
            b.extend_from_slice(bytes)
        }
    };
    for (i, p) in pts.iter().enumerate() {
        b.push((i % 251) as u8);
        for c in p {
            if double {
                put(&mut b, &c.to_le_bytes());
            } else {
                put(&mut b, &(*c as f32).to_le_bytes());
            }
        }
        put(&mut b, &((i as i16).wrapping_mul(7)).to_le_bytes());
    }
    for f in 0..2i32 {
        b.push(3);
        for k in 0..3 {
            put(&mut b, &(f + k).to_le_bytes());
        }
    }
    std::fs::write(path, b).unwrap();
}

/// A binary PLY whose vertices have a list property (no fixed stride).
fn write_list_ply(path: &Path, pts: &[[f64; 3]]) {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty \
         list uchar float weights\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    )
    .into_bytes();
    for (i, p) in pts.iter().enumerate() {
        b.extend_from_slice(&(p[0] as f32).to_le_bytes());
        let k = (i % 3) as u8;
        b.push(k);
        for j in 0..k {
            b.extend_from_slice(&(j as f32 * 0.5).to_le_bytes());
        }
        b.extend_from_slice(&(p[1] as f32).to_le_bytes());
        b.extend_from_slice(&(p[2] as f32).to_le_bytes());
    }
    std::fs::write(path, b).unwrap();
}

/// An ASCII PLY with another property, a list, a face element, tokens
/// spread over lines unevenly and CRLF line ends.
fn write_ascii_ply(path: &Path, pts: &[[f64; 3]]) {
    let mut s = format!(
        "ply\r\nformat ascii 1.0\r\ncomment ascii test\r\nelement vertex {}\r\nproperty float \
         x\r\nproperty float y\r\nproperty double z\r\nproperty uchar red\r\nproperty list \
         uchar int ids\r\nelement face 1\r\nproperty list uchar int vertex_indices\r\n\
         end_header\r\n",
        pts.len()
    );
    for (i, p) in pts.iter().enumerate() {
        s.push_str(&format!("{} {} {:.5}", p[0] as f32, p[1] as f32, p[2]));
        if i % 7 == 0 {
            s.push_str("\r\n");
        } else {
            s.push(' ');
        }
        s.push_str(&format!("{} {} 1 2\r\n", i % 256, 2));
    }
    s.push_str("3 0 1 2\r\n");
    std::fs::write(path, s).unwrap();
}

fn write_xyz(path: &Path, pts: &[[f64; 3]], header: bool) {
    let mut s = String::from("# a comment first\n");
    if header {
        s.push_str("x y z intensity label\n");
    }
    for (i, p) in pts.iter().enumerate() {
        if i == 100 {
            s.push_str("  // a comment between points\n\n");
        }
        s.push_str(&format!(
            "{:.6}\t{:.6} {:.6}  {} cls{}\r\n",
            p[0],
            p[1],
            p[2],
            i % 100,
            i % 3
        ));
    }
    s.push_str("# trailing\n");
    std::fs::write(path, s).unwrap();
}

/// A LAS 1.4 format 6 file with a VLR, two EVLRs and extra bytes.
fn write_las(path: &Path, pts: &[[f64; 3]], compressed: bool) {
    let mut b = Builder::from((1, 4));
    b.point_format = PointFormat::new(6).unwrap();
    b.point_format.extra_bytes = 4;
    b.point_format.is_compressed = compressed;
    b.transforms = common::las_transforms([0.001; 3], 500.0, 300.0);
    b.vlrs.push(common::test_vlr());
    b.evlrs = common::test_evlrs();
    let mut w = Writer::from_path(path, b.into_header().unwrap()).unwrap();
    for (i, p) in pts.iter().enumerate() {
        w.write_point(Point {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: (i % 4000) as u16,
            return_number: 1 + (i % 2) as u8,
            number_of_returns: 2,
            classification: Classification::new(2 + (i % 3) as u8).unwrap(),
            gps_time: Some(3e8 + i as f64 * 1e-5),
            extra_bytes: (i as u32).to_le_bytes().to_vec(),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

#[test]
fn binary_ply_is_mapped_and_written_streaming_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let pts = cloud(N);
    for (double, be) in [(false, false), (true, true), (false, true)] {
        let input = dir.path().join(format!("bin-{double}-{be}.ply"));
        write_binary_ply(&input, &pts, double, be);
        for extra in FIELD_SETS {
            let out = same_both_ways(dir.path(), &input, "ply", extra);
            assert_eq!(written_by(dir.path(), &out), "streamed");
        }
    }
    let input = dir.path().join("list.ply");
    write_list_ply(&input, &pts);
    for extra in FIELD_SETS {
        same_both_ways(dir.path(), &input, "ply", extra);
    }
}

#[test]
fn ascii_ply_is_streamed_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("text.ply");
    write_ascii_ply(&input, &cloud(N));
    for extra in FIELD_SETS {
        let out = same_both_ways(dir.path(), &input, "ply", extra);
        assert_eq!(written_by(dir.path(), &out), "streamed");
    }
}

#[test]
fn xyz_is_streamed_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let pts = cloud(N);
    for header in [true, false] {
        let input = dir.path().join(format!("cols-{header}.xyz"));
        write_xyz(&input, &pts, header);
        for extra in FIELD_SETS {
            let out = same_both_ways(dir.path(), &input, "xyz", extra);
            assert_eq!(written_by(dir.path(), &out), "streamed");
        }
    }
}

#[test]
fn las_and_laz_are_written_streaming_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let pts = cloud(N);
    let las = dir.path().join("in.las");
    let laz = dir.path().join("in.laz");
    write_las(&las, &pts, false);
    write_las(&laz, &pts, true);
    for input in [&las, &laz] {
        for ext in ["las", "laz"] {
            for extra in FIELD_SETS {
                let out = same_both_ways(dir.path(), input, ext, extra);
                let by = written_by(dir.path(), &out);
                if input == &las && ext == "las" && extra.is_empty() {
                    assert_eq!(by, "mmap patch");
                } else {
                    assert_eq!(by, "streamed");
                }
            }
        }
    }
}

#[test]
fn cross_format_outputs_equal_in_memory_too() {
    let dir = tempfile::tempdir().unwrap();
    let pts = cloud(N);
    let ply = dir.path().join("c.ply");
    write_binary_ply(&ply, &pts, false, false);
    let laz = dir.path().join("c.laz");
    write_las(&laz, &pts, true);
    let xyz = dir.path().join("c.xyz");
    write_xyz(&xyz, &pts, true);
    for (input, ext) in [(&ply, "las"), (&laz, "ply"), (&xyz, "laz"), (&laz, "xyz")] {
        same_both_ways(dir.path(), input, ext, &["--write-segment"]);
    }
}

#[test]
fn bad_inputs_are_errors_naming_the_file_out_of_core() {
    let dir = tempfile::tempdir().unwrap();
    let pts = cloud(N);
    let cases: Vec<(PathBuf, &str)> = {
        let trunc = dir.path().join("trunc.ply");
        write_binary_ply(&trunc, &pts, false, false);
        let b = std::fs::read(&trunc).unwrap();
        std::fs::write(&trunc, &b[..b.len() - 100]).unwrap();
        let ascii = dir.path().join("bad.ply");
        write_ascii_ply(&ascii, &pts);
        let s = std::fs::read_to_string(&ascii)
            .unwrap()
            .replacen(" 1 2\r\n", " 1 zz\r\n", 5);
        std::fs::write(&ascii, s).unwrap();
        let utf = dir.path().join("utf.xyz");
        write_xyz(&utf, &pts, true);
        let mut b = std::fs::read(&utf).unwrap();
        b.extend_from_slice(b"1 2 3 \xff\xfe 4\n");
        std::fs::write(&utf, b).unwrap();
        let cols = dir.path().join("cols.xyz");
        write_xyz(&cols, &pts, false);
        let s = std::fs::read_to_string(&cols).unwrap() + "1 2 3\n";
        std::fs::write(&cols, s).unwrap();
        vec![
            (trunc, "truncated"),
            (ascii, "not a valid int"),
            (utf, "not valid text"),
            (cols, "expected 5 columns"),
        ]
    };
    for (input, what) in cases {
        let name = input.file_name().unwrap().to_string_lossy().into_owned();
        let mem = run(&[
            "denoise",
            "-q",
            input.to_str().unwrap(),
            "-o",
            dir.path().join("x-mem.ply").to_str().unwrap(),
        ]);
        let out = dir.path().join("x.ply");
        let o = run(&[
            "denoise",
            "-q",
            "--out-of-core",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name}: accepted");
        assert!(err.contains(&name) && err.contains(what), "{name}: {err}");
        assert_eq!(
            err,
            String::from_utf8_lossy(&mem.stderr),
            "{name}: not the in-memory path's error"
        );
        assert!(!out.exists());
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-") || n.starts_with("msdenoise-"))
            .collect();
        assert!(left.is_empty(), "{name}: left behind: {left:?}");
    }
}
