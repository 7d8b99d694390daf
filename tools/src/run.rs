//! `encircle run [SCENARIO]`: the main job. It validates the scenario, pre-creates the services,
//! starts the recorder, one agent per UAV and the plant as child processes, supervises them, and
//! prints the summary read back from the record.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use encircle_runtime::msg::control;
use encircle_runtime::scenario::{Mode, Scenario, ScenarioSource};
use encircle_runtime::service::{termination_requested, Domain};

use crate::common::load_scenario;
use crate::record::{read_summary, Summary};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (default: the built-in paper LMPC case, N = 3, 240 s).
    pub scenario: Option<PathBuf>,
    /// The plant's clock.
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// Simulated duration, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Where to write the MCAP record (default: runs/<run-id>.mcap).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable. An unknown key is an error.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The run id (default: <scenario>-<time>-<pid>). It names the run's iceoryx2 domain.
    #[arg(long)]
    pub run_id: Option<String>,
    /// Print the summary as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Fail (exit status 4) unless the timing contract held; forwarded to the monitor.
    #[arg(long)]
    pub check: bool,
    /// With --check: MPC-loop misses allowed, over all agents.
    #[arg(long, default_value_t = 0)]
    pub max_misses: u64,
    /// With --check: inner-loop misses allowed per agent, as a fraction of its releases.
    #[arg(long, default_value_t = 0.001)]
    pub max_inner_miss_rate: f64,
    /// No progress display.
    #[arg(long)]
    pub quiet: bool,
    /// Draw the report's plots at the end (into `<record>-plots/`).
    #[arg(long)]
    pub plots: bool,
    /// Print the fully resolved scenario (after --set) as TOML, and exit without running.
    #[arg(long)]
    pub print_scenario: bool,
    /// Start no monitor (so no record): the plant's own report (`<record>.plant.json`) is all
    /// there is. For measuring what the monitor costs.
    #[arg(long, conflicts_with = "check")]
    pub no_monitor: bool,
}

/// A supervised child process.
struct Proc {
    role: String,
    child: Child,
    status: Option<ExitStatus>,
}

impl Proc {
    /// Whether `status` is a failure of this process. A monitor that reports a broken timing
    /// contract did its job: the launcher reports the contract, not a crash.
    fn failed(&self, status: ExitStatus) -> bool {
        let broken_contract = self.role == "monitor"
            && status.code() == Some(i32::from(crate::monitor::EXIT_CONTRACT_BROKEN));
        !status.success() && !broken_contract
    }

    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status
    }
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("signal {sig}"),
        _ => "unknown status".into(),
    }
}

pub fn main(args: Args) -> ExitCode {
    // Everything is validated before anything starts.
    let mut sets = Vec::new();
    if let Some(m) = &args.mode {
        sets.push(format!("timing.mode={m}"));
    }
    if let Some(d) = args.duration {
        sets.push(format!("timing.duration={d}"));
    }
    sets.extend(args.set.iter().cloned());
    let scenario = match load_scenario(args.scenario.as_ref(), &sets) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if args.print_scenario {
        print!("{}", ScenarioSource::resolved_toml(&scenario));
        return ExitCode::SUCCESS;
    }
    let run_id = args
        .run_id
        .clone()
        .unwrap_or_else(|| default_run_id(&scenario));
    let lockstep = scenario.timing.mode == Mode::Lockstep;
    let domain = match Domain::new(&run_id, scenario.swarm.n, lockstep) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let record = args
        .record
        .clone()
        .or_else(|| {
            (!scenario.record.path.is_empty()).then(|| PathBuf::from(&scenario.record.path))
        })
        .unwrap_or_else(|| PathBuf::from(format!("runs/{run_id}.mcap")));
    match launch(&scenario, &domain, &record, &args) {
        Ok((summary, wall, clean)) => {
            if args.no_monitor {
                let report = plant_report_path(&record);
                let text = std::fs::read_to_string(&report).unwrap_or_default();
                println!(
                    "run {}: no monitor; wall time {:.3} s; plant report {}: {text}",
                    run_id,
                    wall.as_secs_f64(),
                    report.display()
                );
                return if clean {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::FAILURE
                };
            }
            let Some(summary) = summary else {
                eprintln!(
                    "error: the record {} has no /summary: the recorder did not finish",
                    record.display()
                );
                return ExitCode::FAILURE;
            };
            if args.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&summary).unwrap_or_default()
                );
            } else {
                print_summary(&summary, wall, &record);
            }
            if args.plots {
                match crate::report::plots_of(&record) {
                    Ok(paths) => paths.iter().for_each(|p| println!("plot: {}", p.display())),
                    Err(e) => eprintln!("error: plots: {e}"),
                }
            }
            if args.check && !summary.violations.is_empty() {
                eprintln!("encircle: the timing contract did not hold:");
                for v in &summary.violations {
                    eprintln!("  {v}");
                }
                return ExitCode::from(crate::monitor::EXIT_CONTRACT_BROKEN);
            }
            if clean && summary.complete {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Where the plant's own report goes, next to the record.
fn plant_report_path(record: &Path) -> PathBuf {
    record.with_extension("plant.json")
}

fn default_run_id(s: &Scenario) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let name: String = s
        .name
        .chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
        .take(16)
        .collect();
    format!(
        "{}-{secs}-{}",
        if name.is_empty() { "run" } else { &name },
        std::process::id()
    )
}

