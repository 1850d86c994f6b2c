//! Compiling a message: each signal's layout, kind and scaling, and the
//! multiplexing resolved into switch slots and value ranges.

use std::sync::Arc;

use super::layout::BitLayout;
use super::{MAX_PAYLOAD, MAX_SWITCHES, MessageCodec};
use crate::model::{Message, Multiplexing, Signal, ValueType};

/// How the raw bits of a signal are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Unsigned,
    Signed,
    Float32,
    Float64,
}

impl Kind {
    /// The value a switch of this kind with raw `bits` compares against its ranges;
    /// `None` when it can select nothing (negative or float). `sign_shift` is 64
    /// minus the signal's length.
    #[inline(always)]
    pub(super) fn selector(self, bits: u64, sign_shift: u32) -> Option<u64> {
        match self {
            Kind::Unsigned => Some(bits),
            Kind::Signed => u64::try_from(sign_extend(bits, sign_shift)).ok(),
            Kind::Float32 | Kind::Float64 => None,
        }
    }
}

/// The low `64 - sign_shift` bits of `bits` read as a two's-complement number.
#[inline(always)]
pub(super) fn sign_extend(bits: u64, sign_shift: u32) -> i64 {
    ((bits << sign_shift) as i64) >> sign_shift
}

/// When a signal is present.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Condition {
    Always,
    Never(&'static str),
    /// The switch in `slot` (signal index `switch`) must be active and have a value in
    /// `ranges[start..start + len]` of the message.
    Switch {
        slot: u8,
        switch: u16,
        start: u32,
        len: u32,
    },
}

/// The compiled plan of one signal.
#[derive(Debug, Clone)]
pub(super) struct SignalPlan {
    pub(super) name: Arc<str>,
    pub(super) layout: BitLayout,
    pub(super) kind: Kind,
    pub(super) size: u32,
    pub(super) factor: f64,
    pub(super) offset: f64,
    pub(super) min: f64,
    pub(super) max: f64,
    pub(super) condition: Condition,
    /// Slot in the switch-value array when other signals depend on this one.
    pub(super) switch_slot: Option<u8>,
}

/// The part of a signal plan that decoding reads, packed together so a message's
/// signals sit in few cache lines.
#[derive(Debug, Clone, Copy)]
pub(super) struct Hot {
    /// Never-decodable signals get `needed_len = u16::MAX`, so the length test drops
    /// them without a separate check.
    pub(super) layout: BitLayout,
    pub(super) factor: f64,
    pub(super) offset: f64,
    pub(super) ranges_start: u32,
    pub(super) ranges_len: u32,
    pub(super) kind: Kind,
    /// 64 - size, for sign extension.
    pub(super) sign_shift: u8,
    /// Behind a switch: `slot` must be active and its value in the ranges.
    pub(super) muxed: bool,
    pub(super) slot: u8,
}

impl Hot {
    fn new(plan: &SignalPlan) -> Self {
        let mut layout = plan.layout;
        let (muxed, slot, ranges_start, ranges_len) = match plan.condition {
            Condition::Always => (false, 0, 0, 0),
            Condition::Never(_) => {
                layout.needed_len = u16::MAX;
                (false, 0, 0, 0)
            }
            Condition::Switch {
                slot, start, len, ..
            } => (true, slot, start, len),
        };
        Hot {
            layout,
            factor: plan.factor,
            offset: plan.offset,
            ranges_start,
            ranges_len,
            kind: plan.kind,
            sign_shift: (64 - plan.size) as u8,
            muxed,
            slot,
        }
    }
}

