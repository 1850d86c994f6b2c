//! A [`Harness`] for each backend of `can-port`.
//!
//! - [`SimHarness`]: the simulated bus in virtual time, a new [`SimBus`] per pair;
//! - [`LoopbackHarness`]: [`LoopbackPort::pair`] and [`LoopbackPort::looped`] in wall
//!   time;
//! - [`SocketCanHarness`]: SocketCAN sockets on one or two interfaces in wall time
//!   (vcan in the VM; a real controller's pair of interfaces the same way).

use std::time::Duration;

use can_port::{BusEvent, Clock, NodeOptions, SimBus, SimConfig, SimPort};
#[cfg(target_os = "linux")]
use can_port::{LoopbackConfig, LoopbackPort, SocketCanConfig, SocketCanPort, WallClock};

use super::{Capabilities, Harness, TxQueue};

/// The simulated bus: each pair on a new [`SimBus`], nodes `sender` and `receiver`
/// with the harness's [`NodeOptions`] (own-frame echo forced off; on for
/// [`Harness::open_echoing`], a node on a new bus of its own). Events come from
/// [`SimBus::inject_event`]. Time is the bus's: [`Harness::pass`] advances it.
///
/// The queue model is [`TxQueue::Exact`] of the node's transmit queue length (the
/// bus moves nothing while time stands still); FD is offered unless the options say
/// `classic_only`. A node with [`can_port::TxOrder::Priority`] does not keep send
/// order across ids and is not a conforming configuration.
#[derive(Debug)]
pub struct SimHarness {
    config: SimConfig,
    options: NodeOptions,
    bus: Option<SimBus>,
}

impl SimHarness {
    /// Nodes with `options` on buses made with `config`.
    pub fn new(config: SimConfig, options: NodeOptions) -> Self {
        Self {
            config,
            options,
            bus: None,
        }
    }

    /// An FD bus at 500 kbit/s nominal and 2 Mbit/s data rate, default nodes.
    pub fn fd() -> Self {
        Self::new(
            SimConfig::fd(500_000, 2_000_000).expect("valid bit rates"),
            NodeOptions::default(),
        )
    }

    /// A classic 500 kbit/s bus whose nodes are classic-only controllers.
    pub fn classic_only() -> Self {
        Self::new(
            SimConfig::classic(500_000).expect("a valid bit rate"),
            NodeOptions {
                classic_only: true,
                ..NodeOptions::default()
            },
        )
    }

    fn node(&self, bus: &SimBus, name: &str, echo: bool) -> SimPort {
        bus.add_node_with(
            name,
            NodeOptions {
                recv_own_msgs: echo,
                ..self.options
            },
        )
    }
}

impl Harness for SimHarness {
    type Port = SimPort;

    fn name(&self) -> String {
        format!(
            "simulated bus ({} kbit/s / {} kbit/s{})",
            self.config.timing.nominal_bps() / 1000,
            self.config.timing.data_bps() / 1000,
            if self.options.classic_only {
                ", classic-only nodes"
            } else {
                ""
            }
        )
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities::virtual_time(
            !self.options.classic_only,
            TxQueue::Exact(
                self.options
                    .tx_queue_len
                    .unwrap_or(self.config.tx_queue_len),
            ),
        )
    }

    fn open_pair(&mut self) -> (SimPort, SimPort) {
        let bus = SimBus::new(self.config);
        let pair = (
            self.node(&bus, "sender", false),
            self.node(&bus, "receiver", false),
        );
        self.bus = Some(bus);
        pair
    }

    fn open_echoing(&mut self) -> Option<SimPort> {
        // A bus of its own, so nothing left over from an earlier check reaches it.
        let bus = SimBus::new(self.config);
        let port = self.node(&bus, "echo", true);
        self.bus = Some(bus);
        Some(port)
    }

    fn inject_event(&mut self, _sender: &mut SimPort, event: &BusEvent) -> bool {
        match &self.bus {
            Some(bus) => {
                bus.inject_event(*event, None);
                true
            }
            None => false,
        }
    }

    fn now(&self) -> Duration {
        self.bus.as_ref().map_or(Duration::ZERO, SimBus::now)
    }

