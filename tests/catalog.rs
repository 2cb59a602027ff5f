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
    // Each output with its completion record (for --resume).
    assert_eq!(
        made,
        [
            ".x1_clean.las.msdenoise.json",
            ".x2_clean.las.msdenoise.json",
            "x1_clean.las",
            "x2_clean.las"
        ]
    );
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

/// Three tiles side by side (the middle one overlapping the first by a
/// metre), written to `dir`; their paths.
fn three_tiles(dir: &Path, points: usize) -> Vec<std::path::PathBuf> {
    let t = tile(points, 0.2, 9);
    let parts = [
        part(&t, |p| p[0] < 21.0),
        part(&t, |p| (20.0..40.0).contains(&p[0])),
        part(&t, |p| p[0] >= 40.0),
    ];
    ["a.las", "b.las", "c.las"]
        .iter()
        .zip(&parts)
        .map(|(n, p)| {
            write_las(&dir.join(n), p, true);
            dir.join(n)
        })
        .collect()
}

/// `msdenoise denoise INPUTS --out-dir OUT` and `extra`.
fn catalog_run(inputs: &[std::path::PathBuf], out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&dyn AsRef<OsStr>> = inputs.iter().map(|p| p as &dyn AsRef<OsStr>).collect();
    args.extend([&"--out-dir" as &dyn AsRef<OsStr>, &out]);
    msdenoise_with(&args, extra, 2)
}

/// Every output of `a` equals `b`'s, byte for byte.
fn assert_same_bytes(a: &Path, b: &Path, inputs: &[std::path::PathBuf]) {
    for i in inputs {
        let n = i.file_name().unwrap();
        let (x, y) = (std::fs::read(a.join(n)), std::fs::read(b.join(n)));
        assert!(
            x.as_ref().ok() == y.as_ref().ok() && x.is_ok(),
            "{}: {} and {} differ",
            n.to_string_lossy(),
            a.display(),
            b.display()
        );
    }
}

/// GNU parallel, installed from Debian's packages when the machine lacks it.
fn gnu_parallel() -> &'static str {
    let has = |c: &str| {
        std::process::Command::new("sh")
            .args(["-c", &format!("command -v {c}")])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if !has("parallel") {
        let ok = std::process::Command::new("sh")
            .args([
                "-c",
                "(apt-get install -y -q parallel || (apt-get update -q && apt-get install -y -q parallel)) >/dev/null 2>&1",
            ])
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok && has("parallel"),
            "GNU parallel is needed and could not be installed (apt-get install parallel)"
        );
    }
    "parallel"
}

/// The shards of a catalog, run one by one (each making the plan itself)
/// and together under GNU parallel (from one plan), write the bytes of one
/// run over the whole catalog; so does a run resumed after an output was
/// lost, which leaves the complete outputs alone.
#[test]
fn shards_a_plan_and_a_resumed_run_give_the_bytes_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let inputs = three_tiles(dir.path(), 12_000);
    assert_ok(&catalog_run(&inputs, &d("whole"), &["--classify-noise"]));

    for i in 1..=3 {
        let shard = format!("{i}/3");
        assert_ok(&catalog_run(
            &inputs,
            &d("shards"),
            &["--classify-noise", "--shard", &shard],
        ));
    }
    assert_same_bytes(&d("whole"), &d("shards"), &inputs);
    // Shards whose sweeps rebuild their regions, one hop wider, and
    // spread taint as far.
    for i in 1..=3 {
        let shard = format!("{i}/3");
        let flags = [
            "--classify-noise",
            "--shard",
            &shard,
            "--temp-space",
            "small",
        ];
        assert_ok(&catalog_run(&inputs, &d("small"), &flags));
    }
    assert_same_bytes(&d("whole"), &d("small"), &inputs);

    let plan = d("plan.json");
    let plan_s = plan.to_string_lossy().into_owned();
    assert_ok(&catalog_run(
        &inputs,
        &d("unused"),
        &["--classify-noise", "--write-plan", &plan_s],
    ));
    assert!(!d("unused/a.las").exists(), "--write-plan denoised");
    let ins: Vec<String> = inputs
        .iter()
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    let o = std::process::Command::new(gnu_parallel())
        .arg("--halt")
        .arg("now,fail=1")
        .arg(env!("CARGO_BIN_EXE_msdenoise"))
        .args(["denoise", "-q"])
        .args(&ins)
        .arg("--out-dir")
        .arg(d("parallel"))
        .args([
            "--classify-noise",
            "--plan",
            &plan_s,
            "--shard",
            "{}/3",
            ":::",
            "1",
            "2",
            "3",
        ])
        .output()
        .unwrap();
    assert_ok(&o);
    assert_same_bytes(&d("whole"), &d("parallel"), &inputs);

    // The Slurm job-array script, its tasks run as Slurm would number them.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/slurm_shards.sh");
    for i in 1..=3 {
        // The tiles' directory: its point files are the catalog, in name order.
        let o = std::process::Command::new(&script)
            .arg(dir.path())
            .arg(d("slurm"))
            .arg(&plan)
            .arg("--classify-noise")
            .env("MSDENOISE", env!("CARGO_BIN_EXE_msdenoise"))
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .output()
            .unwrap();
        assert_ok(&o);
    }
    assert_same_bytes(&d("whole"), &d("slurm"), &inputs);

    // A lost output is computed again; the complete ones are not touched.
    std::fs::remove_file(d("shards/b.las")).unwrap();
    let mtime = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let (a0, c0) = (mtime(&d("shards/a.las")), mtime(&d("shards/c.las")));
    let o = catalog_run(
        &inputs,
        &d("shards"),
        &[
            "--classify-noise",
            "--resume",
            "--report",
            &d("r.json").to_string_lossy(),
        ],
    );
    assert_ok(&o);
    assert_same_bytes(&d("whole"), &d("shards"), &inputs);
    assert_eq!(
        (mtime(&d("shards/a.las")), mtime(&d("shards/c.las"))),
        (a0, c0)
    );
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("r.json")).unwrap()).unwrap();
    assert_eq!(r["skipped"].as_array().unwrap().len(), 2, "{r}");
    assert_eq!(r["files"].as_array().unwrap().len(), 1, "{r}");

    // Other parameters: the records no longer match, everything is redone,
    // and a plan made with the old ones is refused.
    let o = catalog_run(
        &inputs,
        &d("shards"),
        &["--resume", "--k", "20", "--plan", &plan_s],
    );
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("other parameters"), "{e}");
}

