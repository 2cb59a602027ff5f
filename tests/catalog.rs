//! Catalogs: several files denoised as one scan, one output per input. The
//! outputs are, record for record, the output of the files' concatenation
//! denoised as one file, whatever the tiling and thread count; errors name
//! the inputs.

use crate::lidar::{
    assert_ok, msdenoise, msdenoise_with, records, tile, write_las, write_las_crs, Tile,
};
use std::ffi::OsStr;
use std::path::Path;
use std::process::Output;

/// The points of `t` where `keep` holds, in order.
fn part(t: &Tile, keep: impl Fn(&[f64; 3]) -> bool) -> Tile {
    let idx: Vec<usize> = (0..t.points.len())
        .filter(|&i| keep(&t.points[i]))
        .collect();
    Tile {
        points: idx.iter().map(|&i| t.points[i]).collect(),
        kinds: idx.iter().map(|&i| t.kinds[i]).collect(),
    }
}

#[test]
fn a_catalog_gives_the_records_of_its_concatenation() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let t = tile(12_000, 0.2, 9);
    // Three tiles side by side (the middle one overlapping the first by a
    // metre, as flight lines do), and their concatenation as one file.
    let parts = [
        part(&t, |p| p[0] < 21.0),
        part(&t, |p| (20.0..40.0).contains(&p[0])),
        part(&t, |p| p[0] >= 40.0),
    ];
    let names = ["a.las", "b.las", "c.las"];
    let mut all = Tile {
        points: Vec::new(),
        kinds: Vec::new(),
    };
    for (p, n) in parts.iter().zip(names) {
        write_las(&d(n), p, true);
        all.points.extend_from_slice(&p.points);
        all.kinds.extend_from_slice(&p.kinds);
    }
    write_las(&d("all.las"), &all, true);
    assert_ok(&msdenoise(
        &[&d("all.las"), &"-o", &d("all-out.las"), &"--classify-noise"],
        2,
    ));
    let whole: Vec<Vec<u8>> = records(&d("all-out.las"));
    assert!(
        whole != records(&d("all.las")),
        "the whole tile did not change"
    );

    for (out, extra, threads) in [
        ("out1", &[][..], 2),
        ("out2", &["--out-of-core", "--tile-points", "1500"][..], 1),
    ] {
        let inputs: Vec<std::path::PathBuf> = names.iter().map(|n| d(n)).collect();
        let mut args: Vec<&dyn AsRef<OsStr>> =
            inputs.iter().map(|p| p as &dyn AsRef<OsStr>).collect();
        let out_dir = d(out);
        args.extend([
            &"--out-dir" as &dyn AsRef<OsStr>,
            &out_dir,
            &"--classify-noise",
        ]);
        assert_ok(&msdenoise_with(&args, extra, threads));
        let mut got = Vec::new();
        for n in names {
            got.extend(records(&out_dir.join(n)));
        }
        assert_eq!(got.len(), whole.len());
        // X, Y, Z and the class (the test files number intensity and GPS
        // time within each file, so those differ by construction).
        for (i, (a, b)) in got.iter().zip(&whole).enumerate() {
            assert!(
                a[..12] == b[..12] && a[16] == b[16],
                "{out}: point {i} differs from the concatenation's"
            );
        }
    }
}

