//! `candump -L` as the independent peer of the vcan tests: its log lines parsed, a
//! candump running in the background, and `cansend`/`cangw` runs that fail the test
//! when they do not succeed.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long any single wait may last; TCG runs the guest several times slower than a host.
pub const WAIT: Duration = Duration::from_secs(20);

/// What [`Candump::start_listening`] gives candump to bind its socket (and switch
/// kernel stamping on) where no marker frame can be sent to know it has.
pub const SETTLE: Duration = Duration::from_millis(300);

/// What to wait after the last frame before stopping candump
/// ([`Candump::finish`]), so that frames still in flight are printed.
pub const LINGER: Duration = Duration::from_millis(200);

/// A frame as `candump -L` prints it: `(1797147073.002640) vcan0 123#DEADBEEF`.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedFrame {
    /// The kernel's receive stamp (CLOCK_REALTIME) [s].
    pub time: f64,
    /// The interface it was received on.
    pub interface: String,
    /// The CAN identifier.
    pub id: u32,
    /// The payload.
    pub data: Vec<u8>,
}

impl LoggedFrame {
    /// The frame without its time stamp: (interface, id, payload), to compare with
    /// what a test sent.
    pub fn content(&self) -> (&str, u32, &[u8]) {
        (&self.interface, self.id, &self.data)
    }

    /// The frame as `cansend` takes it and as the gateway's fault log writes it:
    /// `0C2#0011223344556677` (id in at least three hex digits).
    pub fn candump(&self) -> String {
        let hex: String = self.data.iter().map(|b| format!("{b:02X}")).collect();
        format!("{:03X}#{hex}", self.id)
    }
}

/// Parses `ID#HEXDATA` (a classic data frame, `cansend` syntax); `None` otherwise.
pub fn parse_frame(text: &str) -> Option<(u32, Vec<u8>)> {
    let (id_hex, data_hex) = text.split_once('#')?;
    let id = u32::from_str_radix(id_hex, 16).ok()?;
    if data_hex.len() % 2 != 0 {
        return None;
    }
    let data = (0..data_hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(data_hex.get(i..i + 2)?, 16).ok())
        .collect::<Option<Vec<u8>>>()?;
    Some((id, data))
}

/// Parses one `candump -L` line; `None` when the line is not a classic data frame line.
pub fn parse_candump_line(line: &str) -> Option<LoggedFrame> {
    let mut words = line.split_whitespace();
    let stamp = words.next()?.strip_prefix('(')?.strip_suffix(')')?;
    let time: f64 = stamp.parse().ok()?;
    let interface = words.next()?.to_string();
    let (id, data) = parse_frame(words.next()?)?;
    Some(LoggedFrame {
        time,
        interface,
        id,
        data,
    })
}

/// Every frame of a `candump -L` log (`what` names it in the failure message); fails
/// the test on a line that is not a frame.
pub fn parse_candump_log(text: &str, what: &str) -> Vec<LoggedFrame> {
    text.lines()
        .enumerate()
        .map(|(n, line)| {
            parse_candump_line(line).unwrap_or_else(|| {
                panic!("{what} line {}: a line that is no frame: {line:?}", n + 1)
            })
        })
        .collect()
}

/// A `candump -L` running in the background, its lines collected by a reader thread;
/// killed when dropped.
pub struct Candump {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Candump {
    /// Starts `candump -L ARGS...` (interfaces, options such as `-n COUNT`).
    pub fn start(args: &[&str]) -> Candump {
        let mut child = Command::new("candump")
            .arg("-L")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start candump (can-utils missing? {e})"));
        let stdout = child.stdout.take().expect("piped stdout");
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&lines);
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                sink.lock().expect("line buffer").push(line);
            }
        });
        Candump {
            child,
            lines,
            reader: Some(reader),
        }
    }

    /// [`Candump::start`], then waits [`SETTLE`] for candump to listen.
    pub fn start_listening(args: &[&str]) -> Candump {
        let dump = Candump::start(args);
        std::thread::sleep(SETTLE);
        dump
    }

    /// The frames printed so far; fails the test on a line that is not a frame.
    pub fn frames(&self) -> Vec<LoggedFrame> {
        self.lines
            .lock()
            .expect("line buffer")
            .iter()
            .map(|line| {
                parse_candump_line(line)
                    .unwrap_or_else(|| panic!("candump printed a line that is no frame: {line:?}"))
            })
            .collect()
    }

    /// Whether candump has exited (as `-n COUNT` makes it after COUNT frames).
    pub fn exited(&mut self) -> bool {
        self.child
            .try_wait()
            .expect("waiting for candump")
            .is_some()
    }

    /// Whether a frame with this identifier has been printed.
    pub fn saw(&self, id: u32) -> bool {
        self.frames().iter().any(|f| f.id == id)
    }

    /// Waits `linger` (candump flushes each line, so killing it loses nothing already
    /// printed, but frames may still be on their way), stops candump and returns every
    /// frame it printed.
    pub fn finish(mut self, linger: Duration) -> Vec<LoggedFrame> {
        std::thread::sleep(linger);
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(reader) = self.reader.take() {
            reader.join().expect("candump reader thread");
        }
        self.frames()
    }
}

impl Drop for Candump {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs a can-utils tool to completion and fails the test when it does not succeed.
pub fn run_tool(program: &str, args: &[&str]) {
    let output = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot start `{program}` (can-utils missing? {e})"));
    assert!(
        output.status.success(),
        "`{program} {}` failed with {}: {}",
        args.join(" "),
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
}

/// Waits until `done` says so, failing the test after [`WAIT`].
pub fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < WAIT,
            "{what} did not happen within {WAIT:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends `frame` on `interface` again and again until `done` says so, failing the test
/// after [`WAIT`]. Repeating covers the moment between candump's start and its socket
/// being bound.
pub fn send_until(interface: &str, frame: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    loop {
        run_tool("cansend", &[interface, frame]);
        std::thread::sleep(Duration::from_millis(100));
        if done() {
            return;
        }
        assert!(
            start.elapsed() < WAIT,
            "no answer to `cansend {interface} {frame}` within {WAIT:?}"
        );
    }
}
