//! The tiled engine against the in-memory path on the same cloud and the
//! same (automatic) settings: `ooc::denoise_slice` with tiles sized from the
//! default 1 GiB budget, state kept in memory (no spill directory, so the
//! figure is the engine's own cost: halo, completeness, fallback regions,
//! state encoding and compression), beside `core::denoise`.
//!
//! `cargo bench --bench ooc` — points per second (criterion's "elem/s"),
//! then one line per size with the ratio of the two means, the figure the
//! out-of-core target is stated in (tiled ≥ 70 % of in memory). A few
//! minutes on 2 cores.
//!
//! The cloud is a small airborne scene in scan-line order: rolling terrain
//! with gable-roofed blocks, vertical noise, one isolated outlier in 20 000
//! (the shape `msdenoise-lidar` writes, without its file format).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use msdenoise::core::{self, Params};
use msdenoise::ooc::{self, Options};

#[path = "../tests/common/mod.rs"]
mod common;

type Vec3 = [f64; 3];

/// `n` points at about 10 per m², in scan lines of ~300 points.
fn scene(n: usize) -> Vec<Vec3> {
    let mut rng = common::Rng::new(7);
    let side = (n as f64 / 10.0).sqrt();
    let lines = (n / 300).max(1);
    let per_line = n.div_ceil(lines);
    (0..n)
        .map(|i| {
            let (line, j) = (i / per_line, i % per_line);
            let y = (line as f64 + rng.uniform()) * side / lines as f64;
            let x = (j as f64 + rng.uniform()) * side / per_line as f64;
            let ground = 3.0 * (x / 40.0).sin() * (y / 55.0).cos();
            // Blocks of 30 m with a 16 m square house whose gable runs along x.
            let (bx, by) = (x.rem_euclid(30.0), y.rem_euclid(30.0));
            let roof = if (7.0..23.0).contains(&bx) && (7.0..23.0).contains(&by) {
                8.0 - 0.4 * (by - 15.0).abs()
            } else {
                0.0
            };
            let outlier = if i % 20_000 == 17 { 60.0 } else { 0.0 };
            [x, y, ground + roof + outlier + 0.05 * rng.gauss()]
        })
        .collect()
}

fn mean_ns(group: &str, name: &str) -> Option<f64> {
    let dir = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into());
    let path = format!("{dir}/criterion/{group}/{name}/new/estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["mean"]["point_estimate"].as_f64()
}

fn tiled_vs_memory(c: &mut Criterion) {
    let params = Params::default();
    let options = Options::default();
    let sizes = [100_000usize, 1_000_000];
    for &n in &sizes {
        let pts = scene(n);
        let group = format!("ooc/{n}");
        let mut g = c.benchmark_group(&group);
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(10);
        g.bench_function(BenchmarkId::from_parameter("in_memory"), |b| {
            b.iter(|| core::denoise(&pts, &params, &core::Silent).unwrap())
        });
        g.bench_function(BenchmarkId::from_parameter("tiled"), |b| {
            b.iter(|| ooc::denoise_slice(&pts, &params, &options).unwrap())
        });
        g.finish();
        let t = ooc::denoise_slice(&pts, &params, &options).unwrap();
        if let (Some(mem), Some(tiled)) = (
            mean_ns(&format!("ooc_{n}"), "in_memory"),
            mean_ns(&format!("ooc_{n}"), "tiled"),
        ) {
            println!(
                "ooc/{n}: tiled {:.0} pts/s, in memory {:.0} pts/s, ratio {:.2} \
                 ({} tiles, {} regions, halo overhead {:.1} %)",
                n as f64 / (tiled * 1e-9),
                n as f64 / (mem * 1e-9),
                mem / tiled,
                t.report.tiles,
                t.report.regions,
                100.0 * t.report.halo_overhead
            );
        }
    }
}

criterion_group!(benches, tiled_vs_memory);
criterion_main!(benches);
