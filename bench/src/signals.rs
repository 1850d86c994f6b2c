//! How long-running commands are stopped: a signal sets a flag that the library's loops
//! check at their safe points (a period boundary, between campaign runs).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Sets `stop` on Ctrl-C; if the handler cannot be installed, says so (`consequence`:
/// what Ctrl-C will then do) and goes on.
pub(crate) fn stop_on_ctrl_c(stop: &Arc<AtomicBool>, consequence: &str) {
    let flag = Arc::clone(stop);
    if let Err(e) = ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)) {
        eprintln!("warning: cannot catch Ctrl-C ({e}); {consequence}");
    }
}
