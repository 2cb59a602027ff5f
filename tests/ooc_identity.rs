//! The tiled engine against the in-memory path: bit-identical positions,
//! normals and segment labels for every point, the exactness the tiles and
//! their halos are built for (docs/out-of-core.md).

use crate::common;

use msdenoise::core::{self, Params, Silent};
use msdenoise::ooc::{self, Options, TempSpace};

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

#[test]
fn automatic_settings_spilled_to_disk() {
    // k, iterations and the noise estimate chosen from the data, over tiles;
    // bins, region states and per-point arrays in a temp dir that goes away.
    let case = common::cube(100_000, 0.006, 5);
    let params = Params::default();
    let mem = memory(&case.noisy, &params);
    let dir = tempfile::tempdir().unwrap();
    let options = Options {
        tile_points: Some(6_000),
        spill_dir: Some(dir.path().to_path_buf()),
        ..Options::default()
    };
    let t = pool(2).install(|| ooc::denoise_slice(&case.noisy, &params, &options).unwrap());
    assert!(t.report.noise_sweeps >= 1);
    assert!(t.report.bin_bytes_stored > 0 && t.report.temp_bytes_peak > 0);
    assert_same("auto, spilled", &mem, &t);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "temp files left behind"
    );
}

/// Noise above the spacing: the estimate grows k over several rounds, and
/// the tiled engine answers the rounds after a retake from the
/// neighbourhoods it copied out at the retake's larger k (a prefix at each
/// smaller k), in fewer sweeps over the bins than rounds.
#[test]
fn the_noise_estimate_retakes_the_same_in_tiles() {
    let case = common::cube(40_000, 0.02, 8);
    let params = Params {
        iterations: Some(1),
        ..Params::default()
    };
    let mem = memory(&case.noisy, &params);
    let e = mem.report.settings.noise.expect("an estimate");
    assert!(e.k > 2 * msdenoise::core::noise::START_K, "k {}", e.k);
    // At the default budget the retake's neighbourhoods are copied; at
    // 4 MiB they do not fit an eighth of it, and every sweep keeps terms.
    let mut sweeps = Vec::new();
    for memory in [Options::default().memory, 4 << 20] {
        let options = Options {
            tile_points: Some(4_000),
            memory,
            ..Options::default()
        };
        let t = pool(2).install(|| ooc::denoise_slice(&case.noisy, &params, &options).unwrap());
        assert!(
            t.report.noise_sweeps >= 2,
            "{} sweeps",
            t.report.noise_sweeps
        );
        assert_same(&format!("noise retaken, memory {memory}"), &mem, &t);
        sweeps.push(t.report.noise_sweeps);
    }
    assert!(
        sweeps[0] < sweeps[1],
        "sweeps {sweeps:?}: the copies saved none"
    );
}

/// A plate 4σ thick, σ 1.5 spacings: most noise samples see both faces, and
/// the automatic k is held to the faces' distance — the same terms (and
/// the same limit) from the tiles, at the default budget and at one where
/// every sweep keeps only the terms.
#[test]
fn a_thin_plate_limits_k_the_same_in_tiles() {
    use msdenoise::core::noise;
    let case = common::thin_plate(40_000, 0.0106, 4.0, 12);
    let params = Params {
        iterations: Some(1),
        ..Params::default()
    };
    let mem = memory(&case.noisy, &params);
    let e = mem.report.settings.noise.expect("an estimate");
    assert!(e.thin_share >= noise::THIN_SHARE, "{e:?}");
    let free = noise::noise_k(&e);
    let k = mem.report.settings.k;
    assert!(
        k == noise::thin_part_k(&e) && k < free * 3 / 4,
        "k {k} against {free}: {e:?}"
    );
    for memory in [Options::default().memory, 4 << 20] {
        let options = Options {
            tile_points: Some(5_000),
            memory,
            ..Options::default()
        };
        let t = pool(2).install(|| ooc::denoise_slice(&case.noisy, &params, &options).unwrap());
        assert_same(&format!("thin plate, memory {memory}"), &mem, &t);
    }
}

#[test]
fn tiles_smaller_than_the_knn_radius() {
    let case = common::plane(12_000, 0.003, 9);
    let params = Params {
        k: Some(16),
        iterations: Some(2),
        ..Params::default()
    };
    let mem = memory(&case.noisy, &params);
    let t = tiled(&case.noisy, &params, 10, 2);
    assert!(t.report.tiles > 1000, "{} tiles", t.report.tiles);
    assert_same("tiny tiles", &mem, &t);
}

