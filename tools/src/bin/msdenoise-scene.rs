//! The synthetic airborne scene with truth (`msdenoise_tools::scene`):
//! `gen` writes it as LAS/LAZ, `eval` scores a denoised copy against the
//! truth, per kind of point.
//!
//! The scene's parameters travel in the file (a VLR, user id
//! `msdenoise-scene`), so `eval` needs only the input and the output: it
//! regenerates each point's truth from its index.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use las::point::{Classification, Format};
use las::{Builder, Point, Reader, Transform, Vector, Vlr, Writer};
use msdenoise_tools::scene::{Kind, Sample, Scene, SceneParams, UTM_OFFSET, WKT};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "msdenoise-scene",
    about = "A synthetic airborne LiDAR scene with ground truth: generate it, score a denoised copy"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Write the scene as LAS or LAZ (by the extension).
    Gen(GenArgs),
    /// Score OUTPUT (a denoised INPUT, same points in the same order)
    /// against the truth.
    Eval(EvalArgs),
}

#[derive(Args)]
struct GenArgs {
    /// Number of points.
    #[arg(long, default_value_t = 100_000)]
    points: u64,
    /// Pulses per square metre.
    #[arg(long, default_value_t = 10.0)]
    density: f64,
    /// Range noise along the beam (m, standard deviation).
    #[arg(long, default_value_t = 0.05)]
    noise: f64,
    /// One point in this many is an outlier (0: none).
    #[arg(long, default_value_t = 1_000)]
    outlier_every: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Every point class 1 (unclassified) instead of the ASPRS classes.
    #[arg(long)]
    unclassified: bool,
    /// Share of the blocks that are forest (no building, crowns close
    /// together), 0 to 1.
    #[arg(long, default_value_t = 0.0)]
    forest: f64,
    /// Point format: 6 (LAS 1.4, WKT CRS) or 3 (LAS 1.2, GeoTIFF keys).
    #[arg(long, default_value_t = 6)]
    format: u8,
    /// Output (.las or .laz).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
struct EvalArgs {
    /// The scene as generated.
    input: PathBuf,
    /// The denoised scene.
    output: PathBuf,
    /// The class a flagged outlier is given.
    #[arg(long, default_value_t = 7)]
    noise_class: u8,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Also list the outliers that were not flagged (index, position, height
    /// above the surface below).
    #[arg(long)]
    missed: bool,
}

const VLR_USER: &str = "msdenoise-scene";

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Gen(a) => generate(&a),
        Command::Eval(a) => evaluate(&a),
    }
}

/// GeoTIFF keys for EPSG:32632 (a GeoKeyDirectory: header, then
/// GTModelType = projected, GTRasterType = pixel is area, ProjectedCRS).
fn geotiff_keys() -> Vec<u8> {
    let keys: [u16; 16] = [1, 1, 0, 3, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, 32632];
    keys.iter().flat_map(|k| k.to_le_bytes()).collect()
}

fn generate(a: &GenArgs) -> Result<()> {
    let params = SceneParams {
        points: a.points,
        density: a.density,
        noise: a.noise,
        outlier_every: a.outlier_every,
        seed: a.seed,
        classified: !a.unclassified,
        forest: a.forest,
    };
    let scene = Scene::new(params.clone());
    let mut b = match a.format {
        6 => Builder::from((1, 4)),
        3 => Builder::from((1, 2)),
        f => bail!("--format {f}: only 3 and 6 are offered"),
    };
    b.point_format = Format::new(a.format)?;
    b.system_identifier = "msdenoise-scene".into();
    b.generating_software = "msdenoise-scene".into();
    let t = |offset: f64| Transform {
        scale: 0.001,
        offset,
    };
    b.transforms = Vector {
        x: t(UTM_OFFSET[0]),
        y: t(UTM_OFFSET[1]),
        z: t(UTM_OFFSET[2]),
    };
    if a.format == 6 {
        b.has_wkt_crs = true;
        b.vlrs.push(Vlr {
            user_id: "LASF_Projection".into(),
            record_id: 2112,
            description: "OGC WKT".into(),
            data: WKT.as_bytes().to_vec(),
        });
    } else {
        b.vlrs.push(Vlr {
            user_id: "LASF_Projection".into(),
            record_id: 34735,
            description: "GeoKeyDirectoryTag".into(),
            data: geotiff_keys(),
        });
    }
    b.vlrs.push(Vlr {
        user_id: VLR_USER.into(),
        record_id: 1,
        description: "scene parameters (JSON)".into(),
        data: serde_json::to_vec(&params)?,
    });
    let header = b.into_header()?;
    let mut w = Writer::from_path(&a.output, header)
        .with_context(|| format!("{}: cannot create", a.output.display()))?;
    let format = Format::new(a.format)?;
    const BATCH: u64 = 1 << 18;
    for start in (0..a.points).step_by(BATCH as usize) {
        let end = (start + BATCH).min(a.points);
        let batch: Vec<Point> = (start..end)
            .into_par_iter()
            .map(|i| to_point(&scene.sample(i), &format))
            .collect::<Result<_>>()?;
        for p in batch {
            w.write_point(p)?;
        }
    }
    w.close()?;
    Ok(())
}

