//! The gateway between two simulated buses, in virtual time.

mod common;

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{
    CanFrame, CanPort, Clock, NodeOptions, Received, SimBus, SimConfig, SimPort, VirtualClock,
};
use common::*;
use fault_scripts::{
    Engine, Gateway, GatewayConfig, IdMatch, Route, RoutingTable, RunEnd, RunOptions, Script,
};

/// Two 500 kbit/s branches: B1 with the VDC, B2 with the sensors; the gateway on both.
/// As a [`Clock`], it advances both buses and makes the sensors and the VDC send on
/// their cycle, so `Gateway::run` drives the whole rig.
struct Rig {
    clock: VirtualClock,
    b1: SimBus,
    b2: SimBus,
    vdc: SimPort,
    sensors: SimPort,
    next_sensor: Duration,
    next_vdc: Duration,
    counter: u8,
    /// Everything the VDC received: (timestamp, frame).
    vdc_rx: Vec<(Duration, CanFrame)>,
    /// Everything the sensor node received.
    sensor_rx: Vec<(Duration, CanFrame)>,
    /// Sensor frames sent: (queue time, frame).
    sensor_tx: Vec<(Duration, CanFrame)>,
}

impl Rig {
    fn new(gateway_on_b2: NodeOptions) -> (Rig, SimPort, SimPort) {
        let b1 = SimBus::new(SimConfig::classic(500_000).unwrap());
        let b2 = SimBus::new(SimConfig::classic(500_000).unwrap());
        let vdc = b1.add_node("vdc");
        let gw1 = b1.add_node("gw");
        let sensors = b2.add_node("sensors");
        let gw2 = b2.add_node_with("gw", gateway_on_b2);
        let rig = Rig {
            clock: VirtualClock::new(),
            b1,
            b2,
            vdc,
            sensors,
            next_sensor: ms(10),
            next_vdc: ms(20),
            counter: 0,
            vdc_rx: Vec::new(),
            sensor_rx: Vec::new(),
            sensor_tx: Vec::new(),
        };
        (rig, gw1, gw2)
    }

    fn advance(&mut self, t: Duration) {
        self.b1.advance_to(t);
        self.b2.advance_to(t);
        while let Some(Received::Frame { frame, timestamp }) = self.vdc.try_recv().unwrap() {
            self.vdc_rx.push((timestamp, frame));
        }
        while let Some(Received::Frame { frame, timestamp }) = self.sensors.try_recv().unwrap() {
            self.sensor_rx.push((timestamp, frame));
        }
    }
}

impl Clock for Rig {
    fn now(&self) -> Duration {
        self.clock.now()
    }

    fn sleep_until(&mut self, deadline: Duration) {
        loop {
            let next = self.next_sensor.min(self.next_vdc);
            if next > deadline {
                break;
            }
            self.advance(next);
            if next == self.next_sensor {
                let c = self.counter;
                for id in [0x0C2, 0x130] {
                    let f = frame(id, &[c, id as u8, 0, 0, 0, 0, c & 0x0F, 0]);
                    self.sensors.try_send(&f).unwrap();
                    self.sensor_tx.push((next, f));
                }
                self.counter = self.counter.wrapping_add(1);
                self.next_sensor += ms(10);
            }
            if next == self.next_vdc {
                self.vdc.try_send(&frame(0x221, &[1, 2, 3, 4])).unwrap();
                self.next_vdc += ms(20);
            }
        }
        self.advance(deadline);
        self.clock.advance_to(deadline);
    }
}

fn run_rig(
    script: &Script,
    config: GatewayConfig,
    gw_b2: NodeOptions,
    until: Duration,
) -> (Rig, Gateway<SimPort, SimPort>) {
    let (mut rig, gw1, gw2) = Rig::new(gw_b2);
    let mut gateway = Gateway::new(gw1, gw2, Engine::new(script), config);
    let mut sink = Lines::default();
    let options = RunOptions {
        until: Some(until),
        max_sleep: Duration::from_micros(100),
        ..RunOptions::default()
    };
    let end = gateway
        .run(&mut rig, &options, &AtomicBool::new(false), &mut sink)
        .unwrap();
    assert_eq!(end, RunEnd::Elapsed);
    (rig, gateway)
}

