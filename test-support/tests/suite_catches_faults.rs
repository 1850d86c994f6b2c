//! The conformance suite fails a backend that breaks the contract: the simulated bus
//! wrapped in a port that breaks one rule at a time (the old UDP loopback's 8-byte
//! truncation, reordering, silent loss, miscounting, a foreign time axis, ...) fails
//! the check of that rule, while the same wrapper without a fault passes everything.

use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Duration;

use can_port::{
    BusEvent, CanFrame, CanPort, FrameKind, PortCounters, PortError, Received, SendError, SimPort,
};
use test_support::conformance::harness::SimHarness;
use test_support::conformance::{self, Capabilities, Harness};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    None,
    /// FD frames longer than 8 bytes go out as classic frames of their first 8.
    TruncateTo8,
    /// Every two received items come in swapped order.
    SwapPairs,
    /// Every 7th received frame is swallowed without a trace.
    LoseSilently,
    /// A refused send is counted as sent.
    CountRefusalsAsSent,
    /// Timestamps an hour late: another epoch.
    ForeignEpoch,
    /// The port hands its own sent frames back.
    EchoOwnFrames,
    /// FD frames lose their ESI flag on the way.
    ClearEsi,
    /// On a classic-only port, FD frames are "accepted" and dropped.
    AcceptFdAndDrop,
    /// Events are also counted as received frames.
    CountEventsAsFrames,
    /// Remote frames arrive with DLC 0.
    RemoteLosesDlc,
}

/// A simulated-bus port with one fault. Its counters are its own tally of what its
/// calls returned (so a fault shows as itself, not as a counter mismatch), but for
/// the counting faults.
struct Faulty {
    inner: SimPort,
    fault: Fault,
    tally: PortCounters,
    frames_in: u64,
    held: Option<CanFrame>,
    echo: VecDeque<Received>,
}

impl Faulty {
    fn new(inner: SimPort, fault: Fault) -> Self {
        Self {
            inner,
            fault,
            tally: PortCounters::default(),
            frames_in: 0,
            held: None,
            echo: VecDeque::new(),
        }
    }

    fn next(&mut self) -> Result<Option<Received>, PortError> {
        if let Some(rx) = self.echo.pop_front() {
            return Ok(Some(rx));
        }
        loop {
            let Some(rx) = self.inner.try_recv()? else {
                return Ok(None);
            };
            if let Received::Frame { .. } = rx {
                self.frames_in += 1;
                if self.fault == Fault::LoseSilently && self.frames_in.is_multiple_of(7) {
                    continue;
                }
            }
            return Ok(Some(rx));
        }
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        if self.fault == Fault::SwapPairs {
            // Hold every first frame of a pair and send it after the second.
            return match self.held.take() {
                None => {
                    self.held = Some(*frame);
                    Ok(())
                }
                Some(first) => {
                    self.inner.try_send(frame)?;
                    self.inner.try_send(&first)
                }
            };
        }
        let mut frame = *frame;
        if self.fault == Fault::TruncateTo8 && frame.len() > 8 {
            frame = CanFrame::classic(frame.id(), &frame.data()[..8]).unwrap();
        }
        let result = self.inner.try_send(&frame);
        if self.fault == Fault::AcceptFdAndDrop && frame.is_fd() {
            return Ok(());
        }
        if self.fault == Fault::EchoOwnFrames && result.is_ok() {
            self.echo.push_back(Received::Frame {
                frame,
                timestamp: self.inner.bus().now(),
            });
        }
        result
    }
}

impl CanPort for Faulty {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        let mut item = self.next()?;
        if let Some(Received::Frame { frame, timestamp }) = &mut item {
            match (self.fault, frame.kind()) {
                (Fault::ClearEsi, FrameKind::Fd { .. }) => *frame = frame.with_esi(false),
                (Fault::RemoteLosesDlc, FrameKind::Remote) => {
                    *frame = CanFrame::remote(frame.id(), 0).unwrap()
                }
                (Fault::ForeignEpoch, _) => *timestamp += Duration::from_secs(3600),
                _ => {}
            }
        }
        match &item {
            Some(Received::Frame { .. }) => self.tally.received += 1,
            Some(Received::Event { .. }) => {
                self.tally.events += 1;
                if self.fault == Fault::CountEventsAsFrames {
                    self.tally.received += 1;
                }
            }
            None => {}
        }
        Ok(item)
    }

    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let result = self.send(frame);
        match &result {
            Ok(()) => self.tally.sent += 1,
            Err(SendError::QueueFull) => {
                self.tally.queue_full += 1;
                if self.fault == Fault::CountRefusalsAsSent {
                    self.tally.sent += 1;
                }
            }
            Err(_) => {}
        }
        result
    }

    fn name(&self) -> &str {
        self.inner.name()
    }

    fn counters(&self) -> PortCounters {
        PortCounters {
            rx_dropped: self.inner.counters().rx_dropped,
            ..self.tally
        }
    }
}

