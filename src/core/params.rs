//! Parameters of the method. Every spatial default is a multiple of the
//! *local* point spacing (the mean distance from a point to its k nearest
//! neighbours), and every range default derives from the automatic range
//! bandwidths, so the same defaults work on a unit-box model and on a 1 km
//! LiDAR tile.

use serde::Serialize;
use std::str::FromStr;

/// Which filter to run. `MeanShift` is the paper's method; the others are the
/// comparisons it discusses, in the same engine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Steps 1–4: mean-shift normals, clustered influence regions, trilateral filter.
    #[value(name = "meanshift")]
    MeanShift,
    /// Mean-shift normals and the trilateral filter over all of `N_k(i)`,
    /// without clustering (the paper's Fig. 7b).
    Trilateral,
    /// PCA normals, `Q_i = N_k(i)` and `s_H = ∞`: the bilateral point filter
    /// that the paper's method reduces to (Sect. 4).
    Bilateral,
    /// The k-NN average (the paper's Fig. 6 baseline); moves points freely.
    Laplacian,
}

/// The kernel profile `g` of the mean shift (Eq. 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// `g(rho) = exp(-rho²/2)`.
    Gaussian,
    /// The Epanechnikov kernel's profile: weight 1 for `rho < 1` (Eq. 8), 0 beyond.
    Epanechnikov,
}

/// How step 3 decides that two modes are similar.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Clustering {
    /// Neighbours whose modes are closer than `r` in space and closer than 1
    /// in range distance.
    Pairwise,
    /// The paper's octree variant: modes in the same cell of size `r` (cells
    /// keyed to a global origin, so every tile cuts the same cells) and
    /// closer than 1 in range distance.
    Octree,
}

/// The largest distance a point may move ([`Params::max_displacement`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Cap {
    /// A multiple of the estimated noise σ.
    Sigma(f64),
    /// A length, in the cloud's unit (metres for LiDAR).
    Length(f64),
    /// No cap.
    None,
}

impl Cap {
    /// The default: 6 σ. Measured on the fandisk cases (σ = 0.2, 0.5 and
    /// 1 % of the diagonal) no surface point moves more than 5.2 σ, so no
    /// mesh result changes; on the LiDAR scene (σ = 5 cm) 6 points in
    /// 100 000 move more than 6 σ without a cap, each of them an outlier or
    /// beside one.
    pub const DEFAULT: Cap = Cap::Sigma(6.0);

    /// The cap as a length, at noise `sigma`; infinite for none.
    pub fn length(&self, sigma: f64) -> f64 {
        match *self {
            Cap::Sigma(m) => m * sigma,
            Cap::Length(l) => l,
            Cap::None => f64::INFINITY,
        }
    }
}

impl FromStr for Cap {
    type Err = String;

    /// Parses `0.3` or `0.3m` (a length), `6sigma` or `6σ` (a multiple of
    /// σ), or `none`: `--max-displacement`.
    fn from_str(s: &str) -> Result<Cap, String> {
        let t = s.trim().to_ascii_lowercase();
        if t == "none" || t == "off" {
            return Ok(Cap::None);
        }
        let (num, sigma) = if let Some(n) = t.strip_suffix("sigma").or_else(|| t.strip_suffix('σ'))
        {
            (n, true)
        } else {
            (t.strip_suffix('m').unwrap_or(&t), false)
        };
        let v: f64 = num
            .trim()
            .parse()
            .map_err(|_| format!("{s:?} is not a distance (examples: 0.3, 0.3m, 6sigma, none)"))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("{s:?}: the distance must be positive"));
        }
        Ok(if sigma { Cap::Sigma(v) } else { Cap::Length(v) })
    }
}

/// [`Params::volume_threshold`] as `--volume-threshold` spells it: a
/// positive number or `off`. (A newtype: clap reads a bare `Option` field
/// as an optional flag and would ask the parser for the inner `f64`.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeThreshold(pub Option<f64>);

impl FromStr for VolumeThreshold {
    type Err = String;

    fn from_str(s: &str) -> Result<VolumeThreshold, String> {
        if s.eq_ignore_ascii_case("off") {
            return Ok(VolumeThreshold(None));
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(VolumeThreshold(Some(v))),
            _ => Err(format!("{s:?} is not a positive number or off")),
        }
    }
}

/// A value of one of the command line's value enums ([`Method`],
/// [`Kernel`], [`Clustering`], ...) from its name there, for callers that
/// are not clap (the Python package): the same names, and a wrong one
/// answered with the possible values, as clap lists them.
pub fn parse_choice<T: clap::ValueEnum>(s: &str) -> Result<T, String> {
    T::from_str(s, false).map_err(|_| {
        let names: Vec<String> = T::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value())
            .map(|p| p.get_name().to_string())
            .collect();
        format!("[possible values: {}]", names.join(", "))
    })
}

