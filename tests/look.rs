//! `msdenoise look` (quick-look pictures) and `msdenoise info` (the fuller
//! description): the library's `look` and `info` modules through the
//! command and directly. Self-contained: every input is made here.

use las::point::{Classification, Format as PointFormat};
use las::{Builder, Point, Transform, Vector, Vlr, Writer};
use msdenoise::io::{self, ExtraFields, PointSet};
use msdenoise::look::{self, Colouring, Options};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tiny_skia::Pixmap;

type Vec3 = [f64; 3];

fn msdenoise(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_msdenoise"))
        .args(args)
        .output()
        .expect("run msdenoise")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn arg(p: &Path) -> &str {
    p.to_str().expect("temporary paths are UTF-8")
}

/// Deterministic values in [0, 1) (splitmix64).
fn unit(i: u64) -> f64 {
    let mut z = i.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// A noisy gable roof over a unit square: clean surface and noisy points.
fn roof(n: usize, sigma: f64) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut clean = Vec::with_capacity(n);
    let mut noisy = Vec::with_capacity(n);
    for i in 0..n as u64 {
        let (x, y) = (unit(3 * i), 0.6 * unit(3 * i + 1));
        let z = 0.3 - 0.4 * (x - 0.5).abs();
        clean.push([x, y, z]);
        noisy.push([x, y, z + sigma * (2.0 * unit(3 * i + 2) - 1.0)]);
    }
    (clean, noisy)
}

fn write_ply(path: &Path, points: &[Vec3]) {
    let set = PointSet::from_positions(points.to_vec());
    io::write(path, &set, points, &ExtraFields::default()).expect("write PLY");
}

fn decode(path: &Path) -> Pixmap {
    let bytes = std::fs::read(path).expect("read the picture");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    Pixmap::decode_png(&bytes).expect("a valid PNG")
}

/// Pixels of strong colour (not white, grey or black text) in the
/// rectangle of fractions `[x0, x1) × [y0, y1)` of the picture.
fn coloured(p: &Pixmap, x: [f64; 2], y: [f64; 2]) -> usize {
    let (w, h) = (p.width() as f64, p.height() as f64);
    let mut n = 0;
    for py in (y[0] * h) as u32..(y[1] * h) as u32 {
        for px in (x[0] * w) as u32..(x[1] * w) as u32 {
            let c = p.pixel(px, py).expect("inside").demultiply();
            let (r, g, b) = (c.red() as i32, c.green() as i32, c.blue() as i32);
            if r.max(g).max(b) - r.min(g).min(b) > 60 {
                n += 1;
            }
        }
    }
    n
}

/// Whether the picture has a pixel of exactly `rgb` in the panels (left
/// 70 %).
fn has_colour(p: &Pixmap, rgb: [u8; 3]) -> bool {
    let w = (0.7 * p.width() as f64) as u32;
    (0..p.height()).any(|y| {
        (0..w).any(|x| {
            let c = p.pixel(x, y).expect("inside").demultiply();
            [c.red(), c.green(), c.blue()] == rgb
        })
    })
}

#[test]
fn look_draws_before_and_after_panels_of_a_ply_scan() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, noisy) = roof(20_000, 0.01);
    let (input, output, png) = (
        dir.path().join("in.ply"),
        dir.path().join("out.ply"),
        dir.path().join("look.png"),
    );
    write_ply(&input, &noisy);
    write_ply(&output, &clean);
    let o = msdenoise(&[
        "look",
        arg(&input),
        arg(&output),
        "-o",
        arg(&png),
        "--width",
        "900",
        "--height",
        "640",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = decode(&png);
    assert_eq!((p.width(), p.height()), (900, 640));
    // Four panels: before | after, top view above the section.
    for (x, name) in [([0.02, 0.35], "before"), ([0.39, 0.72], "after")] {
        let top = coloured(&p, x, [0.12, 0.58]);
        let section = coloured(&p, x, [0.66, 0.98]);
        assert!(top > 2_000, "{name} top view has {top} coloured pixels");
        assert!(section > 50, "{name} section has {section} coloured pixels");
    }
    // The colour bar: a column of turbo colours in the side column.
    assert!(coloured(&p, [0.75, 0.8], [0.1, 0.4]) > 500, "colour bar");
}

#[test]
fn look_figures_count_the_moved_points_and_the_noise() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, mut noisy) = roof(20_000, 0.01);
    // One point in ten stays put.
    for i in (0..noisy.len()).step_by(10) {
        noisy[i] = clean[i];
    }
    let (input, output) = (dir.path().join("in.ply"), dir.path().join("out.ply"));
    write_ply(&input, &noisy);
    write_ply(&output, &clean);
    let options = Options {
        width: 800,
        height: 600,
        ..Options::default()
    };
    let l = look::from_files(&input, Some(&output), &options).unwrap();
    assert_eq!((l.picture.width(), l.picture.height()), (800, 600));
    let f = &l.figures;
    assert_eq!(f.points, 20_000);
    assert_eq!(f.drawn[0], 20_000);
    assert!(
        f.drawn[1] > 100 && f.drawn[1] < 5_000,
        "section {}",
        f.drawn[1]
    );
    let d = f.displacement.expect("displacement figures");
    assert_eq!(d.moved, 18_000);
    assert!(d.max <= 0.01 && d.p99 <= d.max && d.p99 > 0.009, "{d:?}");
    // Uniform noise of half-width 0.01: σ = 0.01/√3 ≈ 0.0058.
    let before = f.sigma_before.unwrap();
    assert!(before > 0.003 && before < 0.009, "σ before {before}");
    assert!(f.sigma_after.unwrap() < 0.2 * before);

    // A subsample, when asked for fewer points than there are.
    let small = Options {
        max_points: 5_000,
        ..options
    };
    let l = look::from_files(&input, Some(&output), &small).unwrap();
    assert!(
        (4_000..6_000).contains(&l.figures.drawn[0]),
        "{}",
        l.figures.drawn[0]
    );
}