    fn pass(&mut self, d: Duration) {
        if let Some(bus) = &self.bus {
            bus.advance_to(bus.now() + d);
        }
    }
}

/// Sleeps `d` on `clock` (to an absolute deadline).
#[cfg(target_os = "linux")]
fn sleep(clock: &mut WallClock, d: Duration) {
    let deadline = clock.now() + d;
    clock.sleep_until(deadline);
}

/// The UDP loopback: [`LoopbackPort::pair_with`] for pairs, [`LoopbackPort::looped_with`]
/// as the echoing port, [`LoopbackPort::send_event`] from the sender for events; all
/// on one [`WallClock`]'s epoch. FD is always offered; the queue model is
/// [`TxQueue::MayFill`] with a flood of 1000 (loopback hands datagrams over at once,
/// so the receiver's buffer overflows, counted, rather than the sender's).
#[cfg(target_os = "linux")]
#[derive(Debug)]
pub struct LoopbackHarness {
    clock: WallClock,
    config: LoopbackConfig,
}

#[cfg(target_os = "linux")]
impl LoopbackHarness {
    /// Ports with the default socket buffers.
    pub fn new() -> Self {
        Self::with_config(LoopbackConfig::default())
    }

    /// Ports with these socket settings.
    pub fn with_config(config: LoopbackConfig) -> Self {
        Self {
            clock: WallClock::new(),
            config,
        }
    }
}

#[cfg(target_os = "linux")]
impl Default for LoopbackHarness {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(target_os = "linux")]
impl Harness for LoopbackHarness {
    type Port = LoopbackPort;

    fn name(&self) -> String {
        format!("UDP loopback ({:?})", self.config)
    }

    fn capabilities(&self) -> Capabilities {
        Capabilities::wall_time(true, TxQueue::MayFill { flood: 1000 })
    }

    fn open_pair(&mut self) -> (LoopbackPort, LoopbackPort) {
        LoopbackPort::pair_with(&self.config, self.clock.epoch())
            .unwrap_or_else(|e| panic!("opening a loopback pair: {e}"))
    }

    fn open_echoing(&mut self) -> Option<LoopbackPort> {
        Some(
            LoopbackPort::looped_with(&self.config, self.clock.epoch())
                .unwrap_or_else(|e| panic!("opening a looped loopback port: {e}")),
        )
    }

    fn inject_event(&mut self, sender: &mut LoopbackPort, event: &BusEvent) -> bool {
        sender
            .send_event(event)
            .unwrap_or_else(|e| panic!("sending {event} over the loopback: {e}"));
        true
    }

    fn now(&self) -> Duration {
        self.clock.now()
    }

    fn pass(&mut self, d: Duration) {
        sleep(&mut self.clock, d);
    }
}

/// SocketCAN: the sender on one interface, the receiver on another or the same (the
/// kernel's local loopback hands a socket's frames to the other sockets of its
/// interface), both opened with the harness's [`SocketCanConfig`] (own-frame echo
/// forced off; on for the echoing port, on the sender's interface), on one
/// [`WallClock`]'s epoch. Events are error frames written with can-utils' `cansend`
/// on the receiver's interface (a vcan hands them to every socket), unless turned off
/// with [`SocketCanHarness::without_event_injection`] (a real controller's driver
/// does not send error frames it is given).
///
/// The opening functions panic when an interface cannot be opened: the tests run in
/// the VM of `deploy/vcan-vm/run-tests`, which has vcan0 and vcan1 up.
#[cfg(target_os = "linux")]
pub struct SocketCanHarness {
    sender: String,
    receiver: String,
    config: SocketCanConfig,
    capabilities: Capabilities,
    cansend_events: bool,
    clock: WallClock,
    /// Called before each fresh pair (real controllers: reset and bring up again).
    fresh: Option<Box<dyn FnMut()>>,
}

#[cfg(target_os = "linux")]
impl std::fmt::Debug for SocketCanHarness {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanHarness")
            .field("sender", &self.sender)
            .field("receiver", &self.receiver)
            .field("capabilities", &self.capabilities)
            .field("fresh", &self.fresh.is_some())
            .finish()
    }
}

