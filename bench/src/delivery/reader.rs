//! One reader process (`encircle-bench delivery-reader`): an agent host's share of the state
//! sample, read in the mode the schedule gives each tick, its latency and CPU measured.

use std::os::fd::OwnedFd;
use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::clock::{monotonic_ns, Clock, MonotonicClock};
use encircle_runtime::msg::{StateHeader, UavState, MAX_UAVS};
use encircle_runtime::service::{
    react, termination_requested, Domain, Flow, ReactEnd, Source, StateRx, Wake, AGENT_BUFFER,
};

use super::sys::{
    recv_packet, rusage_ns, set_timer_slack_ns, thread_cpu_ns, uds_connect, Received,
};
use super::{
    wire_len, Mode, Packet, Pause, ReaderArgs, ReaderReport, Schedule, HEADER, KEPT_GAPS,
    MAX_TIMEOUTS, PERIOD_NS, RX_TIMEOUT,
};
use encircle_runtime::service::sem::{SemRx, SemServices};

/// A reader's timer slack: a sleep to an absolute time wakes within this of it (the default,
/// 50 µs, would be most of a learned margin).
const TIMER_SLACK_NS: u64 = 1_000;

/// `--pause nap`: how long a polling reader sleeps between two polls.
const NAP_NS: u64 = 10_000;

