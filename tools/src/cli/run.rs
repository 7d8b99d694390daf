//! `encircle run [SCENARIO]`: the main job. It validates the scenario, hands it to the launcher
//! ([`crate::launch`]), which starts and supervises the recorder, the agents and the plant as child
//! processes, and prints the summary read back from the record.
//!
//! Exit status: 0 only if every process ended cleanly and the record is complete; 2 for bad
//! input (nothing started); 4 (with `--check`) if the timing contract did not hold; 1 otherwise.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use encircle_runtime::scenario::{Scenario, ScenarioSource};
use encircle_runtime::service::Domain;

use crate::launch::{self, plant_report_path, Outcome, Side};
use encircle_tools::load_scenario;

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
    /// The timing contract, forwarded to the monitor.
    #[command(flatten)]
    pub contract: encircle_monitor::ContractArgs,
    /// The live view in Foxglove, forwarded to the monitor.
    #[command(flatten)]
    pub live: encircle_monitor::LiveArgs,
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
    #[arg(long, conflicts_with_all = ["check", "foxglove"])]
    pub no_monitor: bool,
    /// Be host NAME of a run over hosts (`[[deploy.host]]`): start the agents it lists and a
    /// tunnel that connects to the plant's host, here, and end with the run; give the plant
    /// host's `--run-id`. Of the plant's host: run it alone, the other hosts being started
    /// elsewhere. (With `deploy.start_far`, the plant's launcher starts every host itself.)
    #[arg(long)]
    pub host: Option<String>,
    /// Be the two-side form's far host (`--host far`).
    #[arg(long, conflicts_with = "host")]
    pub far: bool,
    /// The plant is the bench's own (`plant.external = true`): start every other process, print
    /// what it must connect to, and wait `timing.startup_timeout` for it (docs/PROTOCOL.md).
    #[arg(long)]
    pub external_plant: bool,
    /// UAV I's agent is the bench's own (adds I to `swarm.external_agents`); repeatable.
    #[arg(long = "external-agent", value_name = "I")]
    pub external_agents: Vec<usize>,
}

/// A run, resolved from the command line before anything starts.
struct Resolved {
    scenario: Scenario,
    domain: Domain,
    side: Side,
    options: launch::Options,
}

