//! Cost of each step and of a whole pass at k = 12, beside a bare k-NN query
//! pass over the same points (the floor any k-NN method pays).
//!
//! `cargo bench --bench pipeline` — figures are points per second
//! (criterion's "elem/s").

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use msdenoise::core::cluster::ModeSimilarity;
use msdenoise::core::filter::Trilateral;
use msdenoise::core::meanshift::MeanShift;
use msdenoise::core::neighbors::KnnGraph;
use msdenoise::core::range::{self, BandwidthSum};
use msdenoise::core::{self, Aabb, Clustering, Kernel, Params, Region, Settings};
use rayon::prelude::*;
use std::num::NonZeroUsize;

#[path = "../tests/common/mod.rs"]
mod common;

const K: usize = 12;

/// A noisy sphere in Morton order (the order the in-memory driver uses).
fn cloud(n: usize) -> (Vec<[f64; 3]>, Vec<u64>) {
    let case = common::sphere(n, 0.3 * (4.0 * std::f64::consts::PI / n as f64).sqrt(), 1);
    let b = Aabb::of(case.noisy.iter().copied()).unwrap();
    let mut pts = case.noisy;
    pts.sort_by_key(|p| core::morton_code(*p, &b));
    let ids = (0..n as u64).collect();
    (pts, ids)
}

/// Tree build and a k-NN query per point, nothing else.
fn bare_knn(pts: &[[f64; 3]], k: usize) -> f64 {
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(pts).unwrap();
    let k1 = NonZeroUsize::new(k + 1).unwrap();
    pts.par_iter()
        .map_init(
            || tree.create_scratch::<SquaredEuclidean<f64>>(),
            |s, p| {
                let r = tree
                    .query(p)
                    .nearest_n::<SquaredEuclidean<f64>>(k1)
                    .with_scratch(s)
                    .execute();
                r[k].distance
            },
        )
        .sum()
}

fn steps(c: &mut Criterion) {
    for n in [100_000usize, 1_000_000] {
        let (pts, ids) = cloud(n);
        let mut g = c.benchmark_group(format!("steps/{n}"));
        g.throughput(Throughput::Elements(n as u64));
        g.sample_size(if n > 200_000 { 10 } else { 20 });

        // k = 12: the paper's; k = 70: the default at noise 1.35 × spacing,
        // where the graph uses radius queries (see neighbors.rs).
        for k in [K, 70] {
            g.bench_function(BenchmarkId::new("knn_bare_kiddo", k), |b| {
                b.iter(|| bare_knn(&pts, k))
            });
            g.bench_function(BenchmarkId::new("step1_knn_graph", k), |b| {
                b.iter(|| KnnGraph::build(&pts, &ids, k))
            });
        }
        let graph = KnnGraph::build(&pts, &ids, K);
        g.bench_function(BenchmarkId::new("step1_range", K), |b| {
            b.iter(|| {
                let (r, s) = range::estimate_with_spacing(&pts, &graph);
                let bw = BandwidthSum::accumulate(&r, &graph, (0..n).into_par_iter()).bandwidth(K);
                (r, s, bw)
            })
        });
        let (ranges, spacing) = range::estimate_with_spacing(&pts, &graph);
        let bw = BandwidthSum::accumulate(&ranges, &graph, (0..n).into_par_iter()).bandwidth(K);
        let ms = MeanShift {
            kernel: Kernel::Gaussian,
            bandwidth: bw,
            max_steps: Params::default().max_shift_steps,
            epsilon: Params::default().shift_epsilon,
        };
        g.bench_function(BenchmarkId::new("step2_mean_shift", K), |b| {
            b.iter(|| ms.modes(&pts, &ranges, &graph))
        });
        let modes = ms.modes(&pts, &ranges, &graph);
        let sim = ModeSimilarity {
            clustering: Clustering::Pairwise,
            bandwidth: bw,
            radius: Params::default().mode_radius,
        };
        g.bench_function(BenchmarkId::new("step3_clustering", K), |b| {
            b.iter(|| sim.influence_regions(&modes, &spacing, &graph))
        });
        let regions = sim.influence_regions(&modes, &spacing, &graph);
        let normals: Vec<_> = modes.iter().map(|m| m.range.n).collect();
        let tri = Trilateral {
            spatial: 1.0,
            offset: 1.0,
            offset_floor: 0.0,
            curvature: bw.curvature,
        };
        g.bench_function(BenchmarkId::new("step4_trilateral", K), |b| {
            b.iter(|| tri.apply(&pts, &ranges, &normals, &graph, &regions, &spacing))
        });
        let settings = Settings::explicit(Params::default(), K, 1, 0.0);
        g.bench_function(BenchmarkId::new("whole_pass", K), |b| {
            b.iter(|| {
                let mut r = Region::new(pts.clone(), ids.clone(), n, None, K);
                r.estimate_range();
                let bw = settings.bandwidth(r.bandwidth_terms().bandwidth(K));
                r.filter_pass(&settings, bw, 0);
                r.positions
            })
        });
        g.finish();
    }
}

criterion_group!(benches, steps);
criterion_main!(benches);
