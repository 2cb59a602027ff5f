//! Airborne LiDAR: the selection by class and return, the surface test
//! (volumes held back, outliers flagged, not dragged) and the displacement
//! cap, on a small generated tile: noisy ground (class 2), a flat roof (6),
//! tree crowns as volumes (5), a withheld ground point, and outliers 3 m
//! below the ground (multipath, classed as ground by a filter that missed
//! them). Each case through the in-memory path and the tiled engine.

use crate::common::Rng;
use msdenoise::core::{self, Cap, Params};
use msdenoise::ooc;
use std::path::Path;
use std::process::{Command, Output};

type Vec3 = [f64; 3];

/// What a point of the tile is.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Kind {
    Ground,
    Roof,
    Crown,
    Outlier,
    Withheld,
}

pub(crate) struct Tile {
    pub points: Vec<Vec3>,
    pub kinds: Vec<Kind>,
}

const SIGMA: f64 = 0.05;

/// The tile: ~`n` points on 60 m × 60 m, `crown_share` of them in crowns.
pub(crate) fn tile(n: usize, crown_share: f64, seed: u64) -> Tile {
    let mut rng = Rng::new(seed);
    let (mut points, mut kinds) = (Vec::new(), Vec::new());
    let crowns: Vec<Vec3> = (0..8)
        .map(|i| [8.0 + 6.5 * i as f64, 10.0 + 40.0 * rng.uniform(), 9.0])
        .collect();
    for i in 0..n {
        let (x, y) = (60.0 * rng.uniform(), 60.0 * rng.uniform());
        let ground = 0.02 * x + 0.01 * y;
        let (p, kind) = if i % 500 == 7 {
            ([x, y, ground - 3.0], Kind::Outlier)
        } else if i == 11 {
            ([x, y, ground], Kind::Withheld)
        } else if rng.uniform() < crown_share {
            // Uniform in a ball of radius 3 around a crown centre.
            let c = crowns[i % crowns.len()];
            let d = loop {
                let d = [0, 1, 2].map(|_| 2.0 * rng.uniform() - 1.0);
                if d.iter().map(|v| v * v).sum::<f64>() <= 1.0 {
                    break d;
                }
            };
            (
                [c[0] + 3.0 * d[0], c[1] + 3.0 * d[1], c[2] + 3.0 * d[2]],
                Kind::Crown,
            )
        } else if (35.0..50.0).contains(&x) && (35.0..50.0).contains(&y) {
            ([x, y, 6.0 + SIGMA * rng.gauss()], Kind::Roof)
        } else {
            ([x, y, ground + SIGMA * rng.gauss()], Kind::Ground)
        };
        points.push(p);
        kinds.push(kind);
    }
    Tile { points, kinds }
}

/// Writes the tile as LAS 1.4 point format 6 (or LAZ by the extension),
/// with ASPRS classes, or every point class 1 when `classified` is false.
pub(crate) fn write_las(path: &Path, t: &Tile, classified: bool) {
    write_las_crs(path, t, classified, None);
}