#[test]
fn c1_cut_through_the_gateway_hides_yaw_and_steer_from_the_vdc() {
    let s = script(include_str!("../examples/c1_cut.toml"));
    let (rig, gw) = run_rig(
        &s,
        GatewayConfig::default(),
        NodeOptions::default(),
        ms(2000),
    );
    // Sensor frames reach the gateway within a millisecond of being queued; the cut
    // window [1.00 s, 1.05 s) covers the frames queued at 1.00 .. 1.04 s.
    let hidden = |queued: Duration| queued >= ms(1000) && queued < ms(1050);
    let expected: Vec<CanFrame> = rig
        .sensor_tx
        .iter()
        .filter(|(t, _)| !hidden(*t))
        .map(|(_, f)| *f)
        .collect();
    let got: Vec<CanFrame> = rig.vdc_rx.iter().map(|(_, f)| *f).collect();
    // The last frames may still be in flight at the end.
    assert!(
        got.len() + 4 >= expected.len(),
        "{} of {}",
        got.len(),
        expected.len()
    );
    assert_eq!(got[..], expected[..got.len()]);
    assert_eq!(gw.engine().counters().dropped, 10);
    // Every VDC status frame crossed the other way.
    assert_eq!(rig.sensor_rx.len(), 99);
    let st = gw.stats();
    assert_eq!(st.forwarding.count(), st.sent[0] + st.sent[1]);
    assert!(
        st.forwarding.max() <= 100_000,
        "polling every 100 us: {:?}",
        st.forwarding.max()
    );
    assert_eq!(st.echoes_suppressed, 0);
}

#[test]
fn the_hop_guard_stops_own_frames_echoed_back() {
    let s = script("version = 1\n");
    let own = NodeOptions {
        recv_own_msgs: true,
        ..NodeOptions::default()
    };
    let (rig, gw) = run_rig(&s, GatewayConfig::default(), own, ms(500));
    assert_eq!(
        gw.stats().echoes_suppressed,
        gw.stats().sent[1],
        "each frame sent on B2 came back once"
    );
    assert!(
        rig.vdc_rx.iter().all(|(_, f)| f.raw_id() != 0x221),
        "the VDC never gets its own frame back"
    );

    // Without the guard the echo is forwarded back to B1: the loop the guard prevents.
    let no_guard = GatewayConfig {
        hop_guard: None,
        ..GatewayConfig::default()
    };
    let (rig, _) = run_rig(&s, no_guard, own, ms(500));
    assert!(rig.vdc_rx.iter().any(|(_, f)| f.raw_id() == 0x221));
}

#[test]
fn the_routing_table_keeps_unrouted_ids_on_their_branch() {
    let s = script("version = 1\n");
    let config = GatewayConfig {
        routes: RoutingTable {
            b1_to_b2: Route::Nothing,
            b2_to_b1: Route::Only(vec![IdMatch::exact(0x130)]),
        },
        ..GatewayConfig::default()
    };
    let (rig, gw) = run_rig(&s, config, NodeOptions::default(), ms(300));
    assert!(!rig.vdc_rx.is_empty());
    assert!(rig.vdc_rx.iter().all(|(_, f)| f.raw_id() == 0x130));
    assert!(rig.sensor_rx.is_empty());
    assert_eq!(
        gw.stats().not_routed,
        gw.stats().received[0] + gw.stats().received[1] / 2
    );
}

