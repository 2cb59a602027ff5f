//! The command line: flags parsed once by clap, turned into the library's
//! [`Job`]. Nothing here computes; checks that need no file are clap's
//! (types, ranges), the rest are [`Job::validate`]'s.

use clap::{Args, Parser, Subcommand};
use msdenoise::core::params::VolumeThreshold;
use msdenoise::core::{Cap, Clustering, Kernel, Method, Params};
use msdenoise::job::select::{Returns, Selection};
use msdenoise::job::{self, inputs, Job, NewFields, Tiling};
use std::path::PathBuf;
use std::str::FromStr;

#[derive(Parser)]
#[command(
    name = "msdenoise",
    version,
    about = "Mean shift denoising of point-sampled surfaces (Hu, Peng, Forrest)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

// Parsed once per run: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum Command {
    /// Denoise a point cloud: moves each point along its filtered normal.
    Denoise(DenoiseArgs),
    /// Print format, point count, bounds, estimated spacing and noise; for
    /// LAS/LAZ also the header, CRS and counts by class, return and flag; for
    /// PLY the properties and their types.
    Info {
        /// Input file (.ply, .xyz, .txt, .las, .laz).
        input: PathBuf,
    },
    /// Draw a quick-look PNG: top view and cross-section, the denoised file
    /// beside the input when given.
    Look(LookArgs),
}

#[derive(Args)]
pub struct LookArgs {
    /// Input file (.ply, .xyz, .txt, .las, .laz).
    pub input: PathBuf,
    /// Its denoised file (the same points in the same order).
    pub denoised: Option<PathBuf>,
    /// Output picture (.png).
    #[arg(short, long)]
    pub output: PathBuf,
    /// What colours the points [default: displacement with a denoised file, else height].
    #[arg(long, value_enum)]
    pub colour: Option<msdenoise::look::Colouring>,
    /// Picture width, pixels.
    #[arg(long, default_value_t = msdenoise::look::Options::default().width)]
    pub width: u32,
    /// Picture height, pixels.
    #[arg(long, default_value_t = msdenoise::look::Options::default().height)]
    pub height: u32,
    /// Most points drawn per panel; beyond, a deterministic subsample.
    #[arg(long, default_value_t = msdenoise::look::Options::default().max_points)]
    pub max_points: usize,
    /// Cross-section slab thickness, as a fraction of the shorter horizontal extent [default: 4 point spacings].
    #[arg(long, value_name = "FRACTION")]
    pub slab: Option<f64>,
}

impl LookArgs {
    /// The library's options.
    pub fn options(&self) -> msdenoise::look::Options {
        msdenoise::look::Options {
            width: self.width,
            height: self.height,
            colouring: self.colour,
            max_points: self.max_points,
            slab: self.slab,
        }
    }
}

