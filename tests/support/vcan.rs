//! What the tests on real SocketCAN (the `vcan_*` targets, run in the VM of
//! deploy/vcan-vm) share: the `bench` binary, the interfaces, the loop period the VM
//! can keep, and the repetition of runs that the emulated guest disturbed.

use std::path::{Path, PathBuf};

/// The `bench` binary the VM test runner hands over in `$BENCH_BIN`.
pub fn bench_bin() -> PathBuf {
    std::env::var_os("BENCH_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            panic!("BENCH_BIN is not set: run this test through `bash deploy/vcan-vm/run-tests`")
        })
}

/// Fails the test, saying how to run it, when one of `interfaces` does not exist here.
pub fn assert_interfaces(interfaces: &[&str]) {
    for iface in interfaces {
        assert!(
            Path::new("/sys/class/net").join(iface).exists(),
            "{iface} is missing: run this test through `bash deploy/vcan-vm/run-tests`"
        );
    }
}

/// The plant's loop period in the VM: 5 ms, not the default 1 ms; 5 ms divides the
/// DBC's cycle times (10, 20 ms), so frames stay on their cycles.
///
/// Not because of compute time: with the dev profile at opt-level 1, a step of the
/// test build of `bench` costs p50 110 to 280 us in the guest at 1 ms (11 to 28 % of
/// the period), 225 to 400 us at 5 ms. The limit is the emulated guest's wake-up
/// latency, which no code of ours can change: cyclictest in the same VM runs (same
/// interval, same SCHED_OTHER scheduling as the plant) shows p50 140 to 320 us, p99
/// 1.1 to 7.2 ms, max 9 to 86 ms, at either period, and the plant's own wake-up
/// latency follows it (p50 160 to 330 us, p99 2.9 to 8.9 ms). At 1 ms that tail
/// turns into missed periods; at 5 ms far fewer (three VM runs, 2026-12-13):
///
/// | run                                         | at 1 ms                       | at 5 ms          |
/// | ------------------------------------------- | ----------------------------- | ---------------- |
/// | `rig plant`, 10 s, skip policy, candump on  | 558 to 4223 of 10000 skipped  | 11 to 63 of 2000 |
/// | `ecu vdc` + `rig plant --overrun warn`, 5 s | 1708 to 2255 of 5000 overran  | 22 to 53 of 1000 |
/// | `bench run --b1 vcan0 --b2 vcan1`, 5 s      | 196 to 530 of 5000 overran    | 3 to 21 of 1000  |
///
/// and the suite at 1 ms failed 2 of 3 runs in a row (vcan_plant: only 50 of 292
/// YRS_Data intervals one cycle apart on the grid, under the third its assertion
/// asks for; and 2998 trace periods run + skipped of 3000, a stall in the run's last
/// periods), where at 5 ms it passes. Numbers: `deploy/vcan-vm/plant-period.sh` (its
/// header gives the `deploy/vcan-vm/run` command). The 1 kHz timing is measured on
/// the host (tests/bench/loop-latency).
pub const PERIOD_US: &str = "5000";

/// [`PERIOD_US`] in seconds, for the counts and steps the tests derive from it.
pub fn period_s() -> f64 {
    PERIOD_US
        .parse::<f64>()
        .expect("PERIOD_US is a number of microseconds")
        / 1e6
}

/// The longest gap between two VDC steps (10 ms apart) for a run to count: beyond it
/// the emulated guest stalled long enough for the VDC's 50 ms input diagnostics to
/// fire, which no real bus would do, and the run is not a measurement of our code.
pub const MAX_STEP_GAP_S: f64 = 0.040;

/// Runs on vcan that the guest's stalls disturbed are repeated, up to this many in all.
pub const ATTEMPTS: usize = 3;

/// Calls `run(attempt)` for attempts 1 to [`ATTEMPTS`] until one returns `Ok`; `run`
/// returns `Err(gap)` when the guest stalled the VDC by `gap` seconds, more than
/// [`MAX_STEP_GAP_S`], and panics on a mismatch. Fails the test when every run was
/// disturbed.
pub fn first_undisturbed_run(mut run: impl FnMut(usize) -> Result<(), f64>) {
    for attempt in 1..=ATTEMPTS {
        match run(attempt) {
            Ok(()) => return,
            Err(gap) => println!(
                "attempt {attempt}: the guest stalled the VDC for {:.1} ms (limit {:.1} ms); \
                 the run does not count",
                gap * 1e3,
                MAX_STEP_GAP_S * 1e3
            ),
        }
    }
    panic!("every one of {ATTEMPTS} runs on vcan was disturbed by stalls of the emulated guest");
}