/// [`write_las`] with a WKT CRS VLR, when given.
pub(crate) fn write_las_crs(path: &Path, t: &Tile, classified: bool, wkt: Option<&str>) {
    let mut b = las::Builder::from((1, 4));
    if let Some(w) = wkt {
        b.vlrs.push(las::Vlr {
            user_id: "LASF_Projection".into(),
            record_id: 2112,
            description: "OGC WKT".into(),
            data: w.as_bytes().to_vec(),
        });
    }
    b.point_format = las::point::Format::new(6).unwrap();
    b.point_format.is_compressed = path.extension().is_some_and(|e| e == "laz");
    b.transforms = crate::common::las_transforms([0.001; 3], 500_000.0, 5_400_000.0);
    let mut w = las::Writer::from_path(path, b.into_header().unwrap()).unwrap();
    for (i, (p, k)) in t.points.iter().zip(&t.kinds).enumerate() {
        let class = match (classified, k) {
            (false, _) => 1,
            (_, Kind::Ground | Kind::Outlier | Kind::Withheld) => 2,
            (_, Kind::Roof) => 6,
            (_, Kind::Crown) => 5,
        };
        w.write_point(las::Point {
            x: 500_000.0 + p[0],
            y: 5_400_000.0 + p[1],
            z: p[2],
            intensity: (i % 4096) as u16,
            return_number: 1,
            number_of_returns: 1,
            classification: las::point::Classification::new(class).unwrap(),
            is_withheld: *k == Kind::Withheld,
            gps_time: Some(i as f64 * 1e-5),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
}

pub(crate) fn msdenoise(args: &[&dyn AsRef<std::ffi::OsStr>], threads: usize) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_msdenoise"));
    c.arg("denoise")
        .arg("-q")
        .env("RAYON_NUM_THREADS", threads.to_string());
    for a in args {
        c.arg(a);
    }
    c.output().expect("could not run msdenoise")
}

/// [`msdenoise`] with `args` and then `extra` (the path's flags).
pub(crate) fn msdenoise_with(
    args: &[&dyn AsRef<std::ffi::OsStr>],
    extra: &[&str],
    threads: usize,
) -> Output {
    let mut all = args.to_vec();
    all.extend(extra.iter().map(|a| a as &dyn AsRef<std::ffi::OsStr>));
    msdenoise(&all, threads)
}

pub(crate) fn assert_ok(o: &Output) {
    assert!(
        o.status.success(),
        "msdenoise failed ({:?}):\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The point records of an uncompressed LAS file.
pub(crate) fn records(path: &Path) -> Vec<Vec<u8>> {
    let b = std::fs::read(path).unwrap();
    let offset = u32::from_le_bytes(b[96..100].try_into().unwrap()) as usize;
    let len = u16::from_le_bytes(b[105..107].try_into().unwrap()) as usize;
    let n = u64::from_le_bytes(b[247..255].try_into().unwrap()) as usize;
    (0..n)
        .map(|i| b[offset + i * len..offset + (i + 1) * len].to_vec())
        .collect()
}

/// The bytes where two records differ.
fn differing(a: &[u8], b: &[u8]) -> Vec<usize> {
    (0..a.len()).filter(|&i| a[i] != b[i]).collect()
}

/// Points read back with the library (LAS or LAZ).
fn read_points(path: &Path) -> Vec<las::Point> {
    let mut r = las::Reader::from_path(path).unwrap();
    let data = r.read_all().unwrap();
    data.points().map(|p| p.unwrap()).collect()
}

#[test]
fn unselected_points_keep_every_byte_and_selected_ones_change_only_xyz() {
    let dir = tempfile::tempdir().unwrap();
    let t = tile(12_000, 0.2, 1);
    let input = dir.path().join("tile.las");
    write_las(&input, &t, true);
    let recs_in = records(&input);
    let mut outputs = Vec::new();
    for (name, extra, threads) in [
        ("mem.las", &[][..], 2),
        ("mem1.las", &[][..], 1),
        (
            "tiled.las",
            &["--out-of-core", "--tile-points", "2500"][..],
            2,
        ),
    ] {
        let out = dir.path().join(name);
        assert_ok(&msdenoise_with(
            &[&input, &"-o", &out, &"--classify-noise"],
            extra,
            threads,
        ));
        outputs.push(std::fs::read(&out).unwrap());
        let recs_out = records(&out);
        let (mut moved, mut flagged) = (0, 0);
        for (i, (a, b)) in recs_in.iter().zip(&recs_out).enumerate() {
            let d = differing(a, b);
            match t.kinds[i] {
                Kind::Crown | Kind::Withheld => {
                    assert!(
                        d.is_empty(),
                        "{name}: point {i} ({:?}) changed bytes {d:?}",
                        t.kinds[i]
                    )
                }
                _ if d.contains(&16) => {
                    // Flagged: only the class (ASPRS 7) changed, X, Y, Z not.
                    assert_eq!(d, vec![16], "{name}: flagged point {i}");
                    assert_eq!(b[16], 7);
                    flagged += 1;
                }
                _ => {
                    assert!(
                        d.iter().all(|&j| j < 12),
                        "{name}: point {i} changed bytes {d:?}"
                    );
                    moved += usize::from(!d.is_empty());
                }
            }
        }
        let outliers = t.kinds.iter().filter(|&&k| k == Kind::Outlier).count();
        assert!(
            moved > recs_in.len() / 2,
            "{name}: only {moved} points moved"
        );
        assert!(
            flagged >= outliers * 9 / 10,
            "{name}: {flagged} flagged of {outliers} outliers"
        );
    }
    assert!(outputs[0] == outputs[1], "1 and 2 threads differ");
    assert!(outputs[0] == outputs[2], "in memory and tiled differ");

    // LAZ: the same points, record for record.
    let laz = dir.path().join("tile.laz");
    write_las(&laz, &t, true);
    let out = dir.path().join("out.laz");
    assert_ok(&msdenoise(
        &[
            &laz,
            &"-o",
            &out,
            &"--classify-noise",
            &"--out-of-core",
            &"--tile-points",
            &"3000",
        ],
        2,
    ));
    let from_laz = read_points(&out);
    let from_las = read_points(&dir.path().join("mem.las"));
    assert_eq!(from_laz.len(), from_las.len());
    for (i, (a, b)) in from_laz.iter().zip(&from_las).enumerate() {
        assert!(
            a == b,
            "LAZ point {i} differs from LAS: {a:?} against {b:?}"
        );
    }
}

#[test]
fn ground_is_not_pulled_towards_the_points_it_does_not_denoise() {
    // Fixed k and passes, no surface test: the ground and roof points'
    // result must be the one of a file holding only them.
    let dir = tempfile::tempdir().unwrap();
    let t = tile(8_000, 0.3, 2);
    let input = dir.path().join("all.las");
    write_las(&input, &t, true);
    let keep: Vec<usize> = (0..t.points.len())
        .filter(|&i| matches!(t.kinds[i], Kind::Ground | Kind::Roof | Kind::Outlier))
        .collect();
    let only = Tile {
        points: keep.iter().map(|&i| t.points[i]).collect(),
        kinds: keep.iter().map(|&i| t.kinds[i]).collect(),
    };
    let surface = dir.path().join("surface.las");
    write_las(&surface, &only, true);
    let fixed = [
        "--k",
        "16",
        "--iterations",
        "2",
        "--volume-threshold",
        "off",
        "--max-displacement",
        "none",
    ];
    for extra in [&[][..], &["--out-of-core", "--tile-points", "2000"][..]] {
        let (a, b) = (dir.path().join("a.las"), dir.path().join("b.las"));
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&input, &"-o", &a];
        args.extend(
            fixed
                .iter()
                .chain(extra)
                .map(|x| x as &dyn AsRef<std::ffi::OsStr>),
        );
        assert_ok(&msdenoise(&args, 2));
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&surface, &"-o", &b];
        args.extend(
            fixed
                .iter()
                .chain(extra)
                .map(|x| x as &dyn AsRef<std::ffi::OsStr>),
        );
        assert_ok(&msdenoise(&args, 2));
        let (ra, rb) = (records(&a), records(&b));
        let mut moved = 0;
        for (j, &i) in keep.iter().enumerate() {
            assert_eq!(
                ra[i][..12],
                rb[j][..12],
                "point {i} ({:?}) {extra:?}",
                t.kinds[i]
            );
            moved += usize::from(ra[i][..12] != records(&input)[i][..12]);
        }
        assert!(moved > keep.len() / 2, "{moved} of {} moved", keep.len());
    }
}

#[test]
fn unclassified_vegetation_is_not_moved_and_outliers_are_flagged() {
    let dir = tempfile::tempdir().unwrap();
    let t = tile(12_000, 0.25, 3);
    let input = dir.path().join("tile.las");
    write_las(&input, &t, false);
    let recs_in = records(&input);
    for extra in [&[][..], &["--out-of-core", "--tile-points", "3000"][..]] {
        let out = dir.path().join("out.las");
        assert_ok(&msdenoise_with(
            &[&input, &"-o", &out, &"--classify-noise", &"18"],
            extra,
            2,
        ));
        let recs_out = records(&out);
        let count = |kind: Kind, f: &dyn Fn(&[u8], &[u8]) -> bool| {
            (0..recs_in.len())
                .filter(|&i| t.kinds[i] == kind && f(&recs_in[i], &recs_out[i]))
                .count()
        };
        let total = |kind: Kind| t.kinds.iter().filter(|&&k| k == kind).count();
        let unmoved = |a: &[u8], b: &[u8]| a[..12] == b[..12];
        let flagged = |_: &[u8], b: &[u8]| b[16] == 18;
        let crowns_still = count(Kind::Crown, &unmoved);
        assert!(
            crowns_still * 100 >= total(Kind::Crown) * 97,
            "{extra:?}: {crowns_still} of {} crown points unmoved",
            total(Kind::Crown)
        );
        let ground_moved = total(Kind::Ground) - count(Kind::Ground, &unmoved);
        assert!(
            ground_moved * 10 >= total(Kind::Ground) * 9,
            "{extra:?}: ground moved {ground_moved}"
        );
        let outliers = count(Kind::Outlier, &|a, b| flagged(a, b) && unmoved(a, b));
        assert!(
            outliers * 10 >= total(Kind::Outlier) * 9,
            "{extra:?}: {outliers} of {} outliers flagged in place",
            total(Kind::Outlier)
        );
        let wrong = count(Kind::Ground, &flagged) + count(Kind::Crown, &flagged);
        assert!(
            wrong * 200 <= recs_in.len(),
            "{extra:?}: {wrong} surface or crown points flagged"
        );
    }
}

#[test]
fn classify_only_moves_nothing_and_flags_the_outliers() {
    let dir = tempfile::tempdir().unwrap();
    let t = tile(8_000, 0.2, 4);
    let input = dir.path().join("tile.las");
    write_las(&input, &t, true);
    let out = dir.path().join("out.las");
    assert_ok(&msdenoise(&[&input, &"-o", &out, &"--classify-only"], 2));
    let (a, b) = (records(&input), records(&out));
    let mut flagged = 0;
    for i in 0..a.len() {
        let d = differing(&a[i], &b[i]);
        assert!(
            d.is_empty() || d == vec![16],
            "point {i}: bytes {d:?} changed"
        );
        if !d.is_empty() {
            assert_eq!(b[i][16], 7);
            flagged += 1;
            assert_eq!(t.kinds[i], Kind::Outlier, "point {i} flagged");
        }
    }
    let outliers = t.kinds.iter().filter(|&&k| k == Kind::Outlier).count();
    assert!(flagged * 10 >= outliers * 9, "{flagged} of {outliers}");
}

#[test]
fn the_noise_estimate_comes_from_the_selected_surface() {
    // A tile that is mostly canopy: the estimate is the ground's σ.
    let dir = tempfile::tempdir().unwrap();
    let t = tile(12_000, 0.7, 5);
    let input = dir.path().join("tile.las");
    write_las(&input, &t, true);
    let sigma = |classes: &str| {
        let (out, rep) = (dir.path().join("o.las"), dir.path().join("r.json"));
        assert_ok(&msdenoise(
            &[
                &input,
                &"-o",
                &out,
                &"--classes",
                &classes,
                &"--report",
                &rep,
            ],
            2,
        ));
        let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
        r["settings"]["noise"]["sigma"].as_f64().unwrap()
    };
    let ground = sigma("2,6");
    assert!(
        (0.7 * SIGMA..1.3 * SIGMA).contains(&ground),
        "σ {ground} for a true {SIGMA}"
    );
    let with_crowns = sigma("2,5,6");
    assert!(
        with_crowns > ground,
        "with the crowns σ {with_crowns}, without {ground}"
    );
}

#[test]
fn a_class_rule_on_an_input_without_classes_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("cloud.xyz");
    crate::common::write_cloud(&input, &crate::common::plane(500, 0.01, 1).noisy);
    let out = dir.path().join("out.xyz");
    let o = msdenoise(&[&input, &"-o", &out, &"--classes", &"2"], 2);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cloud.xyz") && err.contains("classes"),
        "{err}"
    );
    assert!(!out.exists());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(6))]
    /// Whatever the cap, no point's position changes by more than it, in
    /// memory or in tiles, and both give the same positions.
    #[test]
    fn no_point_moves_farther_than_the_cap(seed in 0u64..1000, cap in 0.005f64..0.2, sigma_cap in proptest::bool::ANY) {
        let t = tile(3_000, 0.2, seed);
        let params = Params {
            max_displacement: if sigma_cap { Cap::Sigma(cap * 20.0) } else { Cap::Length(cap) },
            ..Params::default()
        };
        let mem = core::denoise(&t.points, &params, &core::Silent).unwrap();
        let limit = match params.max_displacement {
            Cap::Length(c) => c,
            Cap::Sigma(m) => m * mem.report.settings.noise.unwrap().sigma,
            Cap::None => unreachable!(),
        };
        for (i, (a, b)) in t.points.iter().zip(&mem.positions).enumerate() {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            proptest::prop_assert!(d <= limit, "point {} moved {} > cap {}", i, d, limit);
        }
        let options = ooc::Options { tile_points: Some(800), ..Default::default() };
        let tiled = ooc::denoise_slice(&t.points, &params, &options).unwrap();
        proptest::prop_assert!(tiled.positions == mem.positions, "tiled and in-memory positions differ");
    }
}

