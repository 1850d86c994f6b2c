//! A port under test that keeps its own tally of what its calls returned and checks
//! the port's counters and timestamps against it after every call; and the waiting
//! loops the checks share.

use std::time::{Duration, Instant};

use can_port::{CanFrame, CanPort, PortCounters, Received, SendError};

use super::Harness;

/// The longest a single `try_send` or `try_recv` may take before it counts as
/// blocking (generous: a syscall in an emulated VM can be slow, a blocking call waits
/// for the bus).
pub(crate) const LONGEST_CALL: Duration = Duration::from_millis(250);

/// A port and what its calls returned so far.
pub(crate) struct Tracked<P> {
    pub port: P,
    role: &'static str,
    /// sent / received / events / queue_full as the calls returned them; rx_dropped
    /// as last read from the port.
    tally: PortCounters,
    last_timestamp: Option<Duration>,
}

impl<P: CanPort> Tracked<P> {
    /// Takes a freshly opened port; its counters must be zero.
    pub fn new(port: P, role: &'static str) -> Self {
        let c = port.counters();
        assert_eq!(
            c,
            PortCounters::default(),
            "{role} ({}): a freshly opened port has counters {c:?}",
            port.name()
        );
        Self {
            port,
            role,
            tally: PortCounters::default(),
            last_timestamp: None,
        }
    }

    /// The port's counters (checked against the tally first).
    pub fn counters(&mut self) -> PortCounters {
        self.check_counters();
        self.port.counters()
    }

    /// `try_send`, tallied; panics when the call blocks.
    pub fn send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        let started = Instant::now();
        let result = self.port.try_send(frame);
        let took = started.elapsed();
        assert!(
            took < LONGEST_CALL,
            "{}: try_send({frame}) took {took:?}: it blocks",
            self.who()
        );
        match &result {
            Ok(()) => self.tally.sent += 1,
            Err(SendError::QueueFull) => self.tally.queue_full += 1,
            Err(_) => {}
        }
        self.check_counters();
        result
    }

    /// `try_recv`, tallied; panics on an error (a fresh bus gives none) or when the
    /// call blocks or a timestamp goes back.
    pub fn recv(&mut self) -> Option<Received> {
        let started = Instant::now();
        let result = self.port.try_recv();
        let took = started.elapsed();
        assert!(
            took < LONGEST_CALL,
            "{}: try_recv took {took:?}: it blocks",
            self.who()
        );
        let item = match result {
            Ok(item) => item,
            Err(e) => panic!("{}: try_recv failed: {e}", self.who()),
        };
        if let Some(rx) = &item {
            match rx {
                Received::Frame { .. } => self.tally.received += 1,
                Received::Event { .. } => self.tally.events += 1,
            }
            let t = rx.timestamp();
            if let Some(last) = self.last_timestamp {
                assert!(
                    t >= last,
                    "{}: timestamp went back from {last:?} to {t:?} ({})",
                    self.who(),
                    describe(rx)
                );
            }
            self.last_timestamp = Some(t);
        }
        self.check_counters();
        item
    }

    /// The port's counters equal the tally; `rx_dropped` did not shrink.
    pub fn check_counters(&mut self) {
        let c = self.port.counters();
        let t = self.tally;
        let who = self.who();
        assert_eq!(
            c.sent, t.sent,
            "{who}: counters().sent is {}, but {} try_send calls returned Ok",
            c.sent, t.sent
        );
        assert_eq!(
            c.queue_full, t.queue_full,
            "{who}: counters().queue_full is {}, but {} try_send calls returned QueueFull",
            c.queue_full, t.queue_full
        );
        assert_eq!(
            c.received, t.received,
            "{who}: counters().received is {}, but try_recv returned {} frames",
            c.received, t.received
        );
        assert_eq!(
            c.events, t.events,
            "{who}: counters().events is {}, but try_recv returned {} events",
            c.events, t.events
        );
        assert!(
            c.rx_dropped >= t.rx_dropped,
            "{who}: counters().rx_dropped went back from {} to {}",
            t.rx_dropped,
            c.rx_dropped
        );
        self.tally.rx_dropped = c.rx_dropped;
    }

    pub fn who(&self) -> String {
        format!("{} ({})", self.role, self.port.name())
    }
}