/// A catalog run stopped by SIGTERM part of the way leaves only complete
/// outputs (each with its record), and `--resume` then gives the bytes of
/// an uninterrupted run.
#[test]
fn a_stopped_catalog_run_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let inputs = three_tiles(dir.path(), 30_000);
    let slow = ["--out-of-core", "--tile-points", "2000"];
    assert_ok(&catalog_run(&inputs, &d("whole"), &slow));
    let out = d("stopped");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(["denoise", "-q"])
        .args(&inputs)
        .arg("--out-dir")
        .arg(&out)
        .args(slow)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(400));
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    let left: Vec<String> = std::fs::read_dir(&out)
        .map(|r| {
            r.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    for n in &left {
        assert!(
            n.ends_with(".las") && left.contains(&format!(".{n}.msdenoise.json"))
                || n.ends_with(".msdenoise.json"),
            "left behind: {n} (exit {status:?}, all: {left:?})"
        );
    }
    assert_ok(&catalog_run(
        &inputs,
        &out,
        &["--resume", "--out-of-core", "--tile-points", "2000"],
    ));
    assert_same_bytes(&d("whole"), &out, &inputs);
}

// Catalogs cut by the tile splitter (tools/src/tiles.rs, `msdenoise-tiles`)
// the way LiDAR is delivered: a 3×3 grid, overlapping tiles, tiles of mixed
// point formats and scales. Each against the single-file run, point for
// point.

/// The splitter's options for a 3×3 grid.
fn grid3(overlap: f64, format_mix: bool) -> msdenoise_tools::tiles::Options {
    msdenoise_tools::tiles::Options {
        grid: msdenoise_tools::tiles::Grid { rows: 3, cols: 3 },
        overlap,
        format_mix,
        assign_by: None,
    }
}

/// Splits `input` into `dir` by `o`, checks the split and returns the
/// tiles, row by row.
fn split_checked(
    input: &Path,
    dir: &Path,
    o: &msdenoise_tools::tiles::Options,
) -> Vec<std::path::PathBuf> {
    use msdenoise_tools::tiles;
    let written = tiles::split(input, dir, o).unwrap();
    assert!(
        written.iter().all(|w| w.points > 0),
        "an empty tile: {written:?}"
    );
    tiles::check(input, dir, o).unwrap();
    written.into_iter().map(|w| w.path).collect()
}

/// The catalog `tiles` denoised into `out` (the flags of
/// [`msdenoise_with`] after `--classify-noise`); the outputs, in order.
fn denoise_catalog(
    tiles: &[std::path::PathBuf],
    out: &Path,
    extra: &[&str],
) -> Vec<std::path::PathBuf> {
    let mut args: Vec<&dyn AsRef<OsStr>> = tiles.iter().map(|p| p as &dyn AsRef<OsStr>).collect();
    args.extend([&"--out-dir" as &dyn AsRef<OsStr>, &out, &"--classify-noise"]);
    assert_ok(&msdenoise_with(&args, extra, 2));
    tiles
        .iter()
        .map(|t| out.join(t.file_name().unwrap()))
        .collect()
}

/// `tiles` (LAS files of one format and scale) as one LAS file, their
/// records one after another, with the first one's header.
fn concatenate(tiles: &[std::path::PathBuf], to: &Path) {
    let first = las::Reader::from_path(&tiles[0]).unwrap();
    let mut w = las::Writer::from_path(to, first.header().clone()).unwrap();
    for t in tiles {
        w.write_points(&las::Reader::from_path(t).unwrap().read_all().unwrap())
            .unwrap();
    }
    w.close().unwrap();
}

/// The points of a LAS file, decoded.
fn las_points(path: &Path) -> Vec<las::Point> {
    let data = las::Reader::from_path(path).unwrap().read_all().unwrap();
    data.points().map(|p| p.unwrap()).collect()
}

/// The engine's flags for the two paths: the whole catalog in one region,
/// and regions of 1 500 points, so that halos cross the files' borders.
const PATHS: [&[&str]; 2] = [&[], &["--out-of-core", "--tile-points", "1500"]];

#[test]
fn a_scene_cut_into_3x3_tiles_gives_the_single_file_output_cut_the_same_way() {
    use msdenoise_tools::tiles::{self, Options};
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    write_las(&d("scene.las"), &tile(12_000, 0.2, 21), true);
    let cut = split_checked(&d("scene.las"), &d("tiles"), &grid3(0.0, false));
    assert_ok(&msdenoise(
        &[
            &d("scene.las"),
            &"-o",
            &d("single.las"),
            &"--classify-noise",
        ],
        2,
    ));
    assert!(records(&d("single.las")) != records(&d("scene.las")));
    // The single file's output, cut as its input was.
    let by_input = Options {
        assign_by: Some(d("scene.las")),
        ..grid3(0.0, false)
    };
    tiles::split(&d("single.las"), &d("single-cut"), &by_input).unwrap();
    for (i, extra) in PATHS.iter().enumerate() {
        let outs = denoise_catalog(&cut, &d(&format!("out{i}")), extra);
        for o in &outs {
            let name = o.file_name().unwrap().to_str().unwrap();
            assert!(
                records(o) == records(&d("single-cut").join(name)),
                "{extra:?}: {name} is not the single file's output cut the same way"
            );
        }
    }
}

#[test]
fn overlapping_tiles_give_the_output_of_their_concatenation() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    write_las(&d("scene.las"), &tile(12_000, 0.2, 22), true);
    // 1.5 m of overlap on 20 m tiles: the points near a border, and near a
    // corner, are in two and in four tiles.
    let cut = split_checked(&d("scene.las"), &d("tiles"), &grid3(1.5, false));
    let counts: Vec<usize> = cut.iter().map(|t| records(t).len()).collect();
    assert!(counts.iter().sum::<usize>() > 12_000 + 1_000, "{counts:?}");
    concatenate(&cut, &d("all.las"));
    assert_ok(&msdenoise(
        &[&d("all.las"), &"-o", &d("all-out.las"), &"--classify-noise"],
        2,
    ));
    let whole = records(&d("all-out.las"));
    for (i, extra) in PATHS.iter().enumerate() {
        let outs = denoise_catalog(&cut, &d(&format!("out{i}")), extra);
        let mut at = 0;
        for (o, n) in outs.iter().zip(&counts) {
            assert!(
                records(o) == whole[at..at + n],
                "{extra:?}: {} is not its part of the concatenation's output",
                o.display()
            );
            at += n;
        }
    }
}

