//! Integration tests of the `msdenoise` binary: `denoise` on PLY, XYZ and
//! LAS/LAZ inputs (counts, moved positions, every other attribute kept),
//! `--report`, the `--write-*` fields, `info`, and the errors (each one
//! checked to leave no partial output and no temporary file behind).

use crate::common;

use msdenoise::io::{self, ExtraFields, PointSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

// ---------------------------------------------------------------- helpers

type Vec3 = [f64; 3];

fn msdenoise(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    for a in args {
        cmd.arg(a);
    }
    // Two threads at most: the machine has two cores and tests run in parallel.
    cmd.env("RAYON_NUM_THREADS", "2");
    cmd.output().expect("could not run msdenoise")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[track_caller]
fn assert_ok(o: &Output) {
    assert!(
        o.status.success(),
        "msdenoise failed ({:?}):\nstdout:\n{}\nstderr:\n{}",
        o.status,
        stdout(o),
        stderr(o)
    );
}

/// Asserts a failed run: exit code 1 (not a signal, not a panic's 101) and
/// an error message on stderr; returns stderr.
#[track_caller]
fn assert_fails(o: &Output) -> String {
    let err = stderr(o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "expected exit code 1, got {:?}; stderr:\n{err}",
        o.status
    );
    assert!(!err.contains("panicked"), "a panic, not an error:\n{err}");
    assert!(err.contains("error"), "no error message on stderr:\n{err}");
    err
}

/// Sorted file names in `dir`.
fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Asserts that `dir` holds exactly `expected` (so no partial output and no
/// `.name.tmp-*` file).
#[track_caller]
fn assert_dir_holds(dir: &Path, expected: &[&str]) {
    let mut want: Vec<String> = expected.iter().map(|s| s.to_string()).collect();
    want.sort();
    let have = files_in(dir);
    assert_eq!(have, want, "unexpected files in {}", dir.display());
    assert!(
        !have.iter().any(|f| f.starts_with('.')),
        "temporary file left in {}: {have:?}",
        dir.display()
    );
}

fn sphere(n: usize, seed: u64) -> Vec<Vec3> {
    common::sphere(n, 0.01, seed).noisy
}

/// Writes `points` (no attributes) with the library's cross-format writer.
fn write_points(path: &Path, points: &[Vec3]) {
    let set = PointSet::from_positions(points.to_vec());
    io::write(path, &set, points, &ExtraFields::default()).unwrap();
}

fn count_moved(a: &[Vec3], b: &[Vec3]) -> usize {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).filter(|(p, q)| p != q).count()
}

/// The output keeps the count, every position is finite, most moved, and
/// none moved far (the cloud is a unit sphere with noise 0.01).
#[track_caller]
fn assert_denoised(input: &[Vec3], output: &[Vec3]) {
    assert_eq!(input.len(), output.len());
    let moved = count_moved(input, output);
    assert!(
        moved * 2 > input.len(),
        "only {moved} of {} points moved",
        input.len()
    );
    for (p, q) in input.iter().zip(output) {
        assert!(q.iter().all(|v| v.is_finite()), "{q:?}");
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        assert!(d < 0.2, "moved by {d}: {p:?} -> {q:?}");
    }
}

/// A binary little-endian PLY: `double x y z`, `uchar red green blue`,
/// `float quality`, `int label`, then a face element; returns the file and
/// the bytes of the face element (the file's tail).
fn binary_ply(points: &[Vec3]) -> (Vec<u8>, Vec<u8>) {
    let n = points.len();
    let faces = 50usize;
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment made by tests/cli.rs\n\
         element vertex {n}\nproperty double x\nproperty double y\nproperty double z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float quality\nproperty int label\n\
         element face {faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    .into_bytes();
    for (i, p) in points.iter().enumerate() {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&[(i % 256) as u8, (i * 7 % 256) as u8, (255 - i % 256) as u8]);
        out.extend_from_slice(&(i as f32 * 0.25).to_le_bytes());
        out.extend_from_slice(&(i as i32 - 1000).to_le_bytes());
    }
    let mut face_bytes = Vec::new();
    for f in 0..faces {
        face_bytes.push(3u8);
        for j in 0..3 {
            face_bytes.extend_from_slice(&(((f * 3 + j) % n) as i32).to_le_bytes());
        }
    }
    out.extend_from_slice(&face_bytes);
    (out, face_bytes)
}

fn header_of(bytes: &[u8]) -> &[u8] {
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("no end_header")
        + 11;
    &bytes[..end]
}

/// An XYZ with a comment, a header line and extra columns in odd spellings
/// (leading zeros, a word, tabs) that must come back verbatim.
fn xyz_text(points: &[Vec3]) -> String {
    let mut s = String::from("# a noisy sphere\nx y z intensity label w\n");
    for (i, p) in points.iter().enumerate() {
        if i == 10 {
            s.push_str("// halfway comment\n");
        }
        s.push_str(&format!(
            "{} {} {}\t{:04} cls{}  {:.2}\n",
            p[0],
            p[1],
            p[2],
            i,
            i % 5,
            i as f64 * 0.5
        ));
    }
    s
}

/// The data lines of an XYZ split into (x y z tokens, the rest of the line).
fn xyz_rows(text: &str) -> Vec<(Vec<String>, Vec<String>)> {
    text.lines()
        .filter(|l| {
            let t = l.trim_start();
            !t.is_empty() && !t.starts_with('#') && !t.starts_with("//") && !t.starts_with('x')
        })
        .map(|l| {
            let toks: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            (toks[..3].to_vec(), toks[3..].to_vec())
        })
        .collect()
}

// ---------------------------------------------------------------- denoise

#[test]
fn denoise_binary_ply_keeps_every_other_attribute() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 1);
    let (bytes, face_bytes) = binary_ply(&points);
    let input = dir.path().join("in.ply");
    let output = dir.path().join("out.ply");
    std::fs::write(&input, &bytes).unwrap();

    let o = msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]);
    assert_ok(&o);
    assert_dir_holds(dir.path(), &["in.ply", "out.ply"]);

    let before = io::read(&input).unwrap();
    let after = io::read(&output).unwrap();
    assert_eq!(before.positions(), &points[..]);
    assert_denoised(before.positions(), after.positions());
    assert_eq!(after.scalar_names(), before.scalar_names());
    for name in ["red", "green", "blue", "quality", "label"] {
        assert_eq!(after.scalar(name), before.scalar(name), "{name}");
    }
    let out_bytes = std::fs::read(&output).unwrap();
    assert_eq!(out_bytes.len(), bytes.len());
    assert_eq!(header_of(&out_bytes), header_of(&bytes), "header changed");
    assert!(out_bytes.ends_with(&face_bytes), "face element changed");
    // Only x, y, z (the first 24 bytes of each 35-byte record) changed.
    let h = header_of(&bytes).len();
    for i in 0..points.len() {
        let r = h + i * 35;
        assert_eq!(
            out_bytes[r + 24..r + 35],
            bytes[r + 24..r + 35],
            "record {i}"
        );
    }
}

