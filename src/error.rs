//! Typed errors of the library. Every variant that concerns a file names it,
//! says what is wrong and, where there is one, what to do about it.

use std::path::PathBuf;

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in msdenoise.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The file's extension names no format msdenoise reads or writes.
    #[error("{path}: unknown point format (expected .ply, .xyz, .txt, .las or .laz)")]
    UnknownFormat { path: PathBuf },

    /// The file is of a known format but its content is not valid.
    #[error("{path}: {what}")]
    Malformed { path: PathBuf, what: String },

    /// A valid file that uses a feature msdenoise does not support.
    #[error("{path}: unsupported: {what}")]
    Unsupported { path: PathBuf, what: String },

    /// The `las` crate rejected the file.
    #[error("{path}: {source}")]
    Las {
        path: PathBuf,
        #[source]
        source: las::Error,
    },

    /// A write would replace the file the point set was read from.
    #[error("{path}: refusing to overwrite the input file; write the output to a different path")]
    OverwritesInput { path: PathBuf },

    /// Options that cannot be used together.
    #[error("{0}")]
    Incompatible(String),

    /// A part of a catalog whose halo was too narrow for some of its own
    /// points (the caller widens it and runs again).
    #[error("internal: a catalog part's halo was too narrow")]
    HaloTooNarrow,

    /// Two files that must hold the same points do not (a denoised file
    /// given with another input).
    #[error("{path}: {what}")]
    Mismatch { path: PathBuf, what: String },

    /// A quick-look picture could not be encoded as PNG.
    #[error("could not encode the picture: {0}")]
    Picture(String),

    /// A parameter is out of its valid range.
    #[error("invalid parameter {name}: {what}")]
    InvalidParameter { name: &'static str, what: String },

    /// A large allocation the run needs could not be made (a system limit
    /// such as `prlimit --data`, or the machine's memory).
    #[error("out of memory: {what}")]
    OutOfMemory { what: String },
}

impl Error {
    /// Wraps an I/O error with the file it happened on.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A malformed-file error.
    pub fn malformed(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Error::Malformed {
            path: path.into(),
            what: what.into(),
        }
    }
}
