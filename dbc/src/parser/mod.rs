//! A hand-written byte-level scanner and recursive-descent parser for DBC text.
//!
//! The scanner works on the bytes of the text with one cursor; the parser asks it for
//! the next name, number or string, so there is no token stream and nothing is
//! allocated except the model's own strings. Statements that refer to other objects
//! (`CM_`, `VAL_`, `SIG_VALTYPE_`, `SG_MUL_VAL_`, `BO_TX_BU_`) are collected first and
//! attached after the whole file is read, through hash maps, so the order of sections
//! does not matter and attaching is linear in the file size.
//!
//! One file per job: this one holds the parser state, the entry point and the
//! statement dispatch; `cursor` and `numbers` scan names, strings and numbers;
//! `recovery` raises warnings and errors and resynchronises after a bad or
//! unterminated statement; one file per statement family (`messages`: `BO_`,
//! `SG_`, `SGTYPE_`, `BO_TX_BU_`, `SIG_VALTYPE_`; `multiplexing`: mux indicators
//! and `SG_MUL_VAL_`; `network`: `NS_`, `BS_`, `BU_`, `EV_`, `ENVVAR_DATA_`,
//! `SIG_GROUP_`; `values`: `VAL_TABLE_`, `VAL_`; `comments`: `CM_`;
//! `attributes`: `BA_DEF_`, `BA_DEF_DEF_`, `BA_`, their `_REL_` forms and their
//! checks); `resolve` attaches the collected references at the end.

mod attributes;
mod comments;
mod cursor;
mod messages;
mod multiplexing;
mod network;
mod numbers;
mod recovery;
mod resolve;
mod values;

use crate::diagnostics::{Diagnostic, ParseError, SourceMap};
use crate::model::*;

pub(crate) use attributes::target_object;
use resolve::Pending;

/// The text a DBC file uses for "no node".
pub(crate) const NO_NODE: &str = "Vector__XXX";

/// Keywords that start a statement; used to resynchronise after a statement that is
/// skipped or misses its `;`.
const STATEMENT_KEYWORDS: &[&str] = &[
    "VERSION",
    "NS_",
    "BS_",
    "BU_",
    "VAL_TABLE_",
    "BO_",
    "SG_",
    "BO_TX_BU_",
    "EV_",
    "ENVVAR_DATA_",
    "SGTYPE_",
    "CM_",
    "BA_DEF_",
    "BA_DEF_REL_",
    "BA_DEF_DEF_",
    "BA_DEF_DEF_REL_",
    "BA_",
    "BA_REL_",
    "VAL_",
    "SIG_GROUP_",
    "SIG_VALTYPE_",
    "SG_MUL_VAL_",
    "CAT_DEF_",
    "CAT_",
    "FILTER",
    "BA_DEF_SGTYPE_",
    "BA_SGTYPE_",
    "SGTYPE_VAL_",
    "SIG_TYPE_REF_",
    "SIGTYPE_VALTYPE_",
    "EV_DATA_",
    "BU_SG_REL_",
    "BU_EV_REL_",
    "BU_BO_REL_",
];

type PResult<T> = Result<T, ParseError>;

/// Warnings kept per file: enough for any real file, and a bound on the memory and
/// time a garbage input can cost.
const MAX_WARNINGS: usize = 2000;

/// The result of a successful parse: the model and what was odd about the text.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    /// The model.
    pub dbc: Dbc,
    /// Warnings, in the order of their position in the file.
    pub warnings: Vec<Diagnostic>,
}

struct Parser<'a> {
    text: &'a str,
    bytes: &'a [u8],
    pos: usize,
    file: &'a str,
    dbc: Dbc,
    /// (byte offset, message) of each warning, at most [`MAX_WARNINGS`].
    warnings: Vec<(usize, String)>,
    /// Warnings beyond [`MAX_WARNINGS`], counted but not kept.
    suppressed_warnings: usize,
    pending: Vec<(usize, Pending<'a>)>,
    /// Byte offset of each message's `BO_` and of each of its signals' `SG_`.
    message_positions: Vec<(usize, Vec<usize>)>,
    /// Byte offset of each `BA_` / `BA_REL_` in `dbc.attributes`.
    attribute_positions: Vec<usize>,
    /// Whether the previous statement was a `BO_` or `SG_` (an `SG_` belongs to it).
    in_message: bool,
}

