//! The cursor over the bytes of the text: white space, single bytes, names and
//! quoted strings. Numbers are in `super::numbers`.

use super::{PResult, Parser};

/// Bytes that may appear in a name: ASCII letters, digits, `_`, and every byte of a
/// non-ASCII UTF-8 character.
const NAME_BYTES: [bool; 256] = {
    let mut table = [false; 256];
    let mut b = 0;
    while b < 256 {
        let c = b as u8;
        table[b] = c.is_ascii_alphanumeric() || c == b'_' || c >= 0x80;
        b += 1;
    }
    table
};

pub(super) fn is_name_byte(b: u8) -> bool {
    NAME_BYTES[b as usize]
}

pub(super) fn is_inline_space(b: u8) -> bool {
    b == b' ' || b == b'\t' || b == b'\r' || b == 0x0B || b == 0x0C
}

impl<'a> Parser<'a> {
    pub(super) fn peek(&self) -> Option<u8> {
        self.bytes.get(self.pos).copied()
    }

    pub(super) fn skip_ws(&mut self) {
        while let Some(b) = self.peek() {
            if b.is_ascii_whitespace() || b == 0x0B {
                self.pos += 1;
            } else {
                break;
            }
        }
    }

    /// Skips blanks but not line breaks.
    pub(super) fn skip_inline_ws(&mut self) {
        while self.peek().is_some_and(is_inline_space) {
            self.pos += 1;
        }
    }

    pub(super) fn slice(&self, start: usize, end: usize) -> &'a str {
        self.text.get(start..end).unwrap_or("")
    }

    /// Consumes `b` after white space, if it is next.
    pub(super) fn eat(&mut self, b: u8) -> bool {
        self.skip_ws();
        if self.peek() == Some(b) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    pub(super) fn expect(&mut self, b: u8, expected: &str) -> PResult<()> {
        if self.eat(b) {
            Ok(())
        } else {
            Err(self.error(expected))
        }
    }

    /// The name-like word at the cursor (after white space), without consuming it.
    pub(super) fn peek_word(&mut self) -> &'a str {
        self.skip_ws();
        let start = self.pos;
        let mut end = start;
        while self.bytes.get(end).copied().is_some_and(is_name_byte) {
            end += 1;
        }
        self.slice(start, end)
    }

    /// Reads a name-like word (letters, digits, `_`); empty when there is none.
    pub(super) fn word(&mut self) -> &'a str {
        let word = self.peek_word();
        self.pos += word.len();
        word
    }

    /// Reads a name: warns about names a strict reader rejects (leading digit, non-ASCII).
    pub(super) fn name(&mut self, what: &str) -> PResult<&'a str> {
        self.skip_ws();
        let start = self.pos;
        let mut end = start;
        let mut high_bits = 0u8;
        while let Some(&b) = self.bytes.get(end) {
            if !is_name_byte(b) {
                break;
            }
            high_bits |= b;
            end += 1;
        }
        let Some(&first) = self.bytes.get(start).filter(|_| end > start) else {
            return Err(self.error(what));
        };
        self.pos = end;
        let word = self.slice(start, end);
        if first.is_ascii_digit() {
            self.warn(
                start,
                format!("{what} `{word}` starts with a digit; accepted as a name"),
            );
        } else if high_bits >= 0x80 {
            self.warn(
                start,
                format!("{what} `{word}` has non-ASCII characters; accepted as a name"),
            );
        }
        Ok(word)
    }

    /// A quoted string; `\"` and `\\` are unescaped, line breaks are kept.
    pub(super) fn string(&mut self, what: &str) -> PResult<String> {
        self.skip_ws();
        let open = self.pos;
        if self.peek() != Some(b'"') {
            return Err(self.error(what));
        }
        let start = open + 1;
        let mut i = start;
        let mut has_escape = false;
        loop {
            match self.bytes.get(i) {
                None => {
                    return Err(self.error_at(
                        open,
                        format!("{what} closed by '\"' before the end of file"),
                    ));
                }
                Some(b'"') => break,
                Some(b'\\') => {
                    has_escape = true;
                    i += 2;
                }
                Some(_) => i += 1,
            }
        }
        self.pos = i + 1;
        let raw = self.slice(start, i);
        if !has_escape {
            return Ok(raw.to_string());
        }
        Ok(unescape(raw))
    }
}

/// Resolves `\"` and `\\` in a string's raw text; other backslashes stay as written.
pub(super) fn unescape(raw: &str) -> String {
    {
        let mut out = String::with_capacity(raw.len());
        let mut chars = raw.chars();
        while let Some(c) = chars.next() {
            if c == '\\' {
                match chars.next() {
                    Some('"') => out.push('"'),
                    Some('\\') => out.push('\\'),
                    Some(other) => {
                        out.push('\\');
                        out.push(other);
                    }
                    None => out.push('\\'),
                }
            } else {
                out.push(c);
            }
        }
        out
    }
}
