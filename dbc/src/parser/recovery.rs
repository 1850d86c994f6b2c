//! Diagnostics and recovery: warnings, errors that quote what was found, the `;`
//! that ends a statement (tolerated when missing at a line break), and skipping a
//! statement that cannot be read to the next one.

use super::cursor::{is_inline_space, is_name_byte};
use super::{MAX_WARNINGS, PResult, Parser, STATEMENT_KEYWORDS};
use crate::diagnostics::{ParseError, SourceMap};

impl<'a> Parser<'a> {
    pub(super) fn warn(&mut self, offset: usize, message: impl Into<String>) {
        if self.warnings.len() < MAX_WARNINGS {
            self.warnings.push((offset, message.into()));
        } else {
            self.suppressed_warnings = self.suppressed_warnings.saturating_add(1);
        }
    }

    /// An error at `offset`: quotes the text found there and says what was expected.
    pub(super) fn error_at(&self, offset: usize, expected: impl Into<String>) -> ParseError {
        let mut map = SourceMap::new(self.text);
        let (line, column, snippet) = map.locate(offset);
        let rest = self.text.get(offset..).unwrap_or("");
        let found = if rest.is_empty() {
            "end of file".to_string()
        } else {
            let word: String = rest
                .chars()
                .take_while(|c| !c.is_whitespace())
                .take(40)
                .collect();
            if word.is_empty() {
                "a line break".to_string()
            } else {
                format!("\"{word}\"")
            }
        };
        ParseError {
            file: self.file.to_string(),
            line,
            column,
            found,
            expected: expected.into(),
            snippet,
        }
    }

    pub(super) fn error(&self, expected: impl Into<String>) -> ParseError {
        self.error_at(self.pos, expected)
    }

    /// Consumes the `;` that ends a statement; a missing one is tolerated with a
    /// warning when the statement is followed by a line break (the next statement).
    pub(super) fn end_statement(&mut self, keyword: &str) -> PResult<()> {
        let before = self.pos;
        self.skip_inline_ws();
        if self.peek() == Some(b';') {
            self.pos += 1;
            return Ok(());
        }
        let at_line_end = matches!(self.peek(), None | Some(b'\n'));
        self.skip_ws();
        if self.peek() == Some(b';') {
            self.pos += 1;
            return Ok(());
        }
        if at_line_end {
            self.warn(before, format!("{keyword} statement is not closed by ';'"));
            Ok(())
        } else {
            Err(self.error(format!("';' closing the {keyword} statement")))
        }
    }

    /// Skips an unsupported or broken statement: up to and including its `;`, or up
    /// to the next line that starts with a statement keyword, whichever comes first.
    pub(super) fn skip_statement(&mut self) {
        let mut line_start = false;
        while let Some(b) = self.peek() {
            match b {
                b';' => {
                    self.pos += 1;
                    return;
                }
                b'"' => {
                    // Skip the string; an unterminated one ends the file.
                    let mut i = self.pos + 1;
                    while let Some(&c) = self.bytes.get(i) {
                        if c == b'\\' {
                            i += 2;
                        } else if c == b'"' {
                            break;
                        } else {
                            i += 1;
                        }
                    }
                    self.pos = i.saturating_add(1).min(self.bytes.len());
                    line_start = false;
                }
                b'\n' => {
                    self.pos += 1;
                    line_start = true;
                }
                b if line_start && is_inline_space(b) => self.pos += 1,
                _ => {
                    if line_start {
                        let mut end = self.pos;
                        while self.bytes.get(end).copied().is_some_and(is_name_byte) {
                            end += 1;
                        }
                        if STATEMENT_KEYWORDS.contains(&self.slice(self.pos, end)) {
                            return;
                        }
                    }
                    line_start = false;
                    self.pos += 1;
                }
            }
        }
    }

    /// Names separated by `,` or white space up to the closing `;`.
    pub(super) fn name_list(&mut self, what: &str, keyword: &str) -> PResult<Vec<String>> {
        let mut names = Vec::new();
        loop {
            let before = self.pos;
            self.skip_ws();
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b) if is_name_byte(b) => {
                    // A keyword on a new line starts the next statement: the list
                    // lacks its ';'. On the same line it is just a name.
                    let new_line = self
                        .bytes
                        .get(before..self.pos)
                        .is_some_and(|s| s.contains(&b'\n'));
                    let word = self.peek_word();
                    if new_line && STATEMENT_KEYWORDS.contains(&word) && !names.is_empty() {
                        self.pos = before;
                        self.end_statement(keyword)?;
                        return Ok(names);
                    }
                    names.push(self.name(what)?.to_string());
                }
                _ => {
                    self.pos = before;
                    self.end_statement(keyword)?;
                    return Ok(names);
                }
            }
        }
    }
}
