//! Warnings and errors with file, line and column, and the source line they point at.

use std::fmt;
use std::path::PathBuf;

/// A warning about something the parser tolerated: the file still loaded, but the
/// named spot is odd (sloppy syntax, a reference to a missing object, a layout that
/// cannot be right).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagnostic {
    /// File name as given to [`crate::parse`].
    pub file: String,
    /// 1-based line.
    pub line: u32,
    /// 1-based column, in characters.
    pub column: u32,
    /// What is odd and what the parser did about it.
    pub message: String,
    /// The whole source line the warning points at (without the line break).
    pub snippet: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: warning: {}",
            self.file, self.line, self.column, self.message
        )?;
        write_snippet(f, &self.snippet, self.column)
    }
}

/// A DBC text that cannot be read: where, what was there and what was expected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ParseError {
    /// File name as given to [`crate::parse`].
    pub file: String,
    /// 1-based line.
    pub line: u32,
    /// 1-based column, in characters.
    pub column: u32,
    /// The offending text (up to the next white space), or `end of file`.
    pub found: String,
    /// What the parser expected at this spot.
    pub expected: String,
    /// The whole source line the error points at (without the line break).
    pub snippet: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: error: expected {}, found {}",
            self.file, self.line, self.column, self.expected, self.found
        )?;
        write_snippet(f, &self.snippet, self.column)
    }
}

/// Why [`crate::load`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read {}: {reason}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said (in the message, so not also a `source()`).
        reason: std::io::Error,
    },
    /// The file was read but is not valid DBC.
    #[error(transparent)]
    Parse(#[from] ParseError),
}

fn write_snippet(f: &mut fmt::Formatter<'_>, snippet: &str, column: u32) -> fmt::Result {
    write!(f, "\n  | {snippet}\n  | ")?;
    // Keep tabs so the caret lines up under the same characters in a terminal; a cut
    // snippet is padded with blanks up to the column.
    let mut chars = snippet.chars();
    let pad = (column.saturating_sub(1) as usize).min(MAX_SNIPPET_CHARS + 2);
    for _ in 0..pad {
        let tab = chars.next() == Some('\t');
        f.write_str(if tab { "\t" } else { " " })?;
    }
    f.write_str("^")?;
    if pad < column.saturating_sub(1) as usize {
        write!(f, " (column {column}, past the quoted part of the line)")?;
    }
    Ok(())
}

/// Longest source line quoted in a diagnostic, in characters; longer lines are cut
/// (the column still counts from the start of the full line).
const MAX_SNIPPET_CHARS: usize = 300;

/// Turns byte offsets into line and column, building the line table only when the
/// first diagnostic needs it (clean files never pay for it).
pub(crate) struct SourceMap<'a> {
    text: &'a str,
    line_starts: Option<Vec<usize>>,
    /// The last located (offset, line index, column): offsets asked for in increasing
    /// order on one line count characters from there, so many diagnostics on one very
    /// long line stay linear.
    last: Option<(usize, usize, usize)>,
}

impl<'a> SourceMap<'a> {
    pub(crate) fn new(text: &'a str) -> Self {
        SourceMap {
            text,
            line_starts: None,
            last: None,
        }
    }

    /// (line, column, source line) of a byte offset; offsets past the end point at the end.
    pub(crate) fn locate(&mut self, offset: usize) -> (u32, u32, String) {
        let text = self.text;
        let starts = self.line_starts.get_or_insert_with(|| {
            let mut starts = vec![0];
            let mut from = 0;
            while let Some(n) = text.get(from..).and_then(|rest| rest.find('\n')) {
                from += n + 1;
                starts.push(from);
            }
            starts
        });
        let offset = offset.min(text.len());
        let index = match starts.binary_search(&offset) {
            Ok(i) => i,
            Err(i) => i.saturating_sub(1),
        };
        let start = starts.get(index).copied().unwrap_or(0);
        let end = starts
            .get(index + 1)
            .map_or(text.len(), |next| next.saturating_sub(1));
        let line_text = text.get(start..end).unwrap_or("").trim_end_matches('\r');
        let before = match self.last {
            Some((last_offset, last_index, last_column))
                if last_index == index && last_offset <= offset =>
            {
                last_column
                    + text
                        .get(last_offset..offset)
                        .map_or(0, |s| s.chars().count())
            }
            _ => text.get(start..offset).map_or(0, |s| s.chars().count()),
        };
        self.last = Some((offset, index, before));
        let snippet: String = if line_text.len() > MAX_SNIPPET_CHARS {
            let mut cut: String = line_text.chars().take(MAX_SNIPPET_CHARS).collect();
            if cut.len() < line_text.len() {
                cut.push_str(" …");
            }
            cut
        } else {
            line_text.to_string()
        };
        let line = u32::try_from(index.saturating_add(1)).unwrap_or(u32::MAX);
        let column = u32::try_from(before.saturating_add(1)).unwrap_or(u32::MAX);
        (line, column, snippet)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_counts_lines_and_characters() {
        let mut map = SourceMap::new("ab\nçd e\r\nx");
        assert_eq!(map.locate(0), (1, 1, "ab".to_string()));
        // 'ç' is two bytes; "e" sits at byte 7, character column 4.
        assert_eq!(map.locate(7), (2, 4, "çd e".to_string()));
        // The line break belongs to the line it ends.
        assert_eq!(map.locate(9), (2, 6, "çd e".to_string()));
        assert_eq!(map.locate(10), (3, 1, "x".to_string()));
        assert_eq!(map.locate(1000), (3, 2, "x".to_string()));
    }

    #[test]
    fn display_points_a_caret_at_the_column() {
        let d = Diagnostic {
            file: "a.dbc".into(),
            line: 3,
            column: 5,
            message: "odd".into(),
            snippet: "BO_ x".into(),
        };
        assert_eq!(
            d.to_string(),
            "a.dbc:3:5: warning: odd\n  | BO_ x\n  |     ^"
        );
    }
}
