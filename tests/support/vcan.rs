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

/// The plant's loop period in the VM: 5 ms, not the default 1 ms. The VM runs the
/// debug build of `bench` under TCG (no KVM), where one model step costs about 1.4 ms
/// (measured: `bench rig plant --sim --duration 1` takes 1.39 s in the guest, 0.11 s
/// for the release build), so a 1 kHz loop cannot keep up there; 5 ms divides both
/// cycle times (10, 20 ms). The 1 kHz timing is measured on the host
/// (tests/bench/loop-latency).
pub const PERIOD_US: &str = "5000";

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
