//! The worker pool of an agent host (docs/ARCHITECTURE.md §8): the shares of its controllers
//! stepped in parallel on each state sample.
//!
//! The caller's thread owns every port (iceoryx2's `ipc::Service` ports are `!Send`) and steps
//! the first share itself; each other share lives on a crossbeam worker thread. For a sample,
//! [`Pool::step`] hands the workers a pointer to one input (the sample read in place, the shared
//! sort, ...) with a reusable output buffer over a bounded channel, steps its own share, and takes
//! the buffers back. Nothing allocates per sample: the buffers travel back and forth.
//!
//! The input is lent to the workers by raw pointer, because its lifetime is one sample and the
//! workers live for the run. [`Pool::step`] therefore never returns, by any path (a result, an
//! error, or a panic unwinding through it), while a worker may still read the input: see
//! [`Drain`].

use crossbeam::channel::{bounded, Receiver, Sender};

use encircle_runtime::msg::Setpoint;

/// What one thread steps: a share of an agent host's controllers.
pub(crate) trait Share: Send {
    /// What every share reads of one sample, shared by all threads.
    type Input<'t>: Sync;

    /// Steps on `input`, pushing its setpoints to `out`.
    fn step(&mut self, input: &Self::Input<'_>, out: &mut Vec<Setpoint>);
}

/// A worker thread ended while it held a job (it panicked): the pool cannot step its share.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct WorkerLost;

/// A pointer to the input of one [`Pool::step`], its lifetime erased.
#[derive(Clone, Copy)]
struct InputPtr(*const ());

// SAFETY: it points to a `Share::Input`, which is `Sync`, so reading it from another thread is
// sound; it is only read while valid (see `Drain`).
unsafe impl Send for InputPtr {}

/// One sample's work for one worker.
struct Job {
    input: InputPtr,
    out: Vec<Setpoint>,
}

/// Where a worker is.
enum Phase {
    /// Waiting for a job; its output buffer is here.
    Idle(Vec<Setpoint>),
    /// It holds a job, and may be reading the input.
    Busy,
    /// It ended while it held a job: it reads nothing any more, and gets no more jobs.
    Lost,
}

/// The caller's end of one worker.
struct Worker {
    jobs: Sender<Job>,
    done: Receiver<Job>,
    phase: Phase,
}

impl Worker {
    /// Hands the worker a job on `input`; false if it has ended.
    fn start(&mut self, input: InputPtr) -> bool {
        let Phase::Idle(out) = std::mem::replace(&mut self.phase, Phase::Lost) else {
            return false;
        };
        if self.jobs.send(Job { input, out }).is_ok() {
            self.phase = Phase::Busy;
        }
        matches!(self.phase, Phase::Busy)
    }

    /// Waits until a busy worker is done with its job: it handed it back (its last read of the
    /// input is behind it), or it dropped its end of `done`, which it does only as its
    /// [`work`] frame is torn down. Returns the job's output, or `None` if the worker was lost.
    fn finish(&mut self) -> Option<&[Setpoint]> {
        if !matches!(self.phase, Phase::Busy) {
            return None;
        }
        self.phase = match self.done.recv() {
            Ok(job) => Phase::Idle(job.out),
            Err(_) => Phase::Lost,
        };
        match &self.phase {
            Phase::Idle(out) => Some(out),
            _ => None,
        }
    }
}

/// Waits for every busy worker when dropped: the guard that keeps one [`Pool::step`]'s input
/// alive until no worker can read it, on every path out of the step, unwinding included.
struct Drain<'w>(&'w mut [Worker]);

impl Drop for Drain<'_> {
    fn drop(&mut self) {
        for w in self.0.iter_mut() {
            let _ = w.finish();
        }
    }
}

/// The shares of an agent host: the first stepped on the caller's thread, the others on
/// workers. Built by [`scoped`].
pub(crate) struct Pool<'a, S> {
    own: &'a mut [S],
    own_out: Vec<Setpoint>,
    workers: Vec<Worker>,
}

/// Runs `f` with a pool over `shares`, split into at most `threads` contiguous shares (one, on
/// the caller's thread, when `threads` ≤ 1). Every worker is joined before this returns. `Err`
/// when a worker panicked; a panic of `f` resumes unwinding once every worker is joined.
pub(crate) fn scoped<S: Share, R>(
    shares: &mut [S],
    threads: usize,
    f: impl FnOnce(&mut Pool<'_, S>) -> R,
) -> std::thread::Result<R> {
    let threads = threads.clamp(1, shares.len().max(1));
    let chunk = shares.len().div_ceil(threads).max(1);
    crossbeam::scope(|scope| {
        let mut chunks = shares.chunks_mut(chunk);
        let own = chunks.next().unwrap_or_default();
        let mut workers = Vec::with_capacity(threads - 1);
        for share in chunks {
            // One message each way: a job, then its result.
            let (job_tx, job_rx) = bounded::<Job>(1);
            let (done_tx, done_rx) = bounded::<Job>(1);
            scope.spawn(move |_| work(share, job_rx, done_tx));
            workers.push(Worker {
                jobs: job_tx,
                done: done_rx,
                phase: Phase::Idle(Vec::with_capacity(chunk)),
            });
        }
        let mut pool = Pool {
            own,
            own_out: Vec::with_capacity(chunk),
            workers,
        };
        // Dropping the pool (the job senders) ends the workers; the scope then joins them.
        f(&mut pool)
    })
}

impl<S: Share> Pool<'_, S> {
    /// Steps every share on `input`, then calls `publish` with each setpoint: the caller's share
    /// first, then each worker's, in order. `Err` if a worker is lost; every other worker is
    /// then drained before this returns, and nothing more is published.
    pub(crate) fn step(
        &mut self,
        input: &S::Input<'_>,
        mut publish: impl FnMut(&Setpoint),
    ) -> Result<(), WorkerLost> {
        if self.workers.iter().any(|w| matches!(w.phase, Phase::Lost)) {
            return Err(WorkerLost);
        }
        let ptr = InputPtr(std::ptr::from_ref(input).cast());
        // Declared after `input`'s borrow begins and dropped before this returns or unwinds:
        // whatever happens below, no worker still reads `input` once `step` is left.
        let drain = Drain(&mut self.workers);
        for w in drain.0.iter_mut() {
            if !w.start(ptr) {
                return Err(WorkerLost);
            }
        }
        self.own_out.clear();
        for s in self.own.iter_mut() {
            s.step(input, &mut self.own_out);
        }
        self.own_out.iter().for_each(&mut publish);
        let mut lost = false;
        for w in drain.0.iter_mut() {
            match w.finish() {
                Some(out) if !lost => out.iter().for_each(&mut publish),
                Some(_) => {}
                None => lost = true,
            }
        }
        if lost {
            Err(WorkerLost)
        } else {
            Ok(())
        }
    }
}

