//! Quality checks on shapes with a known surface: each would fail if its
//! step were broken.

use crate::common;

use msdenoise::core::cluster::InfluenceRegions;
use msdenoise::core::filter::Trilateral;
use msdenoise::core::geom;
use msdenoise::core::neighbors::KnnGraph;
use msdenoise::core::range;
use msdenoise::core::{self, Method, Params, Silent};

#[test]
fn trilateral_step_halves_a_noisy_planes_error_whatever_the_normal_signs() {
    let case = common::plane(20_000, 0.003, 2);
    let ids: Vec<u64> = (0..case.noisy.len() as u64).collect();
    let graph = KnnGraph::build(&case.noisy, &ids, 24);
    let ranges = range::estimate(&case.noisy, &graph);
    let spacing = range::mean_neighbor_distance(&case.noisy, &graph);
    let regions = InfluenceRegions::all(&graph);
    let tri = Trilateral {
        spatial: 1.0,
        offset: 1.0,
        offset_floor: 0.0,
        curvature: f64::INFINITY,
    };
    let normals: Vec<_> = ranges.iter().map(|r| r.n).collect();
    // The same normals with every other one flipped, and all flipped.
    let mixed: Vec<_> = normals
        .iter()
        .enumerate()
        .map(|(i, &n)| if i % 2 == 0 { geom::scale(n, -1.0) } else { n })
        .collect();
    let (base, _) = tri.apply(&case.noisy, &ranges, &normals, &graph, &regions, &spacing);
    let (flip, _) = tri.apply(&case.noisy, &ranges, &mixed, &graph, &regions, &spacing);
    assert_eq!(base, flip, "the result must not depend on normal signs");
    let before = common::rms(case.noisy.iter().map(|p| p[2]));
    let after = common::rms(base.iter().map(|p| p[2]));
    assert!(after < 0.5 * before, "RMS {before} -> {after}");
}

/// RMS distance to the cube's surface over the points whose clean position
/// is within `band` of an edge.
fn edge_rms(case: &common::Case, out: &[[f64; 3]], band: f64) -> f64 {
    common::rms(
        (0..out.len())
            .filter(|&i| common::cube_edge_distance(case.clean[i]) < band)
            .map(|i| common::cube_distance(out[i])),
    )
}

#[test]
fn a_noisy_cube_keeps_its_edges_under_meanshift() {
    let case = common::cube(60_000, 0.006, 4);
    let run = |method| {
        let params = Params {
            method,
            ..Params::default()
        };
        core::denoise(&case.noisy, &params, &Silent).unwrap()
    };
    let ms = run(Method::MeanShift);
    let bil = run(Method::Bilateral);
    let lap = run(Method::Laplacian);
    let band = 0.02;
    let (e_in, e_ms, e_bil, e_lap) = (
        edge_rms(&case, &case.noisy, band),
        edge_rms(&case, &ms.positions, band),
        edge_rms(&case, &bil.positions, band),
        edge_rms(&case, &lap.positions, band),
    );
    eprintln!(
        "edge RMS: input {e_in:.5} meanshift {e_ms:.5} bilateral {e_bil:.5} laplacian {e_lap:.5}"
    );
    assert!(e_ms < 0.8 * e_bil, "meanshift {e_ms} vs bilateral {e_bil}");
    assert!(e_ms < 0.8 * e_lap, "meanshift {e_ms} vs laplacian {e_lap}");
    assert!(e_ms < 0.7 * e_in, "meanshift {e_ms} vs input {e_in}");
    // The segmentation finds the six faces as its largest segments.
    let labels = ms.labels.as_ref().unwrap();
    let mut sizes = std::collections::HashMap::new();
    for &l in labels {
        *sizes.entry(l).or_insert(0usize) += 1;
    }
    let mut sizes: Vec<usize> = sizes.into_values().collect();
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    eprintln!("largest segments: {:?}", &sizes[..sizes.len().min(8)]);
    let n = labels.len();
    let six: usize = sizes.iter().take(6).sum();
    assert!(
        six > n * 85 / 100,
        "six faces hold only {six} of {n} points"
    );
    assert!(
        sizes.get(6).copied().unwrap_or(0) < n / 100,
        "a seventh large segment: {sizes:?}"
    );
}
