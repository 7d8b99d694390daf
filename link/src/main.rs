//! `encircle-tunnel`: one side's end of the link between the two iceoryx2 domains of a run over
//! `[deploy]` (docs/ARCHITECTURE.md §8). It is iceoryx2's own Zenoh tunnel (`iceoryx2-link` over the Zenoh
//! carrier), used as a library rather than as the `iox2-link-tunnel-zenoh` binary, so that it:
//! - joins the side's domain with the run's own iceoryx2 configuration (prefix and root), which
//!   the binary can only take from a config file;
//! - bridges the run's services only (`encircle/<run id>/…`);
//! - wakes on what its side publishes (the state and setpoint events) and on the peer's frames,
//!   instead of polling, and runs discovery rarely (see [`DISCOVERY_LATER`]);
//! - applies the run's `link_cut` faults and reports them, and ends on the launcher's SIGTERM;
//! - is built and pinned with the workspace (`Cargo.lock`), not installed separately.
//!
//! `encircle run` starts one tunnel per side and supervises it. The near side's tunnel listens on
//! `deploy.listen`; the far side's connects to `deploy.connect` (default: the same), retrying
//! every 0.1–1 s. Scouting is off: a tunnel talks only to the peer it is given.
//!
//! A `link_cut` (the scenario's timeline, in the plant's sim time; or `encircle inject
//! link_cut`, from now) makes the near tunnel carry nothing, either way, for its duration, as a
//! broken connection would: the peer's frames queue in its inbox and its side's samples in its
//! subscriber, and flow (late) once the link is back. It publishes `link_down` and `link_up` on
//! its side's `lifecycle` service, for the record.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{fault_source, FaultKind, Lifecycle};
use encircle_runtime::paths::RunDir;
use encircle_runtime::scenario::{Scenario, ScenarioSource};
use encircle_runtime::service::{
    termination_requested, Domain, FaultRx, LifecycleTx, RunNode, Svc,
};
use iceoryx2::prelude::*;
use iceoryx2::service::service_name::ServiceName;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;

/// How often the tunnel wakes without news, to check its faults and to look for new services.
const INTERVAL: Duration = Duration::from_millis(100);
/// Discovery lists every service of the domain and every offer of the peer, which takes
/// milliseconds and holds up the samples waiting behind it: it runs every 100 ms while the run
/// starts (its services appear, and the peer's offers arrive), then every 2 s (a restarted process
/// reuses the services the launcher keeps; the peer's offers may come back after a broken link).
const DISCOVERY_EARLY: Duration = Duration::from_millis(100);
const DISCOVERY_LATER: Duration = Duration::from_secs(2);
const EARLY: Duration = Duration::from_secs(5);

#[derive(Parser, Debug)]
#[command(
    name = "encircle-tunnel",
    version,
    about = "One side's end of the Zenoh link of a run over [deploy] (started by encircle run)"
)]
struct Args {
    /// The run id whose domain to join.
    #[arg(long)]
    domain: String,
    /// The resolved scenario file of the run.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Be the far side's end (connect), not the near side's (listen).
    #[arg(long)]
    far: bool,
}

/// A cut of the link, in the wall clock (CLOCK_MONOTONIC, ns).
#[derive(Debug, Clone, Copy)]
struct Cut {
    from_ns: u64,
    until_ns: u64,
    /// Sim time of its start, for the record.
    at_sim_ns: u64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    let scenario = match load(&args) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args, &scenario) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: tunnel ({}): {e}", side(args.far));
            ExitCode::FAILURE
        }
    }
}

fn side(far: bool) -> &'static str {
    if far {
        "far side"
    } else {
        "near side"
    }
}

fn load(args: &Args) -> Result<Scenario, String> {
    let mut source = match &args.scenario {
        Some(p) => ScenarioSource::from_file(p).map_err(|e| e.to_string())?,
        None => ScenarioSource::builtin(),
    };
    for s in &args.set {
        source.set(s).map_err(|e| e.to_string())?;
    }
    let scenario = source.load().map_err(|e| e.to_string())?;
    if !scenario.deploy.is_split() {
        return Err("the scenario has no link: deploy.far_agents is empty".into());
    }
    Ok(scenario)
}

/// The Zenoh session's configuration: a peer that listens (near) or connects (far) on the one
/// endpoint of the scenario, with scouting off, and quick reconnection after a broken link.
fn zenoh_config(scenario: &Scenario, far: bool) -> Result<zenoh::Config, String> {
    let d = &scenario.deploy;
    let quoted = |ep: &str| serde_quote(ep);
    let (listen, connect) = if far {
        (String::new(), quoted(d.connect_endpoint()))
    } else {
        (quoted(&d.listen), String::new())
    };
    let json = format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: [{listen}], timeout_ms: 0 }},
  connect: {{
    endpoints: [{connect}],
    timeout_ms: 0,
    exit_on_failure: false,
    retry: {{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }},
  }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }}, delay: 0 }},
}}"#
    );
    zenoh::Config::from_json5(&json).map_err(|e| format!("the Zenoh configuration: {e}"))
}

