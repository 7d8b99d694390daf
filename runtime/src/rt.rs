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