/// A PLY with a class property (as PDAL and CloudCompare write it) is
/// selected by class like a LAS file: the vertices not selected keep every
/// byte, in memory and in tiles.
#[test]
fn a_ply_with_classes_keeps_the_unselected_vertices_byte_for_byte() {
    use msdenoise::io::{self, ExtraFields, PointSet};
    let dir = tempfile::tempdir().unwrap();
    let t = tile(8_000, 0.2, 6);
    let input = dir.path().join("tile.ply");
    let mut set = PointSet::from_positions(t.points.clone());
    let class = |k: &Kind| match k {
        Kind::Crown => 5.0,
        Kind::Roof => 6.0,
        _ => 2.0,
    };
    set.set_scalar("classification", t.kinds.iter().map(class).collect())
        .unwrap();
    io::write(&input, &set, &t.points, &ExtraFields::default()).unwrap();
    let bytes_in = std::fs::read(&input).unwrap();
    let body = |b: &[u8]| {
        let at = b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        b[at..].to_vec()
    };
    let rec_in = body(&bytes_in);
    let rl = rec_in.len() / t.points.len();
    for extra in [&[][..], &["--out-of-core", "--tile-points", "2000"][..]] {
        let out = dir.path().join("out.ply");
        // The surface test off: only the selection keeps the crowns still.
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
            &input,
            &"-o",
            &out,
            &"--volume-threshold",
            &"off",
            &"--max-displacement",
            &"none",
        ];
        args.extend(extra.iter().map(|a| a as &dyn AsRef<std::ffi::OsStr>));
        assert_ok(&msdenoise(&args, 2));
        let rec_out = body(&std::fs::read(&out).unwrap());
        assert_eq!(rec_out.len(), rec_in.len());
        let (mut kept, mut moved) = (0, 0);
        for (i, k) in t.kinds.iter().enumerate() {
            let (a, b) = (
                &rec_in[i * rl..(i + 1) * rl],
                &rec_out[i * rl..(i + 1) * rl],
            );
            if *k == Kind::Crown {
                assert!(a == b, "{extra:?}: crown vertex {i} changed");
                kept += 1;
            } else {
                moved += usize::from(a != b);
            }
        }
        assert!(
            kept > 1000 && moved > t.points.len() / 2,
            "{extra:?}: kept {kept}, moved {moved}"
        );
    }
}

