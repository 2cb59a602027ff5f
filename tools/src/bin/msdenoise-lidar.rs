//! A synthetic airborne LiDAR scene of any size, streamed to LAS 1.4 point
//! format 6 (or LAZ, by the extension) without holding it in memory: each
//! point is a pure function of (seed, index).
//!
//! The scene: rolling terrain; buildings on a block grid with flat or gable
//! roofs (sharp ridges and eaves) and a few wall hits; vegetation as
//! scattered multi-return points under tree crowns; isolated outliers (birds,
//! multipath) far above or below; Gaussian scanner noise. Points come in
//! scan-line order (flight strips), as a scanner writes them.

use anyhow::{Context, Result};
use clap::Parser;
use las::point::{Classification, Format};
use las::{Builder, Point, Transform, Vector, Writer};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "msdenoise-lidar",
    about = "Streams a synthetic airborne LiDAR scene to LAS/LAZ"
)]
struct Args {
    /// Number of points.
    #[arg(long, default_value_t = 1_000_000)]
    points: u64,
    /// Points per square metre.
    #[arg(long, default_value_t = 10.0)]
    density: f64,
    /// Vertical scanner noise (m, standard deviation).
    #[arg(long, default_value_t = 0.05)]
    noise: f64,
    /// One point in this many is an isolated outlier (most a few metres off
    /// the surface, a fifth 30–150 m up: birds).
    #[arg(long, default_value_t = 100_000)]
    outlier_every: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output (.las or .laz).
    #[arg(short, long)]
    output: PathBuf,
}

fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in [0, 1) from a key.
fn uni(key: u64) -> f64 {
    (mix(key) >> 11) as f64 / (1u64 << 53) as f64
}