#[test]
fn a_directory_is_its_point_files_and_outputs_take_a_suffix() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    std::fs::create_dir(d("in")).unwrap();
    let t = tile(4_000, 0.1, 2);
    write_las(&d("in/x1.las"), &part(&t, |p| p[0] < 30.0), true);
    write_las(&d("in/x2.las"), &part(&t, |p| p[0] >= 30.0), true);
    std::fs::write(d("in/notes.md"), "not a point file").unwrap();
    assert_ok(&msdenoise(
        &[&d("in"), &"--out-dir", &d("out"), &"--suffix", &"_clean"],
        2,
    ));
    let mut made: Vec<String> = std::fs::read_dir(d("out"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    made.sort();
    assert_eq!(made, ["x1_clean.las", "x2_clean.las"]);
}

#[test]
fn catalog_mistakes_are_errors_that_name_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let t = tile(2_000, 0.1, 3);
    std::fs::create_dir(d("one")).unwrap();
    std::fs::create_dir(d("two")).unwrap();
    write_las(&d("one/t.las"), &t, true);
    write_las(&d("two/t.las"), &t, true);
    let err = |o: &Output| {
        assert_eq!(
            o.status.code(),
            Some(1),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // Two inputs and -o.
    let e = err(&msdenoise(
        &[&d("one/t.las"), &d("two/t.las"), &"-o", &d("x.las")],
        2,
    ));
    assert!(e.contains("--out-dir"), "{e}");
    // Two inputs of the same name into one directory.
    let e = err(&msdenoise(
        &[&d("one/t.las"), &d("two/t.las"), &"--out-dir", &d("out")],
        2,
    ));
    assert!(e.contains("one/t.las") && e.contains("two/t.las"), "{e}");
    // A damaged input: named, and no output left.
    std::fs::write(d("bad.las"), b"LASF but not really").unwrap();
    let e = err(&msdenoise(
        &[&d("one/t.las"), &d("bad.las"), &"--out-dir", &d("out2")],
        2,
    ));
    assert!(e.contains("bad.las"), "{e}");
    let left: Vec<_> = std::fs::read_dir(d("out2"))
        .map(|r| r.count())
        .into_iter()
        .collect();
    assert!(
        left.iter().all(|&n| n == 0),
        "outputs left behind: {left:?}"
    );
    assert!(Path::new(&d("one/t.las")).exists());
}

#[test]
fn files_in_different_coordinate_systems_are_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let t = tile(2_000, 0.1, 4);
    let utm = |zone: u32| {
        format!(
            "PROJCS[\"WGS 84 / UTM zone {zone}N\",GEOGCS[\"WGS 84\"],UNIT[\"metre\",1],AUTHORITY[\"EPSG\",\"326{zone}\"]]"
        )
    };
    write_las_crs(&d("z32.las"), &t, true, Some(&utm(32)));
    write_las_crs(&d("z33.las"), &t, true, Some(&utm(33)));
    write_las_crs(&d("z32b.las"), &t, true, Some(&utm(32)));
    let o = msdenoise(&[&d("z32.las"), &d("z33.las"), &"--out-dir", &d("out")], 2);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("z32.las") && e.contains("z33.las") && e.contains("coordinate"),
        "{e}"
    );
    // The same CRS twice is one catalog.
    assert_ok(&msdenoise(
        &[&d("z32.las"), &d("z32b.las"), &"--out-dir", &d("out2")],
        2,
    ));
}

/// With --keep-going a damaged input is left out of the scan: the others
/// are written (the result of their own concatenation), the report lists
/// the failure, and the exit code says that some input failed.
#[test]
fn keep_going_leaves_out_a_damaged_input_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let t = tile(4_000, 0.1, 5);
    let (a, c) = (part(&t, |p| p[0] < 30.0), part(&t, |p| p[0] >= 30.0));
    write_las(&d("a.las"), &a, true);
    std::fs::write(d("b.las"), b"LASF but not really").unwrap();
    write_las(&d("c.las"), &c, true);
    let o = msdenoise(
        &[
            &d("a.las"),
            &d("b.las"),
            &d("c.las"),
            &"--out-dir",
            &d("out"),
            &"--keep-going",
            &"--report",
            &d("r.json"),
        ],
        2,
    );
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("b.las") && e.contains("1 of 3 inputs failed"),
        "{e}"
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("r.json")).unwrap()).unwrap();
    assert_eq!(r["files"].as_array().unwrap().len(), 2);
    assert!(r["failed"][0]["input"].as_str().unwrap().ends_with("b.las"));
    // a and c as a catalog of their own.
    assert_ok(&msdenoise(
        &[&d("a.las"), &d("c.las"), &"--out-dir", &d("two")],
        2,
    ));
    for n in ["a.las", "c.las"] {
        assert_eq!(
            records(&d("out").join(n)),
            records(&d("two").join(n)),
            "{n}"
        );
    }
    assert!(!d("out/b.las").exists());
}