/// Everything that steers one run. `None` means "choose automatically".
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Params {
    pub method: Method,
    /// Neighbourhood size k; `None`: chosen from the estimated noise level.
    pub k: Option<usize>,
    /// Passes of the four steps; `None`: chosen from the estimated noise level.
    pub iterations: Option<usize>,
    pub kernel: Kernel,
    /// Normal bandwidth `h_n`; `None`: the paper's automatic rule.
    pub h_normal: Option<f64>,
    /// Curvature bandwidth `h_H`; `None`: the paper's automatic rule.
    pub h_curvature: Option<f64>,
    /// Mean-shift step limit.
    pub max_shift_steps: usize,
    /// Mean-shift convergence: stop when the range shift falls below this
    /// (in bandwidth units). The default 0.02 takes 13 % fewer steps than
    /// 0.01 on fandisk (σ = 0.5 %: 3.94 against 4.54 a point) with every
    /// quality figure at σ = 0.2, 0.5 and 1 % within 0.4 %; 0.03 and 0.05
    /// save more but lose up to 0.7 % and 1.3 % of normal accuracy at
    /// σ = 1 %.
    pub shift_epsilon: f64,
    pub clustering: Clustering,
    /// Mode-similarity radius `r`, in units of local spacing (pairwise) or
    /// of the global median spacing (octree cell size).
    pub mode_radius: f64,
    /// Spatial kernel width `s_d` of Eq. 14, in units of local spacing.
    pub sigma_spatial: f64,
    /// Normal-offset kernel width `s_h` of Eq. 14, in units of local spacing.
    pub sigma_offset: f64,
    /// Curvature kernel width `s_H` of Eq. 14, in units of `h_H`.
    pub sigma_curvature: f64,
    /// Whether to label the segments (step 3's connected components of
    /// similar modes) at the last pass, for the mean-shift method. The
    /// influence regions `Q_i` that the filter uses are made either way;
    /// the labels are an output only (a union-find over every edge: 4 % of
    /// a pass at k = 12), so a caller that does not write them can skip them.
    pub segment_labels: bool,
    /// No point moves farther than this; a point the filter would move
    /// farther, or that lies farther off the surface its neighbours form,
    /// is an outlier and stays where it is (see [`super::surface`]).
    pub max_displacement: Cap,
    /// A point whose neighbourhood spreads more than this many noise σ off
    /// a surface lies in a volume and is not moved; `None`: every point is
    /// taken for a surface sample.
    pub volume_threshold: Option<f64>,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::MeanShift,
            k: None,
            iterations: None,
            kernel: Kernel::Gaussian,
            h_normal: None,
            h_curvature: None,
            max_shift_steps: 20,
            shift_epsilon: 2e-2,
            clustering: Clustering::Pairwise,
            mode_radius: 2.0,
            sigma_spatial: 1.0,
            sigma_offset: 1.5,
            sigma_curvature: 2.0,
            segment_labels: true,
            max_displacement: Cap::DEFAULT,
            volume_threshold: Some(3.0),
        }
    }
}

impl Params {
    /// Whether a run needs the noise estimate: for an automatic choice, the
    /// octree cell, or the surface test (whose thresholds are in σ).
    pub fn needs_noise_estimate(&self) -> bool {
        self.k.is_none()
            || self.iterations.is_none()
            || self.clustering == Clustering::Octree
            || self.volume_threshold.is_some()
            || matches!(self.max_displacement, Cap::Sigma(_))
    }

    /// Checks ranges; the error names the parameter.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |name: &'static str, what: &str| {
            Err(crate::Error::InvalidParameter {
                name,
                what: what.to_string(),
            })
        };
        if let Some(k) = self.k {
            if !(1..=1024).contains(&k) {
                return bad("k", "must be between 1 and 1024");
            }
        }
        if let Some(it) = self.iterations {
            if it > 1000 {
                return bad("iterations", "must be at most 1000");
            }
        }
        let positive = [
            ("h-normal", self.h_normal),
            ("h-curvature", self.h_curvature),
            ("mode-radius", Some(self.mode_radius)),
            ("sigma-spatial", Some(self.sigma_spatial)),
            ("sigma-offset", Some(self.sigma_offset)),
            ("sigma-curvature", Some(self.sigma_curvature)),
            ("shift-epsilon", Some(self.shift_epsilon)),
            ("volume-threshold", self.volume_threshold),
            (
                "max-displacement",
                match self.max_displacement {
                    Cap::Sigma(v) | Cap::Length(v) => Some(v),
                    Cap::None => None,
                },
            ),
        ];
        for (name, v) in positive {
            if let Some(v) = v {
                if !(v > 0.0 && v.is_finite()) {
                    return bad(name, "must be a positive finite number");
                }
            }
        }
        Ok(())
    }
}
