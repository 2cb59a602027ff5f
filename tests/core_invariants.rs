//! Invariants of the core: determinism across threads, tiles with halos
//! giving the whole-cloud result, motion along the filtered normal only.
#![allow(clippy::needless_range_loop)] // point-index loops compare several arrays

use crate::common;

use msdenoise::core::geom::{self, Vec3};
use msdenoise::core::range::Bandwidth;
use msdenoise::core::{self, Aabb, Method, Params, Region, Settings, Silent};

fn run(points: &[Vec3], params: &Params, threads: usize) -> core::Denoised {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| core::denoise(points, params, &Silent).unwrap())
}

#[test]
fn one_and_two_threads_give_identical_bits() {
    let case = common::cube(30_000, 0.004, 7);
    for method in [
        Method::MeanShift,
        Method::Bilateral,
        Method::Trilateral,
        Method::Laplacian,
    ] {
        let params = Params {
            method,
            ..Params::default()
        };
        let a = run(&case.noisy, &params, 1);
        let b = run(&case.noisy, &params, 2);
        let bits = |v: &[Vec3]| {
            v.iter()
                .flat_map(|p| p.map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a.positions), bits(&b.positions), "{method:?}");
        assert_eq!(bits(&a.normals), bits(&b.normals), "{method:?}");
        assert_eq!(a.labels, b.labels, "{method:?}");
    }
}

/// Runs a region through `settings.iterations` passes, with the given
/// bandwidth per pass or (None) the region's own automatic one; returns the
/// bandwidths used.
fn run_region(
    region: &mut Region,
    settings: &Settings,
    given: Option<&[Bandwidth]>,
) -> Vec<Bandwidth> {
    let mut used = Vec::new();
    for pass in 0..settings.iterations {
        region.estimate_range();
        let bw = match given {
            Some(b) => b[pass],
            None => settings.bandwidth(region.bandwidth_terms().bandwidth(settings.k)),
        };
        region.filter_pass(settings, bw, pass);
        used.push(bw);
    }
    used
}

#[test]
fn an_interior_subset_with_a_large_halo_gives_the_whole_cloud_result() {
    let case = common::sphere(40_000, 0.01, 3);
    let ids: Vec<u64> = (0..case.noisy.len() as u64).collect();
    for (k, iterations) in [(8, 1), (16, 3)] {
        let settings = Settings::explicit(Params::default(), k, iterations, 0.01);
        let mut whole = Region::new(case.noisy.clone(), ids.clone(), ids.len(), None, k);
        let bandwidths = run_region(&mut whole, &settings, None);

        // A tile: the interior box, and the points of a larger box as halo
        // (in a scrambled order, interior first).
        let interior_box = Aabb {
            min: [-0.3, -0.2, 0.0],
            max: [0.4, 0.5, 1.2],
        };
        let loaded = Aabb {
            min: [-0.9, -0.8, -0.6],
            max: [1.0, 1.1, 1.8],
        };
        let inside = |b: &Aabb, p: &Vec3| (0..3).all(|a| p[a] >= b.min[a] && p[a] < b.max[a]);
        let mut interior: Vec<usize> = (0..ids.len())
            .filter(|&i| inside(&interior_box, &case.noisy[i]))
            .collect();
        let mut halo: Vec<usize> = (0..ids.len())
            .filter(|&i| inside(&loaded, &case.noisy[i]) && !inside(&interior_box, &case.noisy[i]))
            .collect();
        interior.reverse();
        halo.sort_by_key(|&i| (i * 7919) % 10007);
        let order: Vec<usize> = interior.iter().chain(&halo).copied().collect();
        let mut tile = Region::new(
            order.iter().map(|&i| case.noisy[i]).collect(),
            order.iter().map(|&i| i as u64).collect(),
            interior.len(),
            Some(loaded),
            k,
        );
        run_region(&mut tile, &settings, Some(&bandwidths));

        let complete = tile.complete();
        let incomplete = (0..interior.len()).filter(|&i| !complete[i]).count();
        assert_eq!(
            incomplete, 0,
            "k={k} it={iterations}: halo too small for {incomplete} points"
        );
        let whole_labels = whole.labels.as_ref().unwrap();
        let tile_labels = tile.labels.as_ref().unwrap();
        for (local, &i) in interior.iter().enumerate() {
            assert_eq!(
                tile.positions[local].map(f64::to_bits),
                whole.positions[i].map(f64::to_bits),
                "k={k} it={iterations}: point {i}"
            );
            assert_eq!(
                tile.normals[local].map(f64::to_bits),
                whole.normals[i].map(f64::to_bits)
            );
            // Labels are merged across tiles by the out-of-core engine; inside
            // one tile, a label is at least as large as the whole-cloud one
            // (a component seen in part has its smallest id or a larger one).
            assert!(tile_labels[local] >= whole_labels[i]);
        }
        // Points near the loaded box's faces cannot be complete.
        let halo_complete = (interior.len()..tile.len())
            .filter(|&i| complete[i])
            .count();
        assert!(
            halo_complete < halo.len(),
            "some halo points must be marked incomplete"
        );
    }
}

