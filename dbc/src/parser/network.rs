//! The network around the messages: new symbols (`NS_`), bit timing (`BS_`), nodes
//! (`BU_`), environment variables (`EV_`, `ENVVAR_DATA_`) and signal groups
//! (`SIG_GROUP_`).

use super::cursor::is_name_byte;
use super::resolve::Pending;
use super::{PResult, Parser, STATEMENT_KEYWORDS};
use crate::model::*;

impl<'a> Parser<'a> {
    /// `NS_ :` followed by symbols: any on its own line, then one per line; the list
    /// ends at the first line that holds more than one word (the next statement) or
    /// a word followed by `:`.
    pub(super) fn new_symbols(&mut self) -> PResult<()> {
        self.expect(b':', "':' after NS_")?;
        // Symbols on the `NS_ :` line itself.
        loop {
            self.skip_inline_ws();
            if !self.peek().is_some_and(is_name_byte) {
                break;
            }
            let word = self.word();
            self.dbc.new_symbols.push(word.to_string());
        }
        loop {
            self.skip_ws();
            let save = self.pos;
            let word = self.word();
            if word.is_empty() {
                self.pos = save;
                return Ok(());
            }
            self.skip_inline_ws();
            if matches!(self.peek(), None | Some(b'\n')) {
                self.dbc.new_symbols.push(word.to_string());
            } else {
                self.pos = save;
                return Ok(());
            }
        }
    }

    /// `BS_:` with an optional `baudrate` or `baudrate : btr1 , btr2`.
    pub(super) fn bit_timing(&mut self, start: usize) -> PResult<()> {
        self.expect(b':', "':' after BS_")?;
        self.skip_inline_ws();
        if !self.peek().is_some_and(|b| b.is_ascii_digit()) {
            return Ok(());
        }
        let baudrate = self.u32("baud rate")?;
        let mut timing = BitTiming {
            baudrate,
            btr1: 0,
            btr2: 0,
        };
        self.skip_inline_ws();
        if self.peek() == Some(b':') {
            self.pos += 1;
            timing.btr1 = self.u32("BTR1 after ':'")?;
            self.expect(b',', "',' between BTR1 and BTR2")?;
            timing.btr2 = self.u32("BTR2 after ','")?;
        }
        if self.dbc.bit_timing.is_some() {
            self.warn(start, "second BS_ statement; the last one is kept");
        }
        self.dbc.bit_timing = Some(timing);
        Ok(())
    }

    /// `BU_: a b c`, possibly over several lines, up to the next statement keyword.
    pub(super) fn nodes(&mut self) -> PResult<()> {
        self.expect(b':', "':' after BU_")?;
        loop {
            let before = self.pos;
            self.skip_ws();
            if self.peek() == Some(b',') {
                self.pos += 1;
                continue;
            }
            // A statement keyword on a later line ends the list; on the `BU_:` line
            // itself every word is a node.
            let new_line = self
                .bytes
                .get(before..self.pos)
                .is_some_and(|s| s.contains(&b'\n'));
            if !self.peek().is_some_and(is_name_byte)
                || (new_line && STATEMENT_KEYWORDS.contains(&self.peek_word()))
            {
                self.pos = before;
                return Ok(());
            }
            let start = self.pos;
            let name = self.name("node name")?;
            if self.dbc.nodes.iter().any(|n| n.name == name) {
                self.warn(
                    start,
                    format!("node {name} is listed twice in BU_; kept once"),
                );
            } else {
                self.dbc.nodes.push(Node {
                    name: name.to_string(),
                    comment: None,
                });
            }
        }
    }

    /// `EV_ name : type [min|max] "unit" initial id access_type nodes;`.
    pub(super) fn environment_variable(&mut self) -> PResult<()> {
        let name = self.name("environment variable name")?.to_string();
        self.expect(b':', "':' after the environment variable name")?;
        let type_start = {
            self.skip_ws();
            self.pos
        };
        let var_type = match self.unsigned("environment variable type (0, 1 or 2)")? {
            0 => EnvVarType::Integer,
            1 => EnvVarType::Float,
            2 => EnvVarType::String,
            _ => return Err(self.error_at(type_start, "environment variable type (0, 1 or 2)")),
        };
        let (min, max) = self.range()?;
        let unit = self.string("quoted unit")?;
        let initial = self.float("initial value")?;
        let id = self.unsigned("environment variable id")?;
        let access_type = self.name("access type (DUMMY_NODE_VECTORn)")?.to_string();
        let access_nodes = self.name_list("access node", "EV_")?;
        self.dbc.environment_variables.push(EnvironmentVariable {
            name,
            var_type,
            min,
            max,
            unit,
            initial,
            id,
            access_type,
            access_nodes,
            data_size: None,
            comment: None,
            value_descriptions: Vec::new(),
        });
        Ok(())
    }

    /// `ENVVAR_DATA_ name : size;`.
    pub(super) fn envvar_data(&mut self, start: usize) -> PResult<()> {
        let name = self.name("environment variable name")?;
        self.expect(b':', "':' after the environment variable name")?;
        let size = self.u32("data length in bytes")?;
        self.end_statement("ENVVAR_DATA_")?;
        self.pending.push((start, Pending::EnvDataSize(name, size)));
        Ok(())
    }

    /// `SIG_GROUP_ id name repetitions : signal signal ...;`.
    pub(super) fn signal_group(&mut self) -> PResult<()> {
        let id = self.u32("message id")?;
        let name = self.name("signal group name")?.to_string();
        let repetitions = self.u32("repetitions")?;
        self.expect(b':', "':' before the signal names")?;
        let signals = self.name_list("signal name", "SIG_GROUP_")?;
        self.dbc.signal_groups.push(SignalGroup {
            message: MessageId(id),
            name,
            repetitions,
            signals,
        });
        Ok(())
    }
}
