//! The plant's side of the bench: one state sample every 10 ms, over iceoryx2 (either service
//! type) or the socket baseline by the schedule, with the publisher's CPU, page faults and the
//! split of a publish.

use std::os::fd::OwnedFd;

use encircle_runtime::clock::{monotonic_ns, Clock, MonotonicClock};
use encircle_runtime::msg::{flags, run_flags, StateHeader, UavState};
use encircle_runtime::service::{termination_requested, StateTx};
use encircle_runtime::timing::{LatencyHistogram, LatencySummary};

use super::sys::{minor_faults, send_packet, thread_cpu_ns};
use super::{
    wire_len, Case, CaseResult, Mode, Packet, ReaderReport, Row, Schedule, SplitSummary, HEADER,
    KEPT_GAPS, MODES, NMODES, PERIOD_NS,
};
use encircle_runtime::service::sem::SemTx;

/// The plant's side: its own state, the UDS send buffer, the ports and the histograms. Everything
/// is allocated in [`Plant::new`].
pub(super) struct Plant<'a> {
    tx: &'a StateTx,
    /// The semaphore service type's ports, if a mode uses them.
    sem: Option<&'a SemTx>,
    fds: Vec<OwnedFd>,
    n: usize,
    sched: Schedule,
    /// The vehicles' state, as the plant's integrator leaves it.
    own: Box<Packet>,
    /// The plant's buffer for the socket baseline.
    wire: Box<Packet>,
    cpu: [LatencyHistogram; NMODES],
    faults: [u64; NMODES],
    ticks: [u64; NMODES],
    /// Inside the publish, wall ns, [`ipc::Service`, semaphore service] ×
    /// [loan + zeroing, fill, send + notify].
    split: [[LatencyHistogram; 3]; 2],
    uds_drops: u64,
}

/// Where one iceoryx2 publish spends its time, wall ns.
struct PublishSplit {
    /// From the call to the start of the fill: the loan and the zeroing of the whole sample.
    loan: u64,
    /// Writing the header and the N entries.
    fill: u64,
    /// From the end of the fill to the return: send and notify.
    send_and_notify: u64,
}

impl<'a> Plant<'a> {
    pub(super) fn new(
        tx: &'a StateTx,
        sem: Option<&'a SemTx>,
        fds: Vec<OwnedFd>,
        n: usize,
        sched: Schedule,
    ) -> Self {
        let mut own = Box::<Packet>::default();
        for (i, u) in own.uavs[..n].iter_mut().enumerate() {
            let phi = i as f64 * std::f64::consts::TAU / n as f64;
            *u = UavState {
                x: 1.5 * phi.cos(),
                y: 1.5 * phi.sin(),
                vx: -0.2 * phi.sin(),
                vy: 0.2 * phi.cos(),
                flags: flags::ACTIVE,
                ..Default::default()
            };
        }
        let hist = || LatencyHistogram::new(1_000_000_000);
        Self {
            tx,
            sem,
            fds,
            n,
            sched,
            own,
            wire: Box::<Packet>::default(),
            cpu: std::array::from_fn(|_| hist()),
            faults: [0; NMODES],
            ticks: [0; NMODES],
            split: std::array::from_fn(|_| std::array::from_fn(|_| hist())),
            uds_drops: 0,
        }
    }

    /// Publishes ticks `0..ticks` at `epoch + k·T`, then the end sample on both transports.
    pub(super) fn run(&mut self, ticks: u64) -> Result<(), String> {
        let clock = MonotonicClock::default();
        let epoch = (monotonic_ns() / PERIOD_NS + 5) * PERIOD_NS;
        for k in 0..ticks {
            if termination_requested() {
                return Err("interrupted".into());
            }
            let ideal = epoch + k * PERIOD_NS;
            clock.sleep_until(ideal);
            self.tick(k, ideal, monotonic_ns())?;
        }
        self.end(ticks)
    }

