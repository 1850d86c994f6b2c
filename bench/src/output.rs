//! Standard output that the reader may close: `bench plant run | head -1`.
//!
//! Rust ignores SIGPIPE, so a write to a closed pipe fails with EPIPE, and `println!`
//! turns that into a panic ("failed printing to stdout: Broken pipe"). The commands
//! print through [`outln!`] / [`out!`] instead (or, for streamed output, through the
//! writer of [`stdout`]), and end through [`finish`]:
//!
//! - **Broken pipe: quiet, and the command's own exit status.** The reader has all it
//!   wanted; the rest of the text is dropped without a word, and the command goes on:
//!   a run still writes its files (`--out`, `--summary`, `--log`) and exits 0 when it
//!   succeeded, its usual non-zero status when it did not. Not 141 (128 + SIGPIPE, what
//!   a shell reports for a tool killed by the signal): the signal is not used (letting
//!   it kill the process would lose the files), and `set -o pipefail` pipelines then
//!   see the run's real outcome. A command whose only product is its output (`bench
//!   dbc decode`) may stop at the first failed write instead; [`finish`] turns that
//!   broken-pipe error into success (exit 0).
//! - **Any other write error** (a full disk behind `> file`): the rest of the text is
//!   dropped, the command goes on (files written), and [`finish`] then fails it with
//!   that error (`main` prints it and exits 2): the output asked for is incomplete.

use std::fmt;
use std::io::{self, Write};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a write to stdout has failed (any error): later text is dropped.
static LOST: AtomicBool = AtomicBool::new(false);

/// How stdout was lost: `None` while it works.
static LOSS: Mutex<Option<Loss>> = Mutex::new(None);

#[derive(Debug, Clone, PartialEq, Eq)]
enum Loss {
    /// The reader closed the pipe (EPIPE).
    Closed,
    /// Any other error, as text (io::Error is not Clone).
    Failed(String),
}

/// Records a failed write to stdout (the first failure wins).
fn note(e: &io::Error) {
    let mut loss = LOSS.lock().unwrap_or_else(|p| p.into_inner());
    if loss.is_none() {
        *loss = Some(if e.kind() == io::ErrorKind::BrokenPipe {
            Loss::Closed
        } else {
            Loss::Failed(e.to_string())
        });
    }
    LOST.store(true, Ordering::Relaxed);
}

fn loss() -> Option<Loss> {
    LOSS.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

/// Writes `args` (and a newline if `newline`) to stdout and flushes, so a failure is
/// seen now (not at exit); a failure is noted and the text dropped. Used by
/// [`outln!`] / [`out!`].
pub(crate) fn print(args: fmt::Arguments<'_>, newline: bool) {
    if LOST.load(Ordering::Relaxed) {
        return;
    }
    let mut out = io::stdout().lock();
    let written = out
        .write_fmt(args)
        .and_then(|()| {
            if newline {
                out.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|()| out.flush());
    if let Err(e) = written {
        note(&e);
    }
}

/// `println!` that never panics: see the module docs.
macro_rules! outln {
    () => {
        $crate::output::print(format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::output::print(format_args!($($arg)*), true)
    };
}
pub(crate) use outln;

/// `print!` that never panics: see the module docs.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::output::print(format_args!($($arg)*), false)
    };
}
pub(crate) use out;

/// Locked stdout for streamed output (wrap it in a `BufWriter`): errors are returned
/// as usual, so the caller can stop at the first one, and noted for [`finish`].
pub(crate) fn stdout() -> Stdout {
    Stdout(io::stdout().lock())
}

/// See [`stdout`].
pub(crate) struct Stdout(io::StdoutLock<'static>);

impl Write for Stdout {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf).inspect_err(note)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush().inspect_err(note)
    }
}

/// A command's result once its output is done: a broken pipe is no failure (an error
/// it caused becomes exit 0), any other lost output is (see the module docs).
pub(crate) fn finish(result: anyhow::Result<ExitCode>) -> anyhow::Result<ExitCode> {
    decide(result, loss())
}

fn decide(result: anyhow::Result<ExitCode>, loss: Option<Loss>) -> anyhow::Result<ExitCode> {
    match (result, loss) {
        (Err(e), Some(Loss::Closed)) if is_broken_pipe(&e) => Ok(ExitCode::SUCCESS),
        (Ok(_), Some(Loss::Failed(e))) => {
            Err(anyhow::anyhow!("cannot write to standard output: {e}"))
        }
        (result, _) => result,
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain()
        .filter_map(|c| c.downcast_ref::<io::Error>())
        .any(|c| c.kind() == io::ErrorKind::BrokenPipe)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipe_error() -> anyhow::Error {
        anyhow::Error::new(io::Error::from(io::ErrorKind::BrokenPipe)).context("writing")
    }

    #[test]
    fn a_closed_pipe_keeps_the_commands_status() {
        let code = decide(Ok(ExitCode::from(1)), Some(Loss::Closed)).unwrap();
        assert_eq!(code, ExitCode::from(1));
        let code = decide(Ok(ExitCode::SUCCESS), Some(Loss::Closed)).unwrap();
        assert_eq!(code, ExitCode::SUCCESS);
    }

    #[test]
    fn an_error_from_the_closed_pipe_is_success() {
        let code = decide(Err(pipe_error()), Some(Loss::Closed)).unwrap();
        assert_eq!(code, ExitCode::SUCCESS);
        // The same error while stdout works came from elsewhere (a log on a FIFO): kept.
        assert!(decide(Err(pipe_error()), None).is_err());
        let other = anyhow::anyhow!("bad input");
        let err = decide(Err(other), Some(Loss::Closed)).unwrap_err();
        assert_eq!(err.to_string(), "bad input");
    }

    #[test]
    fn other_lost_output_fails_the_command() {
        let err = decide(
            Ok(ExitCode::SUCCESS),
            Some(Loss::Failed("No space left on device".into())),
        )
        .unwrap_err();
        assert!(err.to_string().contains("No space left"), "{err}");
        assert_eq!(
            decide(Ok(ExitCode::SUCCESS), None).unwrap(),
            ExitCode::SUCCESS
        );
    }
}
