//! Ctrl-C and SIGTERM: exit code 130, no partial output, no temp files.

use crate::common;

use msdenoise::io;
use std::process::Command;
use std::time::{Duration, Instant};

fn noisy_sphere(n: usize) -> Vec<[f64; 3]> {
    common::sphere(n, 0.003, 8).noisy
}

fn interrupt(signal: &str, extra: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    let pts = noisy_sphere(400_000);
    common::write_cloud(&input, &pts);
    let output = dir.path().join("out.ply");
    let mut child = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(["denoise", "-q", "--k", "48", "--iterations", "8"])
        .args(extra)
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let start = Instant::now();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        assert!(start.elapsed() < Duration::from_secs(60), "did not stop");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(code, Some(130), "{signal}: exit code");
    let left: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(left, vec!["in.ply".to_string()], "{signal}: left behind");
    // The input is untouched.
    assert_eq!(io::read(&input).unwrap().positions(), &pts[..]);
}

#[test]
fn sigint_leaves_nothing_behind_and_exits_130() {
    interrupt("-INT", &[]);
}

#[test]
fn sigterm_during_an_out_of_core_run_removes_the_spill() {
    interrupt("-TERM", &["--out-of-core", "--tile-points", "20000"]);
}