impl MessageCodec {
    /// Compiles one message.
    pub fn new(message: &Message) -> Self {
        let signals = &message.signals;
        let mut plans: Vec<SignalPlan> = signals.iter().map(plan_signal).collect();
        let mut ranges = Vec::new();

        // The message's single switch, when it has exactly one (`M` or `mNM`).
        let switches: Vec<usize> = signals
            .iter()
            .enumerate()
            .filter(|(_, s)| {
                matches!(
                    s.multiplexing,
                    Multiplexing::Multiplexor | Multiplexing::MultiplexedMultiplexor(_)
                )
            })
            .map(|(i, _)| i)
            .collect();
        let single_switch = if switches.len() == 1 {
            Some(switches[0])
        } else {
            None
        };

        // Each signal's switch (signal index) and selecting ranges.
        let mut parent: Vec<Option<usize>> = vec![None; signals.len()];
        for (i, signal) in signals.iter().enumerate() {
            if matches!(plans[i].condition, Condition::Never(_)) {
                continue;
            }
            let own_value = match signal.multiplexing {
                Multiplexing::Multiplexed(n) | Multiplexing::MultiplexedMultiplexor(n) => Some(n),
                _ => None,
            };
            let mut selecting: Vec<(u64, u64)> = Vec::new();
            let switch = if let Some(first) = signal.extended_multiplexing.first() {
                match signals.iter().position(|s| s.name == first.switch) {
                    None => {
                        plans[i].condition =
                            Condition::Never("its SG_MUL_VAL_ switch is not in the message");
                        continue;
                    }
                    Some(sw) => {
                        for entry in &signal.extended_multiplexing {
                            if entry.switch == first.switch {
                                selecting.extend(entry.ranges.iter().copied());
                            }
                        }
                        if let (Some(n), Some(single)) = (own_value, single_switch)
                            && single == sw
                        {
                            selecting.push((n, n));
                        }
                        sw
                    }
                }
            } else if let Some(n) = own_value {
                match single_switch {
                    Some(sw) if sw == i => continue, // the only switch: plain signal
                    Some(sw) => {
                        selecting.push((n, n));
                        sw
                    }
                    None => {
                        plans[i].condition = Condition::Never(if switches.is_empty() {
                            "it is multiplexed but the message has no multiplexor switch"
                        } else {
                            "several multiplexor switches and no SG_MUL_VAL_ naming one"
                        });
                        continue;
                    }
                }
            } else {
                continue;
            };
            if switch == i {
                plans[i].condition = Condition::Never("it is its own multiplexor switch");
                continue;
            }
            parent[i] = Some(switch);
            let start = ranges.len() as u32;
            ranges.extend(selecting);
            plans[i].condition = Condition::Switch {
                slot: 0,
                switch: switch as u16,
                start,
                len: ranges.len() as u32 - start,
            };
        }

        // Depth of each signal in the switch chains; loops and chains through
        // never-active switches make a signal never active.
        let mut depth: Vec<Option<usize>> = vec![None; signals.len()];
        for i in 0..signals.len() {
            let mut d = 0;
            let mut at = i;
            let mut ok = true;
            while let Some(p) = parent[at] {
                d += 1;
                if d > signals.len() || matches!(plans[p].condition, Condition::Never(_)) {
                    ok = false;
                    break;
                }
                at = p;
            }
            if ok {
                depth[i] = Some(d);
            } else if !matches!(plans[i].condition, Condition::Never(_)) {
                plans[i].condition =
                    Condition::Never("its multiplexor switch is never active (or a loop)");
            }
        }

        // Slots for the switches that live signals depend on, parents first.
        let mut used: Vec<usize> = (0..signals.len())
            .filter_map(|i| match plans[i].condition {
                Condition::Switch { switch, .. } => Some(usize::from(switch)),
                _ => None,
            })
            .collect();
        used.sort_unstable();
        used.dedup();
        used.retain(|&s| depth[s].is_some());
        used.sort_by_key(|&s| depth[s]);
        let mut switch_order = Vec::new();
        for &s in &used {
            if switch_order.len() < MAX_SWITCHES {
                plans[s].switch_slot = Some(switch_order.len() as u8);
                switch_order.push(s as u16);
            }
        }
        for i in 0..plans.len() {
            if let Condition::Switch { switch, .. } = plans[i].condition {
                match plans[usize::from(switch)].switch_slot {
                    Some(slot) => {
                        if let Condition::Switch { slot: s, .. } = &mut plans[i].condition {
                            *s = slot;
                        }
                    }
                    None => {
                        plans[i].condition = Condition::Never(if depth[i].is_none() {
                            "its multiplexor switch is never active (or a loop)"
                        } else {
                            "the message has more multiplexor switches than the codec keeps"
                        })
                    }
                }
            }
        }

        let word_path = plans
            .iter()
            .all(|p| matches!(p.condition, Condition::Never(_)) || p.layout.needed_len <= 8);
        MessageCodec {
            id: message.id,
            name: Arc::from(message.name.as_str()),
            size: (message.size as usize).min(MAX_PAYLOAD),
            hot: plans.iter().map(Hot::new).collect(),
            signals: plans,
            ranges,
            switch_order,
            word_path,
        }
    }
}

fn plan_signal(signal: &Signal) -> SignalPlan {
    let kind = match signal.value_type {
        ValueType::Unsigned => Kind::Unsigned,
        ValueType::Signed => Kind::Signed,
        ValueType::Float32 => Kind::Float32,
        ValueType::Float64 => Kind::Float64,
    };
    let size_ok = match kind {
        Kind::Unsigned | Kind::Signed => (1..=64).contains(&signal.size),
        Kind::Float32 => signal.size == 32,
        Kind::Float64 => signal.size == 64,
    };
    let layout = BitLayout::new(
        signal.start_bit,
        if size_ok { signal.size } else { 1 },
        signal.byte_order,
    );
    let condition = if !size_ok {
        Condition::Never("its length does not fit its type (1..=64 bits, floats 32 or 64)")
    } else if !layout.fits(MAX_PAYLOAD) {
        Condition::Never("its bits lie beyond 64 bytes")
    } else {
        Condition::Always
    };
    SignalPlan {
        name: Arc::from(signal.name.as_str()),
        layout,
        kind,
        size: if size_ok { signal.size } else { 1 },
        factor: signal.factor,
        offset: signal.offset,
        min: signal.min,
        max: signal.max,
        condition,
        switch_slot: None,
    }
}
