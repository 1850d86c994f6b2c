//! Mutations of valid text files for the fuzz properties: byte flips, truncation,
//! insertion of TOML-significant text, duplicated and deleted lines, and numbers
//! replaced by huge, NaN, infinite, negative or zero ones; and the checks the
//! properties make of what a loader said about the result (a `file:line:column`
//! location inside the text, no panic).
//!
//! Used by rt-plant's fuzz targets (tests/fuzz_inputs.rs, tests/fuzz_frames.rs) and
//! bench's campaign-file fuzzing.

use std::sync::OnceLock;

use proptest::prelude::*;

/// The case count of a property: `PROPTEST_CASES` when set, else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The rig's DBC file (deploy/rig/bench.dbc), as embedded.
pub const RIG_DBC: &str = include_str!("../../deploy/rig/bench.dbc");

/// The rig DBC, parsed once per test binary.
///
/// Panics if the embedded file does not parse: it is a fixture of this repository,
/// and `rt-plant`'s own tests check that it loads.
pub fn rig_dbc() -> &'static dbc::Dbc {
    static DBC: OnceLock<dbc::Dbc> = OnceLock::new();
    DBC.get_or_init(|| {
        dbc::parse(RIG_DBC, "deploy/rig/bench.dbc")
            .expect("the embedded rig DBC parses")
            .dbc
    })
}

/// Text that means something to a TOML parser, or to the code reading the values.
pub const TOML_SIGNIFICANT: &[&str] = &[
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    "\"",
    "'",
    "\"\"\"",
    "'''",
    "#",
    "\n",
    ",",
    ".",
    "\\",
    "\\u",
    " = ",
    "[x]\n",
    "[[x]]\n",
    "a.b = 1\n",
    "= =",
    "\r\n",
    "\t",
    "\0",
    "é",
    "😀",
    "\u{2028}",
    "\u{feff}",
    "true",
    "1979-05-27",
    "-",
    "+",
    "_",
    "e",
    "0x",
    "inf",
    "nan",
];

/// Numbers, and things in their place, that a value check must stop.
pub const NUMBERS: &[&str] = &[
    "nan",
    "+nan",
    "-nan",
    "inf",
    "+inf",
    "-inf",
    "-1",
    "-1.0",
    "-0.0",
    "0",
    "0.0",
    "1e308",
    "-1e308",
    "1e-308",
    "5e-324",
    "1e400",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "1_000_000",
    "0x7fffffff",
    "1e6",
    "1000000.0",
    "3",
    "\"1.0\"",
    "[]",
    "{}",
    "true",
];

/// One edit of a file.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// XOR one byte with `1 << bit` (may make the text invalid UTF-8).
    FlipBit {
        /// Byte position (modulo the length).
        at: usize,
        /// Bit 0..8.
        bit: u8,
    },
    /// Cut the file at a position.
    Truncate {
        /// Byte position (modulo the length).
        at: usize,
    },
    /// Insert text at a position.
    Insert {
        /// Byte position (modulo the length + 1).
        at: usize,
        /// What.
        what: &'static str,
    },
    /// Write a line twice.
    DuplicateLine {
        /// Line number (modulo the line count).
        line: usize,
    },
    /// Remove a line.
    DeleteLine {
        /// Line number (modulo the line count).
        line: usize,
    },
    /// Replace the `nth` number of the file.
    Number {
        /// Which number (modulo their count).
        nth: usize,
        /// The replacement.
        with: &'static str,
    },
}

/// Any one mutation.
pub fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::FlipBit { at, bit }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        (any::<usize>(), prop::sample::select(TOML_SIGNIFICANT))
            .prop_map(|(at, what)| Mutation::Insert { at, what }),
        any::<usize>().prop_map(|line| Mutation::DuplicateLine { line }),
        any::<usize>().prop_map(|line| Mutation::DeleteLine { line }),
        // Numbers twice as often: they reach the value checks behind the parser.
        (any::<usize>(), prop::sample::select(NUMBERS))
            .prop_map(|(nth, with)| Mutation::Number { nth, with }),
        (any::<usize>(), prop::sample::select(NUMBERS))
            .prop_map(|(nth, with)| Mutation::Number { nth, with }),
    ]
}

/// One to four mutations.
pub fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..=4)
}

