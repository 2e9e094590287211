//! The host simulator's error type: every failure names the file (and line) and the problem.

use std::fmt;
use std::path::{Path, PathBuf};

/// Result alias for host-sim.
pub type Result<T, E = SimError> = std::result::Result<T, E>;

/// Errors from dataset IO, rendering, evaluation and the CLI.
#[derive(Debug)]
#[non_exhaustive]
pub enum SimError {
    /// Reading or writing a file failed.
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A text file (camera, pair list) does not parse.
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number, 0 if not line-specific.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A file parses but its content is unusable (bit depth, size mismatch, NaN...).
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A file or folder the layout requires is absent or empty.
    Missing {
        /// The expected path.
        path: PathBuf,
        /// What it should have held.
        what: String,
    },
    /// Bad command-line usage or arguments.
    Usage(String),
    /// The kernel rejected an input.
    Kernel(adr_mvs_kernel::Error),
    /// A weight blob file does not parse or does not bind to the network.
    Weights {
        /// The blob file (`<embedded>` for the built-in model).
        path: PathBuf,
        /// The kernel's blob or model error (boxed: keeps `SimError` small).
        source: Box<adr_mvs_kernel::Error>,
    },
    /// Some views of a run failed; the others were written (the run's JSON lists each
    /// failed view with its error).
    ViewsFailed {
        /// Views that failed.
        failed: usize,
        /// Views attempted.
        total: usize,
        /// The first failure, `set/view/name: error`.
        first: String,
    },
    /// Every view of a run was written, but some could not be scored (their GT, camera or
    /// tile grid does not read); the eval table and the JSON (`unscored`) hold the others.
    NotScored {
        /// Views written but not scored.
        count: usize,
        /// The first, `set/view/name: error`.
        first: String,
    },
    /// A tile's source footprint still exceeds the budget at the smallest core the driver
    /// splits to.
    TileTooSmall {
        /// The core that failed, half-resolution `(x0, y0, w, h)`.
        core: (usize, usize, usize, usize),
        /// The kernel's footprint error (boxed: keeps `SimError` small).
        source: Box<adr_mvs_kernel::Error>,
    },
}

impl SimError {
    /// An IO error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        SimError::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A parse error at `line` of `path`.
    pub fn parse(path: impl AsRef<Path>, line: usize, msg: impl Into<String>) -> Self {
        SimError::Parse {
            path: path.as_ref().to_path_buf(),
            line,
            msg: msg.into(),
        }
    }

    /// A content error in `path`.
    pub fn format(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        SimError::Format {
            path: path.as_ref().to_path_buf(),
            msg: msg.into(),
        }
    }

    /// A missing file or folder.
    pub fn missing(path: impl AsRef<Path>, what: impl Into<String>) -> Self {
        SimError::Missing {
            path: path.as_ref().to_path_buf(),
            what: what.into(),
        }
    }
}

impl fmt::Display for SimError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SimError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            SimError::Parse { path, line: 0, msg } => write!(f, "{}: {msg}", path.display()),
            SimError::Parse { path, line, msg } => {
                write!(f, "{}:{line}: {msg}", path.display())
            }
            SimError::Format { path, msg } => write!(f, "{}: {msg}", path.display()),
            SimError::Missing { path, what } => {
                write!(f, "{}: missing ({what})", path.display())
            }
            SimError::Usage(msg) => write!(f, "usage: {msg}"),
            SimError::Kernel(e) => write!(f, "kernel: {e}"),
            SimError::Weights { path, source } => {
                write!(f, "{}: not a usable weight blob: {source}", path.display())
            }
            SimError::ViewsFailed {
                failed,
                total,
                first,
            } => write!(
                f,
                "{failed} of {total} views failed (the others were written; --json lists each \
                 failure); first: {first}"
            ),
            SimError::NotScored { count, first } => write!(
                f,
                "{count} written views could not be scored (the eval table and --json list \
                 each); first: {first}"
            ),
            SimError::TileTooSmall { core, source } => write!(
                f,
                "tile core {}x{} at ({}, {}) cannot be split further: {source} \
                 (raise --source-extra)",
                core.2, core.3, core.0, core.1
            ),
        }
    }
}

impl std::error::Error for SimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SimError::Io { source, .. } => Some(source),
            SimError::Kernel(e) => Some(e),
            SimError::Weights { source, .. } | SimError::TileTooSmall { source, .. } => {
                Some(source.as_ref())
            }
            _ => None,
        }
    }
}

impl From<adr_mvs_kernel::Error> for SimError {
    fn from(e: adr_mvs_kernel::Error) -> Self {
        SimError::Kernel(e)
    }
}
