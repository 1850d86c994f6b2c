//! The gateway on real SocketCAN in wall time: vcan0 is B1, vcan1 is B2. Built only
//! with the `vcan-tests` feature; `bash deploy/vcan-vm/run-tests` runs it inside the
//! qemu VM (the development kernel has no CAN). Fails, never skips, without vcan.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::socketcan_port::{SocketCanConfig, SocketCanPort};
use can_port::{CanFrame, CanPort, Clock, Received, WallClock};
use fault_scripts::{Engine, FaultRecord, Gateway, GatewayConfig, RunEnd, RunOptions, parse};

/// Runs to `until` polling every `poll`.
fn options(until: Duration, poll: Duration) -> RunOptions {
    RunOptions {
        until: Some(until),
        max_sleep: poll,
        ..RunOptions::default()
    }
}

fn open(interface: &str, clock: &WallClock, config: &SocketCanConfig) -> SocketCanPort {
    SocketCanPort::open(interface, config, clock.epoch()).unwrap_or_else(|e| {
        panic!(
            "{interface} must be a CAN interface that is up (run via deploy/vcan-vm/run-tests): {e}"
        )
    })
}

fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::classic(CanFrame::make_id(id, false).unwrap(), data).unwrap()
}

/// Wall time plus the other nodes: on each sleep the sensor node on vcan1 sends its
/// due frames (every 2 ms), the VDC on vcan0 sends its status (every 5 ms), and both
/// nodes' receive queues are drained.
struct Bench {
    clock: WallClock,
    sensor: SocketCanPort,
    vdc: SocketCanPort,
    next_sensor: Duration,
    next_vdc: Duration,
    sent: Vec<(Duration, CanFrame)>,
    vdc_rx: Vec<(Duration, CanFrame)>,
    sensor_rx: Vec<(Duration, CanFrame)>,
    stop_sending: Duration,
    n: u16,
}

impl Bench {
    fn drain(&mut self) {
        while let Some(r) = self.vdc.try_recv().unwrap() {
            if let Received::Frame { frame, timestamp } = r {
                self.vdc_rx.push((timestamp, frame));
            }
        }
        while let Some(r) = self.sensor.try_recv().unwrap() {
            if let Received::Frame { frame, timestamp } = r {
                self.sensor_rx.push((timestamp, frame));
            }
        }
    }
}

impl Clock for Bench {
    fn now(&self) -> Duration {
        self.clock.now()
    }

    fn sleep_until(&mut self, deadline: Duration) {
        loop {
            let next = self.next_sensor.min(self.next_vdc);
            if next > deadline || next >= self.stop_sending {
                break;
            }
            self.clock.sleep_until(next);
            if next == self.next_sensor {
                let [hi, lo] = self.n.to_be_bytes();
                let f = frame(0x130, &[hi, lo, 0, 0, 0, 0, 0, 0]);
                self.sensor.try_send(&f).unwrap();
                self.sent.push((self.clock.now(), f));
                self.n += 1;
                self.next_sensor += Duration::from_millis(2);
            }
            if next == self.next_vdc {
                self.vdc.try_send(&frame(0x221, &[1, 2, 3, 4])).unwrap();
                self.next_vdc += Duration::from_millis(5);
            }
            self.drain();
        }
        self.clock.sleep_until(deadline);
        self.drain();
    }
}

fn bench(clock: WallClock) -> Bench {
    let cfg = SocketCanConfig::default();
    Bench {
        sensor: open("vcan1", &clock, &cfg),
        vdc: open("vcan0", &clock, &cfg),
        clock,
        next_sensor: Duration::from_millis(10),
        next_vdc: Duration::from_millis(10),
        sent: Vec::new(),
        vdc_rx: Vec::new(),
        sensor_rx: Vec::new(),
        stop_sending: Duration::from_millis(450),
        n: 0,
    }
}

