//! `encircle-tunnel`: one host's end of the Zenoh link of a run over `[deploy]`
//! (docs/ARCHITECTURE.md §8), started and supervised by that host's `encircle run`
//! ([`tunnel`]). It is iceoryx2's own Zenoh tunnel (`iceoryx2-link` over the Zenoh carrier),
//! used as a library rather than as the `iox2-link-tunnel-zenoh` binary, so that it joins its
//! host's domain with the run's own iceoryx2 configuration (prefix and root, which the binary
//! only takes from a file), bridges the run's services only, wakes on what its side publishes
//! instead of polling, stops discovering once its services are bridged, applies the run's
//! `link_cut`s, speaks TLS with the run's certificates, and is built and pinned with the
//! workspace.
//!
//! Its other commands serve the link's tools: `certs` makes a run's CA and certificates
//! (`encircle certs`), `ping` measures Zenoh's own round trip with the tunnel's configuration
//! (`encircle-bench link`), and `probe` plays a stranger on the network (the TLS tests).

mod certs;
mod config;
mod cuts;
mod ping;
mod probe;
mod refusals;
mod stats;
mod tunnel;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, Subcommand};
use encircle_runtime::scenario::{Scenario, ScenarioSource};
use encircle_runtime::service::Domain;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::Layer;

#[derive(Parser, Debug)]
#[command(
    name = "encircle-tunnel",
    version,
    about = "One host's end of the Zenoh link of a run over [deploy] (started by encircle run)",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    tool: Option<Tool>,
    #[command(flatten)]
    tunnel: TunnelArgs,
}

#[derive(clap::Args, Debug)]
struct TunnelArgs {
    /// The run id whose domain to join.
    #[arg(long)]
    domain: Option<String>,
    /// The resolved scenario file of the run.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Override a scenario key (`section.key=value`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Be the end of this host of the deployment (default: the plant's).
    #[arg(long)]
    host: Option<String>,
    /// Be the end of the two-side form's far host (`--host far`).
    #[arg(long, conflicts_with = "host")]
    far: bool,
    /// Write the tunnel's figures here as JSON when it ends.
    #[arg(long)]
    stats: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Tool {
    /// Make a run's CA and one certificate per host in DIR.
    Certs {
        #[arg(long)]
        out: PathBuf,
        /// The run the CA is for (its name in the certificates).
        #[arg(long, default_value = "encircle")]
        run: String,
        /// A host to certify; repeatable.
        #[arg(long = "host", required = true)]
        hosts: Vec<String>,
    },
    /// Zenoh's own round trip: ping a pong (started here) through sessions configured as the
    /// tunnels' are, one ping per period; prints one JSON line.
    Ping {
        #[arg(long, default_value = "tcp/127.0.0.1:7446")]
        endpoint: String,
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long, default_value_t = 10.0)]
        period_ms: f64,
        #[arg(long, default_value_t = 512)]
        size: usize,
        /// Over TLS, with certificates made for the occasion.
        #[arg(long)]
        tls: bool,
    },
    /// The ping's other end (started by `ping`).
    #[command(hide = true)]
    Pong {
        #[arg(long)]
        endpoint: String,
        #[arg(long)]
        tag: String,
        #[arg(long, requires_all = ["cert", "key"])]
        ca: Option<PathBuf>,
        #[arg(long)]
        cert: Option<PathBuf>,
        #[arg(long)]
        key: Option<PathBuf>,
    },
    /// A stranger: connect to ENDPOINT, listen to every key for a while, and say how many peers
    /// it reached and how many samples it heard (one JSON line).
    Probe {
        #[arg(long)]
        connect: String,
        /// The CA to trust, to get as far as a TLS handshake.
        #[arg(long)]
        ca: Option<PathBuf>,
        /// Show a certificate of a CA made for the occasion (not the run's).
        #[arg(long)]
        foreign: bool,
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let refusals = Arc::new(refusals::Refusals::default());
    init_logging(&refusals);
    let result = match cli.tool {
        None => tunnel_main(&cli.tunnel, refusals),
        Some(tool) => tool_main(tool),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, e)) => {
            eprintln!("error: {e}");
            ExitCode::from(code)
        }
    }
}

/// `RUST_LOG` (default `info`) to stderr, and the TLS listener's refusals to the loop.
fn init_logging(refusals: &Arc<refusals::Refusals>) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .with_filter(filter);
    let tls = tracing_subscriber::filter::Targets::new()
        .with_target("zenoh_link_tls", tracing::Level::WARN);
    let layer = refusals::RefusalLayer(refusals.clone()).with_filter(tls);
    let subscriber = tracing_subscriber::registry().with(fmt).with(layer);
    let _ = tracing::subscriber::set_global_default(subscriber);
}