/// A frame in candump notation with its kind spelt out, or an event.
pub(crate) fn describe(rx: &Received) -> String {
    match rx {
        Received::Frame { frame, timestamp } => format!("frame {frame} at {timestamp:?}"),
        Received::Event { event, timestamp } => format!("event {event} at {timestamp:?}"),
    }
}

/// Sends each frame, retrying one refused with `QueueFull` after letting time pass;
/// returns the harness time just before each accepted send.
pub(crate) fn send_all<H: Harness>(
    h: &mut H,
    tx: &mut Tracked<H::Port>,
    frames: &[CanFrame],
) -> Vec<Duration> {
    let caps = h.capabilities();
    let mut times = Vec::with_capacity(frames.len());
    for (i, frame) in frames.iter().enumerate() {
        if i > 0 && !caps.send_gap.is_zero() {
            h.pass(caps.send_gap);
        }
        let first_try = h.now();
        loop {
            let t = h.now();
            match tx.send(frame) {
                Ok(()) => {
                    times.push(t);
                    break;
                }
                Err(SendError::QueueFull) => {
                    assert!(
                        h.now().saturating_sub(first_try) <= caps.delivery_timeout,
                        "{}: {frame} still refused with QueueFull after {:?}",
                        tx.who(),
                        caps.delivery_timeout
                    );
                    h.pass(caps.poll_step);
                }
                Err(e) => panic!("{}: try_send({frame}) failed: {e}", tx.who()),
            }
        }
    }
    times
}

/// Receives `n` items, letting time pass while none is waiting; checks each is not
/// later than the moment it was taken. Panics, saying what did arrive, when they do
/// not all come within the delivery timeout.
pub(crate) fn receive<H: Harness>(
    h: &mut H,
    rx: &mut Tracked<H::Port>,
    n: usize,
    what: &str,
) -> Vec<Received> {
    let caps = h.capabilities();
    let start = h.now();
    let mut got = Vec::with_capacity(n);
    while got.len() < n {
        match rx.recv() {
            Some(item) => {
                let now = h.now();
                assert!(
                    item.timestamp() <= now,
                    "{}: {} is stamped after the try_recv that returned it ({now:?})",
                    rx.who(),
                    describe(&item)
                );
                got.push(item);
            }
            None => {
                assert!(
                    h.now().saturating_sub(start) <= caps.delivery_timeout,
                    "{}: {what}: {} of {n} arrived within {:?}; got [{}]",
                    rx.who(),
                    got.len(),
                    caps.delivery_timeout,
                    got.iter().map(describe).collect::<Vec<_>>().join(", ")
                );
                h.pass(caps.poll_step);
            }
        }
    }
    got
}

/// Whether `item` is a receiving controller's report that its FIFO lost frames.
pub(crate) fn is_overflow_report(item: &Received) -> bool {
    item.event()
        .and_then(can_port::BusEvent::controller_flags)
        .is_some_and(|f| f.intersects(can_port::ControllerFlags::RX_OVERFLOW))
}

/// [`receive`], except that on a backend that [reports
/// overflow](super::Capabilities::reports_overflow) its overflow reports are taken
/// out of what arrived; when the `n` items then do not all come, `Err`: frames were
/// lost and the controller said so (not silent). A report with every frame there
/// anyway (a controller that flags an overrun it recovered from) is no loss.
pub(crate) fn receive_or_overflow<H: Harness>(
    h: &mut H,
    rx: &mut Tracked<H::Port>,
    n: usize,
    what: &str,
) -> Result<Vec<Received>, ()> {
    if !h.capabilities().reports_overflow {
        return Ok(receive(h, rx, n, what));
    }
    let caps = h.capabilities();
    let start = h.now();
    let mut got = Vec::with_capacity(n);
    let mut reports = 0usize;
    while got.len() < n {
        match rx.recv() {
            Some(item) if is_overflow_report(&item) => reports += 1,
            Some(item) => got.push(item),
            None if h.now().saturating_sub(start) > caps.delivery_timeout => {
                assert!(
                    reports > 0,
                    "{}: {what}: {} of {n} arrived within {:?}; got [{}]",
                    rx.who(),
                    got.len(),
                    caps.delivery_timeout,
                    got.iter().map(describe).collect::<Vec<_>>().join(", ")
                );
                return Err(());
            }
            None => h.pass(caps.poll_step),
        }
    }
    Ok(got)
}