#[derive(Args)]
pub struct DenoiseArgs {
    /// Input files (.ply, .xyz, .txt, .las, .laz), or directories of them.
    /// Several are denoised as one scan (a catalog of tiles): every point's
    /// neighbourhood reaches across file borders; one output per input in
    /// --out-dir.
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// Output file (one input); its extension chooses the format.
    #[arg(
        short,
        long,
        required_unless_present = "out_dir",
        conflicts_with = "out_dir"
    )]
    pub output: Option<PathBuf>,
    /// Directory for the outputs of several inputs: each the input's file
    /// name (with --suffix before the extension), in the input's format.
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// With several inputs: leave out an input that cannot be read (the
    /// others are denoised together) or whose output cannot be written,
    /// finish the rest, and exit 1 listing them.
    #[arg(long, requires = "out_dir")]
    pub keep_going: bool,
    /// Do shard I of N (e.g. 2/8) of a catalog: about 1/N of its points,
    /// whole files; the N shards' outputs are the bytes of one run. Each
    /// shard makes the catalog's plan itself unless given --plan.
    #[arg(long, value_name = "I/N", value_parser = parse_shard, requires = "out_dir")]
    pub shard: Option<(usize, usize)>,
    /// The catalog's plan, made once by --write-plan (for every shard).
    #[arg(long, value_name = "FILE.json", requires = "out_dir")]
    pub plan: Option<PathBuf>,
    /// Make the catalog's plan (its noise estimate, bandwidths, file
    /// bounds), write it here and stop; shards then take --plan.
    #[arg(long, value_name = "FILE.json", requires = "out_dir", conflicts_with_all = ["plan", "shard"])]
    pub write_plan: Option<PathBuf>,
    /// Skip the inputs whose output is complete (a record beside each
    /// output says from which input and parameters it came).
    #[arg(long, requires = "out_dir")]
    pub resume: bool,
    /// Added to each output's file stem in --out-dir, e.g. _clean.
    #[arg(long, value_name = "TEXT", default_value = "", requires = "out_dir")]
    pub suffix: String,
    /// Filter: the paper's method or one of its comparisons.
    #[arg(long, value_enum, default_value = "meanshift")]
    pub method: Method,
    /// Neighbourhood size k [default: chosen from the estimated noise-to-spacing ratio r: π (3.5 r)², 24 to 128; on a cloud of mostly thin parts, at most π (0.85 t / s)² for faces t apart].
    #[arg(long)]
    pub k: Option<usize>,
    /// Passes of the four steps [default: from the noise-to-spacing ratio r: round(1 + r), 2 to 4].
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Mean-shift kernel.
    #[arg(long, value_enum, default_value = "gaussian")]
    pub kernel: Kernel,
    /// Normal range bandwidth h_n (unitless, differences of unit normals) [default: per pass, the paper's automatic rule scaled by √(12/k)].
    #[arg(long)]
    pub h_normal: Option<f64>,
    /// Curvature range bandwidth h_H (unitless surface variation) [default: per pass, the paper's automatic rule].
    #[arg(long)]
    pub h_curvature: Option<f64>,
    /// Mode clustering: pairwise test or the paper's octree cells.
    #[arg(long, value_enum, default_value = "pairwise")]
    pub clustering: Clustering,
    /// Mode-similarity radius r, in units of local point spacing (octree: of the median spacing).
    #[arg(long, default_value_t = Params::default().mode_radius)]
    pub mode_radius: f64,
    /// Spatial kernel width s_d, in units of local point spacing.
    #[arg(long, default_value_t = Params::default().sigma_spatial)]
    pub sigma_spatial: f64,
    /// Normal-offset kernel width s_h, in units of local point spacing (never below the estimated noise σ).
    #[arg(long, default_value_t = Params::default().sigma_offset)]
    pub sigma_offset: f64,
    /// Curvature kernel width s_H, in units of the curvature bandwidth h_H.
    #[arg(long, default_value_t = Params::default().sigma_curvature)]
    pub sigma_curvature: f64,
    /// Mean-shift step limit.
    #[arg(long, default_value_t = Params::default().max_shift_steps)]
    pub max_shift_steps: usize,
    /// Mean-shift convergence threshold, in range-bandwidth units.
    #[arg(long, default_value_t = Params::default().shift_epsilon)]
    pub shift_epsilon: f64,
    /// Denoise only the points of these ASPRS classes, e.g. 2,6 [default: the surface classes 2,6,9,10,11,17 when the input is classified, else every point]. The others are written unchanged and take no part in any neighbourhood.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "CLASSES",
        help_heading = "LiDAR"
    )]
    pub classes: Option<Vec<u8>>,
    /// Never denoise these ASPRS classes, e.g. 7,18.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "CLASSES",
        help_heading = "LiDAR"
    )]
    pub ignore_classes: Vec<u8>,
    /// Which returns are denoised: all, or last (last and single returns only).
    #[arg(long, value_enum, default_value = "all", help_heading = "LiDAR")]
    pub returns: Returns,
    /// The farthest a point may move: a length (0.3, 0.3m), a multiple of the estimated noise σ (6sigma), or none. A point the filter would move farther is an outlier: left where it is (and flagged with --classify-noise).
    #[arg(long, value_name = "DISTANCE", default_value = "6sigma", value_parser = Cap::from_str, help_heading = "LiDAR")]
    pub max_displacement: Cap,
    /// A point whose neighbourhood spreads more than this many noise σ off a surface is in a volume (vegetation) and is not moved; off: every point is a surface sample.
    #[arg(long, value_name = "F", default_value = "3", value_parser = VolumeThreshold::from_str, help_heading = "LiDAR")]
    pub volume_threshold: VolumeThreshold,
    /// Give outliers this class (ASPRS 7, low noise, when no class is given; lidR uses 18).
    // The bare flag's class is job::DEFAULT_NOISE_CLASS (clap takes it as text).
    #[arg(long, value_name = "CLASS", num_args = 0..=1, default_missing_value = "7", help_heading = "LiDAR")]
    pub classify_noise: Option<u8>,
    /// Move nothing: only classify outliers (implies --classify-noise).
    #[arg(long, help_heading = "LiDAR")]
    pub classify_only: bool,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bars.
    #[arg(short, long)]
    pub quiet: bool,
    /// Write parameters used, counts and per-step times as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Add a per-point segment id (PLY property / LAS extra bytes "segment").
    #[arg(long)]
    pub write_segment: bool,
    /// Add the filtered normal (nx, ny, nz).
    #[arg(long)]
    pub write_normal: bool,
    /// Add the distance each point moved ("displacement").
    #[arg(long)]
    pub write_displacement: bool,
    /// Memory budget for the program's own memory (e.g. 1G, 512M); inputs
    /// larger than fits in it are processed out of core, in tiles.
    #[arg(long, value_name = "SIZE", default_value = "1G", value_parser = job::parse_size)]
    pub memory: u64,
    /// Directory for the out-of-core temp files [default: next to the output].
    #[arg(long, value_name = "DIR")]
    pub tmp_dir: Option<PathBuf>,
    /// Interior points per tile, forced (implies --out-of-core).
    #[arg(long, value_name = "N")]
    pub tile_points: Option<u64>,
    /// Always use the out-of-core (tiled) engine; same result, bounded memory.
    #[arg(long)]
    pub out_of_core: bool,
    /// Trim the page cache of the input and temp files once they are larger
    /// than this together (e.g. 2G) [default: the budget inside a container
    /// with a memory limit, else the memory available at the start].
    #[arg(long, value_name = "SIZE", value_parser = job::parse_size)]
    pub page_cache: Option<u64>,
    /// Out of core, what the passes read back from temp disk: `fast` stores each region's neighbour graph and every point's range once; `small` rebuilds both in every pass from the binned points (on airborne LiDAR about 1.4 times the input's size on disk instead of 3.6, and 1.4 times the time); `auto` is fast where the temp directory has room for it. Same result.
    #[arg(long, value_enum, default_value = "auto")]
    pub temp_space: msdenoise::ooc::TempSpace,
}

