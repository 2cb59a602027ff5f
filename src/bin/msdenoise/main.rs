//! The `msdenoise` command: a thin layer over the library.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use msdenoise::core::{self, Clustering, Kernel, Method, Params};
use msdenoise::io::{self, ExtraFields};
use std::path::{Path, PathBuf};
use std::time::Instant;

mod terminal;

#[derive(Parser)]
#[command(
    name = "msdenoise",
    version,
    about = "Mean shift denoising of point-sampled surfaces (Hu, Peng, Forrest)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per run: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Denoise a point cloud: moves each point along its filtered normal.
    Denoise(DenoiseArgs),
    /// Print format, point count, bounds, estimated spacing and noise.
    Info {
        /// Input file (.ply, .xyz, .txt, .las, .laz).
        input: PathBuf,
    },
}

#[derive(Args)]
struct DenoiseArgs {
    /// Input file (.ply, .xyz, .txt, .las, .laz).
    input: PathBuf,
    /// Output file; its extension chooses the format.
    #[arg(short, long)]
    output: PathBuf,
    /// Filter: the paper's method or one of its comparisons.
    #[arg(long, value_enum, default_value = "meanshift")]
    method: Method,
    /// Neighbourhood size k [default: chosen from the estimated noise-to-spacing ratio r: π (3.5 r)², 24 to 128].
    #[arg(long)]
    k: Option<usize>,
    /// Passes of the four steps [default: from the noise-to-spacing ratio r: round(1 + r), 2 to 4].
    #[arg(long)]
    iterations: Option<usize>,
    /// Mean-shift kernel.
    #[arg(long, value_enum, default_value = "gaussian")]
    kernel: Kernel,
    /// Normal range bandwidth h_n (unitless, differences of unit normals) [default: per pass, the paper's automatic rule scaled by √(12/k)].
    #[arg(long)]
    h_normal: Option<f64>,
    /// Curvature range bandwidth h_H (unitless surface variation) [default: per pass, the paper's automatic rule].
    #[arg(long)]
    h_curvature: Option<f64>,
    /// Mode clustering: pairwise test or the paper's octree cells.
    #[arg(long, value_enum, default_value = "pairwise")]
    clustering: Clustering,
    /// Mode-similarity radius r, in units of local point spacing (octree: of the median spacing).
    #[arg(long, default_value_t = Params::default().mode_radius)]
    mode_radius: f64,
    /// Spatial kernel width s_d, in units of local point spacing.
    #[arg(long, default_value_t = Params::default().sigma_spatial)]
    sigma_spatial: f64,
    /// Normal-offset kernel width s_h, in units of local point spacing (never below the estimated noise σ).
    #[arg(long, default_value_t = Params::default().sigma_offset)]
    sigma_offset: f64,
    /// Curvature kernel width s_H, in units of the curvature bandwidth h_H.
    #[arg(long, default_value_t = Params::default().sigma_curvature)]
    sigma_curvature: f64,
    /// Mean-shift step limit.
    #[arg(long, default_value_t = Params::default().max_shift_steps)]
    max_shift_steps: usize,
    /// Mean-shift convergence threshold, in range-bandwidth units.
    #[arg(long, default_value_t = Params::default().shift_epsilon)]
    shift_epsilon: f64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bars.
    #[arg(short, long)]
    quiet: bool,
    /// Write parameters used, counts and per-step times as JSON.
    #[arg(long, value_name = "FILE.json")]
    report: Option<PathBuf>,
    /// Add a per-point segment id (PLY property / LAS extra bytes "segment").
    #[arg(long)]
    write_segment: bool,
    /// Add the filtered normal (nx, ny, nz).
    #[arg(long)]
    write_normal: bool,
    /// Add the distance each point moved ("displacement").
    #[arg(long)]
    write_displacement: bool,
    /// Memory budget for the program's own memory (e.g. 1G, 512M); inputs
    /// larger than fits in it are processed out of core, in tiles.
    #[arg(long, value_name = "SIZE", default_value = "1G", value_parser = msdenoise::ooc::file::parse_size)]
    memory: u64,
    /// Directory for the out-of-core temp files [default: next to the output].
    #[arg(long, value_name = "DIR")]
    tmp_dir: Option<PathBuf>,
    /// Interior points per tile, forced (implies --out-of-core).
    #[arg(long, value_name = "N")]
    tile_points: Option<u64>,
    /// Always use the out-of-core (tiled) engine; same result, bounded memory.
    #[arg(long)]
    out_of_core: bool,
}

impl DenoiseArgs {
    fn params(&self) -> Params {
        Params {
            method: self.method,
            k: self.k,
            iterations: self.iterations,
            kernel: self.kernel,
            h_normal: self.h_normal,
            h_curvature: self.h_curvature,
            max_shift_steps: self.max_shift_steps,
            shift_epsilon: self.shift_epsilon,
            clustering: self.clustering,
            mode_radius: self.mode_radius,
            sigma_spatial: self.sigma_spatial,
            sigma_offset: self.sigma_offset,
            sigma_curvature: self.sigma_curvature,
            // Made only to be written.
            segment_labels: self.write_segment,
        }
    }
}

fn main() {
    let cli = Cli::parse();
    // Ctrl-C or SIGTERM: remove temporary outputs and spill files, leave the
    // input and any existing output untouched, exit 130 (the shell's code
    // for SIGINT).
    let _ = ctrlc::set_handler(|| {
        msdenoise::cleanup::remove_all();
        eprintln!("msdenoise: interrupted; temporary files removed");
        std::process::exit(130);
    });
    let result = match cli.command {
        Command::Denoise(args) => denoise(&args),
        Command::Info { input } => info(&input),
    };
    if let Err(e) = result {
        // The library's errors already say their cause; print each further
        // cause in the chain only if it adds something.
        let mut msg = e.to_string();
        for cause in e.chain().skip(1) {
            let c = cause.to_string();
            if !msg.contains(&c) {
                msg = format!("{msg}: {c}");
            }
        }
        eprintln!("msdenoise: error: {msg}");
        std::process::exit(1);
    }
}

