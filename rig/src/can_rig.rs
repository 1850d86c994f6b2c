//! The rig on SocketCAN in wall time: the plant and the gateway's B2 port on one
//! interface, the VDC and the gateway's B1 port on the other (four sockets), and one
//! [`WallClock`], running [`crate::closed_loop::drive`]. Late periods run back to back
//! (overrun policy "warn"), never skipped, so every period has its record.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{SocketCanConfig, SocketCanPort, WallClock};
use fault_scripts::{FaultSink, Script};
use rt_plant::plant_loop::PlantLoop;

use crate::closed_loop::{LoopOutcome, RigPorts, drive};
use crate::error::{Result, RigError};
use crate::sim::RigSetup;

/// How long the gateway forwards the VDC's release request after the run.
pub const RELEASE_WINDOW: Duration = Duration::from_millis(5);

/// Runs `setup` through `script` on branch B1 `b1` (the VDC's side) and B2 `b2` (the
/// plant's side) until its periods are done or `stop` is set; the VDC's release
/// request goes out at the end. Call it on the thread that should run the loop (after
/// its real-time setup).
pub fn run_can<S: FaultSink>(
    setup: &RigSetup,
    script: &Script,
    seed: u64,
    (b1, b2): (&str, &str),
    stop: &AtomicBool,
    sink: &mut S,
) -> Result<(PlantLoop, LoopOutcome)> {
    if b1 == b2 {
        return Err(RigError::Invalid(format!(
            "--b1 and --b2 are both {b1}: the gateway needs two interfaces"
        )));
    }
    let parts = setup.parts(script, seed)?;
    let mut clock = WallClock::new();
    let config = SocketCanConfig {
        // Room for a few hundred ms of traffic while the host stalls.
        recv_buffer: Some(1 << 22),
        ..SocketCanConfig::default()
    };
    let open = |iface: &str, what: &str| {
        SocketCanPort::open(iface, &config, clock.epoch()).map_err(|e| RigError::port(what, e))
    };
    let ports = RigPorts {
        plant: open(b2, "plant port (B2)")?,
        gateway_b2: open(b2, "gateway port (B2)")?,
        vdc: open(b1, "VDC port (B1)")?,
        gateway_b1: open(b1, "gateway port (B1)")?,
    };
    WallClock::set_fine_timer_slack();
    Ok(drive(
        &mut clock,
        parts,
        ports,
        sink,
        stop,
        Some(RELEASE_WINDOW),
    ))
}
