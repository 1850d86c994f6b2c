//! The rig library's one error type: every failure of loading, building or running a
//! rig, with the message a bench engineer reads (files named with line and column
//! where the underlying parser knows them; OS reasons said once).

use std::path::{Path, PathBuf};

use can_port::PortError;
use fault_scripts::{GatewayError, ScriptError};
use rt_plant::ParamError;
use rt_plant::ecu::wire::WireError;
use rt_plant::plant_loop::MapError;
use rt_plant::sim::RunError;

/// Why a rig could not be loaded, built or run.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A DBC file could not be read or parsed.
    #[error(transparent)]
    Dbc(#[from] dbc::LoadError),
    /// An embedded DBC did not parse.
    #[error(transparent)]
    DbcText(#[from] dbc::ParseError),
    /// The plant's signal mapping does not fit the DBC or the period.
    #[error(transparent)]
    Map(#[from] MapError),
    /// A parameter file (vehicle, maneuver, calibration, sensors) is bad.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The maneuver cannot be run (or the model diverged).
    #[error(transparent)]
    Run(#[from] RunError),
    /// A fault script is bad.
    #[error(transparent)]
    Script(#[from] ScriptError),
    /// The emulated VDC cannot find its messages in the DBC.
    #[error("the emulated VDC needs the rig's messages (or run with --no-vdc): {0}")]
    Vdc(WireError),
    /// Another rig message is missing from the DBC.
    #[error(transparent)]
    Wire(#[from] WireError),
    /// A CAN interface could not be opened or failed (the port's message names it).
    #[error("{what}: {error}")]
    Port {
        /// Which port of the rig (`plant port (B2)`, `B1`, ...).
        what: String,
        /// What the port said.
        error: PortError,
    },
    /// A gateway port failed.
    #[error(transparent)]
    Gateway(#[from] GatewayError),
    /// A file could not be read.
    #[error("cannot read {}: {reason}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        reason: std::io::Error,
    },
    /// A file or folder could not be written.
    #[error("cannot write {}: {reason}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        reason: std::io::Error,
    },
    /// A value given to the rig (an option, a setting) is out of range.
    #[error("{0}")]
    Invalid(String),
    /// A located error in a campaign file: `file:line:column: message`.
    #[error("{file}:{line}:{column}: {message}")]
    Located {
        /// The file as the error names it.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column, in characters.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The run's records cannot be replayed (gaps, or a replay that disagrees).
    #[error("{0}")]
    Replay(String),
}

impl RigError {
    /// A [`RigError::Read`] of `path`.
    pub fn read(path: &Path, reason: std::io::Error) -> Self {
        RigError::Read {
            path: path.to_path_buf(),
            reason,
        }
    }

    /// A [`RigError::Write`] of `path`.
    pub fn write(path: &Path, reason: std::io::Error) -> Self {
        RigError::Write {
            path: path.to_path_buf(),
            reason,
        }
    }

    /// A [`RigError::Port`] of the port called `what`.
    pub fn port(what: impl Into<String>, error: PortError) -> Self {
        RigError::Port {
            what: what.into(),
            error,
        }
    }

    /// `file:line:column: message` for a byte offset into `text`.
    pub fn located(file: &str, text: &str, offset: usize, message: impl Into<String>) -> Self {
        let (line, column) = line_col(text, offset);
        RigError::Located {
            file: file.to_string(),
            line,
            column,
            message: message.into(),
        }
    }
}

/// The 1-based line and column (in characters) of a byte offset into `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = floor_char_boundary(text, offset.min(text.len()));
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The largest char boundary at or below `i`.
fn floor_char_boundary(text: &str, mut i: usize) -> usize {
    while i > 0 && !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// The rig library's result.
pub type Result<T, E = RigError> = std::result::Result<T, E>;