/// `I/N`, 1 ≤ I ≤ N, as (I - 1, N).
fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{s:?} is not I/N with 1 <= I <= N (e.g. 2/8)");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if i == 0 || i > n {
        return Err(bad());
    }
    Ok((i - 1, n))
}

impl DenoiseArgs {
    /// The library's jobs for these flags: one with -o, one per input file
    /// with --out-dir (directories expanded to their point files, by name).
    pub fn jobs(&self) -> anyhow::Result<Vec<Job>> {
        let inputs = inputs::expand(&self.inputs)?;
        match (&self.output, &self.out_dir) {
            (Some(o), _) => {
                anyhow::ensure!(
                    inputs.len() == 1,
                    "-o names one output, for one input; {} inputs need --out-dir DIR",
                    inputs.len()
                );
                Ok(vec![self.job(&inputs[0], o)])
            }
            (None, Some(dir)) => Ok(inputs
                .iter()
                .map(|i| self.job(i, &inputs::in_dir(i, dir, &self.suffix)))
                .collect()),
            (None, None) => anyhow::bail!("give -o OUTPUT (one input) or --out-dir DIR"),
        }
    }

    /// The library's job for one input and output.
    fn job(&self, input: &std::path::Path, output: &std::path::Path) -> Job {
        Job {
            input: input.to_path_buf(),
            output: output.to_path_buf(),
            params: Params {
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
                max_displacement: self.max_displacement,
                volume_threshold: self.volume_threshold.0,
                ..Params::default()
            },
            select: Selection {
                classes: self.classes.clone(),
                ignore_classes: self.ignore_classes.clone(),
                last_returns: self.returns == Returns::Last,
            },
            noise_class: job::noise_class(self.classify_noise, self.classify_only),
            classify_only: self.classify_only,
            fields: NewFields {
                segment: self.write_segment,
                normal: self.write_normal,
                displacement: self.write_displacement,
            },
            memory: self.memory,
            tiling: Tiling::of(self.tile_points, self.out_of_core),
            tmp_dir: self.tmp_dir.clone(),
            page_cache: self.page_cache,
            temp_space: self.temp_space,
        }
    }
}
