//! The CLI's out-of-core path: `--out-of-core` (and `--tile-points`) give the
//! same output file as the in-memory path, byte for byte; temp files go away;
//! the report carries the plan.

use crate::common;

use std::path::Path;
use std::process::Command;

fn msdenoise(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(args)
        .output()
        .expect("msdenoise runs");
    assert!(
        out.status.success(),
        "msdenoise {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn write_ply(path: &Path, pts: &[[f64; 3]]) {
    let set = msdenoise::io::PointSet::from_positions(pts.to_vec());
    msdenoise::io::write(path, &set, pts, &Default::default()).unwrap();
}

#[test]
fn out_of_core_output_equals_in_memory_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let case = common::sphere(30_000, 0.01, 17);
    write_ply(Path::new(&d("in.ply")), &case.noisy);
    std::fs::create_dir(d("tmp")).unwrap();
    msdenoise(&[
        "denoise",
        &d("in.ply"),
        "-o",
        &d("mem.ply"),
        "-q",
        "--k",
        "12",
    ]);
    msdenoise(&[
        "denoise",
        &d("in.ply"),
        "-o",
        &d("ooc.ply"),
        "-q",
        "--k",
        "12",
        "--tile-points",
        "2000",
        "--tmp-dir",
        &d("tmp"),
        "--report",
        &d("report.json"),
        "--write-segment",
    ]);
    msdenoise(&[
        "denoise",
        &d("in.ply"),
        "-o",
        &d("mem-seg.ply"),
        "-q",
        "--k",
        "12",
        "--write-segment",
    ]);
    assert_eq!(
        std::fs::read(d("mem-seg.ply")).unwrap(),
        std::fs::read(d("ooc.ply")).unwrap(),
        "out-of-core output (with segments) differs from in-memory"
    );
    assert_eq!(
        std::fs::read_dir(d("tmp")).unwrap().count(),
        0,
        "temp files left"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("report.json")).unwrap()).unwrap();
    assert_eq!(r["engine"], "tiled");
    assert!(r["tiled"]["tiles"].as_u64().unwrap() > 5);
    assert!(r["tiled"]["plan"].as_array().unwrap().len() > 5);

    // The automatic choice keeps small inputs in memory; a budget too small
    // for them takes the tiled engine, with the same result.
    msdenoise(&[
        "denoise",
        &d("in.ply"),
        "-o",
        &d("small-budget.ply"),
        "-q",
        "--k",
        "12",
        "--memory",
        "4M",
        "--report",
        &d("r2.json"),
    ]);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("r2.json")).unwrap()).unwrap();
    assert_eq!(r["engine"], "tiled");
    assert_eq!(
        std::fs::read(d("mem.ply")).unwrap(),
        std::fs::read(d("small-budget.ply")).unwrap()
    );
}

#[test]
fn bad_memory_sizes_are_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(["denoise", "x.ply", "-o", "y.ply", "--memory", "lots"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a size"));
    assert_eq!(msdenoise::job::parse_size("512M"), Ok(512 << 20));
    assert_eq!(msdenoise::job::parse_size("1G"), Ok(1 << 30));
    assert_eq!(msdenoise::job::parse_size("1.5k"), Ok(1536));
    assert_eq!(msdenoise::job::parse_size("2GiB"), Ok(2 << 30));
}

#[test]
fn files_larger_than_the_page_cache_limit_are_measured_and_trimmed() {
    // 200 000 points: the input, its decoded positions and the engine's
    // temp files outgrow a 16 MiB page cache limit, so the run trims their
    // page cache as it goes; a 16 GiB limit leaves it. Same bytes either way.
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let case = common::sphere(200_000, 0.01, 5);
    write_ply(Path::new(&d("in.ply")), &case.noisy);
    // A tiled run with one more option; whether it trimmed, and the cache
    // it saw.
    let run = |option: &str, value: &str, out: &str| {
        msdenoise(&[
            "denoise",
            &d("in.ply"),
            "-o",
            &d(out),
            "-q",
            "--k",
            "12",
            "--iterations",
            "1",
            "--out-of-core",
            option,
            value,
            "--report",
            &d(&format!("{out}.json")),
        ]);
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d(&format!("{out}.json"))).unwrap())
                .unwrap();
        (
            r["tiled"]["page_cache_trimmed"].as_bool().unwrap(),
            r["memory"]["peak_page_cache_bytes"].as_u64().unwrap(),
        )
    };
    let (trimmed_small, seen_small) = run("--page-cache", "16M", "small.ply");
    let (trimmed_large, seen_large) = run("--page-cache", "16G", "large.ply");
    assert!(trimmed_small && !trimmed_large);
    // By default the limit is the budget only inside a container with a
    // memory limit (it counts the cache); elsewhere files far below the
    // free memory keep their cache even when they outgrow a 16 MiB budget.
    let (trimmed_default, _) = run("--memory", "16M", "default.ply");
    let in_container = msdenoise::job::limits::cgroup_memory_limit().is_some();
    assert_eq!(trimmed_default, in_container);
    assert!(
        seen_small > 0 && seen_large > 0,
        "{seen_small} {seen_large}"
    );
    assert_eq!(
        std::fs::read(d("small.ply")).unwrap(),
        std::fs::read(d("large.ply")).unwrap()
    );
}
