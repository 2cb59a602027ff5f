//! Property tests of `msdenoise::core::denoise` on arbitrary small point
//! sets (0–300 points in a box, with duplicates, collinear, coplanar and
//! grid sets, and non-finite coordinates), and the replay of the core fuzz
//! target's crash inputs (`tests/fixtures/regressions/core-*.bin`).

use msdenoise::core::{self, Clustering, Kernel, Method, Params, Silent};
use proptest::prelude::*;
use proptest::sample::Index;

#[path = "../tools/fuzz/src/decode.rs"]
#[allow(dead_code)]
mod decode;

type Vec3 = [f64; 3];

// ---------------------------------------------------------------- strategies

fn point(r: f64) -> impl Strategy<Value = Vec3> {
    [-r..r, -r..r, -r..r]
}

fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Finite point sets of 0–300 points of several kinds.
fn cloud() -> impl Strategy<Value = Vec<Vec3>> {
    let n = 0..300usize;
    prop_oneof![
        // Uniform in a box.
        prop::collection::vec(point(10.0), n.clone()),
        // Duplicates: a few distinct points, repeated.
        (
            prop::collection::vec(point(10.0), 1..5),
            prop::collection::vec(any::<Index>(), n.clone())
        )
            .prop_map(|(pool, idx)| idx.iter().map(|i| pool[i.index(pool.len())]).collect()),
        // Many duplicates of grid points (ties at every k-NN radius).
        (
            prop::collection::vec(prop::array::uniform3(-3i8..3), 1..80),
            prop::collection::vec(any::<Index>(), n.clone())
        )
            .prop_map(|(pool, idx)| idx
                .iter()
                .map(|i| pool[i.index(pool.len())].map(|v| f64::from(v) * 0.75))
                .collect()),
        // Many duplicates on a line (ties at every k-NN radius).
        (
            prop::collection::vec(-64i16..64, 1..80),
            prop::collection::vec(any::<Index>(), n.clone())
        )
            .prop_map(|(pool, idx)| idx
                .iter()
                .map(|i| [f64::from(pool[i.index(pool.len())]) * 0.25; 3])
                .collect()),
        // Collinear.
        (
            point(10.0),
            point(1.0),
            prop::collection::vec(-5.0..5.0f64, n.clone())
        )
            .prop_map(|(o, d, ts)| ts.iter().map(|&t| add(o, scale(d, t))).collect()),
        // Coplanar.
        (
            point(10.0),
            point(1.0),
            point(1.0),
            prop::collection::vec((-5.0..5.0f64, -5.0..5.0f64), n.clone())
        )
            .prop_map(|(o, u, v, st)| st
                .iter()
                .map(|&(s, t)| add(o, add(scale(u, s), scale(v, t))))
                .collect()),
        // On a coarse grid (many exact ties in distance).
        prop::collection::vec(prop::array::uniform3(-4i8..4), n.clone())
            .prop_map(|g| g.iter().map(|c| c.map(|v| f64::from(v) * 0.25)).collect()),
        // A noisy plane far from the origin (LiDAR-like coordinates).
        prop::collection::vec((0.0..50.0f64, 0.0..50.0f64, -0.1..0.1f64), n).prop_map(|v| v
            .iter()
            .map(|&(x, y, z)| [6.0e5 + x, 4.5e6 + y, 120.0 + z])
            .collect()),
    ]
}

/// A cloud with some coordinates replaced by NaN or ±∞.
fn cloud_with_non_finite() -> impl Strategy<Value = Vec<Vec3>> {
    (
        cloud(),
        prop::collection::vec((any::<Index>(), 0..3usize, 0..3usize), 0..12),
    )
        .prop_map(|(mut pts, bad)| {
            if !pts.is_empty() {
                for (i, axis, kind) in bad {
                    let i = i.index(pts.len());
                    pts[i][axis] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][kind];
                }
            }
            pts
        })
}

fn method() -> impl Strategy<Value = Method> {
    prop_oneof![
        Just(Method::MeanShift),
        Just(Method::Trilateral),
        Just(Method::Bilateral),
        Just(Method::Laplacian),
    ]
}