#[test]
fn denoise_ascii_ply() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 2);
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nproperty ushort intensity\nend_header\n",
        points.len()
    );
    for (i, p) in points.iter().enumerate() {
        text.push_str(&format!(
            "{} {} {} {}\n",
            p[0] as f32,
            p[1] as f32,
            p[2] as f32,
            i * 31 % 65536
        ));
    }
    let input = dir.path().join("in.ply");
    let output = dir.path().join("out.ply");
    std::fs::write(&input, &text).unwrap();
    let o = msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]);
    assert_ok(&o);
    assert_dir_holds(dir.path(), &["in.ply", "out.ply"]);
    let before = io::read(&input).unwrap();
    let after = io::read(&output).unwrap();
    assert_denoised(before.positions(), after.positions());
    assert_eq!(after.scalar("intensity"), before.scalar("intensity"));
    let out_text = std::fs::read_to_string(&output).unwrap();
    assert!(
        out_text.starts_with("ply\nformat ascii 1.0\n"),
        "{out_text:.200}"
    );
    assert!(out_text.contains("property float x\n"));
}

#[test]
fn denoise_xyz_keeps_extra_columns_verbatim() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 3);
    let text = xyz_text(&points);
    let input = dir.path().join("in.xyz");
    let output = dir.path().join("out.txt");
    std::fs::write(&input, &text).unwrap();

    let o = msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]);
    assert_ok(&o);
    assert_dir_holds(dir.path(), &["in.xyz", "out.txt"]);

    let before = io::read(&input).unwrap();
    let after = io::read(&output).unwrap();
    assert_eq!(before.positions(), &points[..]);
    assert_denoised(before.positions(), after.positions());
    for name in ["intensity", "w"] {
        assert_eq!(after.scalar(name), before.scalar(name), "{name}");
    }
    assert_eq!(after.scalar("label"), None, "a word column is not numeric");

    let out_text = std::fs::read_to_string(&output).unwrap();
    let lines_in: Vec<&str> = text.lines().collect();
    let lines_out: Vec<&str> = out_text.lines().collect();
    assert_eq!(lines_out.len(), lines_in.len());
    // Comments and the header line where they were.
    for i in [0, 1, 12] {
        assert_eq!(lines_out[i], lines_in[i], "line {}", i + 1);
    }
    let rows_in = xyz_rows(&text);
    let rows_out = xyz_rows(&out_text);
    assert_eq!(rows_in.len(), points.len());
    assert_eq!(rows_out.len(), points.len());
    for (i, (a, b)) in rows_in.iter().zip(&rows_out).enumerate() {
        assert_eq!(a.1, b.1, "extra columns of point {i}");
        let q: Vec<f64> = b.0.iter().map(|t| t.parse().unwrap()).collect();
        assert_eq!(q[..], after.positions()[i][..], "positions are exact text");
    }
    // The text after z keeps its inner spacing (the separator before it
    // is rewritten).
    let first = lines_out[2];
    assert!(first.ends_with(" 0000 cls0  0.00"), "{first}");
}