#[test]
fn tiles_of_mixed_point_formats_and_scales_give_the_single_file_positions() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    write_las(&d("scene.las"), &tile(12_000, 0.2, 23), true);
    let plain = split_checked(&d("scene.las"), &d("plain"), &grid3(0.0, false));
    let mixed = split_checked(&d("scene.las"), &d("mixed"), &grid3(0.0, true));
    let formats: Vec<u8> = mixed
        .iter()
        .map(|t| {
            let r = las::Reader::from_path(t).unwrap();
            r.header().point_format().to_u8().unwrap()
        })
        .collect();
    assert_eq!(formats, [6, 1, 6, 1, 6, 1, 6, 1, 6]);
    // The single-file run on the tiles' concatenation, its positions as
    // doubles (PLY), so that each tile's own scale can be applied.
    concatenate(&plain, &d("all.las"));
    assert_ok(&msdenoise(
        &[&d("all.las"), &"-o", &d("all-out.ply"), &"--classify-noise"],
        2,
    ));
    let whole = msdenoise::io::read(&d("all-out.ply")).unwrap();
    let whole = whole.positions();
    for (i, extra) in PATHS.iter().enumerate() {
        let plain_out = denoise_catalog(&plain, &d(&format!("plain-out{i}")), extra);
        let mixed_out = denoise_catalog(&mixed, &d(&format!("mixed-out{i}")), extra);
        let mut at = 0;
        for (m, p) in mixed_out.iter().zip(&plain_out) {
            let t = *las::Reader::from_path(m).unwrap().header().transforms();
            let (got, want) = (las_points(m), las_points(p));
            assert_eq!(got.len(), want.len());
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                let s = whole[at + k];
                // The single file's position in this tile's scale and offset.
                let q = |v: f64, t: &las::Transform| t.direct(t.inverse(v).unwrap());
                assert!(
                    [g.x, g.y, g.z] == [q(s[0], &t.x), q(s[1], &t.y), q(s[2], &t.z)],
                    "{extra:?}: {} point {k} is not the single file's",
                    m.display()
                );
                assert_eq!(
                    (g.classification, g.return_number, g.number_of_returns),
                    (w.classification, w.return_number, w.number_of_returns),
                    "{extra:?}: {} point {k}",
                    m.display()
                );
            }
            at += got.len();
        }
        assert_eq!(at, whole.len());
    }
}
