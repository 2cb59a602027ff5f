//! Cost of the thin-part side test (`core::sides`) at k = 64, on the two
//! neighbourhoods it meets: a single noisy face (a sphere, the common case,
//! where no neighbourhood should split) and a thin slab (two noisy sheets
//! 6σ apart, where nearly every one splits). `find` is the test of steps
//! 2–4 (the mask) on its own, `refit_ranges` the one of step 1 (the test
//! and, where it splits, the refit), `pass` both as a pass in memory makes
//! them (the mask testing again only the refitted points).
//!
//! `cargo bench --bench sides` — figures are points per second
//! (criterion's "elem/s").

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use msdenoise::core::neighbors::KnnGraph;
use msdenoise::core::sides::{self, SideMask};
use msdenoise::core::{self, range, Aabb};

#[path = "../tests/common/mod.rs"]
mod common;

const K: usize = 64;

/// Points in Morton order (the order the in-memory driver uses).
fn morton(mut pts: Vec<[f64; 3]>) -> Vec<[f64; 3]> {
    let b = Aabb::of(pts.iter().copied()).unwrap();
    pts.sort_by_key(|p| core::morton_code(*p, &b));
    pts
}

/// A unit sphere with noise 1.3 × spacing (fandisk at σ = 0.5 %: 1.32).
fn sphere(n: usize) -> Vec<[f64; 3]> {
    let spacing = (4.0 * std::f64::consts::PI / n as f64).sqrt();
    morton(common::sphere(n, 1.3 * spacing, 1).noisy)
}

/// Two unit squares 6σ apart along z, noise σ = 1.3 × spacing.
fn slab(n: usize) -> Vec<[f64; 3]> {
    let sigma = 1.3 / (n as f64 / 2.0).sqrt();
    let mut pts = common::plane(n / 2, sigma, 2).noisy;
    let upper = common::plane(n - n / 2, sigma, 3).noisy;
    pts.extend(upper.into_iter().map(|p| [p[0], p[1], p[2] + 6.0 * sigma]));
    morton(pts)
}

fn side_test(c: &mut Criterion) {
    let n = 100_000usize;
    for (name, pts) in [("sphere", sphere(n)), ("slab", slab(n))] {
        let ids: Vec<u64> = (0..n as u64).collect();
        let graph = KnnGraph::build(&pts, &ids, K);
        let (ranges, _) = range::estimate_with_spacing(&pts, &graph);
        let mut g = c.benchmark_group(format!("sides/{name}/{n}"));
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(20);
        g.bench_function(BenchmarkId::new("find", K), |b| {
            b.iter(|| SideMask::find(&pts, &ranges, &graph, pts.len()).map(|m| m.count()))
        });
        g.bench_function(BenchmarkId::new("refit_ranges", K), |b| {
            b.iter(|| {
                let mut r = ranges.clone();
                sides::refit_ranges(&pts, &graph, &mut r, pts.len());
                r
            })
        });
        g.bench_function(BenchmarkId::new("pass", K), |b| {
            b.iter(|| {
                let mut r = ranges.clone();
                let refitted = sides::refit_ranges(&pts, &graph, &mut r, pts.len());
                SideMask::find_refitted(&pts, &r, &graph, &refitted, pts.len()).map(|m| m.count())
            })
        });
        g.finish();
    }
}

criterion_group!(benches, side_test);
criterion_main!(benches);
