//! Comments (`CM_`): the network comment and those on nodes, messages, signals and
//! environment variables, with the sloppy forms real files use.

use super::cursor::{is_inline_space, unescape};
use super::resolve::Pending;
use super::{PResult, Parser};

impl<'a> Parser<'a> {
    /// A comment string. Some files put unescaped quotes inside comments
    /// (`"say "hi" now";`): when the closing quote is followed by more text on the
    /// same line and a later quote on that line is followed by `;`, the comment runs
    /// to that quote, with a warning.
    fn comment_text(&mut self) -> PResult<String> {
        self.skip_ws();
        let open = self.pos;
        let text = self.string("quoted comment text")?;
        let after = self.pos;
        self.skip_inline_ws();
        if matches!(self.peek(), None | Some(b';' | b'\n')) {
            self.pos = after;
            return Ok(text);
        }
        let line_end = self
            .bytes
            .get(after..)
            .and_then(|rest| rest.iter().position(|&b| b == b'\n'))
            .map_or(self.bytes.len(), |n| after + n);
        let mut close = None;
        let mut i = after;
        while i < line_end {
            if self.bytes.get(i) == Some(&b'"') {
                let mut j = i + 1;
                while self.bytes.get(j).copied().is_some_and(is_inline_space) {
                    j += 1;
                }
                if self.bytes.get(j) == Some(&b';') {
                    close = Some(i);
                }
            }
            i += 1;
        }
        let Some(close) = close else {
            self.pos = after;
            return Ok(text);
        };
        self.warn(
            open,
            "comment has an unescaped '\"' inside; read up to the last '\"' before ';' on the line",
        );
        self.pos = close + 1;
        Ok(unescape(self.slice(open + 1, close)))
    }

    /// The comment text and the `;` that end every form of `CM_`.
    fn comment_end(&mut self) -> PResult<String> {
        let text = self.comment_text()?;
        self.end_statement("CM_")?;
        Ok(text)
    }

    /// `CM_ "text";` and `CM_ BU_|BO_|SG_|EV_ ... "text";`.
    pub(super) fn comment(&mut self, start: usize) -> PResult<()> {
        self.skip_ws();
        if self.peek() == Some(b'"') {
            let text = self.comment_end()?;
            match &mut self.dbc.comment {
                Some(comment) => {
                    comment.push('\n');
                    comment.push_str(&text);
                    self.warn(
                        start,
                        "another network comment; appended to the first after a line break",
                    );
                }
                None => self.dbc.comment = Some(text),
            }
            return Ok(());
        }
        let object_start = self.pos;
        let object = self.word();
        match object {
            "BU_" => {
                let node = self.name("node name")?;
                let text = self.comment_end()?;
                self.pending.push((start, Pending::NodeComment(node, text)));
            }
            "BO_" => {
                let id = self.u32("message id")?;
                let text = self.comment_end()?;
                self.pending
                    .push((start, Pending::MessageComment(id, text)));
            }
            "SG_" => {
                let id = self.u32("message id")?;
                self.skip_ws();
                if self.peek() == Some(b'"') {
                    let text = self.comment_end()?;
                    self.warn(
                        start,
                        format!(
                            "CM_ SG_ {id} has no signal name; read as a comment on message {id}"
                        ),
                    );
                    self.pending
                        .push((start, Pending::MessageComment(id, text)));
                } else {
                    let signal = self.name("signal name")?;
                    let text = self.comment_end()?;
                    self.pending
                        .push((start, Pending::SignalComment(id, signal, text)));
                }
            }
            "EV_" => {
                let name = self.name("environment variable name")?;
                let text = self.comment_end()?;
                self.pending.push((start, Pending::EnvComment(name, text)));
            }
            word if !word.is_empty() && word.bytes().all(|b| b.is_ascii_digit()) => {
                self.pos = object_start;
                let id = self.u32("message id")?;
                let text = self.comment_end()?;
                self.warn(
                    start,
                    format!("CM_ {id} lacks the BO_ keyword; read as a comment on message {id}"),
                );
                self.pending
                    .push((start, Pending::MessageComment(id, text)));
            }
            _ => {
                let shown = if object.is_empty() {
                    self.text
                        .get(object_start..)
                        .and_then(|s| s.chars().next())
                        .map_or_else(|| "end of file".to_string(), |c| format!("{c:?}"))
                } else {
                    object.to_string()
                };
                self.warn(
                    object_start,
                    format!(
                        "CM_ for {shown}, which is not BU_, BO_, SG_, EV_ or a quoted network comment; skipped"
                    ),
                );
                self.pos = object_start;
                self.skip_statement();
            }
        }
        Ok(())
    }
}
