//! `encircle run [SCENARIO]`: the main job. It validates the scenario, pre-creates the services,
//! starts the recorder, one agent per UAV and the plant as child processes, supervises them, and
//! prints the summary read back from the record.
//!
//! Supervision (DESIGN §5), polled every 10 ms:
//! - Every child that dies is reported ("agent 1 (pid N) died: signal 9"), and published on the
//!   `fault` service as a `PROCESS_EXIT` (`uav` = the UAV, or `PLANT`; params\[0\] = the signal,
//!   or −exit code; params\[1\] = the pid; source `LAUNCHER`) for the record (the contract has
//!   no code for the monitor, the recorder itself). The resources of dead nodes are removed at
//!   once.
//! - The run goes on when an agent dies (its UAV goes into failsafe, then is removed), and when
//!   the monitor dies: the swarm flies on, the record stops at the crash, and the end prints the
//!   plant's own report instead of the summary, with exit status 1.
//! - With `[supervisor] restart = true`, a crashed agent or plant is started again with the same
//!   arguments after `restart_delay` s, at most `max_restarts` times each; a plant restarts with
//!   `--resume` and continues the run's clock. Each restart is published as a `PROCESS_RESTART`
//!   (params\[1\] = the new pid). The monitor is never restarted (it would overwrite the record),
//!   nor is a child that ended normally. A lockstep plant cannot resume: its death ends the run.
//! - A plant that dies and is not restarted ends the run.
//! - Exit status: 0 only if every process ended cleanly and the record is complete. A SIGKILL
//!   the run planned (a timeline `agent_crash` or `plant_crash`, or an `encircle inject` crash the
//!   launcher saw on the `fault` service) is no failure; any other death is, restarted or not.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use encircle_runtime::msg::{self, control, fault_kind, fault_source, FaultCommand};
use encircle_runtime::scenario::{FaultKind, Scenario, ScenarioSource, Supervisor, UavSelect};
use encircle_runtime::service::{termination_requested, Domain, FaultTx};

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
    /// With --check: plant ticks allowed to wake more than one period late (a host stall), as a
    /// fraction of its ticks. The misses such a tick causes are plant-late, not the agents'.
    #[arg(long, default_value_t = 0.01)]
    pub max_plant_overrun_rate: f64,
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
    /// Be the far side of a run over a link (`[deploy]`): start the agents of
    /// `deploy.far_agents` and a tunnel that connects to `deploy.connect`, here, and end with
    /// the run. Give the near side's `--run-id`. (With `deploy.start_far`, the near launcher
    /// starts this itself.)
    #[arg(long)]
    pub far: bool,
}

/// What a child process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Monitor,
    Agent(usize),
    /// An agent host: UAVs `a..b` in one process (`[swarm] agents_per_process` > 1).
    Host(usize, usize),
    Plant,
    /// This side's end of the link (`encircle-tunnel`).
    Tunnel,
    /// The far side's launcher (`encircle run --far`), started by the near one.
    FarSide,
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Monitor => write!(f, "monitor"),
            Self::Agent(i) => write!(f, "agent {i}"),
            Self::Host(a, b) => write!(f, "agents {a}..{b}"),
            Self::Plant => write!(f, "plant"),
            Self::Tunnel => write!(f, "tunnel"),
            Self::FarSide => write!(f, "far side"),
        }
    }
}

impl Role {
    /// The contract's `uav` of a process event about this child (none for the monitor).
    fn code(self) -> Option<u32> {
        match self {
            Self::Monitor | Self::Tunnel | Self::FarSide => None,
            Self::Agent(i) => Some(i as u32),
            // A host's events name its first UAV.
            Self::Host(a, _) => Some(a as u32),
            Self::Plant => Some(msg::PLANT),
        }
    }
}

/// A supervised child process, with what it takes to start it again.
struct Proc {
    role: Role,
    args: Vec<String>,
    child: Child,
    status: Option<ExitStatus>,
    restarts: u32,
    /// When a restart is due (wall clock).
    restart_at: Option<Instant>,
    /// SIGKILLs of this process that the fault timeline or an injection announced, not yet seen.
    expected_kills: u32,
    /// The current `status` is such a planned SIGKILL: no failure of the run.
    planned: bool,
}

