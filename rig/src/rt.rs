//! Real-time process setup for the plant loop: SCHED_FIFO, locked memory, CPU
//! affinity, a prefaulted stack.
//!
//! Call [`setup`] on the thread that runs the loop, after every other thread (record
//! writer, signal handler) has been started: Linux scheduling policy and affinity are
//! per thread and inherited by threads created later, so the helpers stay ordinary
//! time-shared threads. Each step that the system refuses (EPERM without
//! CAP_SYS_NICE / CAP_IPC_LOCK, a CPU that does not exist) is listed in the report's
//! `refused` (the command says each once) and the run goes on without it.

use std::io;

/// What to ask for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO at this priority (1..=99).
    pub priority: Option<i32>,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
}

/// How much stack to touch before the loop starts, so its first periods take no
/// page faults on the stack (with mlockall(MCL_FUTURE) the pages then stay).
pub const PREFAULT_STACK_BYTES: usize = 512 * 1024;

/// What [`setup`] achieved, for the run's summary.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RtReport {
    /// SCHED_FIFO priority in force, if it was set.
    pub fifo_priority: Option<i32>,
    /// Memory locked (mlockall current and future).
    pub memory_locked: bool,
    /// CPU the thread is pinned to, if it was set.
    pub cpu: Option<usize>,
    /// Stack bytes prefaulted.
    pub stack_prefaulted: usize,
    /// Steps the system refused, with its reason.
    pub refused: Vec<String>,
}

/// Applies `request` to the calling thread. Does nothing when nothing is asked.
pub fn setup(request: RtRequest) -> RtReport {
    let mut report = RtReport::default();
    if request.priority.is_none() && request.cpu.is_none() {
        return report;
    }
    let mut refuse = |what: String| report.refused.push(what);

    // Memory first: the locked pages then include everything touched below.
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        report.memory_locked = true;
    } else {
        refuse(format!(
            "cannot lock memory (mlockall): {}",
            io::Error::last_os_error()
        ));
    }

    if let Some(cpu) = request.cpu {
        match pin_to_cpu(cpu) {
            Ok(()) => report.cpu = Some(cpu),
            Err(e) => refuse(format!("cannot pin to CPU {cpu} (sched_setaffinity): {e}")),
        }
    }

    if let Some(priority) = request.priority {
        match set_fifo(priority) {
            Ok(()) => report.fifo_priority = Some(priority),
            Err(e) => refuse(format!(
                "cannot run SCHED_FIFO at priority {priority} (sched_setscheduler): {e}"
            )),
        }
    }

    prefault_stack();
    report.stack_prefaulted = PREFAULT_STACK_BYTES;
    report
}

fn pin_to_cpu(cpu: usize) -> io::Result<()> {
    let bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= bits {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("CPU numbers go up to {}", bits - 1),
        ));
    }
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET stays inside it (checked
    // above); sched_setaffinity reads `size_of` bytes of it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

fn set_fifo(priority: i32) -> io::Result<()> {
    // SAFETY: plain queries of the policy's range.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(lo..=hi).contains(&priority) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("SCHED_FIFO priorities are {lo}..={hi}"),
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Touches [`PREFAULT_STACK_BYTES`] of stack below the caller, one write per page.
#[inline(never)]
fn prefault_stack() {
    let mut block = [0u8; PREFAULT_STACK_BYTES];
    for i in (0..PREFAULT_STACK_BYTES).step_by(4096) {
        // SAFETY: `i` is inside `block`; a volatile write keeps the compiler from
        // dropping the touch.
        unsafe { std::ptr::write_volatile(block.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&block);
}
