//! Which signals stop the daemon. SIGINT and SIGTERM do: iceoryx2's handler notes them and the wait
//! reports a termination request, after which the daemon drains and finishes. Every other signal that
//! an operator, a terminal or a supervisor sends in the normal run of things leaves it running
//! (docs/LIVE.md, "Signals"): a daemon that months of unattended running depend on must not end on a
//! Ctrl-Z, a `kill -CONT` or a closed terminal, and a supervisor's `Restart=on-failure` does not
//! restart an exit 0.
//!
//! iceoryx2 catches SIGCONT, SIGQUIT, SIGTSTP, SIGTTIN, SIGTTOU, SIGUSR1, SIGPROF, SIGURG and SIGVTALRM
//! with the same handler as SIGINT and SIGTERM, which keeps only the last signal: a SIGCONT just after
//! a SIGTERM would hide the stop. So those, and the signals whose default action ends the process
//! (SIGHUP, SIGALRM, SIGUSR1, SIGUSR2, SIGQUIT, SIGPIPE), are ignored here, after iceoryx2 has set up
//! its handler. SIGHUP does nothing: the daemon logs to standard error, and has no log file to reopen.
//! A stop and continue (SIGSTOP, SIGTSTP from the kernel's side, SIGCONT) still makes the wait return
//! early with an interrupt, which the wait loop takes as a reason to wait again.

use crate::LiveError;

/// The signals ignored, with their names for the error message.
const IGNORED: [(libc::c_int, &str); 14] = [
    (libc::SIGHUP, "SIGHUP"),
    (libc::SIGALRM, "SIGALRM"),
    (libc::SIGUSR1, "SIGUSR1"),
    (libc::SIGUSR2, "SIGUSR2"),
    (libc::SIGQUIT, "SIGQUIT"),
    (libc::SIGPIPE, "SIGPIPE"),
    (libc::SIGCONT, "SIGCONT"),
    (libc::SIGTSTP, "SIGTSTP"),
    (libc::SIGTTIN, "SIGTTIN"),
    (libc::SIGTTOU, "SIGTTOU"),
    (libc::SIGURG, "SIGURG"),
    (libc::SIGWINCH, "SIGWINCH"),
    (libc::SIGPROF, "SIGPROF"),
    (libc::SIGVTALRM, "SIGVTALRM"),
];

/// Ignore every signal of [`IGNORED`]. Called first thing, so that no signal ends the start, and again
/// once iceoryx2's handler is in place (it is set up on the first look for a termination request, and
/// catches some of these), so that it cannot keep its own. SIGCHLD keeps its default
/// (ignored, without changing how children are reaped), and SIGINT and SIGTERM stay with iceoryx2.
pub(super) fn ignore_all_but_stop() -> Result<(), LiveError> {
    for (signal, name) in IGNORED {
        // SAFETY: SIG_IGN installs no handler code, and sigaction with an initialised, empty mask and no
        // flags is the documented way to set it; nothing else in the process depends on these signals'
        // previous actions.
        let failed = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = libc::SIG_IGN;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut()) != 0
        };
        if failed {
            return Err(LiveError::State(format!(
                "cannot ignore {name}: {}",
                std::io::Error::last_os_error()
            )));
        }
    }
    Ok(())
}
