//! A synthetic airborne LiDAR scene with ground truth, of any size: every
//! point is a pure function of the scene's parameters and its index, so a
//! 10 M-point tile is written in seconds without being held in memory, and
//! the evaluator regenerates the truth of any point instead of reading it.
//!
//! What a LiDAR user's tile has, and what a surface denoiser must get right:
//! - **ground**: rolling terrain with a 1.5 m terrace step (an embankment
//!   between two sharp edges);
//! - **buildings**: flat, gable and two-level roofs (sharp eaves, ridges and
//!   steps), with sparse wall points (walls facing the scanner, hit at a
//!   slant);
//! - **vegetation**: volumetric tree crowns and shrubs; a pulse into a crown
//!   gives several returns, the last of which often reaches the ground;
//! - **outliers**: isolated points 2–15 m above or 2–20 m below the surface
//!   (multipath) and 30–150 m above it (birds);
//! - **noise mostly along the beam**: the scanner flies along y at 1 000 m
//!   above the ground, lines 500 m apart (the first 150 m west of the
//!   tile, so a small tile is seen 8–14° off nadir), scanning across track; each
//!   return's range error is Gaussian along the beam, with a quarter of it
//!   across;
//! - the records of a real tile: ASPRS classes (or none, to test the
//!   unclassified case), return numbers, intensity, scan angle, GPS time in
//!   scan order (the file is in scan order, not spatially sorted).
//!
//! Coordinates here are metres in a local frame; [`UTM_OFFSET`] places the
//! tile in UTM zone 32N (EPSG:32632) when written.

use serde::{Deserialize, Serialize};

/// Where the local frame sits in UTM zone 32N.
pub const UTM_OFFSET: [f64; 3] = [500_000.0, 5_400_000.0, 0.0];

/// The scene's parameters: all a point depends on, with its index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    pub points: u64,
    /// Pulses per square metre.
    pub density: f64,
    /// Range noise along the beam (m, standard deviation).
    pub noise: f64,
    /// One point in this many is an outlier (0: none).
    pub outlier_every: u64,
    pub seed: u64,
    /// ASPRS classes as a classifier would give them; `false`: every point
    /// class 1 (unclassified).
    pub classified: bool,
    /// Share of the blocks that are forest: no building, crowns close
    /// together (a tile that is mostly canopy).
    #[serde(default)]
    pub forest: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        SceneParams {
            points: 100_000,
            density: 10.0,
            noise: 0.05,
            outlier_every: 1_000,
            seed: 1,
            classified: true,
            forest: 0.0,
        }
    }
}

/// What a point is, in truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum Kind {
    Ground = 0,
    Roof = 1,
    Wall = 2,
    Vegetation = 3,
    Outlier = 4,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Ground,
        Kind::Roof,
        Kind::Wall,
        Kind::Vegetation,
        Kind::Outlier,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Kind::Ground => "ground",
            Kind::Roof => "roof",
            Kind::Wall => "wall",
            Kind::Vegetation => "vegetation",
            Kind::Outlier => "outlier",
        }
    }

    /// Whether the point samples a surface (and has a true surface to be
    /// measured against).
    pub fn is_surface(self) -> bool {
        matches!(self, Kind::Ground | Kind::Roof | Kind::Wall)
    }
}

/// One point of the scene with its truth.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// The measured position (local frame, metres).
    pub pos: [f64; 3],
    /// Where the pulse met the surface, before noise (surfaces); the
    /// position itself for vegetation and outliers.
    pub truth: [f64; 3],
    /// The true surface's unit normal at `truth` (surfaces; zero otherwise).
    pub normal: [f64; 3],
    /// Horizontal distance from `truth` to the nearest sharp edge of the
    /// surface (eave, ridge, roof step, terrace edge, wall foot), metres;
    /// infinite where none is near.
    pub edge: f64,
    pub kind: Kind,
    pub class: u8,
    pub return_number: u8,
    pub number_of_returns: u8,
    pub intensity: u16,
    /// Scan angle, degrees (positive to +x).
    pub scan_angle: f32,
    pub gps_time: f64,
    pub point_source_id: u16,
}