fn gauss(key: u64) -> f64 {
    let u1 = uni(key).max(1e-300);
    let u2 = uni(key ^ 0x5555_5555_5555_5555);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

struct Scene {
    seed: u64,
}

/// A building on a block: footprint, eave height, roof kind.
struct Building {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    height: f64,
    gable: f64,
}

const BLOCK: f64 = 40.0;

impl Scene {
    fn ground(&self, x: f64, y: f64) -> f64 {
        let s = (self.seed % 97) as f64;
        30.0 + 6.0 * (x / 310.0 + s).sin() * (y / 270.0).cos()
            + 2.0 * (x / 97.0 + y / 131.0 + 0.3 * s).sin()
            + 0.5 * (x / 23.0).cos() * (y / 29.0 + s).sin()
    }

    fn block(&self, x: f64, y: f64) -> (i64, i64) {
        ((x / BLOCK).floor() as i64, (y / BLOCK).floor() as i64)
    }

    fn key(&self, b: (i64, i64), what: u64) -> u64 {
        mix(self.seed ^ mix((b.0 as u64).wrapping_mul(0x1_0000_0001) ^ (b.1 as u64) ^ (what << 56)))
    }

    fn building(&self, b: (i64, i64)) -> Option<Building> {
        if uni(self.key(b, 1)) > 0.45 {
            return None;
        }
        let bx = b.0 as f64 * BLOCK;
        let by = b.1 as f64 * BLOCK;
        let w = 10.0 + 18.0 * uni(self.key(b, 2));
        let d = 8.0 + 18.0 * uni(self.key(b, 3));
        let x0 = bx + 3.0 + (BLOCK - 6.0 - w) * uni(self.key(b, 4));
        let y0 = by + 3.0 + (BLOCK - 6.0 - d) * uni(self.key(b, 5));
        Some(Building {
            x0,
            y0,
            x1: x0 + w,
            y1: y0 + d,
            height: 4.0 + 16.0 * uni(self.key(b, 6)),
            gable: if uni(self.key(b, 7)) < 0.5 { 0.0 } else { 0.35 },
        })
    }

    /// Tree crowns: up to 3 per block without a building over them.
    fn tree(&self, b: (i64, i64), x: f64, y: f64) -> Option<(f64, f64)> {
        for t in 0..3u64 {
            if uni(self.key(b, 10 + t)) > 0.5 {
                continue;
            }
            let cx = b.0 as f64 * BLOCK + BLOCK * uni(self.key(b, 20 + t));
            let cy = b.1 as f64 * BLOCK + BLOCK * uni(self.key(b, 30 + t));
            let r = 2.5 + 3.5 * uni(self.key(b, 40 + t));
            let d2 = (x - cx).powi(2) + (y - cy).powi(2);
            if d2 < r * r {
                let top = 8.0 + 12.0 * uni(self.key(b, 50 + t));
                return Some((top * (1.0 - 0.5 * d2 / (r * r)), top));
            }
        }
        None
    }
}

fn main() -> Result<()> {
    let a = Args::parse();
    let n = a.points;
    let side = (n as f64 / a.density).sqrt().max(1.0);
    let step = 1.0 / a.density.sqrt();
    let per_line = (side / step).ceil().max(1.0) as u64;
    let scene = Scene { seed: a.seed };

    let mut b = Builder::from((1, 4));
    b.point_format = Format::new(6)?;
    b.system_identifier = "msdenoise-lidar".into();
    b.generating_software = "msdenoise-lidar".into();
    b.transforms = Vector {
        x: Transform {
            scale: 0.001,
            offset: 500_000.0,
        },
        y: Transform {
            scale: 0.001,
            offset: 4_000_000.0,
        },
        z: Transform {
            scale: 0.001,
            offset: 0.0,
        },
    };
    let header = b.into_header()?;
    let mut w = Writer::from_path(&a.output, header)
        .with_context(|| format!("{}: cannot create", a.output.display()))?;
    for i in 0..n {
        let line = i / per_line;
        let along = (i % per_line) as f64;
        // Serpentine strips, jittered like a scanner's footprints.
        let xs = if line.is_multiple_of(2) {
            along
        } else {
            per_line as f64 - 1.0 - along
        };
        let x = (xs + 0.4 * (uni(i.wrapping_mul(3) ^ a.seed) - 0.5)) * step;
        let y = (line as f64 + 0.4 * (uni(i.wrapping_mul(5) ^ a.seed) - 0.5)) * step;
        let g = scene.ground(x, y);
        let blk = scene.block(x, y);
        let key = mix(i ^ (a.seed << 40));
        let mut class = 2u8;
        let mut returns = (1u8, 1u8);
        let mut z = g;
        let mut intensity = 900.0;
        if let Some(bd) = scene.building(blk) {
            let inside = x >= bd.x0 && x < bd.x1 && y >= bd.y0 && y < bd.y1;
            let edge = (x - bd.x0).min(bd.x1 - x).min(y - bd.y0).min(bd.y1 - y);
            let ground_b = scene.ground(bd.x0, bd.y0);
            if inside {
                class = 6;
                let ridge = 0.5 * (bd.y1 - bd.y0);
                let dy = (y - (bd.y0 + ridge)).abs();
                z = ground_b + bd.height + bd.gable * (ridge - dy);
                intensity = 1500.0;
                // A few wall hits along the eaves.
                if edge < 0.3 && uni(key ^ 7) < 0.3 {
                    z = ground_b + bd.height * uni(key ^ 8);
                }
            }
        }
        if class == 2 {
            if let Some((h, _top)) = scene.tree(blk, x, y) {
                let nr = 1 + (uni(key ^ 11) * 4.0) as u8;
                let r = 1 + (uni(key ^ 12) * nr as f64) as u8;
                returns = (r.min(nr), nr);
                if r < nr {
                    class = 5;
                    z = g + h * (0.3 + 0.7 * uni(key ^ 13));
                    intensity = 400.0;
                }
            }
        }
        z += a.noise * gauss(key ^ 21);
        let (mut px, mut py) = (x, y);
        px += 0.3 * a.noise * gauss(key ^ 22);
        py += 0.3 * a.noise * gauss(key ^ 23);
        if a.outlier_every > 0 && mix(key ^ 31).is_multiple_of(a.outlier_every) {
            class = 7;
            let u = uni(key ^ 32);
            z += if u < 0.2 {
                30.0 + 120.0 * uni(key ^ 33)
            } else if u < 0.6 {
                2.0 + 13.0 * uni(key ^ 35)
            } else {
                -(2.0 + 18.0 * uni(key ^ 34))
            };
        }
        let p = Point {
            x: 500_000.0 + px,
            y: 4_000_000.0 + py,
            z,
            intensity: (intensity * (0.8 + 0.4 * uni(key ^ 41))) as u16,
            return_number: returns.0,
            number_of_returns: returns.1,
            classification: Classification::new(class)?,
            scan_angle: (((along / per_line as f64) - 0.5) * 40.0) as f32,
            point_source_id: (line / 200) as u16,
            gps_time: Some(4.0e8 + i as f64 * 1e-5),
            ..Default::default()
        };
        w.write_point(p)?;
    }
    w.close()?;
    Ok(())
}
