//! Ending a run on a signal: SIGINT (Ctrl-C), SIGTERM (`kill`, `docker stop`, systemd,
//! launch files) and SIGHUP (the terminal went away) all ask the run to stop after the frame
//! in hand, so the JSON lines end on a whole record and the recording gets its footer. A
//! second signal while stopping ends the process at once (exit 128 + signal).
//!
//! The handler only stores the signal's number in an atomic (async-signal-safe); the run
//! polls the flag [`install`] returns between frames. Kept on `sigaction` rather than
//! signal-hook: ten lines over two atomics, where the crate would add a dependency and a
//! thread-free registry for the same three handlers.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    if SIGNAL.swap(sig, Ordering::SeqCst) != 0 {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
    STOP.store(true, Ordering::SeqCst);
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP; returns the flag the run polls.
pub fn install() -> std::io::Result<&'static AtomicBool> {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        // SAFETY: a zeroed sigaction with a handler that only touches atomics; the set is
        // emptied before use.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            if libc::sigaction(sig, &sa, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
    }
    Ok(&STOP)
}

/// The signal that asked for the stop, by name ("SIGTERM"), if one did.
pub fn signal_name() -> Option<&'static str> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        libc::SIGINT => Some("SIGINT"),
        libc::SIGTERM => Some("SIGTERM"),
        libc::SIGHUP => Some("SIGHUP"),
        _ => Some("a signal"),
    }
}