fn denoise(args: &DenoiseArgs) -> Result<()> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("could not start the thread pool")?;
    }
    let start = Instant::now();
    let params = args.params();
    params.validate()?;
    if same_file(&args.input, &args.output) {
        bail!(
            "{}: the output would overwrite the input; choose another output path",
            args.output.display()
        );
    }
    // Fail on an unknown output format or impossible request before the
    // work, not after.
    io::Format::from_path(&args.output)?;
    if args.write_segment && args.method != Method::MeanShift {
        bail!("--write-segment needs --method meanshift (the other methods make no segments)");
    }
    if args.write_segment && args.iterations == Some(0) {
        bail!("--write-segment needs at least one pass (--iterations 1 or more): zero iterations make no segments");
    }
    if args.out_of_core
        || args.tile_points.is_some()
        || msdenoise::ooc::file::needs_tiling(&args.input, args.memory, args.k)?
    {
        use msdenoise::ooc::{file, Options};
        let job = file::FileJob {
            input: &args.input,
            output: &args.output,
            params,
            options: Options {
                memory: args.memory,
                tile_points: args.tile_points,
                spill_dir: args.tmp_dir.clone(),
            },
            quiet: args.quiet,
            report: args.report.as_deref(),
            write_segment: args.write_segment,
            write_normal: args.write_normal,
            write_displacement: args.write_displacement,
        };
        return Ok(file::denoise_file(&job, &terminal::Bars::new(args.quiet))?);
    }
    let set = io::read(&args.input)?;
    let read_seconds = start.elapsed().as_secs_f64();
    let progress = terminal::Bars::new(args.quiet);
    let result = core::denoise(set.positions(), &params, &progress)?;

    let t = Instant::now();
    let displacement: Option<Vec<f64>> = args.write_displacement.then(|| {
        set.positions()
            .iter()
            .zip(&result.positions)
            .map(|(a, b)| core::geom::norm(core::geom::sub(*b, *a)))
            .collect()
    });
    if args.write_segment && result.labels.is_none() {
        if result.report.settings.iterations == 0 {
            bail!("--write-segment needs at least one pass (--iterations 1 or more): zero iterations make no segments");
        }
        bail!("--write-segment needs --method meanshift (the other methods make no segments)");
    }
    let extras = ExtraFields {
        segment: if args.write_segment {
            result.labels.as_deref()
        } else {
            None
        },
        normal: args.write_normal.then_some(&result.normals[..]),
        displacement: displacement.as_deref(),
    };
    io::write(&args.output, &set, &result.positions, &extras)?;
    let write_seconds = t.elapsed().as_secs_f64();

    let r = &result.report;
    if !args.quiet {
        let s = &r.settings;
        eprintln!(
            "msdenoise: {} points, method {:?}, k = {}, {} pass(es){}; {:.3} s ({:.3} s denoise)",
            r.points,
            s.params.method,
            s.k,
            s.iterations,
            s.noise
                .map(|e| format!(", noise {:.3} × spacing", e.ratio()))
                .unwrap_or_default(),
            start.elapsed().as_secs_f64(),
            r.seconds_total
        );
    }
    if let Some(path) = &args.report {
        let json = serde_json::json!({
            "input": args.input,
            "output": args.output,
            "seconds_read": read_seconds,
            "seconds_write": write_seconds,
            "seconds_wall": start.elapsed().as_secs_f64(),
            "threads": rayon::current_num_threads(),
            "denoise": r,
        });
        let text = serde_json::to_string_pretty(&json)?;
        std::fs::write(path, text)
            .with_context(|| format!("{}: could not write the report", path.display()))?;
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

fn info(input: &Path) -> Result<()> {
    let set = io::read(input)?;
    let format = io::Format::from_path(input)?;
    let mut text = String::new();
    use std::fmt::Write as _;
    let _ = writeln!(text, "file:    {}", input.display());
    let _ = writeln!(text, "format:  {format:?}");
    let _ = writeln!(text, "points:  {}", set.len());
    match core::Aabb::of(set.positions().iter().copied()) {
        Some(b) => {
            let _ = writeln!(text, "bounds:  min {:?}", b.min);
            let _ = writeln!(text, "         max {:?}", b.max);
        }
        None => {
            let _ = writeln!(text, "bounds:  (no finite point)");
        }
    }
    let non_finite = set
        .positions()
        .iter()
        .filter(|p| !p.iter().all(|v| v.is_finite()))
        .count();
    if non_finite > 0 {
        let _ = writeln!(text, "non-finite points: {non_finite}");
    }
    if let Some(e) = core::estimate_noise(set.positions()) {
        let _ = writeln!(
            text,
            "spacing: {:.6e} (median in-plane spacing, {} samples, k = {})",
            e.spacing, e.samples, e.k
        );
        let _ = writeln!(
            text,
            "noise:   {:.6e} ({:.3} × spacing)",
            e.sigma,
            e.ratio()
        );
        let (k, it) = core::noise::choose_k_and_iterations(&e);
        let _ = writeln!(text, "auto:    k = {k}, iterations = {it}");
    }
    // A reader that went away (`msdenoise info x | head -1`) is not an error.
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.context("could not write to standard output"),
    }
}