#[test]
fn a_delay_fault_shows_on_the_far_branch() {
    let s = script(
        "version = 1\n[[fault]]\naction = \"delay\"\ndirection = \"B2->B1\"\nmessages = [\"YRS_Data\"]\ndelay = \"5 ms\"\n",
    );
    let (rig, gw) = run_rig(
        &s,
        GatewayConfig::default(),
        NodeOptions::default(),
        ms(300),
    );
    let yrs: Vec<Duration> = rig
        .vdc_rx
        .iter()
        .filter(|(_, f)| f.raw_id() == 0x130)
        .map(|(t, _)| *t)
        .collect();
    let sas: Vec<Duration> = rig
        .vdc_rx
        .iter()
        .filter(|(_, f)| f.raw_id() == 0x0C2)
        .map(|(t, _)| *t)
        .collect();
    assert!(yrs.len() >= 25);
    for (y, s) in yrs.iter().zip(&sas) {
        let lag = *y - *s;
        // 5 ms, plus or minus a frame time and a poll period.
        assert!(
            lag > Duration::from_micros(4700) && lag < Duration::from_micros(5700),
            "lag {lag:?}"
        );
    }
    assert!(gw.stats().lateness.count() >= yrs.len() as u64);
}

#[test]
fn virtual_time_runs_are_deterministic() {
    let s = script(include_str!("../examples/e2e_tour.toml"));
    let (a, _) = run_rig(
        &s,
        GatewayConfig::default(),
        NodeOptions::default(),
        ms(9000),
    );
    let (b, _) = run_rig(
        &s,
        GatewayConfig::default(),
        NodeOptions::default(),
        ms(9000),
    );
    assert!(!a.vdc_rx.is_empty());
    assert_eq!(a.vdc_rx, b.vdc_rx);
    assert_eq!(a.sensor_rx, b.sensor_rx);
}

/// A rig run through `Gateway::run` with a start trigger; a stop flag set when the
/// clock passes `stop_at`. Returns the rig, the gateway, the fault records and the end.
fn run_started_on(
    script: &Script,
    trigger: IdMatch,
    until: Duration,
    stop_at: Duration,
) -> (
    Rig,
    Gateway<SimPort, SimPort>,
    Vec<fault_scripts::FaultEvent>,
    RunEnd,
) {
    /// The rig's clock, which also raises the stop flag at a time.
    struct Stopping<'a> {
        rig: Rig,
        at: Duration,
        stop: &'a AtomicBool,
    }
    impl Clock for Stopping<'_> {
        fn now(&self) -> Duration {
            self.rig.now()
        }
        fn sleep_until(&mut self, deadline: Duration) {
            self.rig.sleep_until(deadline);
            if self.rig.now() >= self.at {
                self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        }
    }
    let (rig, gw1, gw2) = Rig::new(NodeOptions::default());
    let stop = AtomicBool::new(false);
    let mut clock = Stopping {
        rig,
        at: stop_at,
        stop: &stop,
    };
    let mut gateway =
        Gateway::new(gw1, gw2, Engine::new(script), GatewayConfig::default()).starting_on(trigger);
    let mut events = Vec::new();
    let mut sink = |r: &fault_scripts::FaultRecord<'_>| events.push(r.event());
    let options = RunOptions {
        until: Some(until),
        max_sleep: Duration::from_micros(100),
        ..RunOptions::default()
    };
    let end = gateway.run(&mut clock, &options, &stop, &mut sink).unwrap();
    (clock.rig, gateway, events, end)
}

const CUT_130: &str = "version = 1\n[[fault]]\nname = \"c1\"\ndirection = \"B2->B1\"\n\
    messages = [0x130]\naction = \"drop\"\nstart = 0.05\nduration = 0.03\n";

