//! Errors of the data files (vehicle parameters, maneuvers), located by file, line and
//! column wherever the TOML parser or the key lookup can tell.

use serde::de::DeserializeOwned;

/// A vehicle or maneuver file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: String,
        /// What the OS said (in the message, so not also a `source()`).
        reason: std::io::Error,
    },
    /// TOML syntax, an unknown key, a missing key or a value of the wrong type.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        file: String,
        /// 1-based line (0 when the parser gave no position).
        line: usize,
        /// 1-based column (0 when the parser gave no position).
        column: usize,
        /// What the parser said.
        message: String,
    },
    /// A value that parses but makes no physical sense (a negative mass, ...).
    #[error("{file}:{line}:{column}: `{key}` {message}")]
    NonPhysical {
        /// The file.
        file: String,
        /// Dotted key, e.g. `mass.sprung_kg`.
        key: String,
        /// 1-based line of the value (0 when unknown).
        line: usize,
        /// 1-based column of the value (0 when unknown).
        column: usize,
        /// What is wrong.
        message: String,
    },
}

/// 1-based (line, column) of byte offset `at` in `text`.
pub(crate) fn line_column(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// Deserializes TOML, turning parser errors into located [`ParamError::Syntax`].
pub(crate) fn parse_toml<T: DeserializeOwned>(text: &str, file: &str) -> Result<T, ParamError> {
    toml::from_str(text).map_err(|err| {
        let (line, column) = err.span().map_or((0, 0), |s| line_column(text, s.start));
        ParamError::Syntax {
            file: file.to_string(),
            line,
            column,
            message: err.message().trim().to_string(),
        }
    })
}

/// 1-based (line, column) of the value of the dotted `key` in `text`, when present.
pub(crate) fn locate_key(text: &str, key: &str) -> Option<(usize, usize)> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut parts = key.split('.').peekable();
    while let Some(part) = parts.next() {
        let (_, value) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part)?;
        if parts.peek().is_none() {
            return Some(line_column(text, value.span().start));
        }
        match value.get_ref() {
            toml::de::DeValue::Table(inner) => table = inner,
            _ => return None,
        }
    }
    None
}

/// A failed value check: the dotted key and what is wrong with its value.
pub(crate) type Check = Result<(), (&'static str, String)>;

/// `v` must be finite and above zero.
pub(crate) fn positive(key: &'static str, v: f64) -> Check {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((key, format!("must be a finite number > 0, got {v}")))
    }
}

/// `v` must be finite and not negative.
pub(crate) fn non_negative(key: &'static str, v: f64) -> Check {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err((key, format!("must be a finite number >= 0, got {v}")))
    }
}

/// `v` must be finite.
pub(crate) fn finite(key: &'static str, v: f64) -> Check {
    if v.is_finite() {
        Ok(())
    } else {
        Err((key, format!("must be finite, got {v}")))
    }
}

/// A failed check as [`ParamError::NonPhysical`], at the key's value in `text`.
pub(crate) fn located(
    text: &str,
    file: &str,
    (key, message): (&'static str, String),
) -> ParamError {
    let (line, column) = locate_key(text, key).unwrap_or((0, 0));
    ParamError::NonPhysical {
        file: file.to_string(),
        key: key.to_string(),
        line,
        column,
        message,
    }
}

/// A parameter file's text and the name errors give it.
pub(crate) fn read_file(path: &std::path::Path) -> Result<(String, String), ParamError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|reason| ParamError::Io {
        file: file.clone(),
        reason,
    })?;
    Ok((text, file))
}