#[test]
fn a_small_halo_is_detected_not_trusted() {
    let case = common::plane(20_000, 0.002, 5);
    let ids: Vec<u64> = (0..case.noisy.len() as u64).collect();
    let settings = Settings::explicit(Params::default(), 12, 2, 0.01);
    let mut whole = Region::new(case.noisy.clone(), ids.clone(), ids.len(), None, 12);
    let bws = run_region(&mut whole, &settings, None);
    // A halo narrower than the k-NN radius: the interior points near the
    // border must be flagged; the ones flagged complete must be exact.
    let loaded = Aabb {
        min: [0.3, 0.3, -1.0],
        max: [0.7, 0.7, 1.0],
    };
    let inner = Aabb {
        min: [0.31, 0.31, -1.0],
        max: [0.69, 0.69, 1.0],
    };
    let inside = |b: &Aabb, p: &Vec3| (0..3).all(|a| p[a] >= b.min[a] && p[a] < b.max[a]);
    let interior: Vec<usize> = (0..ids.len())
        .filter(|&i| inside(&inner, &case.noisy[i]))
        .collect();
    let halo: Vec<usize> = (0..ids.len())
        .filter(|&i| inside(&loaded, &case.noisy[i]) && !inside(&inner, &case.noisy[i]))
        .collect();
    let order: Vec<usize> = interior.iter().chain(&halo).copied().collect();
    let mut tile = Region::new(
        order.iter().map(|&i| case.noisy[i]).collect(),
        order.iter().map(|&i| i as u64).collect(),
        interior.len(),
        Some(loaded),
        12,
    );
    run_region(&mut tile, &settings, Some(&bws));
    let complete = tile.complete();
    let flagged = (0..interior.len()).filter(|&i| !complete[i]).count();
    assert!(flagged > 0);
    let mut exact = 0;
    for (local, &i) in interior.iter().enumerate() {
        if complete[local] {
            assert_eq!(tile.positions[local], whole.positions[i]);
            exact += 1;
        }
    }
    assert!(exact > interior.len() / 4, "{exact} of {}", interior.len());
}

/// The points of `region` in breadth-first order from its interior (the
/// interior first, as it is) and the hop ends of that order.
fn by_hops(region: &Region) -> (Vec<usize>, Vec<usize>) {
    let g = region.graph();
    let mut seen = vec![false; region.len()];
    let mut order: Vec<usize> = (0..region.n_interior).collect();
    for &i in &order {
        seen[i] = true;
    }
    let mut ends = vec![order.len()];
    let mut start = 0;
    while start < order.len() {
        let ring_end = order.len();
        for at in start..ring_end {
            for &j in g.of(order[at]) {
                if !std::mem::replace(&mut seen[j as usize], true) {
                    order.push(j as usize);
                }
            }
        }
        start = ring_end;
        ends.push(order.len());
    }
    (order, ends)
}