/// A LAS file with standard fields: written by the library from a set with
/// scalars named like LAS fields.
fn las_input(path: &Path, points: &[Vec3]) -> PointSet {
    let mut set = PointSet::from_positions(points.to_vec());
    let n = points.len();
    set.set_scalar(
        "intensity",
        (0..n).map(|i| (i * 13 % 65536) as f64).collect(),
    )
    .unwrap();
    set.set_scalar("classification", (0..n).map(|i| (i % 7) as f64).collect())
        .unwrap();
    set.set_scalar("gps_time", (0..n).map(|i| 1e5 + i as f64 * 0.125).collect())
        .unwrap();
    set.set_scalar("user_data", (0..n).map(|i| (i % 200) as f64).collect())
        .unwrap();
    io::write(path, &set, points, &ExtraFields::default()).unwrap();
    io::read(path).unwrap()
}

#[test]
fn denoise_las_and_laz_keep_standard_fields() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 4);
    for (inp, out) in [
        ("in.las", "out.las"),
        ("in.laz", "out.laz"),
        ("in2.las", "out2.laz"),
    ] {
        let input = dir.path().join(inp);
        let output = dir.path().join(out);
        let before = las_input(&input, &points);
        assert!(before.source_format().is_some());
        // Classes 0-6 all selected (by default a classified input has only
        // its surface classes denoised; tests/lidar.rs checks that).
        let o = msdenoise(&[
            &"denoise",
            &input,
            &"-o",
            &output,
            &"-q",
            &"--classes",
            &"0,1,2,3,4,5,6",
        ]);
        assert_ok(&o);
        let after = io::read(&output).unwrap();
        assert_eq!(
            after.source_format(),
            Some(io::Format::from_path(&output).unwrap())
        );
        assert_denoised(before.positions(), after.positions());
        for name in ["intensity", "classification", "gps_time", "user_data"] {
            let a = after.scalar(name);
            assert!(a.is_some(), "{name} missing from {out}");
            assert_eq!(a, before.scalar(name), "{name} of {out}");
        }
    }
    assert_dir_holds(
        dir.path(),
        &[
            "in.las", "in.laz", "in2.las", "out.las", "out.laz", "out2.laz",
        ],
    );
}

#[test]
fn denoise_every_method_and_cross_format() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 5);
    let input = dir.path().join("in.ply");
    write_points(&input, &points);
    for (method, out) in [
        ("meanshift", "m.xyz"),
        ("trilateral", "t.las"),
        ("bilateral", "b.ply"),
        ("laplacian", "l.txt"),
    ] {
        let output = dir.path().join(out);
        let o = msdenoise(&[
            &"denoise",
            &input,
            &"-o",
            &output,
            &"-q",
            &"--method",
            &method,
            &"--clustering",
            &"octree",
        ]);
        assert_ok(&o);
        let after = io::read(&output).unwrap();
        assert_denoised(&points, after.positions());
    }
    assert_dir_holds(dir.path(), &["b.ply", "in.ply", "l.txt", "m.xyz", "t.las"]);
}