/// Noise many spacings deep makes a slab, a volume to a k-NN ball, with a
/// fringe of points whose balls are a few times the typical one: the
/// tiles' first boxes leave some of their points unfinished, and what those
/// reach is much of the tile. Such a tile is built again from a wider box
/// rather than in fallback regions: the same bits as in memory.
#[test]
fn a_slab_of_deep_noise_widens_its_tiles() {
    let case = common::plane(160_000, 0.032, 4);
    let params = Params {
        k: Some(32),
        iterations: Some(2),
        ..Params::default()
    };
    let mem = memory(&case.noisy, &params);
    let t = tiled(&case.noisy, &params, 10_000, 2);
    assert_same("deep noise", &mem, &t);
    assert!(
        t.report.widened_tiles > 0,
        "no tile of {} widened ({} fallback regions)",
        t.report.tiles,
        t.report.fallback_regions
    );
}
/// A noisy plane of `n` points (`seed`) and `outliers` isolated points far
/// above it (`outlier_seed`), each with a huge k-NN radius.
fn plane_with_outliers(n: usize, seed: u64, outliers: usize, outlier_seed: u64) -> Vec<Vec3> {
    let mut pts = common::plane(n, 0.002, seed).noisy;
    let mut rng = common::Rng::new(outlier_seed);
    for _ in 0..outliers {
        pts.push([rng.uniform(), rng.uniform(), 0.2 + 0.5 * rng.uniform()]);
    }
    pts
}

#[test]
fn isolated_outliers_are_finished_in_small_fallback_regions() {
    let pts = plane_with_outliers(60_000, 3, 12, 77);
    let params = Params {
        k: Some(12),
        iterations: Some(2),
        ..Params::default()
    };
    let mem = memory(&pts, &params);
    let t = tiled(&pts, &params, 3_000, 2);
    assert_same("outliers", &mem, &t);
    assert!(t.report.fallback_regions > 0, "outliers need wider regions");
    // Only the outliers (and a few points next to them) are re-processed.
    assert!(
        t.report.reprocessed_points < 2_000,
        "{} re-processed",
        t.report.reprocessed_points
    );
}

/// A tile whose region is larger than the regions' whole share of the
/// budget is built as regions of its parts (Morton halves, the other half
/// among the halo), stored and rebuilt alike: the same bits as in memory,
/// and the regions' leases never held more than their share.
#[test]
fn a_tile_larger_than_the_budget_is_built_in_parts() {
    let pts = plane_with_outliers(40_000, 8, 8, 78);
    let params = Params {
        k: Some(12),
        iterations: Some(2),
        segment_labels: true,
        ..Params::default()
    };
    let mem = memory(&pts, &params);
    for (temp_space, threads) in [(TempSpace::Fast, 2), (TempSpace::Small, 1)] {
        let dir = tempfile::tempdir().unwrap();
        let options = Options {
            // Tiles of up to the whole cloud, at 8 MiB: the regions' share
            // holds a region of about 17 000 points at k = 12.
            tile_points: Some(40_000),
            memory: 8 << 20,
            spill_dir: Some(dir.path().to_path_buf()),
            temp_space,
            ..Options::default()
        };
        let t = pool(threads).install(|| ooc::denoise_slice(&pts, &params, &options).unwrap());
        let r = &t.report;
        let what = format!("{temp_space:?}, {threads} threads");
        // Every tile is split (the planner's bisection made one or two).
        assert!(r.tiles <= 2 && r.split_tiles == r.tiles, "{what}: {r:?}");
        assert!(r.regions >= 2 * r.tiles, "{what}: {} regions", r.regions);
        assert!(
            r.peak_region_memory_bytes <= r.region_memory_bytes,
            "{what}: leases held {} of {}",
            r.peak_region_memory_bytes,
            r.region_memory_bytes
        );
        assert_same(&what, &mem, &t);
    }
}

#[test]
fn a_small_temp_space_rebuilds_the_same_regions() {
    // Every sweep builds its regions again from the bins, fallback regions
    // for the outliers included, instead of reading them back, and estimates
    // the ranges instead of reading them: the same bits as in memory, and
    // neither region states nor ranges on disk.
    let pts = plane_with_outliers(40_000, 8, 8, 78);
    let params = Params {
        k: Some(12),
        iterations: Some(3),
        segment_labels: true,
        ..Params::default()
    };
    let mem = memory(&pts, &params);
    let run = |temp_space, threads, normals| {
        let dir = tempfile::tempdir().unwrap();
        let options = Options {
            tile_points: Some(3_000),
            spill_dir: Some(dir.path().to_path_buf()),
            temp_space,
            normals,
            ..Options::default()
        };
        pool(threads).install(|| ooc::denoise_slice(&pts, &params, &options).unwrap())
    };
    let fast = run(TempSpace::Fast, 2, true);
    for threads in [1, 2] {
        let small = run(TempSpace::Small, threads, true);
        assert_same(&format!("small, {threads} threads"), &mem, &small);
        let (s, f) = (&small.report, &fast.report);
        assert!(s.regions_rebuilt && !f.regions_rebuilt);
        assert!(s.fallback_regions > 0, "outliers need wider regions");
        // One hop wider: each sweep estimates the ranges it reads.
        assert!(s.halo_overhead > f.halo_overhead);
        assert!(
            s.temp_bytes_peak < f.temp_bytes_peak,
            "temp disk {} against {} stored",
            s.temp_bytes_peak,
            f.temp_bytes_peak
        );
    }
    // Without the output normals, no array of them either.
    let bare = run(TempSpace::Small, 2, false);
    assert!(bare.normals.is_empty());
    assert_eq!(bits(&bare.positions), bits(&mem.positions));
    assert_eq!(bare.labels, mem.labels);
    let with = run(TempSpace::Small, 2, true).report.temp_bytes_peak;
    assert!(bare.report.temp_bytes_peak < with);
}

