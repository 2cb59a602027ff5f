//! The files a caller names: directories expanded to the point files in
//! them, and the output each input of a catalog gets in an output
//! directory. The CLI's `denoise PATHS... --out-dir DIR` and the Python
//! package's `denoise_catalog` name their files alike through these.

use crate::io::Format;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The point files of `paths`, in order: a file as it is, a directory as
/// the point files (.las, .laz, .ply, .xyz, .txt) in it, sorted by name.
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut inputs = Vec::new();
    for p in paths {
        if !p.is_dir() {
            inputs.push(p.clone());
            continue;
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(p)
            .map_err(|e| Error::io(p, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|f| f.is_file() && Format::from_path(f).is_ok())
            .collect();
        if files.is_empty() {
            return Err(Error::malformed(
                p,
                "no point files (.las, .laz, .ply, .xyz, .txt) in it",
            ));
        }
        files.sort();
        inputs.extend(files);
    }
    Ok(inputs)
}

/// The output of `input` in the directory `dir`: its file name with
/// `suffix` before the extension (the input's format).
pub fn in_dir(input: &Path, dir: &Path, suffix: &str) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = input
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    dir.join(format!("{stem}{suffix}{ext}"))
}