struct FaultyHarness {
    inner: SimHarness,
    fault: Fault,
}

impl Harness for FaultyHarness {
    type Port = Faulty;

    fn name(&self) -> String {
        format!("{} with fault {:?}", self.inner.name(), self.fault)
    }

    fn capabilities(&self) -> Capabilities {
        self.inner.capabilities()
    }

    fn open_pair(&mut self) -> (Faulty, Faulty) {
        let (tx, rx) = self.inner.open_pair();
        (Faulty::new(tx, self.fault), Faulty::new(rx, self.fault))
    }

    fn open_echoing(&mut self) -> Option<Faulty> {
        // An echoing port echoes already: the echo fault would double it.
        let fault = match self.fault {
            Fault::EchoOwnFrames => Fault::None,
            f => f,
        };
        self.inner.open_echoing().map(|p| Faulty::new(p, fault))
    }

    fn inject_event(&mut self, sender: &mut Faulty, event: &BusEvent) -> bool {
        self.inner.inject_event(&mut sender.inner, event)
    }

    fn now(&self) -> Duration {
        self.inner.now()
    }

    fn pass(&mut self, d: Duration) {
        self.inner.pass(d);
    }
}

/// Runs the suite and returns its failure message (empty when it passed).
fn failures(inner: SimHarness, fault: Fault) -> String {
    let mut harness = FaultyHarness { inner, fault };
    // The suite's own messages go to stderr through the panic hook; keep the output
    // readable by silencing it while the expected failures happen.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = catch_unwind(AssertUnwindSafe(|| conformance::run(&mut harness)));
    std::panic::set_hook(hook);
    match result {
        Ok(report) => {
            report.assert_not_offered(&[]);
            String::new()
        }
        Err(payload) => payload
            .downcast_ref::<String>()
            .cloned()
            .unwrap_or_else(|| "a panic without a message".into()),
    }
}

fn assert_caught(inner: SimHarness, fault: Fault, checks: &[&str]) {
    let message = failures(inner, fault);
    assert!(
        !message.is_empty(),
        "the suite passed a port with {fault:?}"
    );
    for check in checks {
        assert!(
            message.contains(&format!("\n  {check}: ")),
            "{fault:?} did not fail {check}:\n{message}"
        );
    }
}

// One test: the panic hook is process-wide, so the runs must not overlap.
#[test]
fn each_broken_rule_fails_its_check_and_a_correct_port_passes() {
    assert_eq!(failures(SimHarness::fd(), Fault::None), "");
    assert_eq!(failures(SimHarness::classic_only(), Fault::None), "");
    let fd = SimHarness::fd;
    assert_caught(
        fd(),
        Fault::TruncateTo8,
        &[
            "burst_keeps_send_order",
            "fd_frames_are_bit_exact_or_refused",
        ],
    );
    assert_caught(
        fd(),
        Fault::SwapPairs,
        &["burst_keeps_send_order", "classic_frames_are_bit_exact"],
    );
    assert_caught(
        fd(),
        Fault::LoseSilently,
        &[
            "burst_keeps_send_order",
            "full_queue_is_refused_counted_and_loses_nothing",
        ],
    );
    assert_caught(
        fd(),
        Fault::CountRefusalsAsSent,
        &["full_queue_is_refused_counted_and_loses_nothing"],
    );
    assert_caught(
        fd(),
        Fault::ForeignEpoch,
        &[
            "burst_keeps_send_order",
            "timestamps_are_monotonic_and_on_the_epoch_axis",
        ],
    );
    assert_caught(
        fd(),
        Fault::EchoOwnFrames,
        &["own_frames_are_not_echoed_by_default"],
    );
    assert_caught(
        fd(),
        Fault::ClearEsi,
        &["fd_frames_are_bit_exact_or_refused"],
    );
    assert_caught(
        SimHarness::classic_only(),
        Fault::AcceptFdAndDrop,
        &["fd_frames_are_bit_exact_or_refused"],
    );
    assert_caught(
        fd(),
        Fault::CountEventsAsFrames,
        &["bus_events_arrive_in_order_and_are_counted"],
    );
    assert_caught(
        fd(),
        Fault::RemoteLosesDlc,
        &["remote_frames_keep_their_dlc"],
    );
}