#[test]
fn a_scene_denser_in_one_corner() {
    let mut rng = common::Rng::new(4);
    let mut pts: Vec<Vec3> = Vec::new();
    for i in 0..80_000 {
        // A quarter of the area holds most of the points.
        let (x, y) = if i % 4 != 0 {
            (0.25 * rng.uniform(), 0.25 * rng.uniform())
        } else {
            (rng.uniform(), rng.uniform())
        };
        let z = 0.05 * (6.0 * x).sin() * (5.0 * y).cos() + 0.002 * rng.gauss();
        pts.push([x, y, z]);
    }
    let params = Params {
        k: Some(8),
        iterations: Some(3),
        ..Params::default()
    };
    let mem = memory(&pts, &params);
    let t = tiled(&pts, &params, 5_000, 1);
    assert_same("dense corner", &mem, &t);
}

#[test]
fn other_methods_octree_and_non_finite_points() {
    use msdenoise::core::{Clustering, Method};
    let mut pts = common::sphere(15_000, 0.01, 8).noisy;
    pts[5] = [f64::NAN, 0.0, 0.0];
    pts[700] = [1.0, f64::INFINITY, 0.0];
    for (method, clustering) in [
        (Method::MeanShift, Clustering::Octree),
        (Method::Bilateral, Clustering::Pairwise),
        (Method::Trilateral, Clustering::Pairwise),
        (Method::Laplacian, Clustering::Pairwise),
    ] {
        for iterations in [Some(0), Some(2)] {
            let params = Params {
                method,
                clustering,
                k: Some(10),
                iterations,
                ..Params::default()
            };
            let mem = memory(&pts, &params);
            let t = tiled(&pts, &params, 1_500, 2);
            assert_same(
                &format!("{method:?} {clustering:?} {iterations:?}"),
                &mem,
                &t,
            );
            assert!(t.positions[5][0].is_nan() && t.positions[700][1].is_infinite());
        }
    }
    // Nothing finite at all, and nothing at all.
    let none = vec![[f64::NAN; 3]; 10];
    let mem = memory(&none, &Params::default());
    assert_same(
        "no finite point",
        &mem,
        &tiled(&none, &Params::default(), 100, 1),
    );
    let empty: Vec<Vec3> = Vec::new();
    let mem = memory(&empty, &Params::default());
    assert_same("empty", &mem, &tiled(&empty, &Params::default(), 100, 1));
}

/// Without segment labels (what the CLI asks for unless `--write-segment`)
/// both paths skip them and every other result stays the same.
#[test]
fn segment_labels_only_when_asked_for() {
    let case = common::cube(30_000, 0.005, 13);
    let params = Params {
        k: Some(16),
        iterations: Some(2),
        ..Params::default()
    };
    let without = Params {
        segment_labels: false,
        ..params.clone()
    };
    let mem = memory(&case.noisy, &params);
    let mem_without = memory(&case.noisy, &without);
    assert!(mem.labels.is_some() && mem_without.labels.is_none());
    assert_eq!(bits(&mem.positions), bits(&mem_without.positions));
    assert_eq!(bits(&mem.normals), bits(&mem_without.normals));
    let t = tiled(&case.noisy, &without, 5_000, 2);
    assert!(t.labels.is_none() && t.report.tiles > 1);
    assert_same("no labels", &mem_without, &t);
}

/// A thin plate, its two faces in one neighbourhood: from the second pass
/// on the side test keeps each point to its own face (core::sides), and the
/// tiles must make the same decisions for the points of their halos as
/// the whole cloud makes.
#[test]
fn thin_parts_split_the_same_in_tiles() {
    let case = common::thin_plate(40_000, 0.004, 6.0, 31);
    let params = Params {
        k: Some(40),
        iterations: Some(3),
        ..Params::default()
    };
    let mem = memory(&case.noisy, &params);
    let split: usize = mem.report.passes.iter().map(|p| p.thin_part_points).sum();
    assert!(split > 1_000, "only {split} neighbourhoods split");
    for threads in [1, 2] {
        let t = tiled(&case.noisy, &params, 3_000, threads);
        assert!(t.report.tiles >= 10, "{} tiles", t.report.tiles);
        assert_same(&format!("thin plate, threads={threads}"), &mem, &t);
    }
    // Each sweep refitting the ranges it estimates itself, as in memory.
    let options = Options {
        tile_points: Some(3_000),
        temp_space: TempSpace::Small,
        ..Options::default()
    };
    let t = pool(2).install(|| ooc::denoise_slice(&case.noisy, &params, &options).unwrap());
    assert_same("thin plate, small temp space", &mem, &t);
}