/// Receives whatever comes until nothing has come for the quiet time (bounded by
/// ten delivery timeouts in all).
pub(crate) fn receive_until_quiet<H: Harness>(
    h: &mut H,
    rx: &mut Tracked<H::Port>,
) -> Vec<Received> {
    let caps = h.capabilities();
    let start = h.now();
    let mut last_item = h.now();
    let mut got = Vec::new();
    loop {
        match rx.recv() {
            Some(item) => {
                got.push(item);
                last_item = h.now();
            }
            None => {
                let now = h.now();
                if now.saturating_sub(last_item) >= caps.quiet {
                    return got;
                }
                assert!(
                    now.saturating_sub(start) <= caps.delivery_timeout * 10,
                    "{}: still receiving after {:?} ({} items)",
                    rx.who(),
                    caps.delivery_timeout * 10,
                    got.len()
                );
                h.pass(caps.poll_step);
            }
        }
    }
}

/// Nothing arrives for the quiet time (but an overflow report, on a backend that
/// [reports overflow](super::Capabilities::reports_overflow)).
pub(crate) fn assert_quiet<H: Harness>(h: &mut H, port: &mut Tracked<H::Port>, why: &str) {
    let caps = h.capabilities();
    let start = h.now();
    while h.now().saturating_sub(start) < caps.quiet {
        if let Some(item) = port.recv() {
            if caps.reports_overflow && is_overflow_report(&item) {
                continue;
            }
            panic!("{}: {why}, but got {}", port.who(), describe(&item));
        }
        h.pass(caps.poll_step);
    }
}

/// The frames of `items`; panics on an event (a fresh bus reports none).
pub(crate) fn frames(who: &str, items: &[Received]) -> Vec<CanFrame> {
    items
        .iter()
        .map(|rx| match rx {
            Received::Frame { frame, .. } => *frame,
            Received::Event { .. } => panic!("{who}: unexpected {}", describe(rx)),
        })
        .collect()
}

/// `got` is `sent`, frame by frame: id and format, kind (with BRS/ESI), length and
/// payload (compared field by field, not through `PartialEq`).
pub(crate) fn assert_same_frames(who: &str, what: &str, sent: &[CanFrame], got: &[CanFrame]) {
    for (i, (s, g)) in sent.iter().zip(got).enumerate() {
        let same =
            s.id() == g.id() && s.kind() == g.kind() && s.len() == g.len() && s.data() == g.data();
        assert!(
            same,
            "{who}: {what}: frame {i} sent as {s} ({:?}, len {}) arrived as {g} ({:?}, len {})",
            s.kind(),
            s.len(),
            g.kind(),
            g.len()
        );
    }
    assert_eq!(
        got.len(),
        sent.len(),
        "{who}: {what}: {} frames sent, {} arrived",
        sent.len(),
        got.len()
    );
}

/// Every timestamp lies between `earliest` (less the slack) and now.
pub(crate) fn assert_stamped_since<H: Harness>(
    h: &H,
    who: &str,
    items: &[Received],
    earliest: Duration,
) {
    let slack = h.capabilities().timestamp_slack;
    let now = h.now();
    for item in items {
        let t = item.timestamp();
        assert!(
            t + slack >= earliest && t <= now,
            "{who}: {} is not between the first send ({earliest:?}, less {slack:?} of slack) \
             and now ({now:?}): not on the clock's epoch axis",
            describe(item)
        );
    }
}