/// A LAS 1.4 (format 6) scene at UTM coordinates: ground (2) with a
/// building (6), a few high-noise points (18), one withheld, and `vlrs`.
fn write_las(path: &Path, vlrs: Vec<Vlr>, evlrs: Vec<Vlr>, wkt: bool) -> [u64; 3] {
    let mut b = Builder::from((1, 4));
    b.point_format = PointFormat::new(6).unwrap();
    b.has_wkt_crs = wkt;
    let t = |offset| Transform {
        scale: 0.001,
        offset,
    };
    b.transforms = Vector {
        x: t(500_000.0),
        y: t(4_000_000.0),
        z: t(0.0),
    };
    b.vlrs = vlrs;
    b.evlrs = evlrs;
    let mut w = Writer::from_path(path, b.into_header().unwrap()).unwrap();
    let mut counts = [0u64; 3];
    for i in 0..6_000u64 {
        let (u, v) = (100.0 * unit(3 * i), 60.0 * unit(3 * i + 1));
        let building = (40.0..60.0).contains(&u) && (20.0..40.0).contains(&v);
        let noise = i % 1000 == 7;
        let (class, z) = if noise {
            (18, 80.0)
        } else if building {
            (6, 38.0)
        } else {
            (2, 30.0 + 0.05 * u)
        };
        counts[match class {
            2 => 0,
            6 => 1,
            _ => 2,
        }] += 1;
        w.write_point(Point {
            x: 500_100.0 + u,
            y: 4_000_200.0 + v,
            z: z + 0.05 * (unit(3 * i + 2) - 0.5),
            return_number: 1 + (i % 2) as u8,
            number_of_returns: 2,
            classification: Classification::new(class).unwrap(),
            is_withheld: i == 11,
            gps_time: Some(i as f64),
            ..Default::default()
        })
        .unwrap();
    }
    w.close().unwrap();
    counts
}

const WKT: &str = r#"PROJCS["WGS 84 / UTM zone 33N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]],UNIT["degree",0.0174532925199433]],PROJECTION["Transverse_Mercator"],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","32633"]]"#;

fn wkt_vlr() -> Vlr {
    Vlr {
        user_id: "LASF_Projection".into(),
        record_id: 2112,
        description: "OGC WKT".into(),
        data: WKT.as_bytes().to_vec(),
    }
}