/// The iceoryx2 port a polling or blocking tick reads: `ipc::Service`, or our semaphore type.
#[derive(Clone, Copy)]
enum Port<'a> {
    Ipc(&'a StateRx),
    Sem(&'a SemRx),
}

pub fn reader_main(args: ReaderArgs) -> ExitCode {
    match run_reader(&args) {
        Ok(report) => match serde_json::to_string(&report) {
            Ok(line) => {
                println!("{line}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: reader {}: {e}", args.index);
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("error: bench delivery reader {}: {e}", args.index);
            ExitCode::FAILURE
        }
    }
}

fn run_reader(a: &ReaderArgs) -> Result<ReaderReport, String> {
    set_timer_slack_ns(TIMER_SLACK_NS);
    let domain = Domain::new(&a.domain, a.n, false).map_err(|e| e.to_string())?;
    let node = domain
        .node(&format!("reader-{}", a.index))
        .map_err(|e| e.to_string())?;
    let sched = Schedule::new(&a.wake, a.block);
    let sem = match sched.has_sem() {
        true => Some(SemServices::open(
            &domain,
            &format!("reader-sem-{}", a.index),
        )?),
        false => None,
    };
    let sem_rx = sem.as_ref().map(SemServices::rx).transpose()?;
    // The `ipc::Service` subscriber last: the plant counts it first.
    let rx = domain
        .state_rx(&node, AGENT_BUFFER)
        .map_err(|e| e.to_string())?;
    let waitset_setup_ns = waitset_setup_cost(&rx);
    let socket = uds_connect(&a.socket)?;
    let mut buf = Box::<Packet>::default();
    let mut r = Reader::new(a);
    r.report.waitset_setup_ns = waitset_setup_ns;
    r.cpu_mark = thread_cpu_ns();
    while !r.done && !termination_requested() {
        let sem = || sem_rx.as_ref().map(Port::Sem).ok_or("no semaphore service");
        match r.sched.mode(r.next) {
            Mode::Wait => r.wait_block(&rx)?,
            Mode::Sleep => r.sleep_tick(&rx)?,
            Mode::Learn => r.learn_tick(Port::Ipc(&rx), false)?,
            Mode::LearnDrain => r.learn_tick(Port::Ipc(&rx), true)?,
            Mode::Sem => r.sem_tick(sem()?)?,
            Mode::SemLearn => r.learn_tick(sem()?, false)?,
            Mode::Uds => r.uds_tick(&socket, &mut buf)?,
        }
    }
    tracing::debug!(
        reader = a.index,
        next = r.next,
        end = ?r.end,
        termination = termination_requested(),
        "reader ends"
    );
    r.report.rusage_ns = rusage_ns();
    r.report.learned_offset_ns = r.learner.offset_ns().unwrap_or(0);
    Ok(r.report)
}

/// Thread CPU of one `react` call that builds a WaitSet, waits with a zero time-out and tears it
/// down, averaged over a few calls.
fn waitset_setup_cost(rx: &StateRx) -> u64 {
    const TRIES: u64 = 20;
    let t0 = thread_cpu_ns();
    for _ in 0..TRIES {
        let source = Source {
            listener: rx.listener(),
            deadline: None,
        };
        let _ = react(&[source], Duration::ZERO, |_| Flow::Stop);
    }
    thread_cpu_ns().saturating_sub(t0) / TRIES
}

/// A reader's state: what it expects next, and what it measured. Allocated in [`Reader::new`].
struct Reader {
    sched: Schedule,
    /// Its share of the UAVs.
    lo: usize,
    hi: usize,
    lead_ns: u64,
    poll_max_ns: u64,
    margin_ns: u64,
    spin_ns: u64,
    pause: Pause,
    /// When the plant publishes, from the iceoryx2 samples seen.
    /// When samples come: the agents' own learner ([`encircle_runtime::wake::Schedule`]), so that this bench measures
    /// the wake-up the agents ship.
    learner: encircle_runtime::wake::Schedule,
    /// The next tick it expects.
    next: u64,
    /// The plant's tick epoch, from the first sample's `ideal_ns`.
    epoch: Option<u64>,
    done: bool,
    /// Why it is done.
    end: Option<&'static str>,
    /// Thread CPU at the end of the last processed sample.
    cpu_mark: u64,
    timeouts: u32,
    sink: f64,
    report: ReaderReport,
}

impl Reader {
    fn new(a: &ReaderArgs) -> Self {
        let share = |i: usize| i * a.n / a.readers.max(1);
        let capacity = a.ticks as usize + 1;
        Self {
            sched: Schedule::new(&a.wake, a.block),
            lo: share(a.index),
            hi: share(a.index + 1),
            lead_ns: a.lead_us * 1000,
            poll_max_ns: a.poll_max_us * 1000,
            margin_ns: a.margin_us * 1000,
            spin_ns: a.spin_us * 1000,
            pause: a.pause,
            learner: encircle_runtime::wake::Schedule::new(PERIOD_NS),
            next: 0,
            epoch: None,
            done: false,
            end: None,
            cpu_mark: 0,
            timeouts: 0,
            sink: 0.0,
            report: ReaderReport {
                index: a.index,
                latency_ns: std::array::from_fn(|_| Vec::with_capacity(capacity)),
                gaps: Vec::with_capacity(KEPT_GAPS),
                ..Default::default()
            },
        }
    }

    fn finish(&mut self, why: &'static str) {
        self.done = true;
        self.end = Some(why);
    }

    /// Reads this reader's share of `s`, stamps the latency and charges the CPU since the last
    /// sample to the mode of `s`'s tick.
    fn on_sample(&mut self, s: &StateHeader, uavs: &[UavState]) {
        if s.is_end() {
            self.finish("end sample");
            return;
        }
        let t = s.tick;
        if t < self.next {
            self.report.stale += 1;
            return;
        }
        let hi = self.hi.min(s.n as usize);
        let lo = self.lo.min(hi);
        let sum: f64 = uavs[lo..hi.min(uavs.len())]
            .iter()
            .map(|u| u.x + u.y + u.vx + u.vy)
            .sum();
        let now = monotonic_ns();
        self.sink += std::hint::black_box(sum);
        let cpu = thread_cpu_ns();
        if t > self.next && self.report.gaps.len() < KEPT_GAPS {
            self.report.gaps.push(t);
        }
        self.report.skipped += t - self.next;
        self.report.samples += 1;
        self.next = t + 1;
        self.timeouts = 0;
        if self.epoch.is_none() && s.ideal_ns >= t * PERIOD_NS {
            self.epoch = Some(s.ideal_ns - t * PERIOD_NS);
        }
        let mode = self.sched.mode(t);
        // Every iceoryx2 sample teaches the learner (the socket's publish skips the loan and
        // the zeroing, so it comes earlier).
        if mode != Mode::Uds {
            self.learner.observe(s.ideal_ns, s.publish_ns);
        }
        if t >= self.sched.warm_up() {
            let m = mode.idx();
            let lat = &mut self.report.latency_ns[m];
            if lat.len() < lat.capacity() {
                lat.push(now.saturating_sub(s.publish_ns));
            }
            self.report.cpu_ns[m] += cpu.saturating_sub(self.cpu_mark);
            self.report.cpu_samples[m] += 1;
        }
        self.cpu_mark = cpu;
    }

    /// Processes every buffered iceoryx2 sample; returns how many.
    fn drain_samples(&mut self, rx: &StateRx) -> Result<usize, String> {
        let mut count = 0;
        while let Some(s) = rx.receive().map_err(|e| e.to_string())? {
            self.on_sample(s.user_header(), s.payload());
            count += 1;
        }
        Ok(count)
    }

    fn timed_out(&mut self) -> Result<(), String> {
        self.timeouts += 1;
        if self.timeouts >= MAX_TIMEOUTS {
            return Err(format!("no state sample for {MAX_TIMEOUTS} s"));
        }
        Ok(())
    }

    /// A block of WaitSet ticks: one WaitSet (the agents' `react` loop) until the next tick
    /// expected belongs to another mode.
    fn wait_block(&mut self, rx: &StateRx) -> Result<(), String> {
        drain_listener(rx)?;
        self.drain_samples(rx)?;
        if self.done || self.sched.mode(self.next) != Mode::Wait {
            return Ok(());
        }
        let mut failure = None;
        let source = Source {
            listener: rx.listener(),
            deadline: None,
        };
        let end = react(&[source], RX_TIMEOUT, |wake| {
            let step = match wake {
                Wake::Event { .. } => {
                    self.count_wait();
                    self.drain_samples(rx).map(|_| ())
                }
                Wake::MissedDeadline { .. } | Wake::Timeout => self.timed_out(),
            };
            if let Err(e) = step {
                failure = Some(e);
                return Flow::Stop;
            }
            if self.done || self.sched.mode(self.next) != Mode::Wait {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .map_err(|e| e.to_string())?;
        // The tear-down belongs to this block, not to the next mode's first tick.
        let cpu = thread_cpu_ns();
        if self.next > self.sched.warm_up() {
            self.report.cpu_ns[Mode::Wait.idx()] += cpu.saturating_sub(self.cpu_mark);
        }
        self.cpu_mark = cpu;
        if end == ReactEnd::TerminationRequest {
            self.finish("termination request (WaitSet)");
        }
        failure.map_or(Ok(()), Err)
    }

    /// One sleep + poll tick: sleep until `lead` before the tick's known time, then yield-poll;
    /// block on the listener if the sample is more than `poll_max` late.
    fn sleep_tick(&mut self, rx: &StateRx) -> Result<(), String> {
        // Wake-ups of earlier samples, so that none is left for a later WaitSet block.
        drain_listener(rx)?;
        if self.drain_samples(rx)? > 0 {
            return Ok(());
        }
        let Some(epoch) = self.epoch else {
            return self.block_until_sample(Port::Ipc(rx));
        };
        let due = epoch + self.next * PERIOD_NS;
        MonotonicClock::default().sleep_until(due.saturating_sub(self.lead_ns));
        let give_up = due + self.poll_max_ns;
        let m = Mode::Sleep.idx();
        while self.drain_samples(rx)? == 0 {
            if monotonic_ns() > give_up {
                self.report.fallbacks[m] += 1;
                return self.block_until_sample(Port::Ipc(rx));
            }
            self.report.polls[m] += 1;
            std::thread::yield_now();
        }
        Ok(())
    }

    /// One tick at the learned publish time: sleep until `margin` before it, poll for at most
    /// `spin` after waking, then block on the listener. Unless `drain`, a wake-up left pending by
    /// the last tick stays pending: iceoryx2 skips the notify of a listener whose last one was
    /// not taken yet, so the plant's notify to a reader that polled is one compare-and-swap.
    fn learn_tick(&mut self, port: Port, drain: bool) -> Result<(), String> {
        if drain {
            take_pending(port)?;
        }
        if self.drain_port(port)? > 0 {
            return Ok(());
        }
        let (Some(epoch), Some(offset)) = (self.epoch, self.learner.offset_ns()) else {
            return self.block_until_sample(port);
        };
        let wake = (epoch + self.next * PERIOD_NS + offset).saturating_sub(self.margin_ns);
        MonotonicClock::default().sleep_until(wake);
        let give_up = wake.max(monotonic_ns()) + self.spin_ns;
        let m = self.sched.mode(self.next).idx();
        while self.drain_port(port)? == 0 {
            if monotonic_ns() > give_up {
                self.report.fallbacks[m] += 1;
                return self.block_until_sample(port);
            }
            self.report.polls[m] += 1;
            self.pause();
        }
        Ok(())
    }

    /// One semaphore tick: block in `sem_wait` until the sample is there. A wake-up another
    /// mode left pending is taken first (`sem_trywait`, no syscall), so that it does not count as
    /// a second wake-up of this tick.
    fn sem_tick(&mut self, port: Port) -> Result<(), String> {
        take_pending(port)?;
        self.block_until_sample(port)
    }

    /// Between two polls, as `--pause` says.
    fn pause(&self) {
        match self.pause {
            Pause::Yield => std::thread::yield_now(),
            Pause::Spin => {
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
            }
            Pause::Nap => MonotonicClock::default().sleep_until(monotonic_ns() + NAP_NS),
        }
    }

    /// Processes every buffered sample of `port`; returns how many.
    fn drain_port(&mut self, port: Port) -> Result<usize, String> {
        match port {
            Port::Ipc(rx) => self.drain_samples(rx),
            Port::Sem(rx) => rx.drain(|s, uavs| self.on_sample(s, uavs)),
        }
    }

    /// Counts one blocking wait of the tick expected next, if it is counted.
    fn count_wait(&mut self) {
        if self.next >= self.sched.warm_up() {
            self.report.waits[self.sched.mode(self.next).idx()] += 1;
        }
    }

    /// Blocks on the port's event until a sample arrives: with a time-out on `ipc::Service`;
    /// in `sem_wait` on the semaphore type, which the plant's end sample, a signal, or the
    /// plant's death (PR_SET_PDEATHSIG) ends.
    fn block_until_sample(&mut self, port: Port) -> Result<(), String> {
        while self.drain_port(port)? == 0 {
            self.count_wait();
            let woken = match port {
                Port::Ipc(rx) => {
                    rx.listener()
                        .timed_wait(|_| {}, RX_TIMEOUT)
                        .map_err(|e| format!("waiting on the state event: {e:?}"))?
                        > 0
                }
                Port::Sem(rx) => rx.block()?,
            };
            if termination_requested() {
                self.finish("termination request");
                return Ok(());
            }
            if !woken && matches!(port, Port::Ipc(_)) {
                self.timed_out()?;
            }
        }
        Ok(())
    }

    /// One socket tick: block in `recv()` for one whole sample.
    fn uds_tick(&mut self, fd: &OwnedFd, buf: &mut Packet) -> Result<(), String> {
        self.count_wait();
        match recv_packet(fd, buf)? {
            Received::Packet(len) => {
                let n = buf.head.n as usize;
                if len < HEADER || n > MAX_UAVS || len != wire_len(n) {
                    return Err(format!("a {len}-byte packet does not hold {n} UAVs"));
                }
                self.on_sample(&buf.head, &buf.uavs[..n]);
            }
            Received::TimedOut => self.timed_out()?,
            Received::Interrupted => {}
            Received::Closed => self.finish("socket closed"),
        }
        Ok(())
    }
}

/// Takes every pending wake-up of the port's event, without blocking.
fn take_pending(port: Port) -> Result<(), String> {
    match port {
        Port::Ipc(rx) => drain_listener(rx),
        Port::Sem(rx) => rx.take_pending(),
    }
}

/// Takes every pending wake-up of the state event, without blocking.
fn drain_listener(rx: &StateRx) -> Result<(), String> {
    rx.listener()
        .try_wait(|_| {})
        .map(|_| ())
        .map_err(|e| format!("draining the state event: {e:?}"))
}