#[test]
fn denoise_tiny_and_degenerate_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<Vec3>)> = vec![
        ("empty.ply", vec![]),
        ("one.xyz", vec![[1.0, 2.0, 3.0]]),
        ("two.las", vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
        ("dup.ply", vec![[0.5, 0.5, 0.5]; 40]),
        (
            "line.xyz",
            (0..50)
                .map(|i| [i as f64 * 0.1, 2.0 * i as f64 * 0.1, 0.0])
                .collect(),
        ),
        (
            "nan.xyz",
            (0..60)
                .map(|i| {
                    if i % 10 == 3 {
                        [f64::NAN, 0.0, 0.0]
                    } else {
                        [(i % 8) as f64, (i / 8) as f64, ((i * 7) % 3) as f64 * 0.01]
                    }
                })
                .collect(),
        ),
    ];
    for (name, pts) in &cases {
        let input = dir.path().join(name);
        write_points(&input, pts);
        let output = dir.path().join(format!("out-{name}"));
        let o = msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]);
        assert_ok(&o);
        let after = io::read(&output).unwrap();
        assert_eq!(after.len(), pts.len(), "{name}");
        for (p, q) in pts.iter().zip(after.positions()) {
            if p.iter().all(|v| v.is_finite()) {
                assert!(q.iter().all(|v| v.is_finite()), "{name}: {p:?} -> {q:?}");
            } else {
                assert!(
                    q[0].is_nan() && q[1] == p[1] && q[2] == p[2],
                    "{name}: {q:?}"
                );
            }
        }
        let o = msdenoise(&[&"info", &input]);
        assert_ok(&o);
        assert!(
            stdout(&o).contains(&format!("points:  {}", pts.len())),
            "{}",
            stdout(&o)
        );
    }
}

// ---------------------------------------------------------------- --report, --write-*

#[test]
fn report_json_has_settings_k_iterations_passes() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 6);
    let input = dir.path().join("in.ply");
    write_points(&input, &points);

    // Automatic k and iterations.
    let output = dir.path().join("auto.ply");
    let report = dir.path().join("auto.json");
    let o = msdenoise(&[
        &"denoise",
        &input,
        &"-o",
        &output,
        &"-q",
        &"--report",
        &report,
    ]);
    assert_ok(&o);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let d = &json;
    let s = &d["settings"];
    let k = s["k"].as_u64().expect("settings.k");
    let it = s["iterations"].as_u64().expect("settings.iterations");
    assert!((12..=64).contains(&k), "automatic k = {k}");
    assert!(it >= 1, "automatic iterations = {it}");
    assert_eq!(d["passes"].as_array().expect("passes").len() as u64, it);
    assert_eq!(d["points"].as_u64(), Some(2000));
    assert!(s["params"].is_object(), "{s}");
    assert_eq!(s["params"]["method"], "meanshift");
    assert!(
        s["noise"].is_object(),
        "automatic choice without a noise estimate: {s}"
    );
    assert!(json["seconds"]["wall"].as_f64().unwrap() >= 0.0);

    // Explicit k and iterations are used as given.
    let output = dir.path().join("given.ply");
    let report2 = dir.path().join("given.json");
    let o = msdenoise(&[
        &"denoise",
        &input,
        &"-o",
        &output,
        &"-q",
        &"--k",
        &"20",
        &"--iterations",
        &"3",
        &"--method",
        &"bilateral",
        &"--report",
        &report2,
    ]);
    assert_ok(&o);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report2).unwrap()).unwrap();
    let d = &json;
    assert_eq!(d["settings"]["k"].as_u64(), Some(20));
    assert_eq!(d["settings"]["iterations"].as_u64(), Some(3));
    assert_eq!(d["settings"]["params"]["method"], "bilateral");
    assert_eq!(d["passes"].as_array().unwrap().len(), 3);
    assert_dir_holds(
        dir.path(),
        &["auto.json", "auto.ply", "given.json", "given.ply", "in.ply"],
    );
}