#[test]
fn steps_computed_only_as_far_out_as_they_are_read_give_the_same_interior() {
    // An interior cap of a sphere, its whole cloud loaded, three passes run
    // the way the tiled engine runs them: each pass a fresh region on the
    // input graph, every point's position and range given (exact), and hop
    // ends, so each step runs only as far from the interior as a kept
    // result reads it. Against one region computing everything everywhere.
    let case = common::sphere(10_000, 0.01, 9);
    let k = 32;
    let settings = Settings::explicit(Params::default(), k, 3, 0.01);
    let cap: Vec<usize> = (0..case.noisy.len())
        .filter(|&i| case.noisy[i][2] > 0.8)
        .collect();
    let rest = (0..case.noisy.len()).filter(|&i| case.noisy[i][2] <= 0.8);
    let first: Vec<usize> = cap.iter().copied().chain(rest).collect();
    let n_int = cap.len();
    let mut everywhere = Region::new(
        first.iter().map(|&i| case.noisy[i]).collect(),
        first.iter().map(|&i| i as u64).collect(),
        n_int,
        None,
        k,
    );
    let (order, ends) = by_hops(&everywhere);
    assert!(ends.len() > 6, "the cloud reaches beyond the rings read");
    let ids: Vec<u64> = order.iter().map(|&e| first[e] as u64).collect();
    let graph = Region::new(
        order.iter().map(|&e| everywhere.positions[e]).collect(),
        ids.clone(),
        n_int,
        None,
        k,
    )
    .graph()
    .clone();
    let pass_region = |everywhere: &Region, ends: Vec<usize>| {
        let mut r = Region::with_graph(
            order.iter().map(|&e| everywhere.positions[e]).collect(),
            ids.clone(),
            n_int,
            None,
            graph.clone(),
        );
        r.set_ranges(
            order.iter().map(|&e| everywhere.ranges()[e]).collect(),
            None,
        );
        r.set_hop_ends(ends);
        r
    };
    let mut terms = None;
    for pass in 0..settings.iterations {
        everywhere.estimate_range();
        let whole = everywhere.bandwidth_terms();
        if let Some((limited, short)) = terms.take() {
            assert_eq!(limited, whole, "pass {pass}");
            assert!(short < whole.count(), "pass {pass}");
        }
        let bw = settings.bandwidth(whole.bandwidth(k));
        let mut limited = pass_region(&everywhere, ends.clone());
        // Hop ends that say nothing beyond the interior is read: the
        // shortfall is flagged, not computed from placeholders.
        let mut short = pass_region(&everywhere, vec![n_int; 8]);
        limited.filter_pass(&settings, bw, pass);
        short.filter_pass(&settings, bw, pass);
        everywhere.filter_pass(&settings, bw, pass);
        assert!(
            limited.complete()[..n_int].iter().all(|&c| c),
            "pass {pass}"
        );
        assert!(short.complete()[..n_int].iter().any(|&c| !c), "pass {pass}");
        for local in 0..n_int {
            assert_eq!(
                limited.positions[local].map(f64::to_bits),
                everywhere.positions[local].map(f64::to_bits),
                "pass {pass}, point {local}"
            );
        }
        if pass + 1 < settings.iterations {
            // The next pass's terms, from the interior's next ranges, as
            // the whole region gives them at the next pass's start.
            limited.estimate_range();
            short.estimate_range();
            terms = Some((limited.bandwidth_terms(), short.bandwidth_terms().count()));
        } else {
            let (l, e) = (
                limited.labels.as_ref().unwrap(),
                everywhere.labels.as_ref().unwrap(),
            );
            for local in 0..n_int {
                assert_eq!(
                    limited.normals[local].map(f64::to_bits),
                    everywhere.normals[local].map(f64::to_bits)
                );
                // In the last pass only the interior's edges are taken (the
                // engine merges the rest across regions): a label is the
                // smallest id of a part of the component, at least the whole's.
                assert!(l[local] >= e[local]);
            }
        }
    }
}