/// SplitMix64's finaliser: a hash of a key.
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

/// Standard normal from a key (Box–Muller).
fn gauss(key: u64) -> f64 {
    let u1 = uni(key).max(1e-300);
    let u2 = uni(key ^ 0x5555_5555_5555_5555);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Side of a city block: each block holds at most one building and a few
/// trees and shrubs.
const BLOCK: f64 = 30.0;
/// Flying height above the ground and distance between flight lines.
const ALTITUDE: f64 = 1_000.0;
const LINE_SPACING: f64 = 500.0;
/// The first flight line's x: off the tile, so that the tile is seen
/// 8–14° off nadir at its smallest size and walls facing the line are hit.
const FIRST_LINE: f64 = -150.0;
/// The terrace step: height and horizontal width of its embankment.
const TERRACE_HEIGHT: f64 = 1.5;
const TERRACE_WIDTH: f64 = 1.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Roof {
    Flat,
    /// Ridge along the longer side; slope rise per run.
    Gable(f64),
    /// The footprint split across its longer side; the second part higher
    /// by this much.
    TwoLevel(f64),
}

#[derive(Clone, Copy, Debug)]
struct Building {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    /// Eave height above the ground at the footprint's corner.
    height: f64,
    base: f64,
    roof: Roof,
    /// Whether the ridge / split runs along x.
    along_x: bool,
}

impl Building {
    fn inside(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x < self.x1 && y >= self.y0 && y < self.y1
    }

    /// Distance from the footprint's boundary, inside.
    fn inset(&self, x: f64, y: f64) -> f64 {
        (x - self.x0)
            .min(self.x1 - x)
            .min(y - self.y0)
            .min(self.y1 - y)
    }

    /// Roof height, normal and distance to the nearest roof edge at (x, y)
    /// inside the footprint.
    fn roof(&self, x: f64, y: f64) -> (f64, [f64; 3], f64) {
        let eave = self.base + self.height;
        let rim = self.inset(x, y);
        // Across-ridge coordinate: distance from the centre line.
        let (c, half) = if self.along_x {
            (y - 0.5 * (self.y0 + self.y1), 0.5 * (self.y1 - self.y0))
        } else {
            (x - 0.5 * (self.x0 + self.x1), 0.5 * (self.x1 - self.x0))
        };
        match self.roof {
            Roof::Flat => (eave, [0.0, 0.0, 1.0], rim),
            Roof::Gable(slope) => {
                let z = eave + slope * (half - c.abs());
                let s = -c.signum() * slope;
                let n = if self.along_x {
                    normalize([0.0, -s, 1.0])
                } else {
                    normalize([-s, 0.0, 1.0])
                };
                (z, n, rim.min(c.abs()))
            }
            Roof::TwoLevel(step) => {
                let z = if c > 0.0 { eave + step } else { eave };
                (z, [0.0, 0.0, 1.0], rim.min(c.abs()))
            }
        }
    }
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

/// A vegetation volume: a tree crown or a shrub, an ellipsoid.
#[derive(Clone, Copy, Debug)]
struct Crown {
    cx: f64,
    cy: f64,
    radius: f64,
    /// Heights above the ground of the volume's bottom and top.
    bottom: f64,
    top: f64,
    /// Chance that a pulse's last return reaches the ground below.
    gap: f64,
    class: u8,
}

impl Crown {
    /// The volume's vertical extent above the ground at (x, y), if (x, y)
    /// is under it.
    fn column(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let d2 = ((x - self.cx).powi(2) + (y - self.cy).powi(2)) / (self.radius * self.radius);
        if d2 >= 1.0 {
            return None;
        }
        let mid = 0.5 * (self.bottom + self.top);
        let h = 0.5 * (self.top - self.bottom) * (1.0 - d2).sqrt();
        Some((mid - h, mid + h))
    }
}

/// The scene: a pure function from an index to a [`Sample`].
#[derive(Clone, Debug)]
pub struct Scene {
    pub params: SceneParams,
    /// Side of the square tile, metres.
    pub side: f64,
    step: f64,
    per_line: u64,
}

impl Scene {
    pub fn new(params: SceneParams) -> Scene {
        let side = (params.points as f64 / params.density).sqrt().max(1.0);
        let step = 1.0 / params.density.sqrt();
        let per_line = (side / step).ceil().max(1.0) as u64;
        Scene {
            params,
            side,
            step,
            per_line,
        }
    }

    fn key(&self, b: (i64, i64), what: u64) -> u64 {
        mix(self.params.seed
            ^ mix((b.0 as u64).wrapping_mul(0x1_0000_0001) ^ (b.1 as u64))
            ^ mix(what.wrapping_mul(0x9E37_79B9)))
    }

    /// The terrace step's signed distance: the embankment runs along a
    /// gently curved line across the tile; positive above it.
    fn terrace_coordinate(&self, x: f64, y: f64) -> f64 {
        let centre = 0.5 * self.side + 3.0 * (y / 57.0).sin();
        x - centre
    }

    /// Ground height, normal and distance to the terrace edges.
    fn ground(&self, x: f64, y: f64) -> (f64, [f64; 3], f64) {
        let s = (self.params.seed % 97) as f64;
        let (ax, ay) = (6.0 / 310.0, 6.0 / 270.0);
        let base = 30.0
            + 6.0 * (x / 310.0 + s).sin() * (y / 270.0).cos()
            + 2.0 * (x / 97.0 + y / 131.0 + 0.3 * s).sin();
        let mut dzdx = ax * (x / 310.0 + s).cos() * (y / 270.0).cos()
            + 2.0 / 97.0 * (x / 97.0 + y / 131.0 + 0.3 * s).cos();
        let mut dzdy = -ay * (x / 310.0 + s).sin() * (y / 270.0).sin()
            + 2.0 / 131.0 * (x / 97.0 + y / 131.0 + 0.3 * s).cos();
        // The embankment: a straight ramp between two sharp edges.
        let t = self.terrace_coordinate(x, y);
        let (lift, edge) = if t <= 0.0 {
            (0.0, -t)
        } else if t >= TERRACE_WIDTH {
            (TERRACE_HEIGHT, t - TERRACE_WIDTH)
        } else {
            let slope = TERRACE_HEIGHT / TERRACE_WIDTH;
            dzdx += slope;
            dzdy -= slope * 3.0 / 57.0 * (y / 57.0).cos();
            (slope * t, t.min(TERRACE_WIDTH - t))
        };
        (base + lift, normalize([-dzdx, -dzdy, 1.0]), edge)
    }

    fn is_forest(&self, b: (i64, i64)) -> bool {
        uni(self.key(b, 90)) < self.params.forest
    }

    fn building(&self, b: (i64, i64)) -> Option<Building> {
        if self.is_forest(b) || uni(self.key(b, 1)) > 0.6 {
            return None;
        }
        let bx = b.0 as f64 * BLOCK;
        let by = b.1 as f64 * BLOCK;
        let w = 9.0 + 12.0 * uni(self.key(b, 2));
        let d = 8.0 + 12.0 * uni(self.key(b, 3));
        let x0 = bx + 4.0 + (BLOCK - 8.0 - w) * uni(self.key(b, 4));
        let y0 = by + 4.0 + (BLOCK - 8.0 - d) * uni(self.key(b, 5));
        let kind = uni(self.key(b, 7));
        let roof = if kind < 0.3 {
            Roof::Flat
        } else if kind < 0.7 {
            Roof::Gable(0.35 + 0.25 * uni(self.key(b, 8)))
        } else {
            Roof::TwoLevel(2.0 + 3.0 * uni(self.key(b, 9)))
        };
        let (cx, cy) = (x0 + 0.5 * w, y0 + 0.5 * d);
        // Buildings stand on the ground at their centre (no terrace
        // crosses under a building: they sit on one side of it).
        let (g, _, _) = self.ground(cx, cy);
        let straddles = {
            let (a, b) = (
                self.terrace_coordinate(x0, cy),
                self.terrace_coordinate(x0 + w, cy),
            );
            a < TERRACE_WIDTH + 3.0 && b > -3.0
        };
        if straddles {
            return None;
        }
        Some(Building {
            x0,
            y0,
            x1: x0 + w,
            y1: y0 + d,
            height: 4.0 + 12.0 * uni(self.key(b, 6)),
            base: g,
            roof,
            along_x: w >= d,
        })
    }

    /// Up to five tree crowns and three shrubs per block (22 in a forest
    /// block), none over the building or the terrace.
    fn crown_at(
        &self,
        b: (i64, i64),
        building: Option<&Building>,
        x: f64,
        y: f64,
    ) -> Option<Crown> {
        // A forest block: crowns close together, and shrubs.
        let forest = self.is_forest(b);
        let (trees, shrubs) = if forest { (16u64, 6u64) } else { (5, 3) };
        for t in 0..trees + shrubs {
            let shrub = t >= trees;
            let chance = match (forest, shrub) {
                (true, _) => 0.9,
                (false, true) => 0.6,
                (false, false) => 0.7,
            };
            if uni(self.key(b, 100 + t)) > chance {
                continue;
            }
            let cx = b.0 as f64 * BLOCK + BLOCK * uni(self.key(b, 200 + t));
            let cy = b.1 as f64 * BLOCK + BLOCK * uni(self.key(b, 300 + t));
            let radius = if shrub {
                0.8 + 1.4 * uni(self.key(b, 400 + t))
            } else {
                3.0 + 4.0 * uni(self.key(b, 400 + t))
            };
            if let Some(bd) = building {
                let gap = radius + 1.0;
                if cx > bd.x0 - gap && cx < bd.x1 + gap && cy > bd.y0 - gap && cy < bd.y1 + gap {
                    continue;
                }
            }
            if self.terrace_coordinate(cx, cy).abs() < radius + TERRACE_WIDTH + 1.0 {
                continue;
            }
            let crown = if shrub {
                Crown {
                    cx,
                    cy,
                    radius,
                    bottom: 0.3,
                    top: 0.8 + 1.2 * uni(self.key(b, 500 + t)),
                    gap: 0.5,
                    class: 3,
                }
            } else {
                let top = 8.0 + 12.0 * uni(self.key(b, 500 + t));
                Crown {
                    cx,
                    cy,
                    radius,
                    bottom: 2.0 + 0.3 * top * uni(self.key(b, 600 + t)),
                    top,
                    gap: 0.35,
                    class: 5,
                }
            };
            if crown.column(x, y).is_some() {
                return Some(crown);
            }
        }
        None
    }

    /// Pulse `i`'s place on the scan pattern: serpentine scan lines across
    /// track (x), advancing along track (y), jittered like footprints.
    fn pulse(&self, i: u64) -> (f64, f64) {
        let line = i / self.per_line;
        let along = (i % self.per_line) as f64;
        let xs = if line.is_multiple_of(2) {
            along
        } else {
            self.per_line as f64 - 1.0 - along
        };
        let seed = self.params.seed;
        let x = (xs + 0.4 * (uni(i.wrapping_mul(3) ^ seed) - 0.5)) * self.step;
        let y = (line as f64 + 0.4 * (uni(i.wrapping_mul(5) ^ seed) - 0.5)) * self.step;
        (x, y)
    }

    /// The height and kind of what point `i`'s pulse would have met without
    /// noise or outlier (for reports on outliers).
    pub fn surface_below(&self, i: u64) -> (f64, Kind) {
        let mut p = self.params.clone();
        p.outlier_every = 0;
        p.noise = 0.0;
        let s = Scene::new(p).sample(i);
        (s.pos[2], s.kind)
    }

    /// Point `i`.
    pub fn sample(&self, i: u64) -> Sample {
        let p = &self.params;
        let (x, y) = self.pulse(i);
        let key = mix(i ^ (p.seed << 40));
        let blk = ((x / BLOCK).floor() as i64, (y / BLOCK).floor() as i64);
        let (g, gn, gedge) = self.ground(x, y);
        let building = self.building(blk);
        // The scanner: the nearest flight line, at ALTITUDE above.
        let sensor_x = ((x - FIRST_LINE) / LINE_SPACING).round() * LINE_SPACING + FIRST_LINE;
        let theta = ((x - sensor_x) / ALTITUDE).atan();
        let beam = [theta.sin(), 0.0, -theta.cos()];

        let mut s = Sample {
            pos: [x, y, g],
            truth: [x, y, g],
            normal: gn,
            edge: gedge,
            kind: Kind::Ground,
            class: 2,
            return_number: 1,
            number_of_returns: 1,
            intensity: 900,
            scan_angle: theta.to_degrees() as f32,
            gps_time: 3.0e8 + i as f64 * 2e-6,
            point_source_id: ((sensor_x - FIRST_LINE) / LINE_SPACING) as u16 + 1,
        };
        let mut noisy = true;
        if let Some(bd) = building.filter(|b| b.inside(x, y)) {
            let (z, n, edge) = bd.roof(x, y);
            s.truth = [x, y, z];
            s.normal = n;
            s.edge = edge;
            s.kind = Kind::Roof;
            s.class = 6;
            s.intensity = 1_500;
        } else if let Some(bd) = building.as_ref() {
            // A wall facing the scanner, hit at a slant, sparsely: pulses
            // landing within a band outside it (width = the height the beam
            // descends there times the beam's slope) hit the wall instead.
            let toward = if x < bd.x0 { theta > 0.0 } else { theta < 0.0 };
            let out = if x < bd.x0 { bd.x0 - x } else { x - bd.x1 };
            let eave = bd.roof(x.clamp(bd.x0, bd.x1 - 1e-9), y).0 - bd.base;
            let band = eave * theta.tan().abs();
            if y >= bd.y0 && y < bd.y1 && out >= 0.0 && out < band && toward {
                // Where the beam through (x, y, ground) meets the wall.
                let hz = out / theta.tan().abs();
                let wx = if x < bd.x0 { bd.x0 } else { bd.x1 };
                s.truth = [wx, y, bd.base + hz.min(eave)];
                s.normal = [if x < bd.x0 { -1.0 } else { 1.0 }, 0.0, 0.0];
                s.edge = hz.min(eave - hz).max(0.0);
                s.kind = Kind::Wall;
                s.class = 6;
                s.intensity = 1_100;
            } else if out >= 0.0 && y >= bd.y0 - 0.5 && y < bd.y1 + 0.5 {
                // Ground at the wall's foot: a sharp edge.
                s.edge = s.edge.min(out.abs());
            }
        }
        if s.kind == Kind::Ground {
            if let Some(c) = self.crown_at(blk, building.as_ref(), x, y) {
                let nr = 2 + (uni(key ^ 11) * 3.0) as u8;
                let r = 1 + (uni(key ^ 12) * nr as f64) as u8;
                s.return_number = r.min(nr);
                s.number_of_returns = nr;
                let reaches_ground = r == nr && uni(key ^ 14) < c.gap.max(0.3);
                if !reaches_ground {
                    let (lo, hi) = c.column(x, y).expect("under the crown");
                    // Early returns near the top, later ones deeper.
                    let depth = (r as f64 - 1.0 + uni(key ^ 13)) / nr as f64;
                    let z = g + hi - (hi - lo) * depth.powf(0.8);
                    s.pos = [
                        x + 0.3 * (uni(key ^ 15) - 0.5),
                        y + 0.3 * (uni(key ^ 16) - 0.5),
                        z,
                    ];
                    s.truth = s.pos;
                    s.normal = [0.0; 3];
                    s.edge = f64::INFINITY;
                    s.kind = Kind::Vegetation;
                    s.class = if c.class == 3 {
                        3
                    } else if z - g < 5.0 {
                        4
                    } else {
                        5
                    };
                    s.intensity = 400;
                    noisy = false;
                }
            }
        }
        if noisy {
            // Range noise along the beam, a quarter of it across.
            let e = p.noise * gauss(key ^ 21);
            let (ex, ey) = (
                0.25 * p.noise * gauss(key ^ 22),
                0.25 * p.noise * gauss(key ^ 23),
            );
            s.pos = [
                s.truth[0] + e * beam[0] + ex * beam[2].abs(),
                s.truth[1] + ey,
                s.truth[2] + e * beam[2] + ex * beam[0].abs(),
            ];
        }
        if p.outlier_every > 0 && mix(key ^ 31).is_multiple_of(p.outlier_every) {
            let u = uni(key ^ 32);
            let dz = if u < 0.2 {
                30.0 + 120.0 * uni(key ^ 33)
            } else if u < 0.6 {
                2.0 + 13.0 * uni(key ^ 35)
            } else {
                -(2.0 + 18.0 * uni(key ^ 34))
            };
            s.pos[2] += dz;
            s.truth = s.pos;
            s.normal = [0.0; 3];
            s.edge = f64::INFINITY;
            // A coarse classifier calls it what lies below it.
            if s.kind == Kind::Vegetation || s.kind == Kind::Wall {
                s.class = if s.kind == Kind::Wall { 6 } else { 2 };
            }
            s.kind = Kind::Outlier;
            s.return_number = 1;
            s.number_of_returns = 1;
        }
        if !p.classified {
            s.class = 1;
        }
        s
    }
}

/// The WKT of the scene's CRS (EPSG:32632, WGS 84 / UTM zone 32N).
pub const WKT: &str = r#"PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",9],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH],AUTHORITY["EPSG","32632"]]"#;

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(points: u64) -> Scene {
        Scene::new(SceneParams {
            points,
            ..Default::default()
        })
    }

    #[test]
    fn points_are_a_pure_function_of_the_index() {
        let s = scene(50_000);
        for i in [0u64, 17, 4_999, 49_999] {
            let (a, b) = (s.sample(i), s.sample(i));
            assert_eq!(a.pos, b.pos);
            assert_eq!(a.class, b.class);
        }
    }

    #[test]
    fn every_kind_is_present_in_plausible_shares() {
        let s = scene(200_000);
        let mut count = [0u64; 5];
        for i in 0..200_000 {
            count[s.sample(i).kind as usize] += 1;
        }
        let share = |k: Kind| count[k as usize] as f64 / 200_000.0;
        assert!(share(Kind::Ground) > 0.4, "{count:?}");
        assert!(share(Kind::Roof) > 0.1, "{count:?}");
        assert!(share(Kind::Vegetation) > 0.05, "{count:?}");
        assert!(count[Kind::Wall as usize] > 50, "{count:?}");
        assert!(count[Kind::Outlier as usize] > 100, "{count:?}");
    }

    #[test]
    fn surface_samples_lie_on_their_surface_within_the_noise() {
        let s = scene(100_000);
        let mut sum = 0.0;
        let mut n = 0;
        for i in 0..100_000 {
            let p = s.sample(i);
            if !p.kind.is_surface() {
                continue;
            }
            let d: f64 = (0..3).map(|a| (p.pos[a] - p.truth[a]) * p.normal[a]).sum();
            sum += d * d;
            n += 1;
        }
        let rms = (sum / n as f64).sqrt();
        // Mostly-vertical beams: the normal component is most of the noise.
        assert!(rms > 0.7 * 0.05 && rms < 1.05 * 0.05, "rms {rms}");
    }

    #[test]
    fn roofs_have_every_kind_and_edges() {
        let s = scene(400_000);
        let (mut ridge, mut near_edge) = (0, 0);
        for i in 0..400_000 {
            let p = s.sample(i);
            if p.kind == Kind::Roof {
                if p.normal[2] < 0.99 {
                    ridge += 1;
                }
                if p.edge < 0.5 {
                    near_edge += 1;
                }
            }
        }
        assert!(ridge > 1_000 && near_edge > 1_000, "{ridge} {near_edge}");
    }
}