#[test]
fn a_cut_window_on_vcan_drops_exactly_the_frames_received_inside_it() {
    let script = parse(
        "version = 1\n[[fault]]\nname = \"c1\"\ndirection = \"B2->B1\"\nmessages = [0x130]\n\
         action = \"drop\"\nstart = 0.2\nduration = 0.1\n",
        None,
    )
    .unwrap();
    let clock = WallClock::new();
    let cfg = SocketCanConfig::default();
    let b1 = open("vcan0", &clock, &cfg);
    let b2 = open("vcan1", &clock, &cfg);
    let mut rig = bench(clock);
    let mut gateway = Gateway::new(b1, b2, Engine::new(&script), GatewayConfig::default());
    let mut decided = Vec::new();
    let mut sink = |r: &FaultRecord<'_>| decided.push((r.time, r.before));
    let end = gateway
        .run(
            &mut rig,
            &options(Duration::from_millis(500), Duration::from_micros(200)),
            &AtomicBool::new(false),
            &mut sink,
        )
        .unwrap();
    assert_eq!(end, RunEnd::Elapsed);

    // The engine decides on the kernel receive timestamp: every drop lies in the window.
    assert!(!decided.is_empty());
    for (t, _) in &decided {
        assert!(
            *t >= Duration::from_millis(200) && *t < Duration::from_millis(300),
            "drop at {t:?}"
        );
    }
    // One frame per 2 ms puts about 50 in the window, but under emulation the sender
    // stalls and catches up in bursts, so count against the frames actually sent while
    // the window was open (a few may straddle its edges between send and receipt).
    let window = Duration::from_millis(200)..Duration::from_millis(300);
    let sent_in_window = rig.sent.iter().filter(|(t, _)| window.contains(t)).count();
    assert!(
        decided.len().abs_diff(sent_in_window) <= 3,
        "{} drops, {} frames sent inside the window",
        decided.len(),
        sent_in_window
    );
    // Every sensor frame is either dropped or reaches the VDC, in order.
    let sensor_at_vdc: Vec<CanFrame> = rig
        .vdc_rx
        .iter()
        .filter(|(_, f)| f.raw_id() == 0x130)
        .map(|(_, f)| *f)
        .collect();
    let dropped: Vec<CanFrame> = decided.iter().map(|(_, f)| *f).collect();
    let expected: Vec<CanFrame> = rig
        .sent
        .iter()
        .map(|(_, f)| *f)
        .filter(|f| !dropped.contains(f))
        .collect();
    assert_eq!(sensor_at_vdc, expected);
    // Frames sent well outside the window all crossed; none sent well inside did.
    for (t, f) in &rig.sent {
        let crossed = sensor_at_vdc.contains(f);
        if *t < Duration::from_millis(195) || *t > Duration::from_millis(305) {
            assert!(crossed, "frame sent at {t:?} should cross");
        }
        if *t > Duration::from_millis(205) && *t < Duration::from_millis(295) {
            assert!(!crossed, "frame sent at {t:?} should be dropped");
        }
    }
    // The VDC status crossed the other way, untouched.
    assert!(
        rig.sensor_rx
            .iter()
            .filter(|(_, f)| f.raw_id() == 0x221)
            .count()
            >= 80
    );
    let st = gateway.stats();
    println!(
        "vcan gateway forwarding latency: {}",
        st.forwarding.summary_us()
    );
    assert_eq!(
        st.echoes_suppressed, 0,
        "no own-message loopback by default"
    );
}

#[test]
fn with_own_message_reception_on_the_hop_guard_stops_the_echo() {
    let script = parse("version = 1\n", None).unwrap();
    let clock = WallClock::new();
    let b1 = open("vcan0", &clock, &SocketCanConfig::default());
    let own = SocketCanConfig {
        recv_own_msgs: true,
        ..SocketCanConfig::default()
    };
    let b2 = open("vcan1", &clock, &own);
    let mut rig = bench(clock);
    rig.stop_sending = Duration::from_millis(250);
    let mut gateway = Gateway::new(b1, b2, Engine::new(&script), GatewayConfig::default());
    gateway
        .run(
            &mut rig,
            &options(Duration::from_millis(300), Duration::from_micros(200)),
            &AtomicBool::new(false),
            &mut fault_scripts::NullSink,
        )
        .unwrap();
    let st = gateway.stats().clone();
    assert!(
        st.sent[1] >= 40,
        "VDC frames forwarded to B2: {}",
        st.sent[1]
    );
    assert_eq!(
        st.echoes_suppressed, st.sent[1],
        "every frame sent on vcan1 came back once and was stopped"
    );
    assert!(
        rig.vdc_rx.iter().all(|(_, f)| f.raw_id() != 0x221),
        "the VDC never gets its own frame back through the gateway"
    );
}
