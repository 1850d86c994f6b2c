//! Multiplexing: the indicator of an `SG_` (`M`, `mN`, `mNM`) and extended
//! multiplexing (`SG_MUL_VAL_`).

use super::resolve::Pending;
use super::{PResult, Parser};
use crate::model::*;

impl<'a> Parser<'a> {
    pub(super) fn multiplexer_indicator(&self, word: &str) -> Option<Multiplexing> {
        if word == "M" {
            return Some(Multiplexing::Multiplexor);
        }
        let rest = word.strip_prefix('m')?;
        let (digits, switch) = match rest.strip_suffix('M') {
            Some(digits) => (digits, true),
            None => (rest, false),
        };
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let value = digits.parse::<u64>().ok()?;
        Some(if switch {
            Multiplexing::MultiplexedMultiplexor(value)
        } else {
            Multiplexing::Multiplexed(value)
        })
    }

    /// `SG_MUL_VAL_ id signal switch a-b, c-d;`.
    pub(super) fn extended_multiplexing(&mut self, start: usize) -> PResult<()> {
        let id = self.u32("message id")?;
        let signal = self.name("signal name")?;
        let switch = self.name("multiplexor switch name")?.to_string();
        let mut ranges = Vec::new();
        loop {
            let before = self.pos;
            self.skip_ws();
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b) if b.is_ascii_digit() => {
                    let low = self.unsigned("range start")?;
                    self.expect(b'-', "'-' between range start and end")?;
                    let high = self.unsigned("range end")?;
                    ranges.push((low, high));
                }
                _ => {
                    self.pos = before;
                    break;
                }
            }
        }
        self.end_statement("SG_MUL_VAL_")?;
        self.pending.push((
            start,
            Pending::ExtendedMux(id, signal, ExtendedMultiplexing { switch, ranges }),
        ));
        Ok(())
    }
}