#[cfg(target_os = "linux")]
impl SocketCanHarness {
    /// Both ports on the vcan `interface` with `config`; `fd` says whether FD frames
    /// can go through (an FD socket on an interface with MTU 72), the queue model is
    /// [`TxQueue::MayFill`] with a flood of 1000 (vcan delivers as it sends), events by
    /// `cansend`.
    pub fn vcan(interface: &str, config: SocketCanConfig, fd: bool) -> Self {
        Self::new(
            interface,
            interface,
            config,
            Capabilities::wall_time(fd, TxQueue::MayFill { flood: 1000 }),
        )
    }

    /// The sender on `sender`, the receiver on `receiver` (the same name for one
    /// interface), with `config` and `capabilities` stated by the caller (a real
    /// controller: `fd: false` for an SJA1000, [`TxQueue::Fills`] for a short qdisc,
    /// timeouts for its bit rate).
    pub fn new(
        sender: &str,
        receiver: &str,
        config: SocketCanConfig,
        capabilities: Capabilities,
    ) -> Self {
        Self {
            sender: sender.to_owned(),
            receiver: receiver.to_owned(),
            config,
            capabilities,
            cansend_events: true,
            clock: WallClock::new(),
            fresh: None,
        }
    }

    /// Calls `fresh` before opening each pair, so every check starts on controllers in
    /// a known state (the hwcan VM resets its emulated controllers, whose receive FIFO
    /// one bad frame can leave garbled, and brings them up again).
    pub fn with_fresh_controllers(mut self, fresh: impl FnMut() + 'static) -> Self {
        self.fresh = Some(Box::new(fresh));
        self
    }

    /// Declares that this harness cannot raise bus events (the events check is then
    /// reported as not offered).
    pub fn without_event_injection(mut self) -> Self {
        self.cansend_events = false;
        self
    }

    fn open(&self, interface: &str, echo: bool) -> SocketCanPort {
        let config = SocketCanConfig {
            recv_own_msgs: echo,
            ..self.config.clone()
        };
        SocketCanPort::open(interface, &config, self.clock.epoch()).unwrap_or_else(|e| {
            panic!(
                "opening {interface}: {e} (the SocketCAN conformance tests need vcan0 and \
                 vcan1 up: run them with `bash deploy/vcan-vm/run-tests`)"
            )
        })
    }
}

#[cfg(target_os = "linux")]
impl Harness for SocketCanHarness {
    type Port = SocketCanPort;

    fn name(&self) -> String {
        let iface = if self.sender == self.receiver {
            self.sender.clone()
        } else {
            format!("{} -> {}", self.sender, self.receiver)
        };
        format!(
            "SocketCAN {iface} ({} socket{})",
            if self.config.fd { "FD" } else { "classic" },
            if self.capabilities.fd {
                ""
            } else {
                ", classic only"
            }
        )
    }

    fn capabilities(&self) -> Capabilities {
        self.capabilities
    }

    fn open_pair(&mut self) -> (SocketCanPort, SocketCanPort) {
        if let Some(fresh) = self.fresh.as_mut() {
            fresh();
        }
        (
            self.open(&self.sender, false),
            self.open(&self.receiver, false),
        )
    }

    fn open_echoing(&mut self) -> Option<SocketCanPort> {
        Some(self.open(&self.sender, true))
    }

    fn inject_event(&mut self, _sender: &mut SocketCanPort, event: &BusEvent) -> bool {
        if !self.cansend_events {
            return false;
        }
        // An error frame in cansend notation: CAN_ERR_FLAG | classes, 8 data bytes.
        let data: String = event.data().iter().map(|b| format!("{b:02X}")).collect();
        let frame = format!("{:08X}#{data}", 0x2000_0000 | event.classes().bits());
        let out = std::process::Command::new("cansend")
            .args([self.receiver.as_str(), frame.as_str()])
            .output()
            .unwrap_or_else(|e| panic!("cannot run cansend (can-utils): {e}"));
        assert!(
            out.status.success(),
            "`cansend {} {frame}` failed: {}",
            self.receiver,
            String::from_utf8_lossy(&out.stderr)
        );
        true
    }

    fn now(&self) -> Duration {
        self.clock.now()
    }

    fn pass(&mut self, d: Duration) {
        sleep(&mut self.clock, d);
    }
}
