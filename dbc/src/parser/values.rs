//! Value descriptions: named tables (`VAL_TABLE_`) and the descriptions of a signal or
//! an environment variable (`VAL_`).

use super::resolve::Pending;
use super::{PResult, Parser};
use crate::model::*;

impl<'a> Parser<'a> {
    /// `value "description"` pairs up to the closing `;`.
    fn value_pairs(&mut self, keyword: &str) -> PResult<Vec<ValueDescription>> {
        let mut values = Vec::new();
        loop {
            let before = self.pos;
            self.skip_ws();
            match self.peek() {
                Some(b'0'..=b'9' | b'-' | b'+' | b'.') => {
                    let value = self.integer("value")?;
                    let description = self.string("quoted value description")?;
                    values.push(ValueDescription { value, description });
                }
                _ => {
                    self.pos = before;
                    self.end_statement(keyword)?;
                    return Ok(values);
                }
            }
        }
    }

    pub(super) fn value_table(&mut self) -> PResult<()> {
        let name = self.name("value table name")?.to_string();
        let values = self.value_pairs("VAL_TABLE_")?;
        self.dbc.value_tables.push(ValueTable { name, values });
        Ok(())
    }

    /// `VAL_ id signal pairs;` or `VAL_ env_var pairs;`.
    pub(super) fn value_descriptions(&mut self, start: usize) -> PResult<()> {
        self.skip_ws();
        if self.peek().is_some_and(|b| b.is_ascii_digit()) {
            let id = self.u32("message id")?;
            let signal = self.name("signal name")?;
            let values = self.value_pairs("VAL_")?;
            self.pending
                .push((start, Pending::SignalValues(id, signal, values)));
        } else {
            let name = self.name("message id or environment variable name after VAL_")?;
            let values = self.value_pairs("VAL_")?;
            self.pending.push((start, Pending::EnvValues(name, values)));
        }
        Ok(())
    }
}