    fn tick(&mut self, k: u64, ideal: u64, wake: u64) -> Result<(), String> {
        let mode = self.sched.mode(k);
        for u in &mut self.own.uavs[..self.n] {
            u.stamp_tick = k;
        }
        let faults0 = minor_faults();
        let cpu0 = thread_cpu_ns();
        let split = match mode {
            Mode::Uds => self.deliver_uds(k, ideal, wake).map(|()| None),
            m => self.deliver_ipc(m.is_sem(), k, ideal, wake).map(Some),
        };
        let cpu1 = thread_cpu_ns();
        let faults1 = minor_faults();
        let split = split?;
        if k >= self.sched.warm_up() {
            let m = mode.idx();
            self.cpu[m].record(cpu1.saturating_sub(cpu0));
            self.faults[m] += faults1.saturating_sub(faults0);
            self.ticks[m] += 1;
            if let Some(p) = split {
                let h = &mut self.split[usize::from(mode.is_sem())];
                h[0].record(p.loan);
                h[1].record(p.fill);
                h[2].record(p.send_and_notify);
            }
        }
        Ok(())
    }

    /// Publishes over iceoryx2, as the plant does (`StateTx::publish`, or its steps on the
    /// semaphore service type if `sem`), and says where the time went.
    fn deliver_ipc(
        &self,
        sem: bool,
        k: u64,
        ideal: u64,
        wake: u64,
    ) -> Result<PublishSplit, String> {
        let (own, n) = (&*self.own, self.n);
        let (mut fill_start, mut fill_end) = (0, 0);
        let head = header(own, k, ideal, wake, n);
        // The entries as the plant writes them, in place; the fill is timed from the first
        // entry to the last.
        let entry = |i: usize| {
            if i == 0 {
                fill_start = monotonic_ns();
            }
            if i + 1 == n {
                fill_end = monotonic_ns();
            }
            own.uavs[i]
        };
        let called = monotonic_ns();
        match (sem, self.sem) {
            (true, Some(tx)) => tx.publish(head, n, entry)?,
            (true, None) => return Err("the semaphore service is not open".into()),
            (false, _) => self.tx.publish(head, n, entry).map_err(|e| e.to_string())?,
        }
        let returned = monotonic_ns();
        Ok(PublishSplit {
            loan: fill_start.saturating_sub(called),
            fill: fill_end.saturating_sub(fill_start),
            send_and_notify: returned.saturating_sub(fill_end),
        })
    }

    /// Writes the same bytes into the plant's buffer once, and sends them to every reader.
    fn deliver_uds(&mut self, k: u64, ideal: u64, wake: u64) -> Result<(), String> {
        let n = self.n;
        self.wire.head = header(&self.own, k, ideal, wake, n);
        self.wire.uavs[..n].copy_from_slice(&self.own.uavs[..n]);
        self.wire.head.publish_ns = monotonic_ns();
        for fd in &self.fds {
            if !send_packet(fd, &self.wire, wire_len(n), libc::MSG_DONTWAIT)? {
                self.uds_drops += 1;
            }
        }
        Ok(())
    }

    /// The end sample, on every transport: every reader is waiting on one of them.
    fn end(&mut self, ticks: u64) -> Result<(), String> {
        let now = monotonic_ns();
        let end = StateHeader {
            tick: ticks,
            ideal_ns: now,
            run_flags: run_flags::END,
            ..StateHeader::default()
        };
        let none = |_| UavState::default();
        self.tx.publish(end, 0, none).map_err(|e| e.to_string())?;
        if let Some(sem) = self.sem {
            sem.publish(end, 0, none)?;
        }
        self.wire.head = end;
        for fd in &self.fds {
            // Blocking (with the socket's send time-out). A reader that took the iceoryx2 end
            // sample may have closed its socket already: that is no error.
            let _ = send_packet(fd, &self.wire, HEADER, 0);
        }
        Ok(())
    }
}