/// A worker: steps its share on every job, until the caller hangs up.
fn work<S: Share>(share: &mut [S], jobs: Receiver<Job>, done: Sender<Job>) {
    while let Ok(mut job) = jobs.recv() {
        // SAFETY: `job.input` points to the `S::Input` of the `Pool::step` that sent this job.
        // That step's `Drain` does not let it return or unwind until this worker has sent the job
        // back below, or has dropped `done` (only as this frame is torn down). Both come after
        // the last use of `input`, which does not outlive this loop body.
        let input = unsafe { &*job.input.0.cast::<S::Input<'_>>() };
        job.out.clear();
        for s in share.iter_mut() {
            s.step(input, &mut job.out);
        }
        if done.send(job).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    type Log = Arc<Mutex<Vec<String>>>;

    /// The input of a test sample: logs when it is dropped.
    struct Canary {
        value: u64,
        log: Log,
    }

    impl Drop for Canary {
        fn drop(&mut self) {
            self.log.lock().unwrap().push("input dropped".into());
        }
    }

    /// A share that panics, or reads the input after a pause and logs what it read.
    struct Probe {
        name: &'static str,
        panics: bool,
        pause: Duration,
        log: Log,
    }

    impl Share for Probe {
        type Input<'t> = Canary;

        fn step(&mut self, input: &Canary, out: &mut Vec<Setpoint>) {
            assert!(!self.panics, "{} fails", self.name);
            std::thread::sleep(self.pause);
            let read = format!("{} read {}", self.name, input.value);
            self.log.lock().unwrap().push(read);
            out.push(Setpoint::default());
        }
    }

    fn probe(name: &'static str, panics: bool, pause_ms: u64, log: &Log) -> Probe {
        Probe {
            name,
            panics,
            pause: Duration::from_millis(pause_ms),
            log: log.clone(),
        }
    }

    #[test]
    fn every_share_is_stepped_and_published_in_order() {
        let log = Log::default();
        let mut shares: Vec<_> = ["a", "b", "c", "d", "e"]
            .into_iter()
            .map(|n| probe(n, false, 0, &log))
            .collect();
        let published = scoped(&mut shares, 3, |pool| {
            let mut n = 0;
            for value in 0..3 {
                let input = Canary {
                    value,
                    log: log.clone(),
                };
                pool.step(&input, |_| n += 1).unwrap();
            }
            n
        })
        .unwrap();
        assert_eq!(published, 15);
        let one = scoped(&mut shares[..1], 4, |pool| pool.workers.len()).unwrap();
        assert_eq!(one, 0, "a host of one steps on the caller's thread");
    }

    #[test]
    fn a_lost_worker_leaves_the_input_alive_until_the_others_are_done() {
        let log = Log::default();
        // The caller's share, a worker that panics at once, and a slow one still reading.
        let mut shares = vec![
            probe("own", false, 0, &log),
            probe("doomed", true, 0, &log),
            probe("slow", false, 200, &log),
        ];
        let mut results = Vec::new();
        let joined = scoped(&mut shares, 3, |pool| {
            let input = Canary {
                value: 7,
                log: log.clone(),
            };
            results.push(pool.step(&input, |_| {}));
            drop(input);
            // The pool stays unusable, without handing out another job.
            let input = Canary {
                value: 8,
                log: log.clone(),
            };
            results.push(pool.step(&input, |_| {}));
        });
        assert!(joined.is_err(), "the panicked worker shows when joined");
        assert_eq!(results, [Err(WorkerLost), Err(WorkerLost)]);
        assert_eq!(
            *log.lock().unwrap(),
            [
                "own read 7",
                "slow read 7",
                "input dropped",
                "input dropped"
            ],
            "the slow worker read the input before it was dropped, and nothing ran on the second"
        );
    }

    #[test]
    fn a_panic_on_the_callers_share_waits_for_the_workers_first() {
        let log = Log::default();
        let mut shares = vec![probe("own", true, 0, &log), probe("slow", false, 200, &log)];
        let joined = scoped(&mut shares, 2, |pool| {
            let input = Canary {
                value: 3,
                log: log.clone(),
            };
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                pool.step(&input, |_| {})
            }));
            drop(input);
            r.is_err()
        });
        assert_eq!(joined.ok(), Some(true), "the caller's share panicked");
        assert_eq!(*log.lock().unwrap(), ["slow read 3", "input dropped"]);
    }
}