pub fn main(args: Args) -> ExitCode {
    let run = match resolve(&args) {
        Ok(Some(run)) => run,
        Ok(None) => return ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let out = match launch::launch(
        &run.scenario,
        &run.domain,
        &run.side,
        &run.options,
        summary::EXIT_CONTRACT_BROKEN,
    ) {
        Ok(out) => out,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let (run_id, record) = (run.domain.run_id(), &run.options.record);
    if let (true, Some(link)) = (run.side.is_far(), run.side.link()) {
        // The record is the plant host's.
        eprintln!(
            "encircle: host {} of run {run_id}: {} after {:.1} s",
            link.name,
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
        print_plant_report(run_id, "no monitor", out.wall, record);
        return status(out.clean);
    }
    summary::print(&args, &out, run_id, record)
}

fn status(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// Validates everything before anything starts: the scenario with its overrides, the run id and
/// its domain, the record's path. `None`: `--print-scenario` printed it, and there is no run.
fn resolve(args: &Args) -> Result<Option<Resolved>, String> {
    let mut sets = Vec::new();
    if let Some(m) = &args.mode {
        sets.push(format!("timing.mode={m}"));
    }
    if let Some(d) = args.duration {
        sets.push(format!("timing.duration={d}"));
    }
    if args.external_plant {
        sets.push("plant.external=true".into());
    }
    sets.extend(args.set.iter().cloned());
    let external = external_agents_set(args, &sets)?;
    sets.extend(external);
    let scenario = load_scenario(args.scenario.as_ref(), &sets).map_err(|e| e.to_string())?;
    if args.print_scenario {
        print!("{}", ScenarioSource::resolved_toml(&scenario));
        return Ok(None);
    }
    if scenario.plant.fmu.is_some() {
        // The FMU, its map and parameters, checked on one instance before anything starts.
        encircle_fmu::FmuVehicles::with_count(&scenario, 1).map_err(|e| e.to_string())?;
    }
    let run_id = (args.run_id.clone()).unwrap_or_else(|| default_run_id(&scenario));
    let host = match (&args.host, args.far) {
        (Some(h), _) => Some(h.as_str()),
        (None, true) => Some(encircle_runtime::deploy::FAR),
        (None, false) => None,
    };
    let side = Side::of(&scenario, host)?;
    if side.is_far() && args.run_id.is_none() {
        return Err("--host of another host needs the plant host's --run-id".into());
    }
    let domain =
        encircle_tools::join::side_domain(&run_id, &scenario, host).map_err(|e| e.to_string())?;
    let record = (args.record.clone())
        .or_else(|| {
            (!scenario.record.path.is_empty()).then(|| PathBuf::from(&scenario.record.path))
        })
        .unwrap_or_else(|| PathBuf::from(format!("runs/{run_id}.mcap")));
    let options = launch::Options {
        run_id,
        resolved: launch::resolved_path(&record),
        record,
        contract: [args.contract.argv(), args.live.argv()].concat(),
        quiet: args.quiet,
        no_monitor: args.no_monitor,
    };
    Ok(Some(Resolved {
        side,
        scenario,
        domain,
        options,
    }))
}

/// `--external-agent I…` as a `swarm.external_agents` override that keeps the scenario's own
/// list (and any `--set` of it): the list is loaded first, then extended.
fn external_agents_set(args: &Args, sets: &[String]) -> Result<Option<String>, String> {
    if args.external_agents.is_empty() {
        return Ok(None);
    }
    let base = load_scenario(args.scenario.as_ref(), sets).map_err(|e| e.to_string())?;
    let mut all = base.swarm.external_agents;
    all.extend(
        args.external_agents
            .iter()
            .filter(|i| !all.contains(i))
            .collect::<Vec<_>>(),
    );
    let list: Vec<String> = all.iter().map(usize::to_string).collect();
    Ok(Some(format!("swarm.external_agents=[{}]", list.join(", "))))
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

/// The summary read back from the record, printed. Every use of the record, monitor and metrics
/// modules by `encircle run` is here.
mod summary {
    use std::path::Path;
    use std::process::ExitCode;
    use std::time::Duration;

    pub use encircle_monitor::EXIT_CONTRACT_BROKEN;
    use encircle_record::{read_summary, Summary};

    use super::{print_plant_report, status, Args, Outcome};

    /// Prints the run's summary (or what is known without one), its plots if asked, and gives the
    /// exit status.
    pub fn print(args: &Args, out: &Outcome, run_id: &str, record: &Path) -> ExitCode {
        let read = if record.exists() {
            read_summary(record).map_err(|e| e.to_string())
        } else {
            Ok(None)
        };
        let summary = match read {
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
                print_plant_report(run_id, "no summary", out.wall, record);
                return ExitCode::FAILURE;
            }
        };
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&summary).unwrap_or_default()
            );
        } else {
            table(&summary, out.wall, record);
        }
        if args.plots {
            match crate::report::plots_of(record) {
                Ok(paths) => paths.iter().for_each(|p| println!("plot: {}", p.display())),
                Err(e) => eprintln!("error: plots: {e}"),
            }
        }
        for w in &summary.warnings {
            eprintln!("warning: {w}");
        }
        if args.contract.check && !summary.violations.is_empty() {
            eprintln!("encircle: the timing contract did not hold:");
            for v in &summary.violations {
                eprintln!("  {v}");
            }
            return ExitCode::from(EXIT_CONTRACT_BROKEN);
        }
        status(out.clean && summary.complete)
    }

    fn table(s: &Summary, wall: Duration, record: &Path) {
        println!(
            "run {}: {} ({} mode), N = {}, {:.1} s simulated{}",
            s.run_id,
            s.scenario,
            s.mode,
            s.n,
            s.sim_time_s,
            if s.complete { "" } else { " (INCOMPLETE)" }
        );
        if let Some(line) = encircle_record::metrics::start_line(s.tactic_started_s) {
            println!("{line}");
        }
        for line in encircle_record::metrics::control_table(&s.uavs, s.gaps_settle_s) {
            println!("{line}");
        }
        for line in encircle_record::metrics::separation_table(&s.separation) {
            println!("{line}");
        }
        crate::report::print_faults(s);
        for line in crate::report::expect_lines(&s.expectations) {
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
        for (line, _) in encircle_record::table::table(&s.timing, &[]) {
            println!("{line}");
        }
        for line in encircle_record::table::host_table(&s.hosts) {
            println!("{line}");
        }
        if s.lost_state_samples > 0 || s.lost_setpoints > 0 || s.failsafe_ticks > 0 {
            println!(
                "lost state samples: {}, lost setpoints: {}, UAV-ticks in failsafe: {}",
                s.lost_state_samples, s.lost_setpoints, s.failsafe_ticks
            );
        }
        println!(
            "wall time: {:.3} s for the simulation ({:.3} s in all, with start-up)",
            s.wall_time_s,
            wall.as_secs_f64()
        );
        println!("record: {}", record.display());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        run: Args,
    }

    #[test]
    fn contract_flags_reach_the_recorder_only_with_check() {
        let off = Cli::parse_from(["run"]).run.contract.argv();
        assert!(off.is_empty());
        let on = Cli::parse_from(["run", "--check", "--max-misses", "3"])
            .run
            .contract
            .argv();
        assert_eq!(
            on,
            [
                "--check",
                "--max-misses",
                "3",
                "--max-inner-miss-rate",
                "0.001",
                "--max-plant-overrun-rate",
                "0.01"
            ]
        );
        assert!(Cli::try_parse_from(["run", "--check", "--no-monitor"]).is_err());
        let live = Cli::parse_from(["run", "--foxglove=127.0.0.1:9001"])
            .run
            .live;
        assert_eq!(live.argv(), ["--foxglove=127.0.0.1:9001"]);
        // The flag alone does not swallow the scenario after it.
        let run = Cli::parse_from(["run", "--foxglove", "scenarios/four-uavs.toml"]).run;
        assert_eq!(run.live.foxglove, Some("127.0.0.1:8765".parse().unwrap()));
        assert_eq!(
            run.scenario.as_deref(),
            Some(std::path::Path::new("scenarios/four-uavs.toml"))
        );
        assert!(Cli::try_parse_from(["run", "--foxglove", "--no-monitor"]).is_err());
    }
}
