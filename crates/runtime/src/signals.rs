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

/// Why [`stop_with_supervisor`] could not arm the supervisor watch.
#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    /// The supervisor's pid variable does not hold a pid.
    #[error("{SUPERVISOR_PID_ENV}=`{0}` is not a pid; unset it to run a service on its own")]
    BadPid(String),
    /// The kernel refused `prctl(PR_SET_PDEATHSIG)`.
    #[error("prctl(PR_SET_PDEATHSIG): {0}")]
    Prctl(std::io::Error),
}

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
pub fn stop_with_supervisor() -> Result<SupervisorWatch, WatchError> {
    let Ok(text) = std::env::var(SUPERVISOR_PID_ENV) else {
        return Ok(SupervisorWatch::Standalone);
    };
    let pid: i32 = text
        .trim()
        .parse()
        .map_err(|_| WatchError::BadPid(text.clone()))?;
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes an integer signal number and touches no memory.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) };
    if rc != 0 {
        return Err(WatchError::Prctl(std::io::Error::last_os_error()));
    }
    // SAFETY: getppid(2) cannot fail and touches no memory.
    if unsafe { libc::getppid() } != pid {
        request_stop();
        return Ok(SupervisorWatch::AlreadyGone);
    }
    Ok(SupervisorWatch::Armed)
}

/// A signal [`send`] sends to another process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGINT: stop as on Ctrl-C.
    Int,
    /// SIGTERM: stop cleanly.
    Term,
    /// SIGKILL: die at once (no clean-up).
    Kill,
    /// SIGSTOP: freeze until [`Signal::Cont`].
    Stop,
    /// SIGCONT: resume a stopped process.
    Cont,
}

impl Signal {
    /// The signal's number for kill(2).
    pub fn number(self) -> i32 {
        match self {
            Signal::Int => libc::SIGINT,
            Signal::Term => libc::SIGTERM,
            Signal::Kill => libc::SIGKILL,
            Signal::Stop => libc::SIGSTOP,
            Signal::Cont => libc::SIGCONT,
        }
    }
}

impl TryFrom<i32> for Signal {
    type Error = SignalError;

    /// The [`Signal`] of a signal number (2, 15, 9, 19, 18 on Linux); other numbers are refused.
    fn try_from(number: i32) -> Result<Self, Self::Error> {
        [
            Signal::Int,
            Signal::Term,
            Signal::Kill,
            Signal::Stop,
            Signal::Cont,
        ]
        .into_iter()
        .find(|s| s.number() == number)
        .ok_or(SignalError::Unknown(number))
    }
}

/// Why [`send`] did not signal a process.
#[derive(Debug, thiserror::Error)]
pub enum SignalError {
    /// The pid names no single process (0, or above `i32::MAX`: a process group to kill(2)).
    #[error("pid {0} names no single process; refusing to signal it")]
    BadPid(u32),
    /// The process is gone (ESRCH): it exited and was reaped.
    #[error("process {0} is gone")]
    Gone(u32),
    /// The kernel refused (EPERM: not our process).
    #[error("kill({pid}, {sig:?}): {source}")]
    Os {
        /// The process.
        pid: u32,
        /// The signal.
        sig: Signal,
        /// The OS error.
        source: std::io::Error,
    },
    /// A signal number polyknee does not send.
    #[error("signal {0} is not one polyknee sends (INT, TERM, KILL, STOP, CONT)")]
    Unknown(i32),
}

/// Sends `sig` to the one process `pid` (kill(2)): the workspace's only call of `kill`.
///
/// Refuses pid 0 and pids above `i32::MAX` (kill(2) would read them as "my process group" or
/// as a negative group id, or -1 as "every process I may signal"), so a bad pid from a pid file
/// can never signal more than one process: [`SignalError::BadPid`]. A process that is gone is
/// [`SignalError::Gone`] (most callers ignore it), any other refusal [`SignalError::Os`].
pub fn send(pid: u32, sig: Signal) -> Result<(), SignalError> {
    let raw = match libc::pid_t::try_from(pid) {
        Ok(p) if p > 0 => p,
        _ => return Err(SignalError::BadPid(pid)),
    };
    // SAFETY: kill(2) takes two integers and touches no memory of ours; `raw` is positive, so it
    // names exactly one process.
    let rc = unsafe { libc::kill(raw, sig.number()) };
    if rc == 0 {
        return Ok(());
    }
    let source = std::io::Error::last_os_error();
    if source.raw_os_error() == Some(libc::ESRCH) {
        Err(SignalError::Gone(pid))
    } else {
        Err(SignalError::Os { pid, sig, source })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn send_refuses_pids_that_name_a_group() {
        for pid in [0, u32::MAX, i32::MAX as u32 + 1] {
            let e = send(pid, Signal::Cont).expect_err("refused");
            assert!(
                matches!(e, SignalError::BadPid(p) if p == pid),
                "pid {pid}: {e}"
            );
        }
    }

    #[test]
    fn send_signals_one_child_and_reports_a_gone_one() {
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("spawn sleep");
        let pid = child.id();
        send(pid, Signal::Stop).expect("SIGSTOP");
        send(pid, Signal::Cont).expect("SIGCONT");
        send(pid, Signal::Kill).expect("SIGKILL");
        let status = child.wait().expect("wait");
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(status.signal(), Some(libc::SIGKILL), "{status}");
        // reaped: the pid names no process of ours any more (unless reused at once)
        if let Err(e) = send(pid, Signal::Cont) {
            assert!(matches!(e, SignalError::Gone(p) if p == pid), "{e}");
        }
        // init is not ours to signal
        // SAFETY: geteuid(2) cannot fail and touches no memory.
        if unsafe { libc::geteuid() } != 0 {
            let e = send(1, Signal::Cont).expect_err("EPERM");
            assert!(matches!(e, SignalError::Os { pid: 1, .. }), "{e}");
        }
    }

    #[test]
    fn signal_numbers_round_trip() {
        for s in [
            Signal::Int,
            Signal::Term,
            Signal::Kill,
            Signal::Stop,
            Signal::Cont,
        ] {
            assert_eq!(Signal::try_from(s.number()).ok(), Some(s));
        }
        assert!(matches!(
            Signal::try_from(libc::SIGUSR1),
            Err(SignalError::Unknown(n)) if n == libc::SIGUSR1
        ));
        assert!(Signal::try_from(0).is_err());
    }
}
