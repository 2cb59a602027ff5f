//! Small deterministic test clouds: shapes with known surfaces and
//! seeded Gaussian noise.
#![allow(dead_code)]

pub type Vec3 = [f64; 3];

/// SplitMix64: a tiny seeded generator, enough for test data.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    pub fn gauss3(&mut self, sigma: f64) -> Vec3 {
        [
            sigma * self.gauss(),
            sigma * self.gauss(),
            sigma * self.gauss(),
        ]
    }
}

/// A noisy sampled surface with the clean positions it came from.
pub struct Case {
    pub clean: Vec<Vec3>,
    pub noisy: Vec<Vec3>,
}

fn with_noise(clean: Vec<Vec3>, sigma: f64, rng: &mut Rng) -> Case {
    let noisy = clean
        .iter()
        .map(|p| {
            let e = rng.gauss3(sigma);
            [p[0] + e[0], p[1] + e[1], p[2] + e[2]]
        })
        .collect();
    Case { clean, noisy }
}

/// `n` points uniform on the unit square `z = 0`, isotropic noise `sigma`.
pub fn plane(n: usize, sigma: f64, seed: u64) -> Case {
    let mut rng = Rng::new(seed);
    let clean = (0..n)
        .map(|_| [rng.uniform(), rng.uniform(), 0.0])
        .collect();
    with_noise(clean, sigma, &mut rng)
}

/// `n` points on the two faces of a plate `thickness` σ thick over the unit
/// square (`z = ±thickness·σ/2`, half on each), isotropic noise `sigma`:
/// a thin part, whose neighbourhoods hold both faces.
pub fn thin_plate(n: usize, sigma: f64, thickness: f64, seed: u64) -> Case {
    let mut rng = Rng::new(seed);
    let half = thickness * sigma / 2.0;
    let clean = (0..n)
        .map(|i| {
            let z = if i % 2 == 0 { half } else { -half };
            [rng.uniform(), rng.uniform(), z]
        })
        .collect();
    with_noise(clean, sigma, &mut rng)
}

/// `n` points uniform on the unit sphere.
pub fn sphere(n: usize, sigma: f64, seed: u64) -> Case {
    let mut rng = Rng::new(seed);
    let clean = (0..n)
        .map(|_| {
            let z = 2.0 * rng.uniform() - 1.0;
            let phi = 2.0 * std::f64::consts::PI * rng.uniform();
            let r = (1.0 - z * z).sqrt();
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect();
    with_noise(clean, sigma, &mut rng)
}

/// `n` points uniform on the surface of the unit cube `[0, 1]³`.
pub fn cube(n: usize, sigma: f64, seed: u64) -> Case {
    let mut rng = Rng::new(seed);
    let clean = (0..n)
        .map(|_| {
            let face = (rng.next_u64() % 6) as usize;
            let (u, v) = (rng.uniform(), rng.uniform());
            let axis = face / 2;
            let side = (face % 2) as f64;
            let mut p = [0.0; 3];
            p[axis] = side;
            p[(axis + 1) % 3] = u;
            p[(axis + 2) % 3] = v;
            p
        })
        .collect();
    with_noise(clean, sigma, &mut rng)
}

/// Distance from `p` to the surface of the unit cube.
pub fn cube_distance(p: Vec3) -> f64 {
    let inside = p.iter().all(|&c| (0.0..=1.0).contains(&c));
    if inside {
        p.iter()
            .map(|&c| c.min(1.0 - c))
            .fold(f64::INFINITY, f64::min)
    } else {
        let d: f64 = p
            .iter()
            .map(|&c| (0.0 - c).max(c - 1.0).max(0.0).powi(2))
            .sum();
        d.sqrt()
    }
}

/// Distance from a clean cube point to the nearest cube edge.
pub fn cube_edge_distance(p: Vec3) -> f64 {
    // On a face, the distance to the face's border.
    let mut best = f64::INFINITY;
    for axis in 0..3 {
        let on_face = p[axis] == 0.0 || p[axis] == 1.0;
        if on_face {
            for other in [(axis + 1) % 3, (axis + 2) % 3] {
                best = best.min(p[other].min(1.0 - p[other]));
            }
        }
    }
    best
}

pub fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        s += v * v;
        n += 1;
    }
    (s / n.max(1) as f64).sqrt()
}

/// Writes positions only (no other attribute) to `path`, format by extension.
pub fn write_cloud(path: &std::path::Path, points: &[Vec3]) {
    use msdenoise::io::{self, ExtraFields, PointSet};
    io::write(
        path,
        &PointSet::from_positions(points.to_vec()),
        points,
        &ExtraFields::default(),
    )
    .unwrap();
}

/// The VLR the LAS test files carry.
pub fn test_vlr() -> las::Vlr {
    las::Vlr {
        user_id: "msdenoise-test".into(),
        record_id: 42,
        description: "a test vlr".into(),
        data: b"hello vlr".to_vec(),
    }
}

/// The two EVLRs the LAS 1.4 test files carry.
pub fn test_evlrs() -> Vec<las::Vlr> {
    vec![
        las::Vlr {
            user_id: "msdenoise-test".into(),
            record_id: 43,
            description: "first evlr".into(),
            data: vec![1, 2, 3, 4, 5],
        },
        las::Vlr {
            user_id: "msdenoise-test".into(),
            record_id: 44,
            description: "second evlr".into(),
            data: b"the second one".to_vec(),
        },
    ]
}

/// LAS transforms: `scale` per axis, x and y offsets, z offset 0.
pub fn las_transforms(
    scale: [f64; 3],
    x_offset: f64,
    y_offset: f64,
) -> las::Vector<las::Transform> {
    let t = |scale, offset| las::Transform { scale, offset };
    las::Vector {
        x: t(scale[0], x_offset),
        y: t(scale[1], y_offset),
        z: t(scale[2], 0.0),
    }
}
