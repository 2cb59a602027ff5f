//! Splits a LAS/LAZ file into a grid of tiles (tools/src/tiles.rs): for
//! catalog tests and benchmarks, and for anyone who wants a scan cut the
//! way LiDAR deliveries are.

use anyhow::Result;
use clap::Parser;
use msdenoise_tools::tiles::{self, Grid, Options};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "msdenoise-tiles",
    about = "Splits a LAS/LAZ file into a ROWSxCOLS grid of tiles over its x/y bounds"
)]
struct Args {
    /// The file to split (.las or .laz).
    input: PathBuf,
    /// ROWSxCOLS: rows along y (row 0 at the lowest y), columns along x.
    #[arg(long)]
    grid: Grid,
    /// Points within this distance (in x and in y) of a cell also go to its
    /// tile: overlapping tiles, as flight lines overlap.
    #[arg(long, default_value_t = 0.0)]
    overlap: f64,
    /// Write the tiles whose row + column is odd in another point format at
    /// half the scale (the same positions, see tools/README.md).
    #[arg(long)]
    format_mix: bool,
    /// Take each point's cell (and the grid's bounds) from this file's point
    /// of the same index: a denoised output split as its input was.
    #[arg(long, value_name = "FILE")]
    assign_by: Option<PathBuf>,
    /// After splitting, re-read the input and every tile and check that each
    /// tile holds exactly its points, in order.
    #[arg(long)]
    check: bool,
    /// The directory the tiles are written to (tile_r{row}_c{col}.las|laz).
    #[arg(short, long)]
    output: PathBuf,
}

fn main() -> Result<()> {
    let a = Args::parse();
    anyhow::ensure!(
        a.overlap.is_finite() && a.overlap >= 0.0,
        "--overlap must be a distance of 0 or more"
    );
    let o = Options {
        grid: a.grid,
        overlap: a.overlap,
        format_mix: a.format_mix,
        assign_by: a.assign_by,
    };
    for w in tiles::split(&a.input, &a.output, &o)? {
        let note = if w.converted { "  (converted)" } else { "" };
        println!("{}  {} points{note}", w.path.display(), w.points);
    }
    if a.check {
        let c = tiles::check(&a.input, &a.output, &o)?;
        println!(
            "check: the {} tiles hold {} points, each exactly its points of the {} input points, in order",
            o.grid.rows * o.grid.cols,
            c.tile_points,
            c.input_points
        );
    }
    Ok(())
}
