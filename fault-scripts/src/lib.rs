//! Fault scripts: a language to cut, delay and corrupt frames on a gateway between two
//! bus branches, and the engine that applies them in wall or virtual time.
//!
//! - [`parse()`] reads a script (checked against a DBC) into a [`Script`].
//! - [`Engine`] applies it: [`Engine::process`] per received frame, [`Engine::poll`]
//!   for delayed and injected frames, both allocation-free.
//! - [`Gateway`] forwards between two [`can_port::CanPort`]s (B1, B2) through the
//!   engine, with a routing table, hop protection and latency accounting, against any
//!   [`can_port::Clock`] (wall time on SocketCAN, virtual time on the simulated bus).
//! - [`FaultSink`] receives a [`FaultRecord`] for every action; [`Counters`] count
//!   forwarded, dropped, modified, delayed and injected frames.
//!
//! # Why TOML
//!
//! The script is TOML rather than a language of our own: bench engineers already edit
//! TOML (the rig and campaign files are TOML), editors highlight it, it has comments,
//! and its grammar is specified, so nobody has to learn our quoting rules. TOML alone
//! would lose positions after parsing; this crate reads the TOML into a tree that keeps
//! the span of every key and value and checks the meaning itself, so an unknown message,
//! a negative duration or two contradictory faults are reported at their line and column.
//!
//! # The language (version 1)
//!
//! ```toml
//! version = 1          # required header
//! seed = 42            # optional (default 0); a campaign may override it per run
//!
//! [[fault]]                            # one table per fault, applied in file order
//! name = "c1_cut"                      # unique; names the fault in logs and keys its RNG
//! direction = "B2->B1"                 # "B1->B2", "B2->B1" or "both" (default)
//! messages = ["YRS_Data", "SAS_Data"]  # DBC names, ids (0x130), or { id, mask, extended };
//!                                      # leave out to select every frame; `message = X` is
//!                                      # short for one, `signal = "Msg.Sig"` selects its message
//! action = "drop"
//! start = 1.0                          # s since run start, or "1000 ms" (default 0)
//! duration = 0.05                      # default: until the end of the run
//! ```
//!
//! Ids up to 0x7FF are standard, larger ones extended; `{ id = 0x10, extended = true }`
//! forces the format, and `mask` compares only the given id bits.
//!
//! Times are seconds (`1.5`) or strings with a unit (`"20 ms"`, `"250 us"`, `"7 ns"`),
//! read exactly from their decimal text. Windows are half-open: `[start, start + duration)`.
//!
//! ## Triggers (all given parts must hold)
//!
//! | key | meaning |
//! |---|---|
//! | `start`, `duration` | time window relative to the run start |
//! | `repeat_every`, `repeat_count` | repeat the window with this period (count: default unbounded) |
//! | `when = { signal = "YRS_Data.YawRate", above = 10.0, below = 50.0 }` | while the last decoded value (as received at the gateway, either direction) satisfies the bounds |
//! | `every_nth = 3` | only every n-th selected frame inside the window |
//!
//! ## Actions
//!
//! | `action` | parameters | effect |
//! |---|---|---|
//! | `cut` | — (no `messages`) | connector disconnection: every frame in the direction is lost |
//! | `drop` | — | selected frames are lost |
//! | `loss` | `probability` | each selected frame lost with this probability (CRC errors) |
//! | `burst_loss` | `enter_burst`, `leave_burst`, `loss_in_burst` (1), `loss_outside_burst` (0) | Gilbert-Elliott chain stepped per selected frame |
//! | `delay` | `delay`, `jitter`, `distribution` (`uniform` on [0, jitter], `normal` \|N(0, jitter)\|, `exponential` mean jitter) | frames held back; unequal delays reorder them |
//! | `duplicate` | `copies` (1..=4, default 1), `spacing` (default 0) | extra copies |
//! | `flip_bits` | `count` (random distinct bits) or `bits = [..]` (bit i = bit i%8 of byte i/8) | bit errors |
//! | `bytes` | `op` (`and`/`or`/`xor`/`set`), `byte` (first, default 0), `value` (byte or array) | can-gw style byte modification |
//! | `dlc` | `op`, `value` (0..=15; FD: the 4-bit code) | DLC modification (payload cut or zero-padded) |
//! | `id` | `op`, `value` | id modification, format kept |
//! | `signal_set` | `signal`, `value` | physical value replaced |
//! | `signal_offset` | `signal`, `value` | physical offset added |
//! | `signal_scale` | `signal`, `factor` | physical value multiplied |
//! | `signal_freeze` | `signal` | raw value held at the last one seen before the fault |
//! | `signal_noise` | `signal`, `sigma` | normal noise added (physical units) |
//! | `signal_invalid` | `signal`, `raw` (optional) | the signal's invalid code: a `VAL_` text naming it (Invalid, SNA, Error, ...) or all bits set |
//! | `counter_freeze` | `counter` (signal) or `counter_bits = [start, len]`, `modulus` | alive counter stuck |
//! | `counter_skip` | ..., `step` (1) | counter advances `step` more on each affected frame (cumulative) |
//! | `counter_offset` | ..., `value` | counter shifted by a constant |
//! | `checksum_break` | `checksum` (signal) or `checksum_byte`, `algorithm`, `data_id`, `xor` (0xFF) | checksum = correct value XOR `xor` |
//! | `checksum_recompute` | `checksum` or `checksum_byte`, `algorithm`, `data_id` | checksum made right after earlier faults changed the frame |
//! | `inject` | `message` + `signals = { Name = value }`, or `id` + `data = "hex"`; `period` (default: once per window) | spoofed frames sent on the destination branch |
//! | `babble` | `id` (0), `data` (8 zero bytes), `period` (required) | a babbling node |
//!
//! Signals are `"Message.Signal"` or a signal name unique in the selected messages (or
//! the DBC). A signal action with no `messages` selects the signal's message. Values may
//! exceed the DBC `[min|max]`: they saturate at the bit width only.
//!
//! Checksum algorithms: `crc8_j1850` (AUTOSAR E2E profile 1: poly 0x1D, init 0xFF,
//! xor-out 0xFF; the default), `crc8_h2f` (profile 2: poly 0x2F, init 0xFF, xor-out 0xFF),
//! `xor`. The checksum covers the data id (two bytes, low first, when given or set by the
//! DBC attribute `E2EDataID` of the message) then every payload byte except its own.
//!
//! ## Refused scripts
//!
//! A missing or other `version`; unknown keys, actions, messages or signals (with a
//! suggestion); negative or zero durations where a length is needed; `repeat_every`
//! shorter than `duration`; `when` bounds that never hold; duplicate fault names; and
//! two unconditional faults that contradict each other on the same frames in
//! overlapping windows (two different replacements of one signal, counter or DLC/id;
//! breaking and recomputing one checksum). Each error names line and column.
//!
//! ## Randomness
//!
//! Each fault draws from its own xoshiro256** stream seeded from the run seed and the
//! fault's name, so the same script and seed give the same frames, and adding or removing
//! a fault does not change the random choices of the others.

#![deny(missing_docs)]

pub mod e2e;
pub mod engine;
pub mod gateway;
pub mod log;
pub mod parse;
pub mod script;
pub mod signal;
pub mod time;

pub use engine::{
    Change, Counters, Emit, Engine, FaultEvent, FaultRecord, FaultSink, NullSink, OUTPUT_CAPACITY,
    Outputs,
};
pub use gateway::{
    Branch, Gateway, GatewayConfig, GatewayError, GatewayStats, Route, RoutingTable, RunEnd,
    RunOptions,
};
pub use parse::{LANGUAGE_VERSION, ScriptBuilder, ScriptError, Setting, parse};
pub use script::{Action, Direction, Directions, Fault, IdMatch, Script, Trigger, Window};
