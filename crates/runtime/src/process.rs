//! Waiting for child processes to exit without polling on a clock: Linux pidfds (5.3+), each
//! readable once its process has exited, waited on together with poll(2).

use std::time::Duration;

/// An open pidfd, closed on drop.
struct PidFd(libc::c_int);

impl Drop for PidFd {
    fn drop(&mut self) {
        // SAFETY: the fd is ours and open.
        unsafe { libc::close(self.0) };
    }
}

fn pidfd_open(pid: u32) -> Option<PidFd> {
    let pid = libc::pid_t::try_from(pid).ok()?;
    // SAFETY: pidfd_open(2) takes a pid and flags and returns an fd or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
    (fd >= 0).then(|| PidFd(fd as libc::c_int))
}

/// Why [`wait_any_exit`] could not wait.
#[derive(Debug, thiserror::Error)]
pub enum WaitExitError {
    /// pidfd_open(2) is not available (Linux before 5.3, or a seccomp filter).
    #[error(
        "cannot wait for process {pid} to exit: pidfd_open(2) failed ({source}); polyknee needs Linux 5.3 or later"
    )]
    NoPidFd {
        /// The process.
        pid: u32,
        /// The OS's error.
        source: std::io::Error,
    },
}

/// Blocks until one of `pids` (children of this process, not yet reaped) has exited or
/// `timeout` passes; `Ok(true)` when one has (or one is already gone), `Ok(false)` on timeout.
/// The caller reaps with `Child::try_wait`.
pub fn wait_any_exit(pids: &[u32], timeout: Duration) -> Result<bool, WaitExitError> {
    let mut fds = Vec::with_capacity(pids.len());
    for &pid in pids {
        match pidfd_open(pid) {
            Some(fd) => fds.push(fd),
            None => {
                let source = std::io::Error::last_os_error();
                if source.raw_os_error() == Some(libc::ESRCH) {
                    return Ok(true); // already reaped: gone
                }
                return Err(WaitExitError::NoPidFd { pid, source });
            }
        }
    }
    if fds.is_empty() {
        return Ok(true);
    }
    let mut polls: Vec<libc::pollfd> = fds
        .iter()
        .map(|f| libc::pollfd {
            fd: f.0,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    loop {
        // SAFETY: `polls` is a valid array of `polls.len()` pollfds.
        let rc = unsafe { libc::poll(polls.as_mut_ptr(), polls.len() as libc::nfds_t, ms) };
        if rc >= 0 {
            return Ok(rc > 0);
        }
        if std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return Ok(false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;
    use std::time::Instant;

    #[test]
    fn wakes_when_a_child_exits_and_times_out_while_it_runs() {
        let mut sleeper = Command::new("sleep").arg("30").spawn().expect("sleep runs");
        let mut quick = Command::new("true").spawn().expect("true runs");
        let pids = [sleeper.id(), quick.id()];
        assert_eq!(
            wait_any_exit(&pids, Duration::from_secs(20)).ok(),
            Some(true)
        );
        assert!(quick.wait().is_ok_and(|s| s.success()));
        let t0 = Instant::now();
        assert_eq!(
            wait_any_exit(&[sleeper.id()], Duration::from_millis(50)).ok(),
            Some(false),
            "still running: a timeout"
        );
        assert!(t0.elapsed() >= Duration::from_millis(40));
        let _ = sleeper.kill();
        let _ = sleeper.wait();
        assert_eq!(wait_any_exit(&[], Duration::ZERO).ok(), Some(true));
    }
}
