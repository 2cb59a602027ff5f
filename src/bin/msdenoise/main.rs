//! The `msdenoise` command: a thin layer over the library. It parses the
//! flags ([`flags`]), owns the terminal (progress bars and the summary,
//! [`terminal`]) and the process (signals, exit codes); the work is
//! [`msdenoise::job::run`]'s.

use anyhow::{Context, Result};
use clap::Parser;
use flags::{Cli, Command, DenoiseArgs, LookArgs};
use std::path::Path;

mod flags;
mod terminal;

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
        Command::Look(args) => look(&args),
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

/// Said even with --quiet: the run did not have the budget asked for.
fn note_limit(l: &msdenoise::job::limits::Limit) {
    eprintln!(
        "msdenoise: note: memory budget lowered to {} MiB to fit {} of {} MiB",
        l.budget >> 20,
        l.source,
        l.bytes >> 20
    );
}

/// Several inputs as one scan, one output each; the report is the list of
/// the files' reports.
fn catalog(args: &DenoiseArgs, jobs: &[msdenoise::job::Job]) -> Result<()> {
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the output directory", dir.display()))?;
    }
    let bars = terminal::Bars::new(args.quiet);
    if let Some(path) = &args.write_plan {
        let plan = msdenoise::job::catalog::plan_catalog(jobs, &bars)?;
        plan.write(path)?;
        if !args.quiet {
            eprintln!(
                "msdenoise: plan of {} files, {} points taking part, written to {} ({:.1} s)",
                plan.files.len(),
                plan.taking_part,
                path.display(),
                plan.seconds
            );
        }
        return Ok(());
    }
    let options = msdenoise::job::catalog::CatalogOptions {
        shard: args.shard,
        plan: match &args.plan {
            Some(p) => Some(msdenoise::job::catalog::CatalogPlan::read(p)?),
            None => None,
        },
        files: None,
        resume: args.resume,
        keep_going: args.keep_going,
    };
    if !args.quiet {
        let what = match args.shard {
            Some((i, n)) => format!(", shard {}/{n}", i + 1),
            None => String::new(),
        };
        eprintln!("msdenoise: catalog of {} files{what}", jobs.len());
    }
    let run = msdenoise::job::catalog::run(jobs, &options, &bars)?;
    if !args.quiet {
        for s in &run.skipped {
            eprintln!("msdenoise: {} is complete: skipped (--resume)", s.display());
        }
        if let Some((i, n)) = args.shard {
            eprintln!(
                "msdenoise: shard {}/{n}: {} of {} files",
                i + 1,
                run.files.len(),
                jobs.len()
            );
        }
    }
    let catalog = run.catalog;
    let reports = &catalog.reports;
    if let Some(l) = reports.first().and_then(|r| r.memory_limit.as_ref()) {
        note_limit(l);
    }
    if !args.quiet {
        for r in reports {
            eprintln!(
                "msdenoise: {} -> {}: {} points",
                r.input.display(),
                r.output.display(),
                r.points
            );
        }
        // The run's figures, over the whole catalog.
        if let Some(r) = reports.last() {
            let mut all = r.clone();
            // A part's counts are of its run: its files and their halo.
            all.points = match r.part {
                Some(p) => p.points_in_run,
                None => reports.iter().map(|r| r.points).sum(),
            };
            terminal::summary(&all);
        }
    }
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&serde_json::json!({
            "files": reports,
            "failed": catalog.failed,
            "skipped": run.skipped,
        }))?;
        std::fs::write(path, text)
            .with_context(|| format!("{}: could not write the report", path.display()))?;
    }
    for f in &catalog.failed {
        eprintln!("msdenoise: failed: {}: {}", f.input.display(), f.error);
    }
    anyhow::ensure!(
        catalog.failed.is_empty(),
        "{} of {} inputs failed (the others were written, denoised together)",
        catalog.failed.len(),
        jobs.len()
    );
    Ok(())
}

fn denoise(args: &DenoiseArgs) -> Result<()> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("could not start the thread pool")?;
    }
    let jobs = args.jobs()?;
    if jobs.len() > 1 || args.out_dir.is_some() {
        return catalog(args, &jobs);
    }
    let job = &jobs[0];
    let report = msdenoise::job::run(job, &terminal::Bars::new(args.quiet))?;
    if let Some(l) = &report.memory_limit {
        note_limit(l);
    }
    if !args.quiet {
        terminal::summary(&report);
    }
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text)
            .with_context(|| format!("{}: could not write the report", path.display()))?;
    }
    Ok(())
}

fn info(input: &Path) -> Result<()> {
    let text = msdenoise::info::describe(input)?.to_string();
    // A reader that went away (`msdenoise info x | head -1`) is not an error.
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.context("could not write to standard output"),
    }
}

fn look(args: &LookArgs) -> Result<()> {
    let look = msdenoise::look::from_files(&args.input, args.denoised.as_deref(), &args.options())?;
    look.picture.save_png(&args.output)?;
    Ok(())
}
