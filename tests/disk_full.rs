//! A full disk while writing the output or spilling bins: an error naming
//! the file, exit code 1, nothing partial left behind, the input untouched.
//!
//! The disk fills up by the child's file-size limit (`RLIMIT_FSIZE`): a
//! write past it fails with EFBIG ("File too large") where a full disk fails
//! with ENOSPC, through the same write calls and error paths. It needs no
//! mount and no privilege, so the test runs everywhere (a small tmpfs needed
//! root and a mount, and had to skip without them). The kernel also sends
//! SIGXFSZ on such a write, which kills by default; the child ignores it,
//! and an ignored signal stays ignored across exec.

use crate::common;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

/// The largest file the child may write: far less than the output or the
/// spilled bins of [`INPUT_POINTS`] points.
const FILE_SIZE_LIMIT: u64 = 64 << 10;

/// ~480 KB as binary PLY (x, y, z doubles), ~7× the limit.
const INPUT_POINTS: usize = 20_000;

/// Runs `msdenoise denoise` with `args` under the file-size limit.
fn denoise_with_limit(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    cmd.args(["denoise", "-q", "--k", "12", "--iterations", "1"]);
    for a in args {
        cmd.arg(a);
    }
    cmd.env("RAYON_NUM_THREADS", "2");
    // SAFETY: between fork and exec the closure only makes two system calls
    // (no allocation, no lock), which is what `pre_exec` allows.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: FILE_SIZE_LIMIT as libc::rlim_t,
                rlim_max: FILE_SIZE_LIMIT as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::signal(libc::SIGXFSZ, libc::SIG_IGN) == libc::SIG_ERR {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.output().expect("could not run msdenoise")
}

/// Asserts the run failed on a write past the limit (so the limit did bite)
/// with an error, exit code 1, naming `file`; returns stderr.
#[track_caller]
fn assert_file_too_large(o: &Output, file: &str) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(1),
        "expected exit code 1, got {:?}; stderr:\n{err}",
        o.status
    );
    assert!(!err.contains("panicked"), "a panic, not an error:\n{err}");
    // EFBIG's message: the write failed on the limit, not on anything else.
    assert!(
        err.contains("File too large"),
        "not the file-size limit:\n{err}"
    );
    assert!(err.contains(file), "the error does not name {file}:\n{err}");
    err
}

/// Sorted names in `dir`.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn input_cloud(dir: &Path) -> (std::path::PathBuf, Vec<u8>) {
    let input = dir.join("in.ply");
    common::write_cloud(&input, &common::plane(INPUT_POINTS, 0.002, 5).noisy);
    let bytes = std::fs::read(&input).unwrap();
    assert!(bytes.len() as u64 > 4 * FILE_SIZE_LIMIT);
    (input, bytes)
}

#[test]
fn a_full_disk_while_writing_the_output_is_an_error_with_nothing_left() {
    let work = tempfile::tempdir().unwrap();
    let (input, original) = input_cloud(work.path());
    let out = work.path().join("out.ply");
    let o = denoise_with_limit(&[&input, &"-o", &out]);
    assert_file_too_large(&o, "out.ply");
    assert_eq!(entries(work.path()), ["in.ply"], "left behind");
    assert_eq!(std::fs::read(&input).unwrap(), original, "input changed");
}

#[test]
fn a_full_disk_while_spilling_bins_is_an_error_with_nothing_left() {
    let work = tempfile::tempdir().unwrap();
    let (input, original) = input_cloud(work.path());
    let spill = work.path().join("spill");
    std::fs::create_dir(&spill).unwrap();
    let out = work.path().join("out.ply");
    let o = denoise_with_limit(&[
        &"--out-of-core",
        &"--tile-points",
        &"2000",
        &"--tmp-dir",
        &spill,
        &input,
        &"-o",
        &out,
    ]);
    // The bins are spilled before anything else is written: the error is
    // theirs, in the spill directory.
    assert_file_too_large(&o, &spill.to_string_lossy());
    assert_eq!(entries(&spill), Vec::<String>::new(), "spill left behind");
    assert_eq!(entries(work.path()), ["in.ply", "spill"], "left behind");
    assert_eq!(std::fs::read(&input).unwrap(), original, "input changed");
}
