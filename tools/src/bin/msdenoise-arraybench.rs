//! Times the library's array entry, `job::points::denoise_points`, on a
//! file's points in this process (the file read once, untimed): the Rust
//! side of `tools/python_overhead.sh`, which times the Python package's
//! `msdenoise.denoise` on the same points beside it. Defaults, all cores.
//!
//!   msdenoise-arraybench INPUT RUNS
//!
//! Prints the seconds of each run, one a line, after one untimed warm-up.

use anyhow::{bail, Context, Result};
use msdenoise::job::{points, Job};
use msdenoise::progress::Silent;
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, runs] = args.as_slice() else {
        bail!("usage: msdenoise-arraybench INPUT RUNS");
    };
    let runs: usize = runs.parse().context("RUNS: a number of runs")?;
    let set = msdenoise::io::read(&PathBuf::from(input))?;
    let positions = set.positions().to_vec();
    // The job the Python package makes for `msdenoise.denoise(xyz)`.
    let job = Job::new("<array>", "<array>");
    points::denoise_points(&positions, None, &job, &Silent)?;
    for _ in 0..runs {
        let t = Instant::now();
        let out = points::denoise_points(&positions, None, &job, &Silent)?;
        println!("{}", t.elapsed().as_secs_f64());
        drop(out);
    }
    Ok(())
}
