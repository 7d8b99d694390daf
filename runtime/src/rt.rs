//! Realtime scheduling options for the plant and the agents (`[timing.realtime]`).

use crate::scenario::RealtimeOptions;

fn errno() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies `opts` to the calling process. Returns what the system refused, one item each; the
/// caller warns once and goes on without it.
pub fn apply(opts: &RealtimeOptions) -> Vec<String> {
    let mut refused = Vec::new();
    if opts.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            refused.push(format!("lock_memory (mlockall: {})", errno()));
        }
    }
    if !opts.cpu.is_empty() {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET stays within it for cpu < 1024.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in &opts.cpu {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if !ok {
            refused.push(format!(
                "cpu {:?} (sched_setaffinity: {})",
                opts.cpu,
                errno()
            ));
        }
    }
    if opts.fifo_priority > 0 {
        let param = libc::sched_param {
            sched_priority: opts.fifo_priority as i32,
        };
        // SAFETY: `param` is a valid sched_param for the calling process (pid 0).
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            refused.push(format!(
                "fifo_priority {} (sched_setscheduler: {})",
                opts.fifo_priority,
                errno()
            ));
        }
    }
    refused
}

/// Timer slack of the calling thread, ns: how late the kernel may fire its timers to batch them.
const PRECISE_SLACK_NS: libc::c_ulong = 1_000;

/// Lets the calling thread's sleeps end on time: a timer slack of 1 µs instead of the default
/// 50 µs, for a reader that sleeps to just before a sample and naps between polls
/// (`timing.realtime.wake = "poll"`). Threads it starts inherit it. A refusal is returned.
pub fn precise_timers() -> Result<(), String> {
    // SAFETY: PR_SET_TIMERSLACK takes a value and no pointer.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, PRECISE_SLACK_NS, 0, 0, 0) } != 0 {
        return Err(format!("timer slack (prctl: {})", errno()));
    }
    Ok(())
}

/// Applies `opts` and logs one warning for whatever was refused.
pub fn apply_or_warn(who: &str, opts: &RealtimeOptions) {
    let refused = apply(opts);
    if !refused.is_empty() {
        tracing::warn!(
            "{who}: realtime options not granted, running without them: {}",
            refused.join("; ")
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_may_ask_for_precise_timers() {
        // On a thread of its own: the slack is per thread, and the test harness's stays as is.
        let slack = std::thread::spawn(|| {
            precise_timers().unwrap();
            // SAFETY: PR_GET_TIMERSLACK takes no argument and returns the slack.
            unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) }
        });
        assert_eq!(slack.join().unwrap() as libc::c_ulong, PRECISE_SLACK_NS);
    }

    #[test]
    fn nothing_requested_nothing_refused() {
        assert!(apply(&RealtimeOptions::default()).is_empty());
    }

    #[test]
    fn an_impossible_cpu_set_is_refused_not_fatal() {
        // CPU 1023 does not exist on this machine: the affinity call fails, and says so.
        let refused = apply(&RealtimeOptions {
            cpu: vec![1023],
            ..Default::default()
        });
        assert_eq!(refused.len(), 1, "{refused:?}");
        assert!(refused[0].starts_with("cpu [1023]"), "{refused:?}");
    }
}
