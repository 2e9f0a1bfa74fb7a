//! Process lifetime: a process started by a supervisor (`deploy/supervise.sh`, or
//! a planner that spawns its workers) dies with it, so a killed supervisor leaves
//! no orphans behind.
//!
//! The parent opts in by starting the child with [`PARENT_PID_ENV`] set to its own
//! pid; the child calls [`die_with_parent`] first thing. Without the variable
//! nothing changes (a user's `nohup pgcem episode ... &` keeps running when the
//! shell exits).

/// Environment variable naming the pid of the parent a process must not outlive.
pub const PARENT_PID_ENV: &str = "PGCEM_PARENT_PID";

/// Why [`die_with_parent`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LifecycleError {
    #[error("{PARENT_PID_ENV}={0:?} is not a process id")]
    BadPid(String),
    #[error("the process that started this one (pid {0}) is already gone")]
    ParentGone(u32),
    #[error("cannot ask to be stopped with the parent process: prctl(PR_SET_PDEATHSIG): {0}")]
    Prctl(std::io::Error),
}

/// With [`PARENT_PID_ENV`] set: asks the kernel to send SIGTERM to this process
/// when its parent dies (`prctl(PR_SET_PDEATHSIG)`), then checks that the parent
/// is still the one named (it may have died before the request), and removes the
/// variable so that this process's own children do not inherit it. SIGTERM lets
/// the process end as on Ctrl-C: a planner finishes its log, every endpoint
/// removes its shared memory. Call it while the process has a single thread.
pub fn die_with_parent() -> Result<(), LifecycleError> {
    let Some(value) = std::env::var_os(PARENT_PID_ENV) else { return Ok(()) };
    let text = value.to_string_lossy().into_owned();
    let expected: u32 = text.trim().parse().map_err(|_| LifecycleError::BadPid(text.clone()))?;
    std::env::remove_var(PARENT_PID_ENV);
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and touches no memory.
    if unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) } != 0 {
        return Err(LifecycleError::Prctl(std::io::Error::last_os_error()));
    }
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    if parent as u32 != expected {
        return Err(LifecycleError::ParentGone(expected));
    }
    Ok(())
}

/// Restores SIGPIPE's default action (Rust ignores it), so that a process whose
/// output goes to a pipe that closed (`pgcem prior-spread LOG | head -1`) ends
/// quietly, as Unix tools do, instead of panicking on its next `println!`. Logs are
/// flushed step by step, so nothing already written is lost.
pub fn end_quietly_on_closed_pipe() {
    // SAFETY: setting a signal's disposition to SIG_DFL has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Ignores SIGXFSZ, whose default action kills a process that writes past its
/// file-size limit (`ulimit -f`) without a word; ignored, the write fails with
/// EFBIG ("File too large") and the command reports it as its one-line error.
pub fn report_file_size_limit_as_an_error() {
    // SAFETY: setting a signal's disposition to SIG_IGN has no preconditions.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}