/// Valid parameters, automatic or given.
fn params_with(method: impl Strategy<Value = Method>) -> impl Strategy<Value = Params> {
    (
        method,
        prop::option::of(1..40usize),
        prop::option::of(0..4usize),
        prop_oneof![Just(Kernel::Gaussian), Just(Kernel::Epanechnikov)],
        prop_oneof![Just(Clustering::Pairwise), Just(Clustering::Octree)],
        prop::option::of((0.01..2.0f64, 0.0001..0.5f64)),
        (0.25..4.0f64, 0.25..4.0f64, 0.25..4.0f64, 1..25usize),
    )
        .prop_map(
            |(method, k, iterations, kernel, clustering, h, (r, sd, sh, steps))| Params {
                method,
                k,
                iterations,
                kernel,
                clustering,
                h_normal: h.map(|h| h.0),
                h_curvature: h.map(|h| h.1),
                mode_radius: r,
                sigma_spatial: sd,
                sigma_offset: sh,
                max_shift_steps: steps,
                ..Params::default()
            },
        )
}

fn params() -> impl Strategy<Value = Params> {
    params_with(method())
}

// ---------------------------------------------------------------- helpers

fn run(points: &[Vec3], params: &Params, threads: usize) -> core::Denoised {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| core::denoise(points, params, &Silent))
        .expect("denoise failed on valid parameters")
}

fn finite(p: &Vec3) -> bool {
    p.iter().all(|v| v.is_finite())
}

fn bits(v: &[Vec3]) -> Vec<[u64; 3]> {
    v.iter().map(|p| p.map(f64::to_bits)).collect()
}

fn norm(a: Vec3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

// ---------------------------------------------------------------- properties

/// 64 cases from a fixed seed, so a run is repeatable; `PROPTEST_CASES`
/// and `PROPTEST_RNG_SEED` override either (e.g. a long random hunt).
fn config() -> ProptestConfig {
    let env = ProptestConfig::default();
    ProptestConfig {
        cases: if std::env::var_os("PROPTEST_CASES").is_some() {
            env.cases
        } else {
            64
        },
        rng_seed: if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
            env.rng_seed
        } else {
            proptest::test_runner::RngSeed::Fixed(0x6d73_6465_6e6f_6973)
        },
        ..env
    }
}

proptest! {
    #![proptest_config(config())]

    /// No panic; one position, normal and label per input; finite outputs
    /// and unit normals for finite inputs.
    #[test]
    fn counts_kept_and_outputs_finite(points in cloud(), params in params()) {
        let out = run(&points, &params, 2);
        prop_assert_eq!(out.positions.len(), points.len());
        prop_assert_eq!(out.normals.len(), points.len());
        prop_assert_eq!(out.report.points, points.len());
        prop_assert_eq!(out.report.non_finite, 0);
        match &out.labels {
            Some(l) => {
                prop_assert_eq!(params.method, Method::MeanShift);
                prop_assert_eq!(l.len(), points.len());
                // A label is the smallest point index of its segment.
                for (i, &s) in l.iter().enumerate() {
                    prop_assert!(s <= i as u64, "label {} of point {}", s, i);
                    prop_assert_eq!(l[s as usize], s, "label of the segment's own point");
                }
            }
            // Zero passes make no segments (the CLI test
            // `write_segment_with_zero_iterations` is about what that means
            // for `--write-segment`).
            None => prop_assert!(
                params.method != Method::MeanShift || out.report.settings.iterations == 0
            ),
        }
        if !points.is_empty() {
            let it = params.iterations.unwrap_or(out.report.settings.iterations);
            prop_assert_eq!(out.report.settings.iterations, it);
            prop_assert_eq!(out.report.passes.len(), it);
        }
        for (i, (p, q)) in points.iter().zip(&out.positions).enumerate() {
            prop_assert!(finite(q), "point {} {:?} became {:?}", i, p, q);
            let n = norm(out.normals[i]);
            prop_assert!((n - 1.0).abs() < 1e-9, "point {}: |normal| = {}", i, n);
        }
    }

    /// Non-finite inputs keep their exact bits; the others stay finite.
    #[test]
    fn non_finite_inputs_stay(points in cloud_with_non_finite(), params in params()) {
        let out = run(&points, &params, 2);
        prop_assert_eq!(out.positions.len(), points.len());
        prop_assert_eq!(out.normals.len(), points.len());
        let bad = points.iter().filter(|p| !finite(p)).count();
        prop_assert_eq!(out.report.non_finite, bad);
        for (i, (p, q)) in points.iter().zip(&out.positions).enumerate() {
            if finite(p) {
                prop_assert!(finite(q), "point {} {:?} became {:?}", i, p, q);
            } else {
                prop_assert_eq!(p.map(f64::to_bits), q.map(f64::to_bits), "point {}", i);
                prop_assert_eq!(out.normals[i], [0.0; 3]);
                if let Some(l) = &out.labels {
                    prop_assert_eq!(l[i], u64::MAX);
                }
            }
        }
    }

    /// Two runs (one and two threads) give identical bits.
    #[test]
    fn deterministic(points in cloud_with_non_finite(), params in params()) {
        let a = run(&points, &params, 1);
        let b = run(&points, &params, 2);
        prop_assert_eq!(bits(&a.positions), bits(&b.positions));
        prop_assert_eq!(bits(&a.normals), bits(&b.normals));
        prop_assert_eq!(a.labels, b.labels);
        prop_assert_eq!(a.report.settings.k, b.report.settings.k);
        prop_assert_eq!(a.report.settings.iterations, b.report.settings.iterations);
    }

    /// With one pass, mean shift, trilateral and bilateral move each point
    /// along the normal they return.
    #[test]
    fn one_pass_moves_along_the_normal(
        points in cloud(),
        params in params_with(prop_oneof![
            Just(Method::MeanShift),
            Just(Method::Trilateral),
            Just(Method::Bilateral),
        ]),
    ) {
        let params = Params { iterations: Some(1), ..params };
        let out = run(&points, &params, 2);
        for (i, (p, q)) in points.iter().zip(&out.positions).enumerate() {
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            let n = out.normals[i];
            let off = norm(cross(d, n));
            prop_assert!(
                off <= 1e-9 * (1.0 + norm(*p)),
                "point {} {:?} moved by {:?}, normal {:?}: |d x n| = {}", i, p, d, n, off
            );
        }
    }
}