#[test]
fn write_segment_normal_displacement_fields() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 7);
    let input = dir.path().join("in.ply");
    write_points(&input, &points);
    for out in ["f.ply", "f.xyz", "f.las"] {
        let output = dir.path().join(out);
        let o = msdenoise(&[
            &"denoise",
            &input,
            &"-o",
            &output,
            &"-q",
            &"--write-segment",
            &"--write-normal",
            &"--write-displacement",
            &"--iterations",
            &"1",
        ]);
        assert_ok(&o);
        let set = io::read(&output).unwrap();
        assert_eq!(set.len(), points.len());
        let seg = set
            .scalar("segment")
            .unwrap_or_else(|| panic!("{out}: no segment"));
        let nx = set.scalar("nx").unwrap_or_else(|| panic!("{out}: no nx"));
        let ny = set.scalar("ny").unwrap();
        let nz = set.scalar("nz").unwrap();
        let disp = set.scalar("displacement").unwrap();
        // Segment ids are point indices (the smallest of each segment).
        assert!(
            seg.iter()
                .all(|&s| s.fract() == 0.0 && (0.0..2000.0).contains(&s)),
            "{out}"
        );
        let n_segments = {
            let mut s = seg.clone();
            s.sort_by(f64::total_cmp);
            s.dedup();
            s.len()
        };
        assert!(n_segments >= 1, "{out}");
        // LAS stores positions on a grid: allow for it.
        let tol = if out.ends_with(".las") { 1e-6 } else { 1e-12 };
        for i in 0..points.len() {
            let n = [nx[i], ny[i], nz[i]];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-6, "{out}: |n| = {len}");
            let (p, q) = (points[i], set.positions()[i]);
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            assert!(
                (d - disp[i]).abs() <= tol,
                "{out}: point {i}: {d} vs {}",
                disp[i]
            );
            // The move is along the written normal (f32 normals).
            if d > 1e-4 {
                let u = [(q[0] - p[0]) / d, (q[1] - p[1]) / d, (q[2] - p[2]) / d];
                let c = (u[0] * n[0] + u[1] * n[1] + u[2] * n[2]).abs();
                assert!(c > 0.99, "{out}: point {i} moved off its normal ({c})");
            }
        }
    }
    assert_dir_holds(dir.path(), &["f.las", "f.ply", "f.xyz", "in.ply"]);
}

#[test]
fn write_segment_needs_meanshift() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(500, 8));
    let output = dir.path().join("out.ply");
    let o = msdenoise(&[
        &"denoise",
        &input,
        &"-o",
        &output,
        &"-q",
        &"--method",
        &"bilateral",
        &"--write-segment",
    ]);
    let err = assert_fails(&o);
    assert!(err.contains("--write-segment"), "{err}");
    assert_dir_holds(dir.path(), &["in.ply"]);
}

// ---------------------------------------------------------------- info

#[test]
fn info_prints_format_count_bounds_spacing_noise() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(2000, 9);
    for (name, format) in [
        ("s.ply", "Ply"),
        ("s.xyz", "Xyz"),
        ("s.las", "Las"),
        ("s.laz", "Laz"),
    ] {
        let input = dir.path().join(name);
        write_points(&input, &points);
        let o = msdenoise(&[&"info", &input]);
        assert_ok(&o);
        let out = stdout(&o);
        assert!(out.contains(&format!("format:  {format}")), "{out}");
        assert!(out.contains("points:  2000"), "{out}");
        assert!(out.contains("bounds:  min ["), "{out}");
        assert!(out.contains("max ["), "{out}");
        assert!(out.contains("spacing: "), "{out}");
        assert!(out.contains("noise:   "), "{out}");
        assert!(out.contains("auto:    k = "), "{out}");
        // The bounds printed are those of the points.
        let min_line = out.lines().find(|l| l.starts_with("bounds:")).unwrap();
        let nums: Vec<f64> = min_line
            .split(['[', ']', ','])
            .filter_map(|t| t.trim().parse().ok())
            .collect();
        assert_eq!(nums.len(), 3, "{min_line}");
        let true_min = (0..3)
            .map(|a| points.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min))
            .collect::<Vec<_>>();
        for a in 0..3 {
            assert!(
                (nums[a] - true_min[a]).abs() < 1e-6,
                "{min_line} vs {true_min:?}"
            );
        }
    }
}

/// `info` says when a cloud is mostly thin parts and its k is held (a
/// plate 4σ thick, σ 1.5 spacings), and says nothing of it on one face.
#[test]
fn info_says_when_thin_parts_hold_k() {
    let dir = tempfile::tempdir().unwrap();
    let plate = dir.path().join("plate.ply");
    write_points(&plate, &common::thin_plate(40_000, 0.0106, 4.0, 12).noisy);
    let out = stdout(&assert_ok_out(msdenoise(&[&"info", &plate])));
    let line = out
        .lines()
        .find(|l| l.starts_with("thin:"))
        .unwrap_or_default();
    assert!(line.contains("(k held to their distance)"), "{out}");
    let plane = dir.path().join("plane.ply");
    write_points(&plane, &common::plane(40_000, 0.0106, 12).noisy);
    let out = stdout(&assert_ok_out(msdenoise(&[&"info", &plane])));
    assert!(!out.contains("k held"), "{out}");
}

#[track_caller]
fn assert_ok_out(o: Output) -> Output {
    assert_ok(&o);
    o
}

// ---------------------------------------------------------------- errors

