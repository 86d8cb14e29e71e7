//! Pinning threads to cores, and asking the kernel which core a thread is
//! really on.

/// Pins the calling thread to `core`; returns the core the kernel reports
/// afterwards (None when pinning failed or the core does not exist).
pub fn pin_current(core: usize) -> Option<usize> {
    let ids = core_affinity::get_core_ids()?;
    let id = ids.into_iter().find(|c| c.id == core)?;
    if !core_affinity::set_for_current(id) {
        return None;
    }
    current_cpu()
}

/// The CPU the calling thread is running on now.
pub fn current_cpu() -> Option<usize> {
    // SAFETY: sched_getcpu has no preconditions.
    let c = unsafe { libc::sched_getcpu() };
    (c >= 0).then_some(c as usize)
}

/// Cores this process may run on.
pub fn available_cores() -> Vec<usize> {
    core_affinity::get_core_ids()
        .map(|v| v.into_iter().map(|c| c.id).collect())
        .unwrap_or_default()
}

/// CLOCK_MONOTONIC in ns: comparable across processes on one machine (the
/// datagrams carry it), unlike an `Instant`'s private origin.
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// CPU time stolen by the hypervisor so far, ms, summed over CPUs (the
/// `steal` column of /proc/stat); None where the kernel does not say.
pub fn steal_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu = stat.lines().next()?;
    let steal: f64 = cpu.split_whitespace().nth(8)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(steal * 1000.0 / hz.max(1.0))
}

/// Gives the calling thread SCHED_FIFO priority `prio` (1-99); false when
/// not permitted (no root or CAP_SYS_NICE). Only for threads that sleep
/// between bursts: a FIFO thread that spins starves its core.
pub fn set_fifo_priority(prio: i32) -> bool {
    let p = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: a valid sched_param for the calling thread (pid 0).
    unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0 }
}