/// The record of a sample, with the fields point format `f` has.
fn to_point(s: &Sample, f: &Format) -> Result<Point> {
    Ok(Point {
        x: UTM_OFFSET[0] + s.pos[0],
        y: UTM_OFFSET[1] + s.pos[1],
        z: UTM_OFFSET[2] + s.pos[2],
        intensity: s.intensity,
        return_number: s.return_number,
        number_of_returns: s.number_of_returns,
        classification: Classification::new(s.class)?,
        scan_angle: s.scan_angle,
        point_source_id: s.point_source_id,
        gps_time: f.has_gps_time.then_some(s.gps_time),
        color: f.has_color.then(las::Color::default),
        ..Default::default()
    })
}

/// The scene's parameters from a file it wrote.
fn params_of(path: &Path, reader: &Reader) -> Result<SceneParams> {
    let vlr = reader
        .header()
        .all_vlrs()
        .find(|v| v.user_id == VLR_USER && v.record_id == 1)
        .with_context(|| format!("{}: not a scene written by msdenoise-scene", path.display()))?;
    serde_json::from_slice(&vlr.data)
        .with_context(|| format!("{}: bad scene parameters", path.display()))
}

/// Before/after RMS of the distance to the true surface.
#[derive(Default, Serialize)]
struct Rms {
    n: u64,
    input: f64,
    output: f64,
    ratio: f64,
}

impl Rms {
    fn add(&mut self, before: f64, after: f64) {
        self.n += 1;
        self.input += before * before;
        self.output += after * after;
    }
    fn finish(&mut self) {
        let n = self.n.max(1) as f64;
        self.input = (self.input / n).sqrt();
        self.output = (self.output / n).sqrt();
        self.ratio = if self.input > 0.0 {
            self.output / self.input
        } else {
            0.0
        };
    }
}

/// Displacement figures of a set of points, metres.
#[derive(Default, Serialize)]
struct Moves {
    n: u64,
    moved: u64,
    p50: f64,
    p99: f64,
    max: f64,
    #[serde(skip)]
    all: Vec<f64>,
}