impl Proc {
    fn start(
        role: Role,
        args: Vec<String>,
        expected_kills: u32,
        spawn: impl Fn(Role, &[String]) -> Result<Child, String>,
    ) -> Result<Self, String> {
        Ok(Self {
            role,
            child: spawn(role, &args)?,
            args,
            status: None,
            restarts: 0,
            restart_at: None,
            expected_kills,
            planned: false,
        })
    }

    /// Whether `status` is a failure of this process. A monitor that reports a broken timing
    /// contract did its job: the launcher reports the contract, not a crash.
    fn failed(&self, status: ExitStatus) -> bool {
        let broken_contract = self.role == Role::Monitor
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

    /// Whether the process ended in a way that fails the run.
    fn failed_run(&self) -> bool {
        self.status.is_some_and(|s| self.failed(s)) && !self.planned
    }
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(sig)) => format!("signal {sig}"),
        _ => "unknown status".into(),
    }
}

/// A process event for the `/fault` record: `kind` is PROCESS_EXIT or PROCESS_RESTART.
fn process_event(kind: u32, uav: u32, param0: f64, pid: u32) -> FaultCommand {
    FaultCommand {
        kind,
        uav,
        params: [param0, f64::from(pid), 0.0, 0.0],
        source: fault_source::LAUNCHER,
        ..FaultCommand::default()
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
    let domain = match crate::common::side_domain(&run_id, &scenario, args.far) {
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
    let out = match launch(&scenario, &domain, &record, &args) {
        Ok(out) => out,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let status = |ok: bool| {
        if ok {
            ExitCode::SUCCESS
        } else {
            ExitCode::FAILURE
        }
    };
    if args.far {
        // The record is the near side's.
        eprintln!(
            "encircle: far side of run {run_id}: {} after {:.1} s",
            if out.clean {
                "ended cleanly"
            } else {
                "ended with errors"
            },
            out.wall.as_secs_f64()
        );
        return status(out.clean);
    }
    if args.no_monitor {
        print_plant_report(&run_id, "no monitor", out.wall, &record);
        return status(out.clean);
    }
    let summary = match out.summary {
        Ok(Some(summary)) => summary,
        // No summary: say why, and print what is known instead.
        missing => {
            let why = match (&missing, out.monitor_died) {
                (_, true) => "the monitor died, so the record stops at its crash".to_string(),
                (Err(e), false) => format!("it cannot be read to the end: {e}"),
                _ => "the recorder did not finish".into(),
            };
            eprintln!(
                "error: the record {} has no /summary: {why}",
                record.display()
            );
            print_plant_report(&run_id, "no summary", out.wall, &record);
            return ExitCode::FAILURE;
        }
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).unwrap_or_default()
        );
    } else {
        print_summary(&summary, out.wall, &record);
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
    status(out.clean && summary.complete)
}

/// Where the plant's own report goes, next to the record.
fn plant_report_path(record: &Path) -> PathBuf {
    record.with_extension("plant.json")
}

/// The one line of a run without a record summary: the plant's own report (the last plant's,
/// after a restart).
fn print_plant_report(run_id: &str, why: &str, wall: Duration, record: &Path) {
    let report = plant_report_path(record);
    let text = std::fs::read_to_string(&report)
        .unwrap_or_else(|_| "none (the plant did not finish)".into());
    println!(
        "run {run_id}: {why}; wall time {:.3} s; plant report {}: {text}",
        wall.as_secs_f64(),
        report.display()
    );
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

/// What [`launch`] found out.
struct Outcome {
    /// The summary read back from the record (`Ok(None)`: no record, or no `/summary` in it).
    summary: Result<Option<Summary>, String>,
    wall: Duration,
    /// Every process ended cleanly, or by a crash the fault timeline or an injection planned.
    clean: bool,
    monitor_died: bool,
}

/// SIGKILLs of each process that the fault timeline plans: `(agents, plant)`.
fn planned_kills(scenario: &Scenario) -> (Vec<u32>, u32) {
    let mut agents = vec![0; scenario.swarm.n];
    let mut plant = 0;
    for f in &scenario.fault {
        match (f.kind, f.uav) {
            (FaultKind::AgentCrash, UavSelect::One(i)) if i < agents.len() => agents[i] += 1,
            (FaultKind::PlantCrash, _) => plant += 1,
            _ => {}
        }
    }
    (agents, plant)
}

/// Starts and supervises the run (see the module doc), and reads the summary back from the
/// record.
fn launch(
    scenario: &Scenario,
    domain: &Domain,
    record: &Path,
    args: &Args,
) -> Result<Outcome, String> {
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
    let attach = PathBuf::from(Domain::root_for(domain.key())).join("scenario.toml");
    std::fs::write(&attach, ScenarioSource::resolved_toml(scenario))
        .map_err(|e| format!("{}: {e}", attach.display()))?;
    let services = domain
        .create_all(&node, scenario.swarm.n)
        .map_err(|e| e.to_string())?;
    let control_tx = domain.control_tx(&node).map_err(|e| e.to_string())?;
    // Process events out; injected crashes in, so that a planned SIGKILL is no failure.
    let fault_tx = domain.fault_tx(&node).map_err(|e| e.to_string())?;
    let fault_rx = domain.fault_rx(&node).map_err(|e| e.to_string())?;

    let exe =
        std::env::current_exe().map_err(|e| format!("cannot find the encircle binary: {e}"))?;
    let split = scenario.deploy.is_split();
    let far = args.far;
    let tunnel_exe = exe.with_file_name("encircle-tunnel");
    if split && !tunnel_exe.exists() {
        return Err(format!(
            "a run over a link needs {} (cargo build --release --workspace builds it)",
            tunnel_exe.display()
        ));
    }
    let far_record = record.with_extension("far.mcap");
    let spawn = |role: Role, args: &[String]| -> Result<Child, String> {
        let mut cmd = match role {
            Role::Tunnel => {
                let mut c = Command::new(&tunnel_exe);
                c.args(args);
                c
            }
            Role::FarSide if !scenario.deploy.netns.is_empty() => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", &scenario.deploy.netns])
                    .arg(&exe)
                    .args(args);
                c
            }
            _ => {
                let mut c = Command::new(&exe);
                c.arg0("encircle").args(args);
                c
            }
        };
        if role != Role::FarSide {
            cmd.arg("--domain")
                .arg(domain.run_id())
                .arg("--scenario")
                .arg(&resolved);
            if far {
                cmd.arg("--far");
            }
        }
        cmd.stdin(Stdio::null());
        // SAFETY: prctl is async-signal-safe; the child dies with the launcher, so no orphans
        // survive a killed run.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        cmd.spawn().map_err(|e| format!("cannot start {role}: {e}"))
    };

    let (agent_kills, plant_kills) = planned_kills(scenario);
    let mut procs = Vec::new();
    let record_arg = record.to_string_lossy().into_owned();
    // The plant's arguments, when it is started later (the near side waits for the far one).
    let mut pending_plant: Option<(Vec<String>, u32)> = None;
    let mut start_all = || -> Result<(), String> {
        let mut monitor = vec!["monitor", "--quiet", "--record", &record_arg];
        let (max_misses, max_rate, max_overruns) = (
            args.max_misses.to_string(),
            args.max_inner_miss_rate.to_string(),
            args.max_plant_overrun_rate.to_string(),
        );
        if args.check {
            monitor.extend([
                "--check",
                "--max-misses",
                &max_misses,
                "--max-inner-miss-rate",
                &max_rate,
                "--max-plant-overrun-rate",
                &max_overruns,
            ]);
        }
        if !args.quiet {
            monitor.push("--progress");
        }
        // The agents of this side.
        let here = |i: usize| scenario.deploy.is_far(i) == far;
        // One state subscriber per agent process of this side, the recorder's, and the tunnel's.
        let agent_procs = if split {
            (0..scenario.swarm.n).filter(|&i| here(i)).count()
        } else {
            scenario
                .swarm
                .n
                .div_ceil(scenario.swarm.agents_per_process.max(1))
        };
        let expect = (agent_procs + usize::from(!args.no_monitor) + usize::from(split)).to_string();
        let plant_report = plant_report_path(record).to_string_lossy().into_owned();
        let plant = [
            "plant",
            "--expect-subscribers",
            &expect,
            "--report",
            &plant_report,
        ];
        let mut children: Vec<(Role, Vec<String>, u32)> = Vec::new();
        if !args.no_monitor && !far {
            children.push((Role::Monitor, owned(&monitor), 0));
        }
        let per = scenario.swarm.agents_per_process;
        if per <= 1 {
            for (i, kills) in agent_kills.iter().enumerate().filter(|(i, _)| here(*i)) {
                let uav = i.to_string();
                children.push((Role::Agent(i), owned(&["agent", "--uav", &uav]), *kills));
            }
        } else {
            // ⌈N/K⌉ agent hosts of K UAVs each (the last one may have fewer).
            let n = scenario.swarm.n;
            for a in (0..n).step_by(per) {
                let b = (a + per).min(n);
                let range = format!("{a}..{b}");
                let kills = agent_kills[a..b].iter().sum();
                children.push((Role::Host(a, b), owned(&["agent", "--uavs", &range]), kills));
            }
        }
        if split {
            children.push((Role::Tunnel, Vec::new(), 0));
        }
        if split && !far && scenario.deploy.start_far {
            let far_args = [
                "run",
                &resolved.to_string_lossy(),
                "--far",
                "--quiet",
                "--run-id",
                domain.run_id(),
                "--record",
                &far_record.to_string_lossy(),
            ]
            .map(String::from)
            .to_vec();
            children.push((Role::FarSide, far_args, 0));
        }
        if split && !far {
            pending_plant = Some((owned(&plant), plant_kills));
        } else if !far {
            children.push((Role::Plant, owned(&plant), plant_kills));
        }
        for (role, args, expected_kills) in children {
            procs.push(Proc::start(role, args, expected_kills, spawn)?);
        }
        Ok(())
    };
    let started_ok = start_all();
    eprintln!(
        "encircle: run {} ({}, {} mode, N = {}, {} s){}: {} processes started",
        domain.run_id(),
        scenario.name,
        scenario.timing.mode.as_str(),
        scenario.swarm.n,
        scenario.timing.duration,
        match (split, far) {
            (false, _) => String::new(),
            (true, false) => format!(
                ", near side of a link on {} (far agents {:?})",
                scenario.deploy.listen, scenario.deploy.far_agents
            ),
            (true, true) => format!(
                ", far side of a link to {}",
                scenario.deploy.connect_endpoint()
            ),
        },
        procs.len()
    );

    let mut clean = started_ok.is_ok();
    if let Err(e) = &started_ok {
        eprintln!("error: {e}");
    }
    let sv = Supervision {
        fault_tx: &fault_tx,
        config: &scenario.supervisor,
        lockstep: domain.is_lockstep(),
        record,
    };
    // The far side: a state reader, to know when the near side's plant is on the link.
    let far_states = if far {
        Some(domain.state_rx(&node, 2).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let far_agents = scenario.deploy.far_agents.len();
    let link_timeout = Duration::from_secs_f64(scenario.deploy.connect_timeout);
    let mut side_ready = false;
    let mut last_state = Instant::now();
    let mut last_ready_sent: Option<Instant> = None;
    let mut seen_state = false;
    // Supervise: report every child that ends, restart what may be restarted, and end everything
    // on Ctrl-C or when the plant has ended for good (the far side: when its agents have).
    let mut interrupted = false;
    let mut monitor_died = false;
    let mut plant_done = started_ok.is_err();
    while !plant_done {
        // First: the children get the terminal's Ctrl-C too, and their ends are no crashes.
        if termination_requested() {
            interrupted = true;
            clean = false;
            eprintln!("encircle: interrupted; ending every process of the run");
            break;
        }
        let mut ended = Vec::new();
        for (i, p) in procs.iter_mut().enumerate() {
            let was = p.status;
            if let (None, Some(s)) = (was, p.poll()) {
                ended.push((i, s));
            }
        }
        // An injection announces a crash before it signals it: those of these deaths are in.
        let _ = fault_rx.poll(|c| {
            side_ready |= c.kind == fault_kind::SIDE_READY;
            note_injected_kill(&mut procs, c)
        });
        if ended.iter().any(|&(i, s)| procs[i].failed(s)) {
            // The dead one's ports go now, so that no lockstep publisher waits on its buffers.
            domain.remove_dead_nodes(&node);
        }
        for (i, s) in ended {
            let p = &mut procs[i];
            if !p.failed(s) {
                // The plant completed the run; the others end on its last sample: no news.
                plant_done |= p.role == Role::Plant;
                continue;
            }
            clean &= sv.died(p, s);
            monitor_died |= p.role == Role::Monitor;
            // A plant, a tunnel or the far side that is not restarted ends the run.
            plant_done |= matches!(p.role, Role::Plant | Role::Tunnel | Role::FarSide)
                && p.restart_at.is_none();
        }
        for p in procs.iter_mut() {
            if !plant_done && p.restart_at.is_some_and(|at| Instant::now() >= at) {
                if let Err(e) = sv.restart(p, spawn) {
                    eprintln!("error: {e}");
                    clean = false;
                    plant_done |= p.role == Role::Plant;
                }
            }
        }
        // The near side: the plant starts once the far side is up, across the link.
        if let Some((plant_args, kills)) = pending_plant.take_if(|_| side_ready) {
            match Proc::start(Role::Plant, plant_args, kills, spawn) {
                Ok(p) => {
                    eprintln!("encircle: the far side is up across the link; plant started");
                    procs.push(p);
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    clean = false;
                    plant_done = true;
                }
            }
        } else if pending_plant.is_some() && started.elapsed() > link_timeout {
            eprintln!(
                "error: the far side did not come up across the link within {} s (deploy.connect_timeout): \
                 is it started (encircle run --far, or deploy.start_far), and does deploy.connect reach {}?",
                link_timeout.as_secs_f64(),
                scenario.deploy.listen
            );
            clean = false;
            plant_done = true;
        }
        // The far side: say it is up until the plant's first state arrives; end with its agents.
        if let Some(rx) = &far_states {
            if matches!(rx.latest(), Ok(Some(_))) {
                seen_state = true;
                last_state = Instant::now();
            }
            let subscribed = domain.state_subscribers(&node).unwrap_or(0);
            // Its agents, this reader and the tunnel's relay.
            if !seen_state
                && subscribed >= far_agents + 2
                && last_ready_sent.is_none_or(|t| t.elapsed() > Duration::from_millis(200))
            {
                last_ready_sent = Some(Instant::now());
                let ready = FaultCommand {
                    kind: fault_kind::SIDE_READY,
                    uav: msg::NO_UAV,
                    params: [far_agents as f64, 0.0, 0.0, 0.0],
                    source: fault_source::LAUNCHER,
                    ..FaultCommand::default()
                };
                let _ = fault_tx.send(&ready);
            }
            let agents_done = procs
                .iter_mut()
                .filter(|p| matches!(p.role, Role::Agent(_)))
                .all(|p| p.poll().is_some() && p.restart_at.is_none());
            if agents_done {
                plant_done = true;
            } else if last_state.elapsed() > link_timeout {
                eprintln!(
                    "error: no state from the near side for {} s (deploy.connect_timeout): {}",
                    link_timeout.as_secs_f64(),
                    if seen_state {
                        "the link or the near side is gone; ending the far side"
                    } else {
                        "is the near side up, and does deploy.connect reach it?"
                    }
                );
                clean = false;
                plant_done = true;
                let _ = control_tx.send(control::SHUTDOWN);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // The agents and the recorder end on the plant's last sample; a SHUTDOWN covers the rest.
    if interrupted
        || procs
            .iter_mut()
            .any(|p| p.role == Role::Plant && p.poll().is_some_and(|s| !s.success()))
    {
        let _ = control_tx.send(control::SHUTDOWN);
    }
    let grace = Duration::from_secs(if interrupted { 3 } else { 10 });
    // This side first, then the far side (its end crosses the link), then the tunnel. The far
    // agents end on the plant's last sample; should the link have lost it, the SHUTDOWN sent once
    // this side is done crosses it too.
    let here = |p: &Proc| !matches!(p.role, Role::Tunnel | Role::FarSide);
    let mut ended_in_grace = wait_all(&mut procs, grace, here);
    if split && !far {
        let _ = control_tx.send(control::SHUTDOWN);
    }
    ended_in_grace &= wait_all(&mut procs, grace, |p| p.role != Role::Tunnel);
    for p in procs
        .iter_mut()
        .filter(|p| p.role == Role::Tunnel && p.status.is_none())
    {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe { libc::kill(p.child.id() as i32, libc::SIGTERM) };
    }
    ended_in_grace &= wait_all(&mut procs, Duration::from_secs(3), |_| true);
    if !ended_in_grace {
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
        if !wait_all(&mut procs, Duration::from_secs(3), |_| true) {
            for p in procs.iter_mut().filter(|p| p.status.is_none()) {
                eprintln!("encircle: {} (pid {}) killed", p.role, p.child.id());
                let _ = p.child.kill();
                let _ = p.child.wait();
            }
        }
        clean = false;
    }
    clean &= !procs.iter().any(Proc::failed_run);
    drop((control_tx, fault_tx, fault_rx, far_states, services, node));
    Domain::remove_files(domain.key());
    let wall = started.elapsed();
    let summary = if record.exists() && !args.no_monitor && !far {
        read_summary(record).map_err(|e| e.to_string())
    } else {
        Ok(None)
    };
    Ok(Outcome {
        summary,
        wall,
        clean: clean && !interrupted,
        monitor_died,
    })
}

fn owned(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

/// Counts an injected crash (`encircle inject agent_crash | plant_crash`) as planned.
fn note_injected_kill(procs: &mut [Proc], c: &FaultCommand) {
    let i = c.uav as usize;
    let hits = |role: Role| match (c.kind, role) {
        (fault_kind::AGENT_CRASH, Role::Agent(j)) => i == j,
        (fault_kind::AGENT_CRASH, Role::Host(a, b)) => (a..b).contains(&i),
        (fault_kind::PLANT_CRASH, Role::Plant) => true,
        _ => false,
    };
    if c.source == fault_source::INJECT {
        if let Some(p) = procs.iter_mut().find(|p| hits(p.role)) {
            p.expected_kills += 1;
        }
    }
}

/// What the supervisor needs when a child dies or restarts.
struct Supervision<'a> {
    fault_tx: &'a FaultTx,
    config: &'a Supervisor,
    lockstep: bool,
    record: &'a Path,
}

impl Supervision<'_> {
    /// A child died (`status` is a failure): report it, in the log and on the `fault` service,
    /// and schedule its restart if it may have one. Returns false if the death fails the run.
    fn died(&self, p: &mut Proc, status: ExitStatus) -> bool {
        let pid = p.child.id();
        p.planned = status.signal() == Some(libc::SIGKILL) && p.expected_kills > 0;
        p.expected_kills -= u32::from(p.planned);
        eprintln!(
            "encircle: {} (pid {pid}) died: {}{}",
            p.role,
            describe(status),
            if p.planned { " (a planned fault)" } else { "" }
        );
        if let Some(uav) = p.role.code() {
            let code = status
                .signal()
                .map_or(-f64::from(status.code().unwrap_or(0)), f64::from);
            let event = process_event(fault_kind::PROCESS_EXIT, uav, code, pid);
            if let Err(e) = self.fault_tx.send(&event) {
                eprintln!("encircle: cannot publish the death of {}: {e}", p.role);
            }
        }
        let c = self.config;
        let can_restart = c.restart && p.restarts < c.max_restarts;
        match p.role {
            Role::Monitor => eprintln!(
                "encircle: the record {} stops here; the swarm flies on without a recorder",
                self.record.display()
            ),
            Role::FarSide => {
                eprintln!("encircle: the far side of the link is gone, and its agents with it")
            }
            Role::Tunnel if !can_restart => {
                eprintln!("encircle: this side's end of the link is gone: the run ends")
            }
            Role::Plant if self.lockstep => {
                eprintln!("encircle: a lockstep run cannot go on without its plant: the run ends")
            }
            _ if can_restart => {
                p.restart_at = Some(Instant::now() + Duration::from_secs_f64(c.restart_delay));
                eprintln!(
                    "encircle: restarting {} in {} s (restart {} of {})",
                    p.role,
                    c.restart_delay,
                    p.restarts + 1,
                    c.max_restarts
                );
            }
            Role::Plant if c.restart => {
                eprintln!("encircle: the plant has used all its restarts: the run ends")
            }
            Role::Plant => eprintln!(
                "encircle: the run ends without its plant ([supervisor] restart = true restarts it)"
            ),
            Role::Agent(_) | Role::Host(..) if c.restart => {
                eprintln!(
                    "encircle: {} has used all its restarts: it stays down",
                    p.role
                )
            }
            Role::Agent(_) | Role::Host(..) | Role::Tunnel => {}
        }
        p.planned
    }

    /// Starts `p` again with its arguments (a plant with `--resume`), and reports it.
    fn restart(
        &self,
        p: &mut Proc,
        spawn: impl Fn(Role, &[String]) -> Result<Child, String>,
    ) -> Result<(), String> {
        p.restart_at = None;
        p.restarts += 1;
        if p.role == Role::Plant && !p.args.iter().any(|a| a == "--resume") {
            p.args.push("--resume".into());
        }
        p.child = spawn(p.role, &p.args)?;
        (p.status, p.planned) = (None, false);
        let pid = p.child.id();
        eprintln!("encircle: {} restarted (pid {pid})", p.role);
        let uav = p.role.code().unwrap_or(msg::NO_UAV);
        let event = process_event(fault_kind::PROCESS_RESTART, uav, 0.0, pid);
        if let Err(e) = self.fault_tx.send(&event) {
            eprintln!("encircle: cannot publish the restart of {}: {e}", p.role);
        }
        Ok(())
    }
}

/// Waits up to `limit` for every process that `which` selects to end; true if they all did.
fn wait_all(procs: &mut [Proc], limit: Duration, which: impl Fn(&Proc) -> bool) -> bool {
    let deadline = Instant::now() + limit;
    loop {
        let mut all = true;
        for p in procs.iter_mut().filter(|p| which(p)) {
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
    crate::report::print_faults(s);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeline_crashes_are_planned_kills() {
        let text = "[swarm]\nn = 3\n[timing]\nmode = \"realtime\"\nduration = 30.0\n\
                    [[fault]]\nat = 5.0\nuav = 1\nkind = \"agent_crash\"\n\
                    [[fault]]\nat = 6.0\nuav = 1\nkind = \"agent_stall\"\nduration = 1.0\n\
                    [[fault]]\nat = 8.0\nkind = \"plant_crash\"\n";
        let s = ScenarioSource::from_str("t.toml", text)
            .unwrap()
            .load()
            .unwrap();
        assert_eq!(planned_kills(&s), (vec![0, 1, 0], 1));
        let c = process_event(fault_kind::PROCESS_EXIT, msg::PLANT, 9.0, 42);
        assert_eq!(
            (c.params[0], c.params[1], c.source),
            (9.0, 42.0, fault_source::LAUNCHER)
        );
    }
}