#[test]
fn look_colours_a_las_scene_by_class() {
    let dir = tempfile::tempdir().unwrap();
    let (las, png) = (dir.path().join("scene.las"), dir.path().join("look.png"));
    write_las(&las, vec![wkt_vlr()], Vec::new(), true);
    let o = msdenoise(&["look", arg(&las), "-o", arg(&png), "--colour", "class"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = decode(&png);
    assert_eq!((p.width(), p.height()), (1600, 1000));
    // One column: top view above, section below.
    assert!(coloured(&p, [0.02, 0.7], [0.12, 0.58]) > 20_000, "top view");
    assert!(coloured(&p, [0.02, 0.7], [0.66, 0.98]) > 100, "section");
    // Ground is drawn in its ASPRS brown, buildings in red.
    let ground = look::colour::class_colour(2);
    let building = look::colour::class_colour(6);
    assert!(has_colour(&p, ground) && has_colour(&p, building));

    // The WKT says metres: the library reads the unit the labels print.
    assert_eq!(msdenoise::info::length_unit(&las), Some("m"));
    let l = look::from_files(
        &las,
        None,
        &Options {
            colouring: Some(Colouring::Height),
            ..Options::default()
        },
    )
    .unwrap();
    assert_eq!(l.figures.points, 6_000);
    assert!(l.figures.displacement.is_none());
}

#[test]
fn look_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (_, noisy) = roof(2_000, 0.01);
    let input = dir.path().join("in.ply");
    let short = dir.path().join("short.ply");
    let png = dir.path().join("look.png");
    write_ply(&input, &noisy);
    write_ply(&short, &noisy[..1_500]);

    let missing = dir.path().join("missing.ply");
    let o = msdenoise(&["look", arg(&missing), "-o", arg(&png)]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(arg(&missing)), "{}", stderr(&o));

    let o = msdenoise(&["look", arg(&input), arg(&short), "-o", arg(&png)]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains(arg(&short)) && e.contains("1500 points"), "{e}");
    assert!(!png.exists(), "no picture on error");
    let err = look::from_files(&input, Some(&short), &Options::default()).unwrap_err();
    assert!(matches!(err, msdenoise::Error::Mismatch { ref path, .. } if *path == short));

    // No segment field: says which file and how to get one.
    let o = msdenoise(&["look", arg(&input), "-o", arg(&png), "--colour", "segment"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(arg(&input)) && e.contains("--write-segment"),
        "{e}"
    );

    // The picture is PNG: a point-cloud path is refused, not overwritten.
    let before = std::fs::read(&short).unwrap();
    let o = msdenoise(&["look", arg(&input), "-o", arg(&short)]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(".png"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&short).unwrap(), before);

    let o = msdenoise(&["look", arg(&input), "-o", arg(&png), "--width", "10"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("width"), "{}", stderr(&o));
}

fn info(path: &Path) -> String {
    let o = msdenoise(&["info", arg(path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8(o.stdout).unwrap()
}

/// The line of `text` that starts (after spaces) with `start`.
fn line<'a>(text: &'a str, start: &str) -> &'a str {
    text.lines()
        .find(|l| l.trim_start().starts_with(start))
        .unwrap_or_else(|| panic!("no line starting {start:?} in\n{text}"))
}

#[test]
fn info_prints_las_header_crs_and_class_counts() {
    let dir = tempfile::tempdir().unwrap();
    let las = dir.path().join("scene.las");
    let [ground, building, noise] = write_las(&las, vec![wkt_vlr()], Vec::new(), true);
    let text = info(&las);
    // What it printed before stays.
    assert!(text.contains("points:  6000"), "{text}");
    assert!(line(&text, "noise:").contains("× spacing"), "{text}");
    assert!(line(&text, "LAS:").contains("version 1.4"), "{text}");
    assert!(line(&text, "point format").contains("6 (30 bytes per record)"));
    assert!(line(&text, "scale").contains("[0.001, 0.001, 0.001]"));
    assert!(line(&text, "offset").contains("[500000.0, 4000000.0, 0.0]"));
    assert!(line(&text, "global encoding").contains("WKT CRS"));
    assert!(line(&text, "crs:").contains("WKT (EPSG:32633)"), "{text}");
    assert!(text.contains("WGS 84 / UTM zone 33N"), "{text}");
    let counts = |start: &str| -> Vec<u64> {
        line(&text, start)
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect()
    };
    assert_eq!(counts("2 ground"), vec![2, ground]);
    assert_eq!(counts("6 building"), vec![6, building]);
    assert_eq!(counts("18 high noise"), vec![18, noise]);
    assert!(ground > 0 && building > 0 && noise == 6);
    assert!(
        line(&text, "flags:").contains("withheld 1, synthetic 0"),
        "{text}"
    );

    let d = msdenoise::info::describe(&las).unwrap();
    let l = d.las.expect("LAS details");
    assert_eq!(l.classes, vec![(2, ground), (6, building), (18, noise)]);
    assert_eq!(l.return_numbers, vec![(1, 3_000), (2, 3_000)]);
    assert_eq!(l.numbers_of_returns, vec![(2, 6_000)]);
    assert_eq!(l.flags.overlap, Some(0));
    assert_eq!(l.crs.epsg(), Some(32633));
    assert!(d.bounds.unwrap().min[0] >= 500_100.0);
}

#[test]
fn info_finds_the_crs_in_a_later_evlr_or_in_geotiff_keys() {
    let dir = tempfile::tempdir().unwrap();
    let other = Vlr {
        user_id: "msdenoise-test".into(),
        record_id: 1,
        description: "first evlr".into(),
        data: vec![1, 2, 3],
    };
    let las = dir.path().join("evlr.las");
    write_las(&las, Vec::new(), vec![other, wkt_vlr()], true);
    assert!(line(&info(&las), "crs:").contains("EPSG:32633"));

    // GeoKeyDirectoryTag: version 1.1.0, three keys (model type projected,
    // ProjectedCRS 32618, linear unit metre).
    let keys: [u16; 16] = [
        1, 1, 0, 3, 1024, 0, 1, 1, 3072, 0, 1, 32618, 3076, 0, 1, 9001,
    ];
    let geotiff = Vlr {
        user_id: "LASF_Projection".into(),
        record_id: 34735,
        description: "GeoKeyDirectoryTag".into(),
        data: keys.iter().flat_map(|k| k.to_le_bytes()).collect(),
    };
    let las = dir.path().join("geotiff.las");
    write_las(&las, vec![geotiff], Vec::new(), false);
    let text = info(&las);
    assert!(
        line(&text, "crs:").contains("GeoTIFF keys, EPSG:32618"),
        "{text}"
    );
    assert_eq!(msdenoise::info::length_unit(&las), Some("m"));

    let las = dir.path().join("none.las");
    write_las(&las, Vec::new(), Vec::new(), false);
    assert_eq!(line(&info(&las), "crs:").trim(), "crs:     none");
}

#[test]
fn info_lists_ply_properties_and_classes() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("classes.ply");
    let mut text = String::from(
        "ply\nformat ascii 1.0\ncomment made by a test\nelement vertex 5\nproperty float x\n\
         property float y\nproperty float z\nproperty uchar class\nelement face 1\n\
         property list uchar int vertex_indices\nend_header\n",
    );
    for (i, c) in [2, 2, 6, 2, 9].iter().enumerate() {
        text.push_str(&format!("{} {} {} {c}\n", i, i * i, i % 2));
    }
    text.push_str("3 0 1 2\n");
    std::fs::write(&ply, text).unwrap();
    let out = info(&ply);
    assert!(line(&out, "PLY:").contains("ascii 1.0"), "{out}");
    assert!(line(&out, "element vertex").contains("(5)"), "{out}");
    assert!(line(&out, "class ").contains("uchar"), "{out}");
    assert!(
        line(&out, "vertex_indices").contains("list uchar int"),
        "{out}"
    );
    assert!(line(&out, "classes (class)").ends_with(':'), "{out}");
    let counts = |start: &str| -> Vec<u64> {
        line(&out, start)
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect()
    };
    assert_eq!(counts("2 "), vec![2, 3]);
    assert_eq!(counts("6 "), vec![6, 1]);
    assert_eq!(counts("9 "), vec![9, 1]);

    let d = msdenoise::info::describe(&ply).unwrap();
    let p = d.ply.expect("PLY details");
    assert_eq!(p.elements.len(), 2);
    assert_eq!(p.classes.unwrap().counts, vec![(2, 3), (6, 1), (9, 1)]);
}

#[test]
fn look_of_a_denoised_file_with_segments_uses_them() {
    let dir = tempfile::tempdir().unwrap();
    let (_, noisy) = roof(4_000, 0.01);
    let input: PathBuf = dir.path().join("in.ply");
    let output = dir.path().join("out.ply");
    let png = dir.path().join("look.png");
    write_ply(&input, &noisy);
    let o = msdenoise(&[
        "denoise",
        arg(&input),
        "-o",
        arg(&output),
        "-q",
        "--write-segment",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = msdenoise(&[
        "look",
        arg(&input),
        arg(&output),
        "-o",
        arg(&png),
        "--colour",
        "segment",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = decode(&png);
    assert!(
        coloured(&p, [0.39, 0.72], [0.12, 0.58]) > 2_000,
        "after top view"
    );
}

#[test]
fn info_on_damaged_las_files_is_an_error_naming_the_file() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/regressions");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "las") {
            continue;
        }
        seen += 1;
        let o = msdenoise(&["info", arg(&path)]);
        // Exit code 1 (a reported error), not a panic or an abort.
        assert_eq!(
            o.status.code(),
            Some(1),
            "{}: {}",
            path.display(),
            stderr(&o)
        );
        assert!(stderr(&o).contains(arg(&path)), "{}", stderr(&o));
    }
    assert!(seen >= 10, "only {seen} damaged LAS fixtures found");
}