#[test]
fn script_time_starts_at_the_trigger_frames_arrival() {
    // The VDC's first 0x221 is queued at 20 ms: script time zero is its receive time.
    let (rig, gw, events, end) =
        run_started_on(&script(CUT_130), IdMatch::exact(0x221), ms(150), ms(10_000));
    assert_eq!(end, RunEnd::Elapsed);
    let zero = gw.script_zero().expect("the trigger came");
    assert!(zero > ms(20) && zero < ms(21), "{zero:?}");
    // Script [50, 80) ms is port [zero + 50, zero + 80): the 0x130 frames queued at
    // 70, 80 and 90 ms (arriving just after) lie in it; nothing else does.
    assert_eq!(events.len(), 3, "{events:?}");
    for e in &events {
        assert!(e.time >= ms(50) && e.time < ms(80), "{:?}", e.time);
        assert_eq!(e.before.raw_id(), 0x130);
    }
    let dropped_queue_times: Vec<Duration> = rig
        .sensor_tx
        .iter()
        .filter(|(_, f)| f.raw_id() == 0x130)
        .filter(|(_, f)| !rig.vdc_rx.iter().any(|(_, g)| g == f))
        .map(|(t, _)| *t)
        // The last ones may still be on the wire at the end.
        .filter(|t| *t < zero + ms(140))
        .collect();
    assert_eq!(dropped_queue_times, [ms(70), ms(80), ms(90)]);
    // The sensor frames at 10 ms crossed untouched before the start; the trigger
    // frame itself is the script's first frame.
    assert_eq!(gw.stats().before_start, [0, 2]);
    let counters = gw.engine().counters_by_direction();
    assert_eq!(counters[1].dropped, 3);
    assert_eq!(counters[0].received, gw.stats().received[0]);
    assert_eq!(
        counters[1].received + gw.stats().before_start[1],
        gw.stats().received[1]
    );
}

#[test]
fn a_trigger_that_never_comes_forwards_everything_untouched() {
    // Without a start, script time never begins and `until` never comes: the run
    // ends by the stop flag, with every frame through although 50..80 ms is "in" the cut.
    let (rig, gw, events, end) =
        run_started_on(&script(CUT_130), IdMatch::exact(0x7FF), ms(10), ms(150));
    assert_eq!(end, RunEnd::Stopped);
    assert_eq!(gw.script_zero(), None);
    assert!(events.is_empty());
    let sent = rig.sensor_tx.iter().filter(|(t, _)| *t < ms(149)).count();
    assert!(sent >= 28, "{sent}");
    assert_eq!(rig.vdc_rx.len(), sent);
    assert_eq!(gw.engine().counters().received, 0);
    assert_eq!(
        gw.stats().before_start[1],
        gw.stats().sent[0],
        "before the start every frame is forwarded untouched"
    );
}

#[test]
fn per_direction_counters_count_frames_not_records() {
    // Two faults modify each 0x0C2 frame, one each 0x130 frame, and a drop takes two
    // 0x130 frames that an earlier fault had already modified: the engine counts
    // frames modified and sent, so those two are dropped, not modified.
    let s = script(
        "version = 1\n\
         [[fault]]\nname = \"x\"\nmessages = [0x0C2]\naction = \"bytes\"\nop = \"xor\"\nvalue = 0xFF\n\
         [[fault]]\nname = \"y\"\nmessages = [0x0C2]\naction = \"bytes\"\nop = \"or\"\nbyte = 1\nvalue = 0x01\n\
         [[fault]]\nname = \"z\"\nmessages = [0x130]\naction = \"bytes\"\nop = \"xor\"\nvalue = 0x0F\n\
         [[fault]]\nname = \"d\"\nmessages = [0x130]\naction = \"drop\"\nstart = 0.025\nduration = 0.02\n",
    );
    let (rig, gw) = run_rig(
        &s,
        GatewayConfig::default(),
        NodeOptions::default(),
        ms(105),
    );
    let c = gw.engine().counters_by_direction()[1];
    // Sensor frames at 10..=100 ms: ten of each id; 0x130 at 30 and 40 ms dropped.
    assert_eq!(c.received, 20);
    assert_eq!(c.dropped, 2);
    assert_eq!(c.modified, 10 + 8);
    assert_eq!(gw.engine().counters_by_direction()[0].modified, 0);
    let sas: Vec<&CanFrame> = rig
        .vdc_rx
        .iter()
        .map(|(_, f)| f)
        .filter(|f| f.raw_id() == 0x0C2)
        .collect();
    assert_eq!(sas.len(), 10);
    for (n, f) in sas.iter().enumerate() {
        let c = n as u8;
        assert_eq!(f.data()[..2], [c ^ 0xFF, 0xC2 | 0x01]);
    }
}