/// Invalid parameters are errors naming the parameter, never panics.
#[test]
fn invalid_parameters_are_errors() {
    let pts = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let cases: Vec<(Params, &str)> = vec![
        (
            Params {
                k: Some(0),
                ..Params::default()
            },
            "k",
        ),
        (
            Params {
                iterations: Some(100_000),
                ..Params::default()
            },
            "iterations",
        ),
        (
            Params {
                mode_radius: f64::NAN,
                ..Params::default()
            },
            "mode-radius",
        ),
        (
            Params {
                sigma_spatial: 0.0,
                ..Params::default()
            },
            "sigma-spatial",
        ),
        (
            Params {
                h_normal: Some(-1.0),
                ..Params::default()
            },
            "h-normal",
        ),
        (
            Params {
                shift_epsilon: f64::INFINITY,
                ..Params::default()
            },
            "shift-epsilon",
        ),
    ];
    for (params, name) in cases {
        for input in [&pts[..], &[]] {
            match core::denoise(input, &params, &Silent) {
                Err(msdenoise::Error::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                Err(e) => panic!("{name}: wrong error {e}"),
                Ok(_) => panic!("{name}: accepted"),
            }
        }
    }
}

// ---------------------------------------------------------------- fuzz regressions

/// Core crash inputs kept under `tests/fixtures/regressions/` when this
/// test was written: fewer fixtures there means some went missing.
const CORE_FIXTURES_KNOWN: usize = 3;

/// Every `core-*.bin` under `tests/fixtures/regressions/` (crash inputs of
/// the core fuzz target, decoded as `tools/fuzz/src/decode.rs` says) runs
/// without panic and with the properties the fuzz target checks. Each one
/// must decode to a case (a fixture that decodes to nothing replays
/// nothing), and there must be at least the known number of them.
#[test]
fn core_fuzz_regressions() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/regressions");
    let mut fixtures: Vec<std::path::PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.starts_with("core-") && name.ends_with(".bin")
        })
        .collect();
    fixtures.sort();
    let mut failures = Vec::new();
    let mut replayed = 0;
    for path in &fixtures {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let bytes = std::fs::read(path).unwrap();
        let Some(case) = decode::decode(&bytes) else {
            failures.push(format!("{name}: decodes to no case, replays nothing"));
            continue;
        };
        replayed += 1;
        let outcome = std::panic::catch_unwind(|| decode::check(&case));
        match outcome {
            Ok(Ok(())) => {}
            Ok(Err(e)) => failures.push(format!("{name}: {e}")),
            Err(p) => failures.push(format!(
                "{name}: panicked: {}",
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            )),
        }
    }
    assert!(
        failures.is_empty(),
        "{} inputs, failures:\n{}",
        fixtures.len(),
        failures.join("\n")
    );
    assert_eq!(replayed, fixtures.len(), "replayed of the fixtures");
    assert!(
        replayed >= CORE_FIXTURES_KNOWN,
        "{replayed} core fixtures in {}, {CORE_FIXTURES_KNOWN} known: some are missing",
        dir.display()
    );
}