#[test]
fn missing_input_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("no-such-cloud.ply");
    let output = dir.path().join("out.ply");
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
    assert!(err.contains("no-such-cloud.ply"), "{err}");
    assert_dir_holds(dir.path(), &[]);
    let err = assert_fails(&msdenoise(&[&"info", &input]));
    assert!(err.contains("no-such-cloud.ply"), "{err}");
}

#[track_caller]
fn assert_lists_formats(err: &str) {
    for ext in [".ply", ".xyz", ".txt", ".las", ".laz"] {
        assert!(err.contains(ext), "{err} should list {ext}");
    }
}

#[test]
fn unknown_extensions_name_the_file_and_list_formats() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("in.ply");
    write_points(&good, &sphere(300, 10));
    let odd = dir.path().join("cloud.obj");
    std::fs::copy(&good, &odd).unwrap();
    let noext = dir.path().join("cloud");
    std::fs::copy(&good, &noext).unwrap();
    let all = ["cloud", "cloud.obj", "in.ply"];

    let err = assert_fails(&msdenoise(&[
        &"denoise",
        &odd,
        &"-o",
        &dir.path().join("o.ply"),
        &"-q",
    ]));
    assert!(err.contains("cloud.obj"), "{err}");
    assert_lists_formats(&err);
    assert_dir_holds(dir.path(), &all);

    let err = assert_fails(&msdenoise(&[&"info", &noext]));
    assert!(err.contains("cloud"), "{err}");
    assert_lists_formats(&err);

    for out in ["out.obj", "out", "out.PLY.bak"] {
        let output = dir.path().join(out);
        let err = assert_fails(&msdenoise(&[&"denoise", &good, &"-o", &output, &"-q"]));
        assert!(err.contains(out), "{err}");
        assert_lists_formats(&err);
        assert_dir_holds(dir.path(), &all);
    }
    // Extensions are case-insensitive.
    let upper = dir.path().join("OUT.PLY");
    assert_ok(&msdenoise(&[&"denoise", &good, &"-o", &upper, &"-q"]));
}

#[test]
fn output_equal_to_input_is_refused_and_input_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(500, 11));
    let original = std::fs::read(&input).unwrap();
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    let link = dir.path().join("link.ply");
    std::fs::hard_link(&input, &link).unwrap();
    let same: Vec<PathBuf> = vec![
        input.clone(),
        dir.path().join(".").join("in.ply"),
        sub.join("..").join("in.ply"),
        link.clone(),
    ];
    for out in &same {
        let o = msdenoise(&[&"denoise", &input, &"-o", out, &"-q"]);
        let err = assert_fails(&o);
        assert!(err.contains("overwrite"), "{}: {err}", out.display());
        assert_eq!(
            std::fs::read(&input).unwrap(),
            original,
            "{}",
            out.display()
        );
        assert_dir_holds(dir.path(), &["in.ply", "link.ply", "sub"]);
        assert_dir_holds(&sub, &[]);
    }
    #[cfg(unix)]
    {
        let sym = dir.path().join("sym.ply");
        std::os::unix::fs::symlink(&input, &sym).unwrap();
        let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &sym, &"-q"]));
        assert!(err.contains("overwrite"), "{err}");
        assert_eq!(std::fs::read(&input).unwrap(), original);
        assert_dir_holds(dir.path(), &["in.ply", "link.ply", "sub", "sym.ply"]);
    }
}

#[test]
fn malformed_xyz_line_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = xyz_text(&sphere(200, 12));
    text.push_str("0.1 0.2 zero 1 cls1 0.5\n");
    let bad_line = text.lines().count();
    let input = dir.path().join("bad.xyz");
    std::fs::write(&input, &text).unwrap();
    let output = dir.path().join("out.xyz");
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
    assert!(err.contains("bad.xyz"), "{err}");
    assert!(err.contains(&format!("line {bad_line}")), "{err}");
    assert!(err.contains("'zero'"), "{err}");
    assert_dir_holds(dir.path(), &["bad.xyz"]);

    // A line with a missing column.
    let text = "1 2 3 4\n5 6 7 8\n9 10 11\n";
    std::fs::write(&input, text).unwrap();
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
    assert!(err.contains("line 3"), "{err}");
    assert_dir_holds(dir.path(), &["bad.xyz"]);

    // Not UTF-8 on line 2.
    std::fs::write(&input, b"1 2 3\n4 5 \xff\n").unwrap();
    let err = assert_fails(&msdenoise(&[&"info", &input]));
    assert!(err.contains("line 2"), "{err}");
}