fn header(own: &Packet, k: u64, ideal: u64, wake: u64, n: usize) -> StateHeader {
    StateHeader {
        tick: k,
        t_ns: k * PERIOD_NS,
        wake_ns: wake,
        ideal_ns: ideal,
        n: n as u32,
        run_flags: 0,
        target: own.head.target,
        publish_ns: 0,
    }
}

/// Zeroing a private, cache-hot sample of `MAX_UAVS` entries, as the plant zeroed every loaned
/// sample before the sample was sized to N: thread CPU.
fn zeroing_hot() -> LatencySummary {
    let mut s = Box::<Packet>::default();
    let mut h = LatencyHistogram::new(1_000_000_000);
    for k in 0..200u64 {
        let t0 = thread_cpu_ns();
        s.uavs.fill(UavState::default());
        s.head.tick = k;
        std::hint::black_box(&mut *s);
        h.record(thread_cpu_ns().saturating_sub(t0));
    }
    h.summary()
}

/// One case's figures: the plant's, and the readers' reports merged per mode.
pub(super) fn merge(
    case: &Case,
    sched: Schedule,
    plant: &Plant,
    reports: &[ReaderReport],
) -> CaseResult {
    let rows = MODES.map(|m| sched.has(m).then(|| row(m, plant, reports)));
    let sum = |f: fn(&ReaderReport) -> u64| reports.iter().map(f).sum::<u64>();
    let samples = sum(|r| r.samples);
    let readers = reports.len().max(1) as u64;
    let split = |h: &[LatencyHistogram; 3]| SplitSummary {
        loan: h[0].summary(),
        fill: h[1].summary(),
        send_and_notify: h[2].summary(),
    };
    CaseResult {
        n: case.n,
        readers: case.readers,
        load: case.load,
        rows,
        load_average: case.load_average,
        split_ipc: split(&plant.split[0]),
        split_sem: sched.has_sem().then(|| split(&plant.split[1])),
        zeroing_hot: zeroing_hot(),
        waitset_setup_ns: sum(|r| r.waitset_setup_ns) / readers,
        learned_offset_ns: sum(|r| r.learned_offset_ns) / readers,
        skipped: sum(|r| r.skipped),
        gaps: reports
            .iter()
            .flat_map(|r| r.gaps.iter().map(|t| (r.index, *t)))
            .take(KEPT_GAPS)
            .collect(),
        stale: sum(|r| r.stale),
        uds_drops: plant.uds_drops,
        rusage_per_tick_ns: sum(|r| r.rusage_ns) as f64 / samples.max(1) as f64,
    }
}

/// Mode `m`'s row: the plant's figures and the readers' merged.
fn row(m: Mode, plant: &Plant, reports: &[ReaderReport]) -> Row {
    let i = m.idx();
    let mut lat = LatencyHistogram::new(10_000_000_000);
    for v in reports.iter().flat_map(|r| &r.latency_ns[i]) {
        lat.record(*v);
    }
    let sum = |f: &dyn Fn(&ReaderReport) -> u64| reports.iter().map(f).sum::<u64>();
    let samples = sum(&|r| r.cpu_samples[i]);
    let per_tick = |v: u64| v as f64 / samples.max(1) as f64;
    Row {
        mode: m.label(),
        publisher_cpu: plant.cpu[i].summary(),
        latency: lat.summary(),
        reader_cpu_per_tick_ns: per_tick(sum(&|r| r.cpu_ns[i])),
        minor_faults_per_tick: plant.faults[i] as f64 / plant.ticks[i].max(1) as f64,
        reader_ticks: samples,
        fallback_share: per_tick(sum(&|r| r.fallbacks[i])),
        polls_per_tick: per_tick(sum(&|r| r.polls[i])),
        waits_per_tick: per_tick(sum(&|r| r.waits[i])),
    }
}