#[test]
fn one_pass_moves_every_point_along_its_own_filtered_normal() {
    let case = common::cube(20_000, 0.005, 11);
    for method in [Method::MeanShift, Method::Trilateral, Method::Bilateral] {
        let params = Params {
            method,
            iterations: Some(1),
            ..Params::default()
        };
        let out = core::denoise(&case.noisy, &params, &Silent).unwrap();
        let mut moved = 0;
        for i in 0..case.noisy.len() {
            let d = geom::sub(out.positions[i], case.noisy[i]);
            let n = out.normals[i];
            assert!((geom::norm(n) - 1.0).abs() < 1e-12);
            let tangential = geom::norm(geom::cross(d, n));
            assert!(
                tangential <= 1e-12 * (1.0 + geom::norm(case.noisy[i])),
                "{method:?} point {i}: {tangential}"
            );
            moved += (geom::norm(d) > 0.0) as usize;
        }
        assert!(
            moved > case.noisy.len() * 9 / 10,
            "{method:?}: only {moved} points moved"
        );
    }
}

#[test]
fn awkward_inputs_are_results_not_errors() {
    let p = Params::default();
    // Empty, one point, two points, fewer points than k, all identical.
    for pts in [
        vec![],
        vec![[1.0, 2.0, 3.0]],
        vec![[0.0; 3], [1.0, 0.0, 0.0]],
        (0..5)
            .map(|i| [i as f64, (i * i) as f64, 0.0])
            .collect::<Vec<_>>(),
        vec![[0.5; 3]; 50],
    ] {
        let out = core::denoise(&pts, &p, &Silent).unwrap();
        assert_eq!(out.positions.len(), pts.len());
        assert!(out
            .positions
            .iter()
            .all(|q| q.iter().all(|v| v.is_finite())));
    }
    // Non-finite points keep their place and take no part.
    let mut case = common::plane(2_000, 0.002, 1).noisy;
    case[10] = [f64::NAN, 0.0, 0.0];
    case[20] = [f64::INFINITY, 1.0, 2.0];
    let out = core::denoise(&case, &p, &Silent).unwrap();
    assert!(out.positions[10][0].is_nan());
    assert_eq!(out.positions[20][0], f64::INFINITY);
    assert_eq!(out.report.non_finite, 2);
    assert!(out
        .positions
        .iter()
        .enumerate()
        .all(|(i, q)| i == 10 || i == 20 || q.iter().all(|v| v.is_finite())));
}

#[test]
fn utm_sized_offsets_keep_millimetre_precision() {
    // A 100 m patch of terrain-like noisy surface, at the origin and at
    // UTM-like coordinates: the results must agree to well below 1 mm.
    let case = common::plane(20_000, 0.002, 9);
    let scaled: Vec<Vec3> = case.noisy.iter().map(|p| geom::scale(*p, 100.0)).collect();
    let offset = [512_345.678, 5_412_345.678, 312.5];
    let shifted: Vec<Vec3> = scaled.iter().map(|p| geom::add(*p, offset)).collect();
    let a = core::denoise(&scaled, &Params::default(), &Silent).unwrap();
    let b = core::denoise(&shifted, &Params::default(), &Silent).unwrap();
    assert_eq!(a.report.settings.k, b.report.settings.k);
    let mut worst = 0.0f64;
    let mut moved = 0.0f64;
    for i in 0..scaled.len() {
        let back = geom::sub(b.positions[i], offset);
        worst = worst.max(geom::norm(geom::sub(back, a.positions[i])));
        moved = moved.max(geom::norm(geom::sub(a.positions[i], scaled[i])));
    }
    assert!(moved > 0.05, "the filter moved points by up to {moved} m");
    // Lost precision would show at the scale of the coordinates' rounding
    // in single precision (0.5 m here) or of a millimetre at least; what is
    // left is a point's mean shift stopping a step sooner or later after a
    // last-bit difference, a micrometre or so.
    assert!(
        worst < 1e-5,
        "results differ by up to {worst} m at UTM offsets"
    );
}
