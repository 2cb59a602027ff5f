//! LAZ through the out-of-core engine: the same points as in memory, and a
//! damaged file is an error there too.

use crate::common;

use msdenoise::io::{self, ExtraFields, PointSet};
use std::process::Command;

/// A noisy unit sphere away from the origin (LAS coordinates with an offset).
fn cloud(n: usize) -> Vec<[f64; 3]> {
    common::sphere(n, 0.002, 5)
        .noisy
        .into_iter()
        .map(|p| [p[0] + 100.0, p[1] + 200.0, p[2]])
        .collect()
}

fn run(args: &[&dyn AsRef<std::ffi::OsStr>]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(args.iter().map(|a| a.as_ref()))
        .output()
        .unwrap()
}

#[test]
fn laz_out_of_core_equals_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.laz");
    let pts = cloud(30_000);
    let mut set = PointSet::from_positions(pts.clone());
    set.set_scalar(
        "intensity",
        (0..pts.len()).map(|i| (i % 1000) as f64).collect(),
    )
    .unwrap();
    io::write(&input, &set, &pts, &ExtraFields::default()).unwrap();
    let a = dir.path().join("a.laz");
    let b = dir.path().join("b.laz");
    let o = run(&[
        &"denoise",
        &"-q",
        &"--k",
        &"16",
        &"--iterations",
        &"2",
        &input,
        &"-o",
        &a,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&[
        &"denoise",
        &"-q",
        &"--k",
        &"16",
        &"--iterations",
        &"2",
        &"--out-of-core",
        &"--tile-points",
        &"4000",
        &input,
        &"-o",
        &b,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (ra, rb) = (io::read(&a).unwrap(), io::read(&b).unwrap());
    assert_eq!(ra.positions(), rb.positions());
    assert_eq!(ra.scalar("intensity"), rb.scalar("intensity"));
    assert_ne!(ra.positions(), &pts[..]);
}

#[test]
fn damaged_laz_is_an_error_out_of_core_too() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.laz");
    let pts = cloud(20_000);
    common::write_cloud(&input, &pts);
    let mut bytes = std::fs::read(&input).unwrap();
    let cut = bytes.len() * 2 / 3;
    bytes.truncate(cut);
    std::fs::write(&input, &bytes).unwrap();
    let out = dir.path().join("out.laz");
    let o = run(&[&"denoise", &"-q", &"--out-of-core", &input, &"-o", &out]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("in.laz") && !err.contains("panicked"), "{err}");
    assert!(!out.exists());
}
