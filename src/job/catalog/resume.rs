//! Resuming a catalog: beside each output written, a record of the input
//! it came from (size, modification time) and the parameters; an output
//! whose record still matches is complete and is not computed again.
//! Outputs are written whole or not at all (a temp file renamed), and the
//! record after the output, so a killed run leaves either both or an
//! output without a record (computed again).

use crate::job::Job;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct Record {
    input: PathBuf,
    input_bytes: u64,
    input_mtime_ns: u128,
    output_bytes: u64,
    parameters: String,
}

/// The record's path: a hidden file beside the output.
pub fn record_path(output: &Path) -> PathBuf {
    let name = output
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    output.with_file_name(format!(".{name}.msdenoise.json"))
}

fn size_and_mtime(path: &Path) -> std::io::Result<(u64, u128)> {
    let m = std::fs::metadata(path)?;
    let mtime = m
        .modified()?
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    Ok((m.len(), mtime))
}

fn record_of(job: &Job) -> std::io::Result<Record> {
    let (input_bytes, input_mtime_ns) = size_and_mtime(&job.input)?;
    Ok(Record {
        input: job.input.clone(),
        input_bytes,
        input_mtime_ns,
        output_bytes: std::fs::metadata(&job.output)?.len(),
        parameters: super::plan::parameters(job),
    })
}

/// Records `job`'s output as complete.
pub fn write_record(job: &Job) -> Result<()> {
    let path = record_path(&job.output);
    let r = record_of(job).map_err(|e| Error::io(&job.output, e))?;
    let text = serde_json::to_string_pretty(&r)
        .map_err(|e| Error::Incompatible(format!("internal: record to JSON: {e}")))?;
    std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
}

/// Whether `job`'s output exists and its record matches the input and the
/// parameters as they are now.
pub fn is_complete(job: &Job) -> bool {
    let Ok(text) = std::fs::read_to_string(record_path(&job.output)) else {
        return false;
    };
    let Ok(saved) = serde_json::from_str::<Record>(&text) else {
        return false;
    };
    record_of(job).is_ok_and(|now| now == saved)
}