/// Parses DBC text. `file_name` only labels diagnostics.
pub(crate) fn parse(text: &str, file_name: &str) -> Result<Parsed, ParseError> {
    let mut parser = Parser {
        text,
        bytes: text.as_bytes(),
        pos: 0,
        file: file_name,
        dbc: Dbc::default(),
        warnings: Vec::new(),
        suppressed_warnings: 0,
        pending: Vec::new(),
        message_positions: Vec::new(),
        attribute_positions: Vec::new(),
        in_message: false,
    };
    parser.file_body()?;
    parser.resolve();
    let mut warnings = std::mem::take(&mut parser.warnings);
    // Stable: warnings at the same spot keep the order they were raised in.
    warnings.sort_by_key(|(offset, _)| *offset);
    if parser.suppressed_warnings > 0 {
        warnings.push((
            text.len(),
            format!(
                "{} further warnings not shown (at most {MAX_WARNINGS} are kept)",
                parser.suppressed_warnings
            ),
        ));
    }
    let mut map = SourceMap::new(text);
    let warnings = warnings
        .into_iter()
        .map(|(offset, message)| {
            let (line, column, snippet) = map.locate(offset);
            Diagnostic {
                file: file_name.to_string(),
                line,
                column,
                message,
                snippet,
            }
        })
        .collect();
    Ok(Parsed {
        dbc: parser.dbc,
        warnings,
    })
}

impl<'a> Parser<'a> {
    fn file_body(&mut self) -> PResult<()> {
        loop {
            self.skip_ws();
            let start = self.pos;
            if self.peek().is_none() {
                return Ok(());
            }
            let keyword = self.word();
            let was_in_message = self.in_message;
            self.in_message = false;
            match keyword {
                "VERSION" => {
                    let version = self.string("version string after VERSION")?;
                    if self.dbc.version.is_some() {
                        self.warn(start, "second VERSION statement; the last one is kept");
                    }
                    self.dbc.version = Some(version);
                }
                "NS_" => self.new_symbols()?,
                "BS_" => self.bit_timing(start)?,
                "BU_" => self.nodes()?,
                "VAL_TABLE_" => self.value_table()?,
                "BO_" => {
                    self.message(start)?;
                    self.in_message = true;
                }
                "SG_" => {
                    if self.dbc.messages.is_empty() {
                        self.warn(start, "SG_ before any BO_ message; skipped");
                        self.skip_statement();
                    } else {
                        if !was_in_message {
                            self.warn(
                                start,
                                "SG_ does not follow its BO_ block; added to the last message",
                            );
                        }
                        self.signal(start)?;
                        self.in_message = true;
                    }
                }
                "BO_TX_BU_" => self.transmitters(start)?,
                "EV_" => self.environment_variable()?,
                // EV_DATA_ is the older spelling of ENVVAR_DATA_.
                "ENVVAR_DATA_" | "EV_DATA_" => self.envvar_data(start)?,
                "SGTYPE_" => self.signal_type(start)?,
                "CM_" => self.comment(start)?,
                "BA_DEF_" => self.attribute_definition(false)?,
                "BA_DEF_REL_" => self.attribute_definition(true)?,
                "BA_DEF_DEF_" => self.attribute_default(false)?,
                "BA_DEF_DEF_REL_" => self.attribute_default(true)?,
                "BA_" => self.attribute(start, false)?,
                "BA_REL_" => self.attribute(start, true)?,
                "VAL_" => self.value_descriptions(start)?,
                "SIG_GROUP_" => self.signal_group()?,
                "SIG_VALTYPE_" => self.signal_value_type(start)?,
                "SG_MUL_VAL_" => self.extended_multiplexing(start)?,
                "" => {
                    let c = self.text.get(start..).and_then(|s| s.chars().next());
                    self.warn(
                        start,
                        format!(
                            "unexpected {:?} where a statement keyword should start; skipped to the next statement",
                            c.unwrap_or(' ')
                        ),
                    );
                    self.pos = start + c.map_or(1, char::len_utf8);
                    self.skip_statement();
                }
                other => {
                    let note = if STATEMENT_KEYWORDS.contains(&other) {
                        "is not supported"
                    } else {
                        "is not a known keyword"
                    };
                    self.warn(
                        start,
                        format!("statement {other} {note}; skipped to the next statement"),
                    );
                    self.skip_statement();
                }
            }
        }
    }
}