/// Starts and supervises the run. Returns the summary read back from the record, the wall time,
/// and whether every process ended cleanly.
fn launch(
    scenario: &Scenario,
    domain: &Domain,
    record: &Path,
    args: &Args,
) -> Result<(Option<Summary>, Duration, bool), String> {
    let started = Instant::now();
    if let Some(dir) = record.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    // The children read the fully resolved scenario, so that a run can be reproduced exactly.
    let resolved = record.with_extension("toml");
    std::fs::write(&resolved, ScenarioSource::resolved_toml(scenario))
        .map_err(|e| format!("{}: {e}", resolved.display()))?;

    let node = domain.node("launcher").map_err(|e| e.to_string())?;
    // A monitor attaching to this run later finds its scenario in the domain's directory.
    let attach = PathBuf::from(Domain::root_for(domain.run_id())).join("scenario.toml");
    std::fs::write(&attach, ScenarioSource::resolved_toml(scenario))
        .map_err(|e| format!("{}: {e}", attach.display()))?;
    let services = domain
        .create_all(&node, scenario.swarm.n)
        .map_err(|e| e.to_string())?;
    let control_tx = domain.control_tx(&node).map_err(|e| e.to_string())?;

    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the encircle binary: {e}"))?;
    let common = |cmd: &mut Command| {
        cmd.arg("--domain")
            .arg(domain.run_id())
            .arg("--scenario")
            .arg(&resolved);
    };
    let spawn = |role: String, args: &[&str]| -> Result<Proc, String> {
        let mut cmd = Command::new(&exe);
        cmd.arg0("encircle").args(args);
        common(&mut cmd);
        cmd.stdin(Stdio::null());
        // SAFETY: prctl is async-signal-safe; the child dies with the launcher, so no orphans
        // survive even a SIGKILLed launcher.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {role}: {e}"))?;
        Ok(Proc {
            role,
            child,
            status: None,
        })
    };

    let mut procs = Vec::new();
    let record_arg = record.to_string_lossy().into_owned();
    let mut start_all = || -> Result<(), String> {
        let mut monitor = vec!["monitor", "--quiet", "--record", &record_arg];
        let (max_misses, max_rate) = (
            args.max_misses.to_string(),
            args.max_inner_miss_rate.to_string(),
        );
        if args.check {
            monitor.extend([
                "--check",
                "--max-misses",
                &max_misses,
                "--max-inner-miss-rate",
                &max_rate,
            ]);
        }
        if !args.quiet {
            monitor.push("--progress");
        }
        if !args.no_monitor {
            procs.push(spawn("monitor".into(), &monitor)?);
        }
        for i in 0..scenario.swarm.n {
            let uav = i.to_string();
            procs.push(spawn(format!("agent {i}"), &["agent", "--uav", &uav])?);
        }
        let expect = (scenario.swarm.n + usize::from(!args.no_monitor)).to_string();
        let plant_report = plant_report_path(record).to_string_lossy().into_owned();
        procs.push(spawn(
            "plant".into(),
            &[
                "plant",
                "--expect-subscribers",
                &expect,
                "--report",
                &plant_report,
            ],
        )?);
        Ok(())
    };
    let started_ok = start_all();
    let plant = procs.len().saturating_sub(1);
    eprintln!(
        "encircle: run {} ({}, {} mode, N = {}, {} s): {} processes started",
        domain.run_id(),
        scenario.name,
        scenario.timing.mode.as_str(),
        scenario.swarm.n,
        scenario.timing.duration,
        procs.len()
    );

    let mut clean = started_ok.is_ok();
    if let Err(e) = &started_ok {
        eprintln!("error: {e}");
    }
    // Supervise: report every child that ends, end everything on Ctrl-C or when the plant ends.
    let mut interrupted = false;
    let mut plant_done = started_ok.is_err();
    while !plant_done {
        // The plant first: the others end on its last sample, which is no news.
        plant_done = procs.get_mut(plant).is_some_and(|p| p.poll().is_some());
        for p in procs.iter_mut() {
            let was = p.status;
            if let (None, Some(s)) = (was, p.poll()) {
                if p.failed(s) {
                    clean = false;
                    eprintln!(
                        "encircle: {} (pid {}) died: {}",
                        p.role,
                        p.child.id(),
                        describe(s)
                    );
                }
            }
        }
        if termination_requested() {
            interrupted = true;
            clean = false;
            eprintln!("encircle: interrupted; ending every process of the run");
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // The agents and the recorder end on the plant's last sample; a SHUTDOWN covers the rest.
    if interrupted
        || procs
            .iter_mut()
            .any(|p| p.role == "plant" && p.poll().is_some_and(|s| !s.success()))
    {
        let _ = control_tx.send(control::SHUTDOWN);
    }
    let grace = Duration::from_secs(if interrupted { 3 } else { 10 });
    if !wait_all(&mut procs, grace) {
        let _ = control_tx.send(control::SHUTDOWN);
        for p in procs.iter_mut().filter(|p| p.status.is_none()) {
            eprintln!(
                "encircle: {} (pid {}) did not end; sending SIGTERM",
                p.role,
                p.child.id()
            );
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe { libc::kill(p.child.id() as i32, libc::SIGTERM) };
        }
        if !wait_all(&mut procs, Duration::from_secs(3)) {
            for p in procs.iter_mut().filter(|p| p.status.is_none()) {
                eprintln!("encircle: {} (pid {}) killed", p.role, p.child.id());
                let _ = p.child.kill();
                let _ = p.child.wait();
            }
        }
        clean = false;
    }
    for p in procs.iter_mut() {
        if p.status.is_some_and(|s| p.failed(s)) {
            clean = false;
        }
    }
    drop(control_tx);
    drop(services);
    drop(node);
    Domain::remove_files(domain.run_id());
    let wall = started.elapsed();
    let summary = if record.exists() {
        read_summary(record).map_err(|e| e.to_string())?
    } else {
        None
    };
    Ok((summary, wall, clean && !interrupted))
}

/// Waits up to `limit` for every process to end; true if they all did.
fn wait_all(procs: &mut [Proc], limit: Duration) -> bool {
    let deadline = Instant::now() + limit;
    loop {
        let mut all = true;
        for p in procs.iter_mut() {
            let was = p.status;
            match p.poll() {
                Some(s) if was.is_none() && p.failed(s) => {
                    eprintln!(
                        "encircle: {} (pid {}) ended with {}",
                        p.role,
                        p.child.id(),
                        describe(s)
                    )
                }
                Some(_) => {}
                None => all = false,
            }
        }
        if all {
            return true;
        }
        if Instant::now() > deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn print_summary(s: &Summary, wall: Duration, record: &Path) {
    println!(
        "run {}: {} ({} mode), N = {}, {:.1} s simulated{}",
        s.run_id,
        s.scenario,
        s.mode,
        s.n,
        s.sim_time_s,
        if s.complete { "" } else { " (INCOMPLETE)" }
    );
    for line in crate::metrics::control_table(&s.uavs, s.gaps_settle_s) {
        println!("{line}");
    }
    let us = |ns: u64| ns as f64 / 1e3;
    let st = &s.solve_time;
    println!(
        "MPC solve time: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs over {} releases ({} fallbacks)",
        us(st.p50_ns),
        us(st.p99_ns),
        us(st.max_ns),
        st.count,
        s.solver_fallbacks
    );
    let (ri, rm) = (&s.response_time_inner, &s.response_time_mpc);
    println!(
        "response (state publish → setpoint publish): inner p50 {:.1} µs p99 {:.1} µs max {:.1} µs; mpc p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
        us(ri.p50_ns), us(ri.p99_ns), us(ri.max_ns), us(rm.p50_ns), us(rm.p99_ns), us(rm.max_ns)
    );
    for (line, _) in crate::monitor::table(&s.timing, &[]) {
        println!("{line}");
    }
    if s.lost_state_samples > 0 || s.failsafe_ticks > 0 {
        println!(
            "lost state samples: {}, UAV-ticks in failsafe: {}",
            s.lost_state_samples, s.failsafe_ticks
        );
    }
    println!(
        "wall time: {:.3} s for the simulation ({:.3} s in all, with start-up)",
        s.wall_time_s,
        wall.as_secs_f64()
    );
    println!("record: {}", record.display());
}
