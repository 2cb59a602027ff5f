//! Disk full while writing the output or spilling bins: a clear error, a
//! non-zero exit, nothing partial left. Needs a small filesystem: the test
//! mounts a 256 KiB tmpfs, which takes root (CI runs as root); elsewhere it
//! says so and skips.

use crate::common;

use msdenoise::io;
use std::path::{Path, PathBuf};
use std::process::Command;

struct TinyFs(PathBuf);

impl TinyFs {
    fn mount(at: &Path) -> Option<TinyFs> {
        std::fs::create_dir_all(at).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
            .arg(at)
            .status()
            .ok()?
            .success();
        ok.then(|| TinyFs(at.to_path_buf()))
    }
}

impl Drop for TinyFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn cloud(n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|i| {
            let (a, b) = ((i % 300) as f64 / 300.0, (i / 300) as f64 / 300.0);
            [a, b, 0.001 * ((i * 7919) % 1000) as f64 / 1000.0]
        })
        .collect()
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_full_disk_is_an_error_with_nothing_left_behind() {
    let work = tempfile::tempdir().unwrap();
    let Some(fs) = TinyFs::mount(&work.path().join("tiny")) else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let input = work.path().join("in.ply");
    let pts = cloud(30_000); // ~720 KB as binary PLY: more than the disk holds
    common::write_cloud(&input, &pts);

    // The output does not fit.
    let out = fs.0.join("out.ply");
    let o = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(["denoise", "-q", "--k", "12", "--iterations", "1"])
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("out.ply") && !err.contains("panicked"),
        "{err}"
    );
    assert!(
        entries(&fs.0).is_empty(),
        "left on the full disk: {:?}",
        entries(&fs.0)
    );

    // The spill does not fit (the output goes elsewhere).
    let out = work.path().join("out2.ply");
    let o = Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args([
            "denoise",
            "-q",
            "--k",
            "12",
            "--iterations",
            "1",
            "--out-of-core",
            "--tile-points",
            "2000",
        ])
        .arg("--tmp-dir")
        .arg(&fs.0)
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    if o.status.success() {
        // The engine kept its bins in memory: nothing was spilled, so
        // nothing could fill the disk. Then the output must be complete.
        assert_eq!(io::read(&out).unwrap().len(), pts.len());
    } else {
        assert!(!err.contains("panicked"), "{err}");
        assert!(
            err.to_lowercase().contains("space") || err.contains(&*fs.0.to_string_lossy()),
            "{err}"
        );
        assert!(!out.exists());
    }
    assert!(
        entries(&fs.0).is_empty(),
        "left on the full disk: {:?}",
        entries(&fs.0)
    );
    assert_eq!(entries(work.path()), {
        let mut v = vec!["in.ply".to_string(), "tiny".to_string()];
        if out.exists() {
            v.push("out2.ply".into());
        }
        v.sort();
        v
    });
}
