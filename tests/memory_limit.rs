//! The budget holds under a system limit: the CLI run under `RLIMIT_DATA`
//! (what `prlimit --data` sets) with the default `--memory 1G` lowers its
//! budget to fit, says so, finishes within the limit and writes the bytes
//! an unlimited run writes. The case is dense for its size (noise about
//! one spacing: k near 50), so that the regions and their halos, not the
//! points alone, are what must fit.

use crate::common;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Output};

/// The data limit of the constrained run.
const DATA_LIMIT: u64 = 160 << 20;

fn denoise(input: &Path, output: &Path, report: &Path, limit: Option<u64>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    cmd.args(["denoise", "-q"])
        .arg(input)
        .arg("-o")
        .arg(output)
        .arg("--report")
        .arg(report)
        .env("RAYON_NUM_THREADS", "2");
    if let Some(bytes) = limit {
        // SAFETY: between fork and exec the closure makes one system call
        // (no allocation, no lock), which is what `pre_exec` allows.
        unsafe {
            cmd.pre_exec(move || {
                let l = libc::rlimit {
                    rlim_cur: bytes as libc::rlim_t,
                    rlim_max: bytes as libc::rlim_t,
                };
                if libc::setrlimit(libc::RLIMIT_DATA, &l) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    cmd.output().expect("could not run msdenoise")
}

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn a_data_limit_lowers_the_budget_and_the_run_fits_it() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("dense.ply");
    common::write_cloud(&input, &common::sphere(200_000, 0.011, 5).noisy);
    let d = |n: &str| dir.path().join(n);

    let free = denoise(&input, &d("free.ply"), &d("free.json"), None);
    assert!(
        free.status.success(),
        "{}",
        String::from_utf8_lossy(&free.stderr)
    );
    let k = report(&d("free.json"))["settings"]["k"].as_u64().unwrap();
    assert!(k >= 40, "the case is meant to be dense: k = {k}");

    let held = denoise(&input, &d("held.ply"), &d("held.json"), Some(DATA_LIMIT));
    let stderr = String::from_utf8_lossy(&held.stderr);
    assert!(held.status.success(), "under the limit: {stderr}");
    assert!(
        stderr.contains("memory budget lowered") && stderr.contains("RLIMIT_DATA"),
        "{stderr}"
    );
    let r = report(&d("held.json"));
    let budget = r["memory_budget_bytes"].as_u64().unwrap();
    assert!(budget < DATA_LIMIT, "budget {budget}");
    assert_eq!(r["engine"], "tiled");
    assert!(r["memory_limit"]["bytes"].as_u64() == Some(DATA_LIMIT));
    let peak = r["memory"]["peak_rss_anon_bytes"].as_u64().unwrap();
    assert!(
        peak <= DATA_LIMIT,
        "peak anonymous {peak} over the limit {DATA_LIMIT}"
    );
    assert!(
        std::fs::read(d("free.ply")).unwrap() == std::fs::read(d("held.ply")).unwrap(),
        "the limited run wrote other bytes"
    );
}

/// With an automatic k the in-memory path's cost is not known until the
/// noise estimate: a cloud that fits the budget at the k its data selects
/// runs in memory, one that does not goes to the tiled engine, and both
/// write what a run with a budget to spare writes.
#[test]
fn the_path_follows_the_k_the_data_selects() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    // 20 000 points: 12 MiB holds them at k = 24 (544 bytes a point), not
    // at k near 64 (796).
    for (name, cloud, engine) in [
        ("light", common::sphere(20_000, 0.002, 7).noisy, "in-memory"),
        ("dense", common::sphere(20_000, 0.033, 7).noisy, "tiled"),
    ] {
        let input = d(&format!("{name}.ply"));
        common::write_cloud(&input, &cloud);
        let run = |out: &str, memory: &str| {
            let o = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
                .args(["denoise", "-q", "--memory", memory])
                .arg(&input)
                .arg("-o")
                .arg(d(out))
                .arg("--report")
                .arg(d("r.json"))
                .env("RAYON_NUM_THREADS", "2")
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            report(&d("r.json"))
        };
        let r = run("small.ply", "12M");
        assert_eq!(r["engine"], engine, "{name}: k = {}", r["settings"]["k"]);
        let big = run("big.ply", "4G");
        assert_eq!(big["engine"], "in-memory");
        assert!(
            std::fs::read(d("small.ply")).unwrap() == std::fs::read(d("big.ply")).unwrap(),
            "{name}"
        );
    }
}
