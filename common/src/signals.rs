//! SIGINT/SIGTERM → a flag every loop of a process can read (iceoryx2's own handling is off).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

/// The name of the signal that asked this process to stop (`SIGINT`, `SIGTERM`), if one did.
pub fn stop_signal() -> Option<&'static str> {
    match SIGNAL.load(Ordering::SeqCst) {
        libc::SIGINT => Some("SIGINT"),
        libc::SIGTERM => Some("SIGTERM"),
        _ => None,
    }
}

/// Installs the handler for SIGINT and SIGTERM (without SA_RESTART, so blocking waits return).
pub fn install() {
    // SAFETY: `on_signal` only stores to an atomic, which is async-signal-safe; the sigaction
    // struct is zero-initialised and fully set before use.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        sa.sa_flags = 0;
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}

/// True once SIGINT or SIGTERM arrived (or [`request_stop`] was called).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Asks every loop of this process to stop.
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Environment variable through which `polyknee` gives the services it starts its pid.
pub const SUPERVISOR_PID_ENV: &str = "POLYKNEE_SUPERVISOR_PID";

/// What [`stop_with_supervisor`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupervisorWatch {
    /// Not started by a supervisor (no [`SUPERVISOR_PID_ENV`]): nothing to watch.
    Standalone,
    /// The kernel sends SIGTERM to this process when the supervisor dies.
    Armed,
    /// The supervisor was already gone: a stop has been requested.
    AlreadyGone,
}

/// For a service started by `polyknee`: asks the kernel (`PR_SET_PDEATHSIG`) to send SIGTERM
/// when the supervisor dies, so an orphaned service stops the way Ctrl-C stops it (the motor
/// service holds and disables the drive) instead of running on unsupervised. The death signal
/// follows the supervisor *thread* that spawned the service; the supervisor spawns from its
/// main thread. Checks the parent after arming, for a supervisor that died before that.
pub fn stop_with_supervisor() -> Result<SupervisorWatch, String> {
    let Ok(text) = std::env::var(SUPERVISOR_PID_ENV) else {
        return Ok(SupervisorWatch::Standalone);
    };
    let pid: i32 = text.trim().parse().map_err(|_| {
        format!("{SUPERVISOR_PID_ENV}=`{text}` is not a pid; unset it to run a service on its own")
    })?;
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes an integer signal number and touches no memory.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) };
    if rc != 0 {
        return Err(format!(
            "prctl(PR_SET_PDEATHSIG): {}",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: getppid(2) cannot fail and touches no memory.
    if unsafe { libc::getppid() } != pid {
        request_stop();
        return Ok(SupervisorWatch::AlreadyGone);
    }
    Ok(SupervisorWatch::Armed)
}
