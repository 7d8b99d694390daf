//! What the recorder costs: a [`Recorder`] fed N UAVs' states and setpoints at 100 Hz for S
//! simulated seconds, as the monitor feeds it (a state, then the setpoints of its tick, a flush
//! check after each; timing once per simulated second), without IPC. Prints the recorder's CPU
//! per simulated second and the record's bytes per UAV per simulated second.
//!
//! The data are made up but shaped like a run's: positions and velocities on a circle with
//! full-precision noise (the record's floats are not rounded, and noise is what they compress
//! like), wall-clock stamps with jitter, an MPC release every 10 ticks.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Args as ClapArgs;
use encircle_monitor::deadlines::DeadlineBook;
use encircle_record::{Recorder, RunInfo, Summary};
use encircle_runtime::msg::{flags, Setpoint, SetpointKind, SwarmState};
use encircle_runtime::timing::{Loop, ReleaseGrid};

#[derive(ClapArgs, Debug)]
pub struct Args {
    /// Swarm sizes.
    #[arg(long, value_delimiter = ',', default_value = "3,100,1000")]
    pub n: Vec<usize>,
    /// Simulated seconds per size.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Where to write the records (removed after); default: the temporary directory.
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

const TICK_NS: u64 = 10_000_000;

/// A small, fast, deterministic noise source (xorshift64*): uniform in [-1, 1).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (v >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// One tick's state sample of `n` UAVs on a 200 m circle.
fn fill_state(s: &mut SwarmState, n: usize, tick: u64, noise: &mut Noise) {
    (s.n, s.tick, s.t_ns) = (n as u32, tick, tick * TICK_NS);
    let t = tick as f64 * 0.01;
    for (i, u) in s.uavs.iter_mut().take(n).enumerate() {
        let a = std::f64::consts::TAU * i as f64 / n as f64 + 0.005 * t;
        let r = 200.0 + noise.next();
        (u.x, u.y) = (r * a.cos(), r * a.sin());
        (u.vx, u.vy) = (
            -a.sin() + 0.01 * noise.next(),
            a.cos() + 0.01 * noise.next(),
        );
        u.flags = flags::ACTIVE;
        u.stamp_tick = tick;
        u.setpoint_tick = tick.saturating_sub(1);
        u.setpoint_mpc_tick = tick.saturating_sub(1) / 10 * 10;
    }
}

/// UAV `i`'s setpoint answering `tick`, released at `release_ns`.
fn fill_setpoint(sp: &mut Setpoint, i: usize, tick: u64, release_ns: u64, noise: &mut Noise) {
    let mpc = tick.is_multiple_of(10);
    let jitter = |noise: &mut Noise, ns: f64| (ns * (1.0 + noise.next())) as u64;
    sp.uav = i as u32;
    sp.kind = if mpc {
        SetpointKind::Mpc
    } else {
        SetpointKind::Inner
    } as u32;
    (sp.tick, sp.reply_tick, sp.seq, sp.mpc_tick) = (tick, tick, tick, tick / 10 * 10);
    sp.release_ns = release_ns;
    sp.finish_ns = release_ns + jitter(noise, if mpc { 100_000.0 } else { 2_000.0 });
    sp.publish_ns = sp.finish_ns + jitter(noise, 1_000.0);
    sp.solve_ns = if mpc { sp.finish_ns - release_ns } else { 0 };
    sp.cmd = [300.0 * noise.next(), 300.0 * noise.next()];
    if mpc {
        sp.v = [noise.next(), 0.01 * noise.next()];
        sp.phi_di = 0.005 + 1e-4 * noise.next();
        sp.input = [200.0 + noise.next(), 3.0 * noise.next(), 0.006, 0.006];
        sp.iterations = 8 + (noise.next().abs() * 8.0) as u32;
        (sp.lead, sp.lag) = (((i + 1) % 1000) as u32, ((i + 999) % 1000) as u32);
    }
}

/// CPU time of this process (all its threads: the compressor's too), ns.
fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; this clock always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The figures of one size.
struct Figures {
    cpu_s: f64,
    wall_s: f64,
    bytes: u64,
}

/// Feeds `n` UAVs for `ticks` ticks, to a recorder at `path` if given (else only makes the
/// data, to measure what that costs); returns the process CPU and wall time it took.
fn feed(n: usize, ticks: u64, path: Option<&std::path::Path>) -> Result<(f64, f64), String> {
    let info = RunInfo {
        run_id: "bench-record".into(),
        n,
        r_d: 200.0,
        phi_d: 0.005,
        tick_s: 0.01,
        scenario: String::new(),
    };
    let mut rec = match path {
        Some(p) => Some(Recorder::create(p, &info).map_err(|e| e.to_string())?),
        None => None,
    };
    let book = DeadlineBook::new(n, ReleaseGrid::aligned(10), 1, TICK_NS);
    let mut s = Box::new(SwarmState::default());
    let mut sps = vec![Setpoint::default(); n];
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    let (cpu0, wall0) = (process_cpu_ns(), Instant::now());
    for tick in 0..ticks {
        fill_state(&mut s, n, tick, &mut noise);
        let release_ns = 1_000_000_000_000 + tick * TICK_NS + (noise.next().abs() * 1e5) as u64;
        for (i, sp) in sps.iter_mut().enumerate() {
            fill_setpoint(sp, i, tick, release_ns, &mut noise);
        }
        let Some(rec) = rec.as_mut() else { continue };
        let e = |e: encircle_record::RecordError| e.to_string();
        rec.state(&s).map_err(e)?;
        for sp in &sps {
            let rt = Some((sp.publish_ns - release_ns + 20_000, 20_000));
            let response = Some(sp.publish_ns - release_ns);
            rec.setpoint(sp, s.t_ns, response, rt).map_err(e)?;
        }
        if tick.is_multiple_of(100) {
            for (i, a) in book.agents.iter().enumerate() {
                rec.timing(Loop::Mpc, i, s.t_ns, &a.mpc).map_err(e)?;
                rec.timing(Loop::Inner, i, s.t_ns, &a.inner).map_err(e)?;
            }
        }
        rec.flush_due(s.t_ns, encircle_runtime::clock::monotonic_ns())
            .map_err(e)?;
    }
    if let Some(mut rec) = rec {
        let e = |e: encircle_record::RecordError| e.to_string();
        rec.summary(&Summary::default(), ticks * TICK_NS)
            .map_err(e)?;
        rec.finish().map_err(e)?;
    }
    let cpu = (process_cpu_ns() - cpu0) as f64 * 1e-9;
    Ok((cpu, wall0.elapsed().as_secs_f64()))
}

fn measure(n: usize, seconds: f64, dir: &std::path::Path) -> Result<Figures, String> {
    let ticks = (seconds / 0.01).round() as u64;
    let path = dir.join(format!(
        "encircle-bench-record-{}-{n}.mcap",
        std::process::id()
    ));
    let (make_cpu, make_wall) = feed(n, ticks, None)?;
    let (cpu, wall) = feed(n, ticks, Some(&path))?;
    let bytes = std::fs::metadata(&path).map_err(|e| e.to_string())?.len();
    std::fs::remove_file(&path).ok();
    Ok(Figures {
        cpu_s: (cpu - make_cpu).max(0.0),
        wall_s: (wall - make_wall).max(0.0),
        bytes,
    })
}

pub fn main(a: Args) -> ExitCode {
    let dir = a.dir.clone().unwrap_or_else(std::env::temp_dir);
    println!(
        "recorder fed N UAVs at 100 Hz for {} simulated s (a state and N setpoints a tick; the \
         cost of making the data measured apart and taken off)",
        a.seconds
    );
    println!(
        "{:>6} {:>14} {:>14} {:>16} {:>12}",
        "N", "CPU s / sim s", "wall s / sim s", "kB / UAV / sim s", "record MB"
    );
    for &n in &a.n {
        match measure(n, a.seconds, &dir) {
            Ok(f) => println!(
                "{n:>6} {:>14.4} {:>14.4} {:>16.2} {:>12.1}",
                f.cpu_s / a.seconds,
                f.wall_s / a.seconds,
                f.bytes as f64 / 1e3 / (n as f64 * a.seconds),
                f.bytes as f64 / 1e6
            ),
            Err(e) => {
                eprintln!("encircle-bench record: N = {n}: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