impl Moves {
    fn add(&mut self, d: f64, moved: bool) {
        self.n += 1;
        self.moved += moved as u64;
        self.all.push(d);
    }
    fn finish(&mut self) {
        self.all.sort_unstable_by(f64::total_cmp);
        let q = |f: f64| {
            self.all
                .get(((self.all.len() as f64 - 1.0) * f).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        self.p50 = q(0.5);
        self.p99 = q(0.99);
        self.max = self.all.last().copied().unwrap_or(0.0);
    }
}

#[derive(Default, Serialize)]
struct Report {
    points: u64,
    noise: f64,
    ground: Rms,
    roof: Rms,
    wall: Rms,
    /// Ground and roof points within 0.5 m of a sharp edge.
    edges: Rms,
    vegetation: Moves,
    /// Every point.
    all: Moves,
    outliers: u64,
    outliers_flagged: u64,
    /// Points that are not outliers, given the noise class.
    wrongly_flagged: u64,
    /// The same by kind: ground, roof, wall, vegetation.
    wrongly_flagged_by_kind: [u64; 4],
    outliers_flagged_share: f64,
    wrongly_flagged_share: f64,
    /// Surface (ground, roof, wall) points left unmoved.
    surface_unmoved: u64,
    surface: u64,
}

fn evaluate(a: &EvalArgs) -> Result<()> {
    let open =
        |p: &Path| Reader::from_path(p).with_context(|| format!("{}: cannot read", p.display()));
    let mut rin = open(&a.input)?;
    let mut rout = open(&a.output)?;
    let params = params_of(&a.input, &rin)?;
    let scene = Scene::new(params.clone());
    let n = rin.header().number_of_points();
    if rout.header().number_of_points() != n || n != params.points {
        bail!(
            "{}: {} points, the scene has {}",
            a.output.display(),
            rout.header().number_of_points(),
            params.points
        );
    }
    let mut rep = Report {
        points: n,
        noise: params.noise,
        ..Default::default()
    };
    let mut i = 0u64;
    loop {
        let din = rin.read_points(1 << 18)?;
        let dout = rout.read_points(1 << 18)?;
        if din.is_empty() {
            break;
        }
        let raw = |d: &las::PointData| -> Vec<[i32; 3]> {
            d.x_raw()
                .zip(d.y_raw())
                .zip(d.z_raw())
                .map(|((x, y), z)| [x, y, z])
                .collect()
        };
        let (rawin, rawout) = (raw(&din), raw(&dout));
        let pin: Vec<Point> = din.points().collect::<las::Result<_>>()?;
        let pout: Vec<Point> = dout.points().collect::<las::Result<_>>()?;
        for (j, (p, q)) in pin.iter().zip(&pout).enumerate() {
            let s = scene.sample(i);
            i += 1;
            let before = [p.x, p.y, p.z];
            let after = [q.x, q.y, q.z];
            let d: f64 = (0..3)
                .map(|k| (after[k] - before[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            let moved = rawin[j] != rawout[j];
            rep.all.add(d, moved);
            let class_in = u8::from(p.classification);
            let class_out = u8::from(q.classification);
            let flagged = class_out == a.noise_class && class_in != a.noise_class;
            if s.kind == Kind::Outlier {
                rep.outliers += 1;
                rep.outliers_flagged += flagged as u64;
                if a.missed && !flagged {
                    let below = scene.surface_below(i - 1);
                    eprintln!(
                        "missed outlier {}: at {:.1} {:.1} {:.1}, {:+.1} m off the surface below ({}), class {}",
                        i - 1,
                        s.pos[0],
                        s.pos[1],
                        s.pos[2],
                        s.pos[2] - below.0,
                        below.1.name(),
                        class_in
                    );
                }
            } else if flagged {
                rep.wrongly_flagged += 1;
                rep.wrongly_flagged_by_kind[s.kind as usize] += 1;
            }
            if s.kind == Kind::Vegetation {
                rep.vegetation.add(d, moved);
            }
            if s.kind.is_surface() {
                rep.surface += 1;
                rep.surface_unmoved += !moved as u64;
                let off = |v: [f64; 3]| -> f64 {
                    (0..3)
                        .map(|k| (v[k] - UTM_OFFSET[k] - s.truth[k]) * s.normal[k])
                        .sum()
                };
                let (b, c) = (off(before), off(after));
                match s.kind {
                    Kind::Ground => rep.ground.add(b, c),
                    Kind::Roof => rep.roof.add(b, c),
                    _ => rep.wall.add(b, c),
                }
                if s.edge < 0.5 && s.kind != Kind::Wall {
                    rep.edges.add(b, c);
                }
            }
        }
    }
    for r in [
        &mut rep.ground,
        &mut rep.roof,
        &mut rep.wall,
        &mut rep.edges,
    ] {
        r.finish();
    }
    rep.vegetation.finish();
    rep.all.finish();
    rep.outliers_flagged_share = rep.outliers_flagged as f64 / rep.outliers.max(1) as f64;
    rep.wrongly_flagged_share = rep.wrongly_flagged as f64 / (n - rep.outliers).max(1) as f64;
    if a.json {
        println!("{}", serde_json::to_string(&rep)?);
        return Ok(());
    }
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "scene: {} points, noise σ = {} m along the beam",
        rep.points, rep.noise
    );
    let _ = writeln!(
        out,
        "{:<22} {:>9} {:>11} {:>11} {:>7}",
        "surface", "points", "RMS in (m)", "RMS out (m)", "ratio"
    );
    for (name, r) in [
        ("ground", &rep.ground),
        ("roof", &rep.roof),
        ("wall", &rep.wall),
        ("ground+roof at edges", &rep.edges),
    ] {
        let _ = writeln!(
            out,
            "{name:<22} {:>9} {:>11.4} {:>11.4} {:>7.3}",
            r.n, r.input, r.output, r.ratio
        );
    }
    let v = &rep.vegetation;
    let _ = writeln!(out,
        "vegetation: {} points, {} moved; displacement p50 {:.4} m, p99 {:.4} m ({:.2} σ), max {:.4} m",
        v.n,
        v.moved,
        v.p50,
        v.p99,
        v.p99 / rep.noise,
        v.max
    );
    let all = &rep.all;
    let _ = writeln!(
        out,
        "all points: {} moved ({:.1} %); displacement p99 {:.4} m, max {:.4} m",
        all.moved,
        100.0 * all.moved as f64 / all.n.max(1) as f64,
        all.p99,
        all.max
    );
    let _ = writeln!(
        out,
        "outliers: {} of {} flagged as class {} ({:.1} %); other points flagged: {} ({:.3} %; ground {}, roof {}, wall {}, vegetation {})",
        rep.outliers_flagged,
        rep.outliers,
        a.noise_class,
        100.0 * rep.outliers_flagged_share,
        rep.wrongly_flagged,
        100.0 * rep.wrongly_flagged_share,
        rep.wrongly_flagged_by_kind[0],
        rep.wrongly_flagged_by_kind[1],
        rep.wrongly_flagged_by_kind[2],
        rep.wrongly_flagged_by_kind[3],
    );
    let _ = writeln!(
        out,
        "surface points left unmoved: {} of {} ({:.1} %)",
        rep.surface_unmoved,
        rep.surface,
        100.0 * rep.surface_unmoved as f64 / rep.surface.max(1) as f64
    );
    use std::io::Write as _;
    // A reader that went away (`| head`) is not an error.
    let _ = std::io::stdout().lock().write_all(out.as_bytes());
    Ok(())
}