/// Byte ranges of the numbers in `text` (a run of digits, signs, `.`, `_`, `e`
/// starting with a digit or a sign before a digit).
fn numbers(text: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let starts = text[i].is_ascii_digit()
            || (matches!(text[i], b'-' | b'+') && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_word = i > 0 && (text[i - 1].is_ascii_alphanumeric() || text[i - 1] == b'_');
        if starts && !after_word {
            let mut j = i + 1;
            while j < text.len()
                && (text[j].is_ascii_digit()
                    || matches!(text[j], b'.' | b'_' | b'e' | b'E' | b'-' | b'+'))
            {
                j += 1;
            }
            out.push(i..j);
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn line_ranges(text: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            out.push(start..i + 1);
            start = i + 1;
        }
    }
    if start < text.len() {
        out.push(start..text.len());
    }
    out
}

/// `text` with the mutations applied in order, as bytes.
pub fn apply_bytes(text: &str, mutations: &[Mutation]) -> Vec<u8> {
    let mut bytes = text.as_bytes().to_vec();
    for m in mutations {
        match *m {
            Mutation::FlipBit { at, bit } => {
                if !bytes.is_empty() {
                    let at = at % bytes.len();
                    bytes[at] ^= 1 << bit;
                }
            }
            Mutation::Truncate { at } => bytes.truncate(at % (bytes.len() + 1)),
            Mutation::Insert { at, what } => {
                let at = at % (bytes.len() + 1);
                bytes.splice(at..at, what.bytes());
            }
            Mutation::DuplicateLine { line } => {
                let lines = line_ranges(&bytes);
                if !lines.is_empty() {
                    let r = lines[line % lines.len()].clone();
                    let mut copy = bytes[r.clone()].to_vec();
                    if copy.last() != Some(&b'\n') {
                        copy.insert(0, b'\n');
                    }
                    bytes.splice(r.end..r.end, copy);
                }
            }
            Mutation::DeleteLine { line } => {
                let lines = line_ranges(&bytes);
                if !lines.is_empty() {
                    bytes.drain(lines[line % lines.len()].clone());
                }
            }
            Mutation::Number { nth, with } => {
                let found = numbers(&bytes);
                if !found.is_empty() {
                    bytes.splice(found[nth % found.len()].clone(), with.bytes());
                }
            }
        }
    }
    bytes
}

/// `text` with the mutations applied, made valid UTF-8 (the parsers take `&str`).
pub fn apply(text: &str, mutations: &[Mutation]) -> String {
    String::from_utf8_lossy(&apply_bytes(text, mutations)).into_owned()
}

/// The (line, column) of an error message `file:line:column: ...`, when it has that
/// form with both numbers at least 1.
pub fn location(message: &str, file: &str) -> Option<(usize, usize)> {
    let rest = message.strip_prefix(file)?.strip_prefix(':')?;
    let mut parts = rest.splitn(3, ':');
    let line: usize = parts.next()?.parse().ok()?;
    let column: usize = parts.next()?.parse().ok()?;
    parts.next()?;
    (line >= 1 && column >= 1).then_some((line, column))
}

/// Runs `f`, turning a panic into an `Err` with its message.
pub fn no_panic<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "a panic without a message".into())
    })
}

/// The line and column are within the text (line 1..=lines+1; a column past a line's
/// end points at its newline or the end of the file).
pub fn location_in_text(text: &str, (line, column): (usize, usize)) -> bool {
    let lines: Vec<&str> = text.split('\n').collect();
    line <= lines.len() && column <= lines[line - 1].chars().count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rig_dbc_is_the_deploy_file_with_its_six_messages() {
        let dbc = rig_dbc();
        for name in [
            "SAS_Data",
            "YRS_Data",
            "WSS_Data",
            "VDC_BrakeRequest",
            "VDC_Status",
            "ABS_Status",
        ] {
            assert!(dbc.message_by_name(name).is_some(), "{name} missing");
        }
        assert!(std::ptr::eq(dbc, rig_dbc()), "parsed once");
    }

    #[test]
    fn mutations_edit_as_described() {
        let edits = [Mutation::Truncate { at: 3 }];
        assert_eq!(apply("abcdef", &edits), "abc");
        let edits = [Mutation::Insert { at: 1, what: "[[" }];
        assert_eq!(apply("ab", &edits), "a[[b");
        let edits = [Mutation::DeleteLine { line: 0 }];
        assert_eq!(apply("a = 1\nb = 2\n", &edits), "b = 2\n");
        let edits = [Mutation::Number {
            nth: 1,
            with: "nan",
        }];
        assert_eq!(apply("x = 1\ny = 2.5\n", &edits), "x = 1\ny = nan\n");
        assert!(location_in_text("a\nbc", (2, 3)));
        assert!(!location_in_text("a\nbc", (2, 4)));
        assert!(!location_in_text("a\nbc", (3, 1)));
        assert_eq!(no_panic(|| 7), Ok(7));
    }
}
