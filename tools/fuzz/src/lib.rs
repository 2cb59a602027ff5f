//! Fuzz checks for msdenoise, called by the targets in `fuzz_targets/`.
//!
//! - [`check_io`]: the bytes as a `.ply` / `.xyz` / `.las` file through
//!   `msdenoise::io::read` (which takes a path: the bytes go to a file in a
//!   per-process temporary directory); whatever is accepted must also be
//!   readable by name ([`msdenoise::io::PointSet::scalar`]) and, written
//!   back in the same format, read again with the same count and positions.
//! - [`check_core`]: `msdenoise::core::denoise` on points decoded from the
//!   bytes ([`decode`]): no panic, one output per input, non-finite inputs
//!   unmoved, finite outputs.
//!
//! Any violated property panics, which libFuzzer reports as a crash.

pub mod decode;

use msdenoise::io::{self, ExtraFields};
use std::path::PathBuf;
use std::sync::OnceLock;

/// A directory for this process's files (under `$TMPDIR`).
fn work_dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("msdenoise-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("cannot create the fuzz work directory");
        d
    })
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Reads `data` as a file with extension `ext`; checks a same-format write
/// back of what was read.
pub fn check_io(ext: &str, data: &[u8]) {
    let dir = work_dir();
    let input = dir.join(format!("in.{ext}"));
    std::fs::write(&input, data).expect("cannot write the input file");
    let Ok(set) = io::read(&input) else {
        return;
    };
    for name in set.scalar_names() {
        if let Some(v) = set.scalar(&name) {
            assert_eq!(v.len(), set.len(), "scalar {name}");
        }
    }
    let output = dir.join(format!("out.{ext}"));
    if io::write(&output, &set, set.positions(), &ExtraFields::default()).is_err() {
        return;
    }
    let again = match io::read(&output) {
        Ok(s) => s,
        Err(e) => panic!("msdenoise cannot read back its own output: {e}"),
    };
    assert_eq!(
        again.len(),
        set.len(),
        "point count changed by a write back"
    );
    for (i, (p, q)) in set.positions().iter().zip(again.positions()).enumerate() {
        assert!(
            (0..3).all(|a| same(p[a], q[a])),
            "point {i}: {p:?} written back as {q:?}"
        );
    }
    let _ = std::fs::remove_file(&output);
}

/// Denoises the point set decoded from `data` and checks the result.
pub fn check_core(data: &[u8]) {
    if let Some(case) = decode::decode(data) {
        if let Err(e) = decode::check(&case) {
            panic!("{e}\nparams: {:?}\npoints: {:?}", case.params, case.points);
        }
    }
}
