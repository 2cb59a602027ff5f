//! msdenoise-gen: sample a mesh or an analytic shape, add seeded Gaussian
//! noise, and write a PLY cloud carrying the noisy, clean and input
//! positions (plus, optionally, the ground-truth mesh in final coordinates).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{ArgGroup, Parser, ValueEnum};

use msdenoise_tools::hard_shapes::{self, thickness_for};
use msdenoise_tools::mesh::{read_off, write_off};
use msdenoise_tools::ply;
use msdenoise_tools::rng::Rng;
use msdenoise_tools::sample::add_noise;
use msdenoise_tools::shapes::{Model, Shape};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ShapeArg {
    /// Unit square at z = 0.
    Plane,
    /// Sphere of radius 0.5 centred in the unit box (sampled exactly on it).
    Sphere,
    /// Surface of the unit cube (sharp edges and corners).
    Cube,
    /// Undulating height field with four box buildings.
    Terrain,
    /// Bent sheet whose two faces are --thickness noise σ apart.
    ThinPlate,
    /// Box body with a double-sided fin --thickness noise σ thick on top.
    Fin,
    /// Sphere displaced by seeded bumps and ridges at three scales (fine
    /// relief, no sharp edge); the shape follows --seed.
    Organic,
}

/// Generate a noisy test cloud from a triangle mesh (OFF) or an analytic
/// shape.
///
/// The model is first scaled into the unit box (min corner at the origin,
/// largest extent 1); points are sampled area-uniformly, then isotropic
/// Gaussian noise of standard deviation sigma = NOISE x (diagonal of the
/// model's bounding box) is added per axis. The PLY output (binary, doubles)
/// has x,y,z (noisy), gt_x,gt_y,gt_z (clean sample) and in_x,in_y,in_z (the
/// noisy position again, kept by the denoiser as the input position).
/// The same seed gives the same clean samples at every noise level.
#[derive(Parser, Debug)]
#[command(name = "msdenoise-gen", version)]
#[command(group(ArgGroup::new("model").required(true).args(["mesh", "shape"])))]
struct Args {
    /// Triangle mesh to sample (OFF; polygons are fan-triangulated).
    #[arg(long, value_name = "FILE.off")]
    mesh: Option<PathBuf>,
    /// Analytic shape to sample instead of a mesh.
    #[arg(long, value_enum)]
    shape: Option<ShapeArg>,
    /// Number of points.
    #[arg(long, short = 'n', default_value_t = 100_000)]
    points: usize,
    /// Noise standard deviation as a fraction of the bounding-box diagonal.
    #[arg(long, default_value_t = 0.005)]
    noise: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Thickness of thin-plate and fin, in noise σ (which is --noise times
    /// the shape's diagonal).
    #[arg(long, default_value_t = 4.0, value_name = "SIGMAS")]
    thickness: f64,
    /// Output PLY file.
    #[arg(short = 'o', long = "output", value_name = "OUT.ply")]
    output: PathBuf,
    /// Also write the ground-truth mesh, in the final (unit-box) coordinates,
    /// as OFF: the file msdenoise-eval takes with --mesh.
    #[arg(long, value_name = "GT.off")]
    mesh_out: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("msdenoise-gen: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<()> {
    if args.points == 0 {
        bail!("--points must be at least 1");
    }
    if !args.noise.is_finite() || args.noise < 0.0 {
        bail!("--noise must be a finite number >= 0 (got {})", args.noise);
    }
    let t0 = Instant::now();
    let (model, source) = match (&args.mesh, args.shape) {
        (Some(path), _) => {
            let mesh = read_off(path)?;
            let model = Model::from_mesh(mesh)
                .with_context(|| format!("scaling {} to the unit box", path.display()))?;
            (model, format!("mesh {}", path.display()))
        }
        (None, Some(s)) => {
            let value = s.to_possible_value().context("every shape has a name")?;
            let name = format!("shape {}", value.get_name());
            let thin = |build: fn(f64) -> msdenoise_tools::mesh::Mesh| -> Result<(Model, String)> {
                if !(args.thickness.is_finite() && args.thickness > 0.0 && args.noise > 0.0) {
                    bail!(
                        "--{name} needs --noise > 0 and --thickness > 0: its thickness is in noise σ"
                    );
                }
                let t = thickness_for(args.thickness, args.noise, build);
                let model = Model::from_mesh(build(t))?;
                Ok((
                    model,
                    format!("{name} thickness {} sigma = {t:.6}", args.thickness),
                ))
            };
            match s {
                ShapeArg::Plane => (Model::shape(Shape::Plane), name),
                ShapeArg::Sphere => (Model::shape(Shape::Sphere), name),
                ShapeArg::Cube => (Model::shape(Shape::Cube), name),
                ShapeArg::Terrain => (Model::shape(Shape::Terrain), name),
                ShapeArg::ThinPlate => thin(hard_shapes::thin_plate)?,
                ShapeArg::Fin => thin(hard_shapes::fin)?,
                ShapeArg::Organic => (
                    Model::from_mesh(hard_shapes::organic(args.seed))?,
                    format!("{name} seed {}", args.seed),
                ),
            }
        }
        (None, None) => bail!("give --mesh FILE.off or --shape NAME"),
    };
    let diag = model.bbox.diagonal();
    let sigma = args.noise * diag;
    let clean = model.sample(args.points, &mut Rng::new(args.seed, 0))?;
    let noisy = add_noise(&clean, sigma, &mut Rng::new(args.seed, 1));
    let t_sample = t0.elapsed();

    let col = |v: &[[f64; 3]], k: usize| v.iter().map(|p| p[k]).collect::<Vec<f64>>();
    let (x, y, z) = (col(&noisy, 0), col(&noisy, 1), col(&noisy, 2));
    let (gx, gy, gz) = (col(&clean, 0), col(&clean, 1), col(&clean, 2));
    let comments = vec![
        format!("msdenoise-gen {source}"),
        format!(
            "points {} seed {} noise {} sigma {:e} bbox_diagonal {}",
            args.points, args.seed, args.noise, sigma, diag
        ),
        "coordinates: unit box (min corner at origin, largest extent 1)".to_string(),
    ];
    ply::write_f64(
        &args.output,
        &[
            "x", "y", "z", "gt_x", "gt_y", "gt_z", "in_x", "in_y", "in_z",
        ],
        &[&x, &y, &z, &gx, &gy, &gz, &x, &y, &z],
        &comments,
    )?;
    if let Some(path) = &args.mesh_out {
        write_off(
            path,
            &model.mesh,
            &format!(
                "msdenoise-gen ground truth for {source}\n\
                 final coordinates (unit box): evaluate without rescaling"
            ),
        )?;
    }
    eprintln!(
        "msdenoise-gen: {source}: {} triangles, area {:.6}, bbox diagonal {:.6}, sigma {:.6e}; \
         {} points -> {} ({:.3} s, sampling {:.3} s)",
        model.mesh.tris.len(),
        model.mesh.area(),
        diag,
        sigma,
        args.points,
        args.output.display(),
        t0.elapsed().as_secs_f64(),
        t_sample.as_secs_f64()
    );
    Ok(())
}
