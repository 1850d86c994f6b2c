//! The id look-up of a [`DatabaseCodec`](super::DatabaseCodec): open addressing
//! with a multiplicative hash, so a frame finds its message without hashing a key
//! through a general-purpose map.

/// Open-addressing table from DBC id to message index, with a multiplicative hash.
#[derive(Debug, Clone)]
pub(super) struct IdTable {
    keys: Vec<u32>,
    slots: Vec<u32>,
    shift: u32,
}

const EMPTY: u32 = u32::MAX;

impl IdTable {
    pub(super) fn new(ids: impl Iterator<Item = u32>, count: usize) -> Self {
        let capacity = (count * 2).next_power_of_two().max(16);
        let mut table = IdTable {
            keys: vec![0; capacity],
            slots: vec![EMPTY; capacity],
            shift: 32 - capacity.trailing_zeros(),
        };
        for (index, id) in ids.enumerate() {
            let mut at = table.home(id);
            loop {
                if table.slots[at] == EMPTY {
                    table.keys[at] = id;
                    table.slots[at] = index as u32;
                    break;
                }
                if table.keys[at] == id {
                    break; // the first message with this id keeps it
                }
                at = (at + 1) & (capacity - 1);
            }
        }
        table
    }

    #[inline(always)]
    fn home(&self, id: u32) -> usize {
        (id.wrapping_mul(0x9E37_79B9) >> self.shift) as usize
    }

    #[inline(always)]
    pub(super) fn get(&self, id: u32) -> Option<usize> {
        let mask = self.slots.len() - 1;
        let mut at = self.home(id);
        loop {
            let slot = self.slots[at];
            if slot == EMPTY {
                return None;
            }
            if self.keys[at] == id {
                return Some(slot as usize);
            }
            at = (at + 1) & mask;
        }
    }
}
