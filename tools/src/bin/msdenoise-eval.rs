//! msdenoise-eval: measure a denoised cloud against its ground-truth mesh.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;

use msdenoise_tools::mesh::read_off;
use msdenoise_tools::metrics::{evaluate, EvalOptions, Report};
use msdenoise_tools::ply;

/// Evaluate a denoised cloud against the ground-truth mesh.
///
/// OUT.ply must carry x,y,z (denoised), gt_x,gt_y,gt_z (clean sample) and
/// in_x,in_y,in_z (noisy input), as written by msdenoise-gen and kept by the
/// denoiser. The mesh is used as is (msdenoise-gen --mesh-out writes it in
/// final unit-box coordinates); --normalize applies the generator's unit-box
/// transform to a raw mesh instead.
///
/// ALL LENGTHS ARE IN UNITS OF 1e-3 OF THE UNIT BOX (largest model extent =
/// 1), in both the table and --json; angles in degrees.
///
/// Figures: p2m = exact point-to-triangle distance to the mesh (mean, RMS,
/// max); normal error = mean unsigned angle between the PCA normal (point and
/// its K nearest neighbours) and the normal of the closest triangle; drift =
/// tangential part of (output - input) in the tangent plane of the triangle
/// closest to the clean position (L2 = RMS over points, Linf = max); sharp =
/// p2m RMS over the points whose clean position lies within SHARP_RADIUS of
/// a sharp edge (two faces whose normals differ by more than SHARP_ANGLE).
/// input_* are the same figures for the noisy input positions.
#[derive(Parser, Debug)]
#[command(name = "msdenoise-eval", version, verbatim_doc_comment)]
struct Args {
    /// Ground-truth triangle mesh (OFF), in the cloud's coordinates.
    #[arg(long, value_name = "GT.off")]
    mesh: PathBuf,
    /// The cloud to evaluate (PLY with x,y,z, gt_*, in_*).
    #[arg(value_name = "OUT.ply")]
    cloud: PathBuf,
    /// Print one JSON object instead of the table (same 1e-3 units).
    #[arg(long)]
    json: bool,
    /// Scale the mesh into the unit box first (for a raw mesh such as the
    /// one given to msdenoise-gen --mesh).
    #[arg(long)]
    normalize: bool,
    /// Neighbours for the PCA normals.
    #[arg(long, default_value_t = 12)]
    k: usize,
    /// Dihedral angle (between face normals) above which an edge is sharp,
    /// degrees.
    #[arg(long, default_value_t = 30.0)]
    sharp_angle: f64,
    /// Distance (unit-box units) from a sharp edge within which a point
    /// counts as a sharp point.
    #[arg(long, default_value_t = 0.01)]
    sharp_radius: f64,
}

fn table(r: &Report, secs: f64) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
    let _ = writeln!(t, "points            {}", r.n);
    let _ = writeln!(
        t,
        "mesh              {} triangles, {} sharp edges",
        r.triangles, r.sharp_edges
    );
    let _ = writeln!(
        t,
        "units             1e-3 of the unit box; angles in degrees"
    );
    let _ = writeln!(t, "                  {:>12} {:>12}", "output", "input");
    let _ = writeln!(
        t,
        "p2m mean          {:>12.4} {:>12.4}",
        r.p2m_mean, r.input_p2m_mean
    );
    let _ = writeln!(
        t,
        "p2m RMS           {:>12.4} {:>12.4}",
        r.p2m_rms, r.input_p2m_rms
    );
    let _ = writeln!(t, "p2m max           {:>12.4}", r.p2m_max);
    let _ = writeln!(
        t,
        "normal error      {:>12.3} {:>12.3}",
        r.normal_err_deg, r.input_normal_err_deg
    );
    let _ = writeln!(
        t,
        "sharp RMS         {:>12} {:>12}   ({} sharp points)",
        opt(r.sharp_rms),
        opt(r.input_sharp_rms),
        r.sharp_count
    );
    let _ = writeln!(t, "drift L2          {:>12.4}", r.drift_l2);
    let _ = writeln!(t, "drift Linf        {:>12.4}", r.drift_linf);
    let _ = writeln!(t, "time              {secs:.3} s");
    t
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("msdenoise-eval: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    let t0 = Instant::now();
    let mut mesh = read_off(&args.mesh)?;
    if args.normalize {
        mesh.normalize_unit_box()
            .with_context(|| format!("scaling {} to the unit box", args.mesh.display()))?;
    }
    let cols = ply::read(&args.cloud)?;
    let ctx = || format!("reading positions from {}", args.cloud.display());
    let out = cols.points("").with_context(ctx)?;
    let gt = cols.points("gt_").with_context(ctx)?;
    let inp = cols.points("in_").with_context(ctx)?;
    let opt = EvalOptions {
        k: args.k.max(1),
        sharp_angle_deg: args.sharp_angle,
        sharp_radius: args.sharp_radius,
    };
    let r = evaluate(&mesh, &out, &gt, &inp, &opt).with_context(|| {
        format!(
            "evaluating {} against {}",
            args.cloud.display(),
            args.mesh.display()
        )
    })?;
    let text = if args.json {
        serde_json::to_string(&r).context("serialising the report")? + "\n"
    } else {
        table(&r, t0.elapsed().as_secs_f64())
    };
    // A reader that went away (`msdenoise-eval ... | head -3`) is not an
    // error, as for `msdenoise info`.
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.context("could not write to standard output"),
    }
}