#[test]
fn truncated_binary_ply_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, face_bytes) = binary_ply(&sphere(500, 13));
    let output = dir.path().join("out.ply");
    let h = header_of(&bytes).len();
    for (i, cut) in [
        bytes.len() - 1,
        bytes.len() - face_bytes.len() - 7,
        h + 100,
        h,
        h - 5,
    ]
    .into_iter()
    .enumerate()
    {
        let name = format!("cut{i}.ply");
        let input = dir.path().join(&name);
        std::fs::write(&input, &bytes[..cut]).unwrap();
        let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
        assert!(err.contains(&name), "{err}");
        assert_dir_holds(dir.path(), &[name.as_str()]);
        std::fs::remove_file(&input).unwrap();
    }
}

/// Runs `msdenoise` as [`msdenoise`] does, but as root without the
/// capability to override file permissions (`CAP_DAC_OVERRIDE`), so that a
/// read-only directory is read-only to it too. The child drops it from its
/// bounding set before exec, which leaves root's exec without it; a process
/// that is not root has no such capability to drop.
#[cfg(target_os = "linux")]
fn msdenoise_bound_by_permissions(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    use std::os::unix::process::CommandExt;
    /// `CAP_DAC_OVERRIDE` of `<linux/capability.h>` (the libc crate has no
    /// capability numbers).
    const CAP_DAC_OVERRIDE: libc::c_ulong = 1;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let root = unsafe { libc::geteuid() } == 0;
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    for a in args {
        cmd.arg(a);
    }
    cmd.env("RAYON_NUM_THREADS", "2");
    if root {
        // SAFETY: between fork and exec the closure only makes one system
        // call (no allocation, no lock), which is what `pre_exec` allows.
        // If it fails (no CAP_SETPCAP), the spawn fails and the test with it.
        unsafe {
            cmd.pre_exec(|| {
                if libc::prctl(libc::PR_CAPBSET_DROP, CAP_DAC_OVERRIDE, 0, 0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    cmd.output()
        .expect("could not run msdenoise without CAP_DAC_OVERRIDE")
}

#[test]
fn unwritable_output_is_an_error_without_leftovers() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(500, 14));
    let original = std::fs::read(&input).unwrap();

    // The output directory does not exist.
    let output = dir.path().join("missing").join("out.ply");
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
    assert!(err.contains("out.ply"), "{err}");
    assert_dir_holds(dir.path(), &["in.ply"]);
    assert_eq!(std::fs::read(&input).unwrap(), original);

    // The output's "directory" is a file (ENOTDIR, for root too).
    let output = dir.path().join("in.ply").join("out.ply");
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]));
    assert!(err.contains("out.ply"), "{err}");
    assert_dir_holds(dir.path(), &["in.ply"]);
    assert_eq!(std::fs::read(&input).unwrap(), original);

    // The output path is a directory: the temporary file is written, then
    // the rename fails; it must be removed.
    let out_dir = dir.path().join("out.ply");
    std::fs::create_dir(&out_dir).unwrap();
    let err = assert_fails(&msdenoise(&[&"denoise", &input, &"-o", &out_dir, &"-q"]));
    assert!(err.contains("out.ply"), "{err}");
    assert_dir_holds(dir.path(), &["in.ply", "out.ply"]);
    assert_dir_holds(&out_dir, &[]);
    assert_eq!(std::fs::read(&input).unwrap(), original);
    std::fs::remove_dir(&out_dir).unwrap();

    // A read-only directory, for the out-of-core path's spill too (root,
    // who CI runs as, writes there anyway: it runs without that right).
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::PermissionsExt;
        let ro = dir.path().join("ro");
        std::fs::create_dir(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        let output = ro.join("out.ply");
        for extra in [&[][..], &["--out-of-core"][..]] {
            let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
                vec![&"denoise", &input, &"-o", &output, &"-q"];
            for e in extra {
                args.push(e);
            }
            let err = assert_fails(&msdenoise_bound_by_permissions(&args));
            assert!(err.contains("Permission denied"), "{extra:?}: {err}");
            assert!(err.contains(&*ro.to_string_lossy()), "{extra:?}: {err}");
            assert_dir_holds(&ro, &[]);
            assert_dir_holds(dir.path(), &["in.ply", "ro"]);
            assert_eq!(std::fs::read(&input).unwrap(), original);
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
        std::fs::remove_dir(&ro).unwrap();
    }

    // An unwritable report: the error names it (the point file itself is
    // already complete by then).
    let output = dir.path().join("out.ply");
    let report = dir.path().join("missing").join("r.json");
    let err = assert_fails(&msdenoise(&[
        &"denoise",
        &input,
        &"-o",
        &output,
        &"-q",
        &"--report",
        &report,
    ]));
    assert!(err.contains("r.json"), "{err}");
    assert!(files_in(dir.path()).iter().all(|f| !f.starts_with('.')));
}

#[test]
fn invalid_parameters_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(300, 15));
    let output = dir.path().join("out.ply");
    let cases: &[(&[&str], &str)] = &[
        (&["--k", "0"], "k"),
        (&["--k", "5000"], "k"),
        (&["--iterations", "100000"], "iterations"),
        (&["--mode-radius", "0"], "mode-radius"),
        (&["--sigma-spatial=-1"], "sigma-spatial"),
        (&["--sigma-offset", "inf"], "sigma-offset"),
        (&["--sigma-curvature", "NaN"], "sigma-curvature"),
        (&["--h-normal", "0"], "h-normal"),
        (&["--h-curvature=-0.5"], "h-curvature"),
        (&["--shift-epsilon", "0"], "shift-epsilon"),
    ];
    for (extra, name) in cases {
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> =
            vec![&"denoise", &input, &"-o", &output, &"-q"];
        for e in extra.iter() {
            args.push(e);
        }
        let err = assert_fails(&msdenoise(&args));
        assert!(
            err.contains(&format!("invalid parameter {name}:")),
            "{extra:?}: {err}"
        );
        assert_dir_holds(dir.path(), &["in.ply"]);
    }
    // Values clap itself rejects: exit code 2, the option named.
    for (extra, name) in [
        (["--k", "1.5"], "--k"),
        (["--method", "median"], "--method"),
        (["--k", "many"], "--k"),
    ] {
        let o = msdenoise(&[
            &"denoise", &input, &"-o", &output, &"-q", &extra[0], &extra[1],
        ]);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        assert!(stderr(&o).contains(name), "{extra:?}: {}", stderr(&o));
        assert_dir_holds(dir.path(), &["in.ply"]);
    }
}

