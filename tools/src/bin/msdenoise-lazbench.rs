//! The baseline of issue #3's LAZ figure: the time the `las` crate alone
//! needs to decode a LAZ file and encode the same points to a new LAZ file
//! (nothing else: no validation, no conversion to positions, no denoising).
//! Decoding and encoding are timed separately, batch by batch, and printed
//! as one JSON line.
//!
//! `--sequential` uses the crate's single-threaded decoder and encoder;
//! the default is the crate's defaults (with the `laz-parallel` feature,
//! which msdenoise enables: parallel chunk decoding and encoding).

use anyhow::{Context, Result};
use clap::Parser;
use las::{LazParallelism, PointDataBuilder, Reader, ReaderOptions, Writer, WriterOptions};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "msdenoise-lazbench",
    about = "Times the las crate's bare LAZ decode + re-encode of a file"
)]
struct Args {
    /// LAZ input.
    input: PathBuf,
    /// LAZ output (overwritten).
    #[arg(short, long)]
    output: PathBuf,
    /// Points decoded and encoded per batch.
    #[arg(long, default_value_t = 1 << 20)]
    batch: u64,
    /// Single-threaded decoder and encoder.
    #[arg(long)]
    sequential: bool,
    /// Sync the output to disk at the end (msdenoise does, before renaming
    /// its output into place), counted in the encode time.
    #[arg(long)]
    sync: bool,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let par = if args.sequential {
        LazParallelism::No
    } else {
        LazParallelism::Yes
    };
    let start = Instant::now();
    let mut reader = Reader::with_options(
        std::io::BufReader::new(
            std::fs::File::open(&args.input)
                .with_context(|| format!("{}", args.input.display()))?,
        ),
        ReaderOptions::default().with_laz_parallelism(par),
    )
    .with_context(|| format!("{}", args.input.display()))?;
    let mut header = reader.header().clone();
    // The encoder re-creates the laszip VLR for its own chunking.
    let mut b = las::Builder::from(header);
    b.vlrs.retain(|v| !las::laz::is_laszip_vlr(v));
    b.evlrs.retain(|v| !las::laz::is_laszip_vlr(v));
    b.point_format.is_compressed = true;
    header = b.into_header()?;
    let out = std::fs::File::create(&args.output)
        .with_context(|| format!("{}", args.output.display()))?;
    let mut writer = Writer::with_options(
        std::io::BufWriter::with_capacity(1 << 20, out),
        header.clone(),
        WriterOptions::default().with_laz_parallelism(par),
    )?;
    let mut points = PointDataBuilder::new().for_header(&header).build();
    let (mut decode, mut encode, mut n) = (0.0f64, 0.0f64, 0u64);
    let open = start.elapsed().as_secs_f64();
    loop {
        let t = Instant::now();
        let k = reader.fill_points(args.batch, &mut points)?;
        decode += t.elapsed().as_secs_f64();
        if k == 0 {
            break;
        }
        n += k;
        let t = Instant::now();
        writer.write_points(&points)?;
        encode += t.elapsed().as_secs_f64();
    }
    let t = Instant::now();
    writer.close()?;
    if args.sync {
        let f = writer.into_inner()?.into_inner()?;
        f.sync_all()?;
    }
    encode += t.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "input": args.input,
            "points": n,
            "parallel": !args.sequential,
            "synced": args.sync,
            "seconds_open": open,
            "seconds_decode": decode,
            "seconds_encode": encode,
            "seconds_total": start.elapsed().as_secs_f64(),
        })
    );
    Ok(())
}
