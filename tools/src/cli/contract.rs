//! `encircle contract [SCENARIO]`: the transport contract of this build, for a bench that joins a
//! run from C, C++ or Python: the payloads' layouts, the constants, and every service with the
//! parameters of that scenario's run. As text, `--json`, `--markdown` (the tables of
//! docs/PROTOCOL.md) or `--c-header` (`include/encircle.h`); `--check` looks at a running run's
//! services instead.
//!
//! Exit status: 0; 2 for bad input; 1 when `--check` finds a service missing or different.

use std::path::PathBuf;
use std::process::ExitCode;

use encircle_runtime::contract::{self, Contract, ServiceEntry, ServiceKind};
use encircle_runtime::msg::MAX_UAVS;
use encircle_runtime::scenario::{Mode, Scenario};
use encircle_tools::join::{bad_input, side_domain};
use encircle_tools::load_scenario;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file of the run (default: the built-in paper LMPC case).
    pub scenario: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Name the services for this run, and give its domain's files (prefix and root).
    #[arg(long)]
    pub run_id: Option<String>,
    /// The run's mode (default: the scenario's `timing.mode`).
    #[arg(long, value_parser = ["realtime", "lockstep"])]
    pub mode: Option<String>,
    /// The swarm size (default: the scenario's `swarm.n`).
    #[arg(long)]
    pub n: Option<usize>,
    /// The domain of this host of a run over hosts (`[[deploy.host]]`).
    #[arg(long, requires = "run_id")]
    pub host: Option<String>,
    /// The two-side form's far host's domain (`--host far`).
    #[arg(long, requires = "run_id", conflicts_with = "host")]
    pub far: bool,
    /// Print JSON.
    #[arg(long, group = "format")]
    pub json: bool,
    /// Print the Markdown tables of docs/PROTOCOL.md.
    #[arg(long, group = "format")]
    pub markdown: bool,
    /// Print the C header (`include/encircle.h`).
    #[arg(long, group = "format")]
    pub c_header: bool,
    /// Check that every service of the running run `--run-id` exists with this build's
    /// parameters; say what is missing or differs.
    #[arg(long, group = "format", requires = "run_id")]
    pub check: bool,
}

/// The scenario with `--mode` and `--n` applied.
fn scenario(args: &Args) -> Result<Scenario, String> {
    let mut sets: Vec<String> = args
        .mode
        .iter()
        .map(|m| format!("timing.mode={m}"))
        .collect();
    sets.extend(args.set.iter().cloned());
    let mut scenario = load_scenario(args.scenario.as_ref(), &sets).map_err(|e| e.to_string())?;
    if let Some(n) = args.n {
        if !(1..=MAX_UAVS).contains(&n) {
            return Err(format!("--n {n}: a swarm has 1 to {MAX_UAVS} UAVs"));
        }
        scenario.swarm.n = n;
    }
    Ok(scenario)
}

/// The contract of the run the arguments describe, and its domain when a run id is given.
fn resolve(args: &Args) -> Result<(Contract, Option<encircle_runtime::service::Domain>), String> {
    let scenario = scenario(args)?;
    let lockstep = scenario.timing.mode == Mode::Lockstep;
    let shape = contract::RunShape::new(scenario.swarm.n, lockstep, scenario.deploy.is_split())
        .with_batch(scenario.swarm.agents_per_process);
    let Some(id) = &args.run_id else {
        return Ok((Contract::new(None, shape), None));
    };
    let host = match (&args.host, args.far) {
        (Some(h), _) => Some(h.as_str()),
        (None, true) => Some(encircle_runtime::deploy::FAR),
        (None, false) => None,
    };
    let domain = side_domain(id, &scenario, host).map_err(|e| e.to_string())?;
    let mut c = Contract::new(Some(id), domain.shape());
    c.domain = Some(domain.files());
    Ok((c, Some(domain)))
}