type Failure = (u8, String);

fn tunnel_main(args: &TunnelArgs, refusals: Arc<refusals::Refusals>) -> Result<(), Failure> {
    let bad = |e: String| (2, e);
    let run_id = args
        .domain
        .as_deref()
        .ok_or_else(|| bad("--domain is required".into()))?;
    let scenario = load(args).map_err(bad)?;
    let d = &scenario.deploy;
    let name = match (&args.host, args.far) {
        (Some(h), _) => Some(h.as_str()),
        (None, true) => Some(encircle_runtime::deploy::FAR),
        (None, false) => None,
    };
    let index = match name {
        Some(n) => d.find(n).map(|(i, _)| i).ok_or_else(|| {
            let names: Vec<&str> = d.host.iter().map(|h| h.name.as_str()).collect();
            bad(format!(
                "the deployment has no host {n:?}: its hosts are {names:?}"
            ))
        })?,
        None => d.plant_index(),
    };
    let host = tunnel::Host::of(&scenario, index);
    let lockstep = scenario.timing.mode == encircle_runtime::scenario::Mode::Lockstep;
    let domain = Domain::new(run_id, scenario.swarm.n, lockstep)
        .map(|d| d.batched(scenario.swarm.agents_per_process))
        .and_then(|d| d.bridged((!host.plant).then_some(host.name.as_str())))
        .map_err(|e| bad(e.to_string()))?;
    tunnel::run(&scenario, &domain, &host, refusals, args.stats.as_deref())
        .map_err(|e| (1, format!("tunnel of host {:?}: {e}", host.name)))
}

fn load(args: &TunnelArgs) -> Result<Scenario, String> {
    let mut source = match &args.scenario {
        Some(p) => ScenarioSource::from_file(p).map_err(|e| e.to_string())?,
        None => ScenarioSource::builtin(),
    };
    for s in &args.set {
        source.set(s).map_err(|e| e.to_string())?;
    }
    let scenario = source.load().map_err(|e| e.to_string())?;
    if !scenario.deploy.is_split() {
        return Err("the scenario has no link: [deploy] lists no hosts".into());
    }
    Ok(scenario)
}

fn tool_main(tool: Tool) -> Result<(), Failure> {
    let fail = |e: String| (1, e);
    match tool {
        Tool::Certs { out, run, hosts } => {
            for f in certs::make(&out, &run, &hosts).map_err(fail)? {
                println!("{}", f.display());
            }
            Ok(())
        }
        Tool::Ping {
            endpoint,
            seconds,
            period_ms,
            size,
            tls,
        } => {
            let exe = std::env::current_exe().map_err(|e| fail(e.to_string()))?;
            let dir = std::env::temp_dir().join(format!("encircle-ping-{}", std::process::id()));
            let files = if tls {
                certs::make(&dir, "ping", &["hub".into(), "spoke".into()]).map_err(fail)?;
                Some((
                    config::TlsFiles::of_host(&dir, "hub"),
                    config::TlsFiles::of_host(&dir, "spoke"),
                ))
            } else {
                None
            };
            let period = Duration::from_secs_f64(period_ms * 1e-3);
            let tls = files.as_ref().map(|(h, s)| (h, s));
            let report = ping::ping(&exe, &endpoint, seconds, period, size, tls);
            let _ = std::fs::remove_dir_all(&dir);
            println!(
                "{}",
                serde_json::to_string(&report.map_err(fail)?).unwrap_or_default()
            );
            Ok(())
        }
        Tool::Pong {
            endpoint,
            tag,
            ca,
            cert,
            key,
        } => {
            let files = match (ca, cert, key) {
                (Some(ca), Some(cert), Some(key)) => Some(config::TlsFiles { ca, cert, key }),
                _ => None,
            };
            ping::pong(&endpoint, &tag, files.as_ref()).map_err(fail)
        }
        Tool::Probe {
            connect,
            ca,
            foreign,
            seconds,
        } => probe_main(&connect, ca, foreign, seconds).map_err(fail),
    }
}

fn probe_main(
    connect: &str,
    ca: Option<PathBuf>,
    foreign: bool,
    seconds: f64,
) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("encircle-probe-{}", std::process::id()));
    let mut who = probe::Identity {
        ca,
        ..Default::default()
    };
    if foreign {
        certs::make(&dir, "stranger", &["stranger".into()])?;
        let files = config::TlsFiles::of_host(&dir, "stranger");
        who.cert = Some(files.cert);
        who.key = Some(files.key);
        who.ca = who.ca.or(Some(files.ca));
    }
    let report = probe::probe(connect, &who, seconds);
    let _ = std::fs::remove_dir_all(&dir);
    println!("{}", serde_json::to_string(&report?).unwrap_or_default());
    Ok(())
}