// ---------------------------------------------------------------- known bugs

/// `msdenoise info cloud.ply | head -1`: a closed stdout must not make the
/// program panic ("failed printing to stdout: Broken pipe").
#[test]
fn info_into_a_closed_pipe_does_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(2000, 16));
    let mut child = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .arg("info")
        .arg(&input)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the reading end before the child prints anything (it reads
    // and analyses 2 000 points first).
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        o.status.code().is_some(),
        "killed by a signal: {:?}",
        o.status
    );
}

/// `--write-segment` with zero passes: the method is meanshift, so the
/// message must not say "needs --method meanshift"; it says that zero
/// iterations make no segments.
#[test]
fn write_segment_with_zero_iterations() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    write_points(&input, &sphere(500, 17));
    let output = dir.path().join("out.ply");
    let o = msdenoise(&[
        &"denoise",
        &input,
        &"-o",
        &output,
        &"-q",
        &"--iterations",
        &"0",
        &"--write-segment",
    ]);
    let err = assert_fails(&o);
    assert!(
        !err.contains("needs --method meanshift") && err.contains("iterations"),
        "misleading message: {err}"
    );
    assert_dir_holds(dir.path(), &["in.ply"]);
}

/// A LAZ output whose GPS times have both signs: the laz crate's GPS-time
/// compressor subtracts their bit patterns as `i64`, which overflows; in a
/// build with overflow checks (dev/test profiles) that panics inside
/// `Writer::close`, the writer's `Drop` panics again, and the process
/// aborts (SIGABRT). Release builds wrap, as LASzip intends.
#[test]
fn laz_output_with_gps_times_of_both_signs() {
    let dir = tempfile::tempdir().unwrap();
    let points = sphere(500, 18);
    let input = dir.path().join("in.las");
    let mut set = PointSet::from_positions(points.clone());
    let gps: Vec<f64> = (0..points.len())
        .map(|i| {
            if i % 2 == 0 {
                1e8 + i as f64
            } else {
                -1e8 - i as f64
            }
        })
        .collect();
    set.set_scalar("gps_time", gps.clone()).unwrap();
    io::write(&input, &set, &points, &ExtraFields::default()).unwrap();
    let output = dir.path().join("out.laz");
    let o = msdenoise(&[&"denoise", &input, &"-o", &output, &"-q"]);
    assert_ok(&o);
    let back = io::read(&output).unwrap();
    assert_eq!(back.scalar("gps_time"), Some(gps));
    assert_dir_holds(dir.path(), &["in.las", "out.laz"]);
}