/// A LAS 1.4 point-format-6 file whose legacy point counts are zero (as a
/// LAS 1.4 writer may leave them): every writer keeps the input's header
/// but for the bounds, in memory and in tiles.
#[test]
fn the_header_is_the_input_s_but_for_the_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let t = tile(5_000, 0.2, 8);
    let input = dir.path().join("tile.las");
    write_las(&input, &t, true);
    let mut bytes = std::fs::read(&input).unwrap();
    bytes[107..131].fill(0);
    std::fs::write(&input, &bytes).unwrap();
    let header_len = u16::from_le_bytes([bytes[94], bytes[95]]) as usize;
    // Max and min X, Y, Z: six doubles from byte 179.
    let bounds = 179..227;
    for extra in [&[][..], &["--out-of-core", "--tile-points", "1500"][..]] {
        let out = dir.path().join("out.las");
        assert_ok(&msdenoise_with(
            &[&input, &"-o", &out, &"--classify-noise"],
            extra,
            2,
        ));
        let got = std::fs::read(&out).unwrap();
        let differ: Vec<usize> = (0..header_len)
            .filter(|&i| got[i] != bytes[i] && !bounds.contains(&i))
            .collect();
        assert!(
            differ.is_empty(),
            "{extra:?}: header bytes {differ:?} changed"
        );
    }
}
