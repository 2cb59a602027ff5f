//! `MSDENOISE_ISA=baseline` end to end: the CLI's output with the baseline
//! kernels is byte for byte the one with the best instruction set this CPU
//! runs (AVX2 on x86-64), in memory and out of core, normals, segments and
//! displacements included. The kernels' unit tests compare each kernel on
//! every instruction set; this compares whole runs of the default build.

use crate::common;
use msdenoise::core::simd::Isa;
use std::path::Path;
use std::process::Command;

/// Runs `msdenoise denoise` on `input` into `output` with `extra`
/// arguments, `isa` = `Some("baseline")` forcing the baseline kernels.
fn denoise(input: &Path, output: &Path, extra: &[&str], isa: Option<&str>) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    cmd.args(["denoise", "-q"])
        .args(["--write-normal", "--write-segment", "--write-displacement"])
        .args(extra)
        .arg(input)
        .arg("-o")
        .arg(output)
        .env("RAYON_NUM_THREADS", "2")
        .env_remove("MSDENOISE_ISA");
    if let Some(isa) = isa {
        cmd.env("MSDENOISE_ISA", isa);
    }
    let o = cmd.output().expect("could not run msdenoise");
    assert!(
        o.status.success(),
        "msdenoise {extra:?} (MSDENOISE_ISA={isa:?}) failed ({:?}):\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn baseline_and_best_isa_write_the_same_bytes() {
    let isas = Isa::available();
    assert!(
        isas.len() > 1,
        "this CPU runs no instruction set beyond the baseline ({isas:?}): \
         forcing MSDENOISE_ISA=baseline would compare the baseline with itself, \
         so this test cannot check anything here"
    );
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.ply");
    common::write_cloud(&input, &common::cube(20_000, 0.005, 31).noisy);
    for (path, extra) in [
        ("in-memory", &[][..]),
        (
            "out-of-core",
            &["--out-of-core", "--tile-points", "4000"][..],
        ),
    ] {
        let best = dir.path().join(format!("{path}-best.ply"));
        let baseline = dir.path().join(format!("{path}-baseline.ply"));
        denoise(&input, &best, extra, None);
        denoise(&input, &baseline, extra, Some("baseline"));
        let (a, b) = (
            std::fs::read(&best).unwrap(),
            std::fs::read(&baseline).unwrap(),
        );
        assert!(a.len() > 20_000 * 24, "{path}: output of {} bytes", a.len());
        assert!(
            a == b,
            "{path}: the output with MSDENOISE_ISA=baseline differs from the one with {:?} \
             (first difference at byte {:?})",
            isas.last().unwrap(),
            a.iter().zip(&b).position(|(x, y)| x != y)
        );
    }
}