/// `s` as a JSON string.
fn serde_quote(s: &str) -> String {
    let escaped: String = s
        .chars()
        .flat_map(|c| match c {
            '"' | '\\' => vec!['\\', c],
            c => vec![c],
        })
        .collect();
    format!("\"{escaped}\"")
}

/// The tunnel of one side: the link, and what it holds.
type TunnelLink = Link<Svc, Tunnel<ZenohCarrier>>;

fn run(args: &Args, scenario: &Scenario) -> Result<(), String> {
    let far = args.far;
    let domain = Domain::new(&args.domain, scenario.swarm.n, false)
        .and_then(|d| d.batched(scenario.swarm.agents_per_process).bridged(far))
        .map_err(|e| e.to_string())?;
    let node = domain
        .join(if far { "tunnel-far" } else { "tunnel-near" })
        .map_err(|e| e.to_string())?;
    let wake = domain.wake_listeners(&node).map_err(|e| e.to_string())?;
    // Only the near side's tunnel cuts the link, and reports it.
    let mut cuts = if far {
        None
    } else {
        Some(Cuts::new(&domain, &node, scenario)?)
    };
    let carrier = ZenohCarrier::create(zenoh_config(scenario, far)?)
        .map_err(|e| format!("cannot open the Zenoh session: {e:?}"))?;
    let prefix = domain.service_prefix();
    let mut link = Link::new(node, Tunnel::new(carrier, domain.config()))
        .with_filter(move |name: &ServiceName| name.as_str().starts_with(&prefix));
    let link_wake = link
        .listener()
        .map_err(|e| format!("cannot create the tunnel's wake-up: {e:?}"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Svc>()
        .map_err(|e| format!("cannot create the wait set: {e:?}"))?;
    let wait_err = |e: &dyn std::fmt::Debug| format!("cannot attach to the wait set: {e:?}");
    let _interval = waitset
        .attach_interval(INTERVAL)
        .map_err(|e| wait_err(&e))?;
    let _peer = waitset
        .attach_notification(&link_wake)
        .map_err(|e| wait_err(&e))?;
    let _local: Vec<_> = wake
        .iter()
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<_, _>>()
        .map_err(|e| wait_err(&e))?;
    tracing::info!(
        run = %domain.run_id(),
        side = side(far),
        endpoint = if far { scenario.deploy.connect_endpoint() } else { &scenario.deploy.listen },
        "tunnel up"
    );
    let mut relay = Relay::new(monotonic_ns());
    let result = waitset.wait_and_process(|_| {
        for l in &wake {
            let _ = l.try_wait(|_| {});
        }
        let _ = link_wake.try_wait(|_| {});
        let now = monotonic_ns();
        if cuts.as_mut().is_some_and(|c| c.is_cut(now)) {
            return CallbackProgression::Continue;
        }
        relay.round(&mut link, now);
        if termination_requested() {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    relay.log(far);
    result
        .map(|_| ())
        .map_err(|e| format!("the wait set failed: {e:?}"))
}

/// The near side's cuts of the link: the scenario's `link_cut` timeline (in the plant's sim time)
/// and the live injections, each reported as `link_down` and `link_up` on the side's
/// `lifecycle` service.
struct Cuts {
    dir: RunDir,
    events: LifecycleTx,
    faults: FaultRx,
    /// The timeline's cuts, (at, duration) in sim ns, by onset.
    timeline: Vec<(u64, u64)>,
    next: usize,
    cut: Option<Cut>,
    /// The plant's epoch, once it has written it.
    epoch: Option<u64>,
}

impl Cuts {
    fn new(domain: &Domain, node: &RunNode, scenario: &Scenario) -> Result<Self, String> {
        let timeline: Vec<(u64, u64)> = scenario
            .fault
            .iter()
            .filter(|f| f.kind == FaultKind::LinkCut)
            .map(|f| ((f.at * 1e9) as u64, (f.duration * 1e9) as u64))
            .collect();
        Ok(Self {
            dir: domain.run_dir(),
            events: domain.lifecycle_tx(node).map_err(|e| e.to_string())?,
            faults: domain.fault_rx(node).map_err(|e| e.to_string())?,
            timeline,
            next: 0,
            cut: None,
            epoch: None,
        })
    }

    /// Whether the link is cut at `now` (CLOCK_MONOTONIC ns): starts the cuts that are due,
    /// and ends the one that is over.
    fn is_cut(&mut self, now: u64) -> bool {
        self.epoch = self.epoch.or_else(|| self.dir.read_plant_epoch());
        let sim = self.epoch.map(|e| now.saturating_sub(e));
        self.start_timeline(now, sim);
        self.start_injected(now, sim);
        let Some(c) = self.cut else {
            return false;
        };
        if now < c.until_ns {
            return true;
        }
        self.cut = None;
        tracing::warn!("link back");
        report(
            &self.events,
            Lifecycle::LinkUp {
                at_ns: c.at_sim_ns + (c.until_ns - c.from_ns),
                duration_ns: c.until_ns - c.from_ns,
            },
        );
        false
    }

    /// The timeline's next cut, once the plant's sim time `sim` has reached it.
    fn start_timeline(&mut self, now: u64, sim: Option<u64>) {
        let (Some(sim), Some(&(at, dur))) = (sim, self.timeline.get(self.next)) else {
            return;
        };
        if sim < at {
            return;
        }
        self.next += 1;
        let start = now - (sim - at);
        tracing::warn!(
            t_s = at as f64 * 1e-9,
            dur_s = dur as f64 * 1e-9,
            "fault: link_cut"
        );
        let c = Cut {
            from_ns: now,
            until_ns: (start + dur).max(now),
            at_sim_ns: at,
        };
        self.cut = Some(begin(&self.events, c));
    }

    /// A live `link_cut` from `encircle inject`: it starts now.
    fn start_injected(&mut self, now: u64, sim: Option<u64>) {
        let Self {
            faults,
            events,
            cut,
            ..
        } = self;
        let _ = faults.poll(|kind, c| {
            if kind == FaultKind::LinkCut && c.source == fault_source::INJECT {
                tracing::warn!(
                    dur_s = c.duration_ns as f64 * 1e-9,
                    "fault: link_cut (injected)"
                );
                *cut = Some(begin(
                    events,
                    Cut {
                        from_ns: now,
                        until_ns: now + c.duration_ns,
                        at_sim_ns: sim.unwrap_or(0),
                    },
                ));
            }
        });
    }
}

/// Reports the start of cut `c`, and returns it.
fn begin(events: &LifecycleTx, c: Cut) -> Cut {
    report(
        events,
        Lifecycle::LinkDown {
            at_ns: c.at_sim_ns,
            duration_ns: c.until_ns - c.from_ns,
        },
    );
    c
}

fn report(events: &LifecycleTx, event: Lifecycle) {
    if let Err(e) = events.send(&event) {
        tracing::warn!("cannot report {}: {e}", event.kind().name());
    }
}

/// Discovery and propagation rounds of the link, and their costs (logged at the end).
struct Relay {
    started_ns: u64,
    last_discovery: u64,
    discoveries: u64,
    discovery_ns: u64,
    discovery_max_ns: u64,
    failures: u64,
    rounds: u64,
}

impl Relay {
    fn new(started_ns: u64) -> Self {
        Self {
            started_ns,
            last_discovery: 0,
            discoveries: 0,
            discovery_ns: 0,
            discovery_max_ns: 0,
            failures: 0,
            rounds: 0,
        }
    }

    /// Discovers when it is due (see [`DISCOVERY_LATER`]), then moves what is queued both ways.
    fn round(&mut self, link: &mut TunnelLink, now: u64) {
        let every = if now - self.started_ns < EARLY.as_nanos() as u64 {
            DISCOVERY_EARLY
        } else {
            DISCOVERY_LATER
        };
        if now - self.last_discovery >= every.as_nanos() as u64 {
            self.last_discovery = now;
            if let Err(e) = link.discover() {
                self.failures += 1;
                tracing::debug!("discovery failed: {e:?}");
            }
            let took = monotonic_ns() - now;
            self.discoveries += 1;
            self.discovery_ns += took;
            self.discovery_max_ns = self.discovery_max_ns.max(took);
        }
        match link.propagate() {
            Ok(()) => self.rounds += 1,
            Err(e) => {
                self.failures += 1;
                tracing::debug!("propagation failed: {e:?}");
            }
        }
    }

    fn log(&self, far: bool) {
        tracing::info!(
            side = side(far),
            rounds = self.rounds,
            failures = self.failures,
            discoveries = self.discoveries,
            discovery_mean_ms = self.discovery_ns as f64 * 1e-6 / self.discoveries.max(1) as f64,
            discovery_max_ms = self.discovery_max_ns as f64 * 1e-6,
            "tunnel down"
        );
    }
}
