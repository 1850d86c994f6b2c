//! Vector DBC files: a tolerant parser, a writer and a signal codec.
//!
//! The crate depends on nothing else of the bench; every other crate that talks
//! signals goes through it.
//!
//! - [`parse`] / [`load`] read DBC text into the [`Dbc`] model and report what was
//!   odd about it as [`Diagnostic`] warnings; only text that cannot be read at all is
//!   a [`ParseError`], which names file, line and column.
//! - [`write()`] turns a model back into DBC text that parses to an equal model.
//! - [`bit_spans`] / [`Signal::bit_spans`] walk a signal's bits (Intel or Motorola)
//!   a payload byte at a time; the layout checks and `bench dbc dump` use it.
//! - Typed attribute access lives on [`Dbc`]: [`Dbc::attribute_value`] (with
//!   `BA_DEF_DEF_` defaults), [`Dbc::message_cycle_time`], [`Dbc::message_send_type`],
//!   [`Dbc::signal_start_value`], [`Dbc::frame_format`], [`Dbc::e2e_data_id`],
//!   [`Dbc::baudrate`], [`Dbc::message_senders`], [`Dbc::signal_receivers`].
//!
//! # Tolerance
//!
//! Real DBC files are sloppy; the parser reads what it can and says what it did:
//! a missing `;` before a line break, `CM_ SG_ id "text"` without a signal name
//! (read as a message comment), `CM_ id "text"` without `BO_`, numbers like `.25`,
//! names starting with a digit, a multiplexer `m` without value (read as `M`),
//! node lists over several lines, several network comments (joined). References to
//! missing objects (`VAL_`, `CM_`, `SIG_VALTYPE_`, `SG_MUL_VAL_`, `BO_TX_BU_` for a
//! message or signal that does not exist) are dropped with a warning; `BA_`
//! assignments to missing objects are kept (the writer reproduces them) and warned
//! about. Unknown or unsupported statements (`CAT_DEF_`, `FILTER`, `BA_DEF_SGTYPE_`,
//! ...) are skipped to the next statement with a warning. Layout problems
//! (overlapping signals, signals outside the payload, lengths of 0 or above 64 bits)
//! are warnings only; the codec handles such signals without panicking.
//!
//! A "standard" id above 0x7FF without the extended flag (bit 31) is kept exactly
//! as written (so [`write()`] reproduces it and [`MessageId::is_extended`] stays
//! false), warned about, and reported extended by [`Dbc::frame_format`], since it only
//! fits a 29-bit frame. The codec never looks at ids.

#![deny(missing_docs)]

mod attributes;
pub mod codec;
mod diagnostics;
mod layout;
pub mod model;
mod parser;
mod writer;

use std::path::Path;

pub use attributes::{AttributeIndex, FrameFormat};
pub use diagnostics::{Diagnostic, LoadError, ParseError};
pub use layout::{BitSpan, BitSpans, bit_spans};
pub use model::*;
pub use parser::Parsed;
pub use writer::write;

/// Parses DBC text. `file_name` labels diagnostics and errors.
///
/// Sloppy but readable text loads with warnings in [`Parsed::warnings`]; text that
/// cannot be read is a [`ParseError`] naming file, line, column, the text found and
/// what was expected. No input panics.
pub fn parse(text: &str, file_name: &str) -> Result<Parsed, ParseError> {
    parser::parse(text, file_name)
}

/// Reads and parses a DBC file.
///
/// The bytes are read as UTF-8 (a byte order mark is dropped); a file that is not
/// valid UTF-8 is decoded as Windows-1252, which is what older tools write, and a
/// warning points at the first byte that is not UTF-8. A file with a UTF-16 byte
/// order mark is decoded as UTF-16, with a warning.
pub fn load(path: &Path) -> Result<Parsed, LoadError> {
    let bytes = std::fs::read(path).map_err(|reason| LoadError::Io {
        path: path.to_path_buf(),
        reason,
    })?;
    let file_name = path.display().to_string();
    let (encoding, bom_len) = match bytes.get(..2) {
        Some([0xFF, 0xFE]) => (Some(encoding_rs::UTF_16LE), 2),
        Some([0xFE, 0xFF]) => (Some(encoding_rs::UTF_16BE), 2),
        _ => (None, 0),
    };
    if let Some(encoding) = encoding {
        let body = bytes.get(bom_len..).unwrap_or(&[]);
        let (text, _) = encoding.decode_without_bom_handling(body);
        let mut parsed = parse(&text, &file_name)?;
        let message = format!("file is {} (byte order mark); decoded", encoding.name());
        parsed
            .warnings
            .insert(0, file_warning(&text, 0, &file_name, message));
        return Ok(parsed);
    }
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    match std::str::from_utf8(bytes) {
        Ok(text) => Ok(parse(text, &file_name)?),
        Err(utf8_error) => {
            let (text, _) = encoding_rs::WINDOWS_1252.decode_without_bom_handling(bytes);
            let mut parsed = parse(&text, &file_name)?;
            // cp1252 turns every byte into one character, so the first byte that is not
            // UTF-8 is the character at the same index.
            let offset = text
                .char_indices()
                .nth(utf8_error.valid_up_to())
                .map_or(text.len(), |(i, _)| i);
            let message = "file is not valid UTF-8; decoded as Windows-1252 (cp1252)";
            parsed
                .warnings
                .insert(0, file_warning(&text, offset, &file_name, message.into()));
            Ok(parsed)
        }
    }
}

/// A warning about the whole file, pointing at byte `offset` of the decoded text.
fn file_warning(text: &str, offset: usize, file: &str, message: String) -> Diagnostic {
    let (line, column, snippet) = diagnostics::SourceMap::new(text).locate(offset);
    Diagnostic {
        file: file.to_string(),
        line,
        column,
        message,
        snippet,
    }
}
