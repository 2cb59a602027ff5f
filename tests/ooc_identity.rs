//! The tiled engine against the in-memory path: bit-identical positions,
//! normals and segment labels for every point (DESIGN §3, invariant 1).

mod common;

use msdenoise::core::{self, Params, Silent};
use msdenoise::ooc::{self, Options};

type Vec3 = [f64; 3];

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn bits(v: &[Vec3]) -> Vec<[u64; 3]> {
    v.iter().map(|p| p.map(f64::to_bits)).collect()
}

/// Asserts the tiled result equals the in-memory one, point by point.
fn assert_same(what: &str, mem: &core::Denoised, tiled: &ooc::Tiled) {
    assert_eq!(mem.positions.len(), tiled.positions.len(), "{what}: count");
    let (a, b) = (bits(&mem.positions), bits(&tiled.positions));
    let diff = (0..a.len()).filter(|&i| a[i] != b[i]).count();
    let first = (0..a.len()).find(|&i| a[i] != b[i]);
    assert_eq!(diff, 0, "{what}: {diff} positions differ, first {first:?}");
    let (a, b) = (bits(&mem.normals), bits(&tiled.normals));
    let diff = (0..a.len()).filter(|&i| a[i] != b[i]).count();
    assert_eq!(diff, 0, "{what}: {diff} normals differ");
    match (&mem.labels, &tiled.labels) {
        (Some(a), Some(b)) => {
            let diff = (0..a.len()).filter(|&i| a[i] != b[i]).count();
            let first = (0..a.len()).find(|&i| a[i] != b[i]);
            assert_eq!(
                diff,
                0,
                "{what}: {diff} labels differ, first {first:?} ({:?})",
                first.map(|i| (a[i], b[i]))
            );
        }
        (None, None) => {}
        _ => panic!("{what}: labels present in one result only"),
    }
    assert_eq!(mem.report.settings.k, tiled.settings.k, "{what}: k");
    assert_eq!(
        mem.report.settings.iterations, tiled.settings.iterations,
        "{what}: iterations"
    );
    assert_eq!(
        mem.report.settings.noise, tiled.settings.noise,
        "{what}: noise"
    );
}

fn tiled(points: &[Vec3], params: &Params, tile: u64, threads: usize) -> ooc::Tiled {
    let options = Options {
        tile_points: Some(tile),
        ..Options::default()
    };
    pool(threads).install(|| ooc::denoise_slice(points, params, &options).unwrap())
}

fn memory(points: &[Vec3], params: &Params) -> core::Denoised {
    pool(2).install(|| core::denoise(points, params, &Silent).unwrap())
}

#[test]
fn small_tiles_k_iterations_threads() {
    let case = common::sphere(100_000, 0.004, 21);
    for (k, iterations) in [(8, 1), (16, 3), (8, 3), (16, 1)] {
        let params = Params {
            k: Some(k),
            iterations: Some(iterations),
            ..Params::default()
        };
        let mem = memory(&case.noisy, &params);
        for threads in [1, 2] {
            let t = tiled(&case.noisy, &params, 4_000, threads);
            assert!(t.report.tiles >= 25, "{} tiles", t.report.tiles);
            assert_same(
                &format!("k={k} it={iterations} threads={threads}"),
                &mem,
                &t,
            );
            eprintln!(
                "k={k} it={iterations} thr={threads}: tiles {} regions {} reprocessed {} overhead {:.3}",
                t.report.tiles, t.report.regions, t.report.reprocessed_points, t.report.halo_overhead
            );
        }
    }
}