pub fn main(args: Args) -> ExitCode {
    let (contract, domain) = match resolve(&args) {
        Ok(r) => r,
        Err(e) => return bad_input(e),
    };
    if args.check {
        return domain.map_or(ExitCode::from(2), |d| check(&d));
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&contract).unwrap_or_default()
        );
    } else if args.markdown {
        print!("{}", contract::markdown(contract.shape));
    } else if args.c_header {
        print!("{}", contract::c_header());
    } else {
        print!("{}", text(&contract));
    }
    ExitCode::SUCCESS
}

/// `--check`: every problem on a line of its own.
fn check(domain: &encircle_runtime::service::Domain) -> ExitCode {
    let problems = domain.check_services();
    if problems.is_empty() {
        println!(
            "run {}: every service exists with the parameters of this build (N = {})",
            domain.run_id(),
            domain.shape().n
        );
        return ExitCode::SUCCESS;
    }
    for p in &problems {
        eprintln!("error: {p}");
    }
    ExitCode::FAILURE
}

/// The contract for a reader: one line per payload field, constant and service.
fn text(c: &Contract) -> String {
    let mut out = format!("encircle {} transport contract\n", c.version);
    if let (Some(id), Some(d)) = (&c.run_id, &c.domain) {
        out += &format!(
            "run {id} of uid {}: file prefix {}, root {} (domain id {} in the runtime root {}, \
             private to that user)\n",
            d.uid, d.prefix, d.root, d.id, d.runtime_root
        );
    }
    for p in &c.payloads {
        out += &format!(
            "\n{} ({}): {} bytes, align {}\n",
            p.name, p.type_name, p.size, p.align
        );
        for f in &p.fields {
            let ty = if f.count == 1 {
                f.ty.name().to_string()
            } else {
                format!("{}[{}]", f.ty.name(), f.count)
            };
            out += &format!("  {:>6}  {:<18} {ty}\n", f.offset, f.name);
        }
    }
    out += "\nconstants:";
    for (name, v) in &c.constants.0 {
        out += &format!(" {name}={}", serde_json::to_string(v).unwrap_or_default());
    }
    for (group, values) in &c.flags.0 {
        out += &format!("\nflags {group}:");
        values
            .0
            .iter()
            .for_each(|(n, v)| out += &format!(" {n}={v}"));
    }
    for (name, values) in &c.enums.0 {
        out += &format!("\nenum {name}:");
        values
            .0
            .iter()
            .for_each(|(n, v)| out += &format!(" {n}={v}"));
    }
    let s = c.shape;
    out += &format!(
        "\n\nservices (N = {}, {}, {}):\n",
        s.n,
        if s.lockstep { "lockstep" } else { "realtime" },
        if s.bridged {
            "over a link"
        } else {
            "on one host"
        }
    );
    c.services.iter().for_each(|e| out += &service_line(e));
    out
}

fn service_line(s: &ServiceEntry) -> String {
    let count = if s.count > 1 {
        format!(" (×{})", s.count)
    } else {
        String::new()
    };
    match &s.kind {
        ServiceKind::PublishSubscribe { params: p, .. } => format!(
            "  {}{count}  publish-subscribe {}: publishers {}, subscribers {}, nodes {}, \
             buffer {}, borrowed {}, history {}, safe overflow {}\n",
            s.name,
            s.kind.carries().unwrap_or_default(),
            p.max_publishers,
            p.max_subscribers,
            p.max_nodes,
            p.subscriber_max_buffer_size,
            p.subscriber_max_borrowed_samples,
            p.history_size,
            if p.safe_overflow { "on" } else { "off" }
        ),
        ServiceKind::Event {
            params: p,
            event_ids,
        } => format!(
            "  {}  event: notifiers {}, listeners {}, nodes {}, max event id {} ({event_ids})\n",
            s.name, p.max_notifiers, p.max_listeners, p.max_nodes, p.event_id_max_value
        ),
    }
}
