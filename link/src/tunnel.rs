//! One host's end of the link: its iceoryx2 domain bridged to the other hosts' over Zenoh by
//! iceoryx2's own tunnel (`iceoryx2-link` over the Zenoh carrier), driven by this loop.
//!
//! - **What it bridges.** The plant host's tunnel: the state, the setpoints of the agents of the
//!   other hosts, and the control, fault and lifecycle services. Another host's: the state, the
//!   setpoints of its own agents, control, fault and lifecycle. A host hears only what it needs;
//!   the plant host's side hears every host.
//! - **It rings the readers' doorbells itself.** The state's and the setpoints' events are not
//!   bridged: the peer's notification and its sample would come as two frames, and a reader
//!   woken by the first could find the second not there yet (a lockstep plant or agent then
//!   waits for a notification that never comes). Once a round has put a relayed state into its
//!   side's memory (another host), or setpoints of another host's agents (the plant's), the
//!   tunnel notifies the event itself, so the sample is always there first; and each tick
//!   crosses as one frame less.
//! - **Discovery runs until every one of those services is bridged, then never again.** The
//!   launcher creates every service of its host before it starts the tunnel and holds them for
//!   the whole run, so a bridge once open stays right; a discovery, which lists every service and
//!   offer (milliseconds, and up to 54 ms on a busy host), would hold up the samples behind it,
//!   and on a busy host a listing that misses a service for a moment would make the link close
//!   the bridge and reopen it as a mirror of the peer's offer, which the service's own settings
//!   refuse (`OpenError::Ports`), so its samples would stop for good.
//! - **Wake-ups.** It blocks in a WaitSet on what its side publishes (the plant host: the state's
//!   event; another host: the setpoint event) and on the carrier's arrivals, then moves what is
//!   pending both ways; a 100 ms interval covers the rest (faults, lifecycle, control, cuts).
//! - **Faults.** It applies its cuts ([`crate::cuts`]), and reports the peers its TLS listener
//!   refused ([`crate::refusals`]), on its side's `lifecycle` service.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use encircle_runtime::clock::monotonic_ns;
use encircle_runtime::msg::{Lifecycle, NO_UAV};
use encircle_runtime::scenario::Scenario;
use encircle_runtime::service::{
    termination_requested, Bell, Domain, FaultRx, LifecycleTx, SetpointWatch, StateRx, Svc,
    AGENT_BUFFER,
};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::messaging_pattern::MessagingPattern;
use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2::service::service_name::ServiceName;
use iceoryx2::service::Service;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;

use crate::config::{self, Role, TlsFiles};
use crate::cuts::Cuts;
use crate::refusals::Refusals;
use crate::stats::Stats;

/// How often the tunnel wakes without news: its cuts, injections and refusals, the services
/// that only this wake moves (fault, lifecycle, control), and discovery until it is complete.
const INTERVAL: Duration = Duration::from_millis(100);
/// After this long without every service bridged, the tunnel says which are missing.
const MISSING_AFTER_NS: u64 = 5_000_000_000;

/// Which host a tunnel is, of a scenario's deployment.
#[derive(Debug, Clone)]
pub struct Host {
    pub index: usize,
    pub name: String,
    pub plant: bool,
}

impl Host {
    /// Host `index` of `scenario`'s deployment.
    pub fn of(scenario: &Scenario, index: usize) -> Self {
        let d = &scenario.deploy;
        Self {
            index,
            name: d.host[index].name.clone(),
            plant: index == d.plant_index(),
        }
    }

    /// The UAV that names the host in its events: its first, [`NO_UAV`] for the plant's.
    fn uav(&self, scenario: &Scenario) -> u32 {
        if self.plant {
            return NO_UAV;
        }
        (scenario
            .deploy
            .uavs_of(self.index, scenario.swarm.n)
            .first())
        .map_or(NO_UAV, |&u| u as u32)
    }
}

/// The services a host's tunnel bridges: their names (what the link's filter admits) and their
/// hashes (what tells that each is bridged).
pub struct Wanted {
    names: Vec<String>,
    hashes: Vec<ServiceHash>,
}

impl Wanted {
    pub fn of(domain: &Domain, scenario: &Scenario, host: &Host) -> Result<Self, String> {
        let prefix = domain.service_prefix();
        let mut pubsub: Vec<String> = ["state", "fault", "lifecycle"]
            .iter()
            .map(|s| format!("{prefix}{s}"))
            .collect();
        pubsub.extend(
            (relayed_groups(domain, scenario, host).into_iter())
                .map(|g| format!("{prefix}setpoint/{g}")),
        );
        let events = vec![format!("{prefix}control")];
        let hash = |name: &str, p: MessagingPattern| -> Result<ServiceHash, String> {
            let n = ServiceName::new(name).map_err(|e| format!("{name}: {e:?}"))?;
            Ok(ServiceHash::new::<<Svc as Service>::ServiceNameHasher>(
                &n, p,
            ))
        };
        let mut hashes = Vec::new();
        for n in &pubsub {
            hashes.push(hash(n, MessagingPattern::PublishSubscribe)?);
        }
        for n in &events {
            hashes.push(hash(n, MessagingPattern::Event)?);
        }
        let mut names = pubsub;
        names.extend(events);
        names.sort();
        names.dedup();
        Ok(Self { names, hashes })
    }

    /// Whether the link bridges service `name` (either pattern).
    pub fn admits(&self, name: &str) -> bool {
        self.names
            .binary_search_by(|n| n.as_str().cmp(name))
            .is_ok()
    }

    /// The services not bridged yet.
    fn missing(&self, link: &TunnelLink) -> usize {
        (self.hashes.iter())
            .filter(|h| !link.bridges().contains(h))
            .count()
    }
}

/// The setpoint services a host's tunnel relays: on the plant's host, those of the other hosts'
/// agents; on another, its own agents'.
fn relayed_groups(domain: &Domain, scenario: &Scenario, host: &Host) -> Vec<usize> {
    let d = &scenario.deploy;
    let shape = domain.shape();
    (0..shape.setpoint_groups())
        .filter(|&g| {
            let here = d.host_of(shape.setpoint_uavs(g).start) == host.index;
            here != host.plant
        })
        .collect()
}

/// Who the tunnel wakes once a round has put relayed samples into its side's memory.
enum Doorbell {
    /// Another host: its agents, once a new state is in.
    State(Notifier<Svc>),
    /// The plant's host: the plant and the monitor, once setpoints of these groups are in.
    Setpoints(Notifier<Svc>, SetpointWatch),
}

impl Doorbell {
    /// The doorbell of `host`'s tunnel, its ports on `node`.
    fn of(
        domain: &Domain,
        node: &iceoryx2::node::Node<Svc>,
        scenario: &Scenario,
        host: &Host,
    ) -> Result<Self, encircle_runtime::service::TransportError> {
        Ok(match host.plant {
            false => Doorbell::State(domain.bell(node, Bell::State)?),
            true => Doorbell::Setpoints(
                domain.bell(node, Bell::Setpoint)?,
                domain.setpoint_watch(node, &relayed_groups(domain, scenario, host))?,
            ),
        })
    }
}

/// The tunnel of one host: the link, and what it holds.
type TunnelLink = Link<Svc, Tunnel<ZenohCarrier>>;

/// What the loop needs besides the link.
struct Relay {
    wanted: Wanted,
    complete: bool,
    started_ns: u64,
    last_discovery_ns: u64,
    warned_missing: bool,
    cuts: Cuts,
    faults: FaultRx,
    events: LifecycleTx,
    last_tick: Option<u64>,
    tick_ns: u64,
    refusals: Arc<Refusals>,
    refusals_seen: u64,
    uav: u32,
    ready_file: std::path::PathBuf,
    doorbell: Doorbell,
    stats: Stats,
}

impl Relay {
    /// The relay of `host`'s tunnel at its start: nothing relayed yet; its fault and lifecycle
    /// ports on the tunnel's `reports` node.
    fn new(
        scenario: &Scenario,
        domain: &Domain,
        host: &Host,
        reports: &Node<Svc>,
        wanted: Wanted,
        refusals: Arc<Refusals>,
        doorbell: Doorbell,
    ) -> Result<Self, String> {
        let err = |e: encircle_runtime::service::TransportError| e.to_string();
        Ok(Self {
            wanted,
            complete: false,
            started_ns: monotonic_ns(),
            last_discovery_ns: 0,
            warned_missing: false,
            cuts: Cuts::of(scenario, host.index),
            faults: domain.fault_rx(reports).map_err(err)?,
            events: domain.lifecycle_tx(reports).map_err(err)?,
            last_tick: None,
            tick_ns: scenario.tick_ns(),
            refusals,
            refusals_seen: 0,
            uav: host.uav(scenario),
            ready_file: domain.run_dir().tunnel_ready(),
            doorbell,
            stats: Stats::new(),
        })
    }
}

/// Runs the tunnel of `host` until SIGTERM; `stats`: where to write its figures at the end.
pub fn run(
    scenario: &Scenario,
    domain: &Domain,
    host: &Host,
    refusals: Arc<Refusals>,
    stats: Option<&Path>,
) -> Result<(), String> {
    let err = |e: encircle_runtime::service::TransportError| e.to_string();
    let node = domain.join(&format!("tunnel-{}", host.name)).map_err(err)?;
    // Its own reports (a cut, a refusal) go out from a node of their own: the link exports no
    // sample of its own node's (those are what it ingested from the peer).
    let reports = domain
        .join(&format!("tunnel-{}-reports", host.name))
        .map_err(err)?;
    let wanted = Wanted::of(domain, scenario, host)?;
    let states = domain.state_rx(&node, AGENT_BUFFER).map_err(err)?;
    let setpoints = match host.plant {
        true => None,
        false => Some(domain.setpoint_listener(&node).map_err(err)?),
    };
    let doorbell = Doorbell::of(domain, &node, scenario, host).map_err(err)?;
    // The link is part of every loop's round trip: it runs with the realtime options the plant
    // and the agents run with, before Zenoh starts its threads (which inherit them).
    encircle_runtime::rt::apply_or_warn(
        &format!("tunnel-{}", host.name),
        &scenario.timing.realtime,
    );
    let tls = tls_files(scenario, host)?;
    let role = role(scenario, host);
    let carrier = ZenohCarrier::create(config::config(&role, tls.as_ref())?)
        .map_err(|e| format!("cannot open the Zenoh session: {e:?}"))?;
    let filter_names = Wanted::of(domain, scenario, host)?;
    let mut link = Link::new(node, Tunnel::new(carrier, domain.config()))
        .with_filter(move |name: &ServiceName| filter_names.admits(name.as_str()));
    let link_wake = link
        .listener()
        .map_err(|e| format!("cannot create the tunnel's wake-up: {e:?}"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Svc>()
        .map_err(|e| format!("cannot create the wait set: {e:?}"))?;
    let attach_err = |e: &dyn std::fmt::Debug| format!("cannot attach to the wait set: {e:?}");
    let _interval = waitset
        .attach_interval(INTERVAL)
        .map_err(|e| attach_err(&e))?;
    let _peer = waitset
        .attach_notification(&link_wake)
        .map_err(|e| attach_err(&e))?;
    let local = setpoints.as_ref().unwrap_or(states.listener());
    let _local = waitset
        .attach_notification(local)
        .map_err(|e| attach_err(&e))?;
    let ep = match &role {
        Role::Hub { listen } => listen,
        Role::Spoke { connect } => connect,
    };
    tracing::info!(run = %domain.run_id(), host = %host.name, endpoint = %config::endpoint(ep, tls.is_some()), "tunnel up");
    let mut relay = Relay::new(scenario, domain, host, &reports, wanted, refusals, doorbell)?;
    let result = waitset.wait_and_process(|_| {
        let _ = link_wake.try_wait(|_| {});
        let _ = local.try_wait(|_| {});
        relay.round(&mut link, &states);
        if termination_requested() {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    write_stats(&relay.stats, host, stats);
    result
        .map(|_| ())
        .map_err(|e| format!("the wait set failed: {e:?}"))
}

/// Logs the tunnel's end and writes its figures to `path`, if given.
fn write_stats(stats: &Stats, host: &Host, path: Option<&Path>) {
    let report = stats.report(&host.name, host.plant);
    tracing::info!(host = %host.name, wakes = report.wakes, failures = report.failures, discoveries = report.discoveries, "tunnel down");
    if let Some(path) = path {
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            tracing::warn!("cannot write {}: {e}", path.display());
        }
    }
}

/// The plant host's tunnel listens on its endpoint; another host's connects to the plant's.
fn role(scenario: &Scenario, host: &Host) -> Role {
    let d = &scenario.deploy;
    if host.plant {
        Role::Hub {
            listen: d.listen_endpoint().into(),
        }
    } else {
        Role::Spoke {
            connect: d.connect_endpoint(host.index).into(),
        }
    }
}

/// The host's TLS files when the link runs TLS; an error that says how to make them when they
/// are missing.
fn tls_files(scenario: &Scenario, host: &Host) -> Result<Option<TlsFiles>, String> {
    let d = &scenario.deploy;
    if !d.tls_on() {
        return Ok(None);
    }
    if d.certs.is_empty() {
        return Err(format!(
            "the link runs TLS (deploy.tls = {:?}, and an endpoint is not loopback), and \
             deploy.certs names no certificates: make them with `encircle certs SCENARIO --out \
             DIR` and set deploy.certs = DIR",
            d.tls
        ));
    }
    let files = TlsFiles::of_host(Path::new(&d.certs), &host.name);
    if let Some(missing) = files.missing() {
        return Err(format!(
            "{} is missing: host {:?} needs the run's CA and its own certificate and key \
             (`encircle certs` makes them)",
            missing.display(),
            host.name
        ));
    }
    Ok(Some(files))
}

impl Relay {
    /// One wake-up: refusals, discovery while incomplete, cuts, then the link's traffic.
    fn round(&mut self, link: &mut TunnelLink, states: &StateRx) {
        let woke = monotonic_ns();
        self.stats.wakes += 1;
        self.report_refusals();
        if !self.complete {
            self.discover(link, woke);
        }
        let sim = self.last_tick.map(|k| k * self.tick_ns);
        self.injected_cuts(woke, sim);
        let (cut, news) = self.cuts.step(woke, sim);
        if let Some(news) = news {
            tracing::warn!(?news, "link cut");
            self.report(news);
        }
        if cut {
            self.stats.cut_wakes += 1;
            return;
        }
        if let Err(e) = link.propagate() {
            self.stats.failures += 1;
            tracing::debug!("propagation failed: {e:?}");
        }
        let moved = monotonic_ns();
        self.stats.propagated(moved - woke);
        let new_state = self.note_state(states, woke, moved);
        self.ring(new_state, moved);
    }

    /// Wakes the readers of what the round put into this side's memory (`moved`: when the
    /// round had moved it).
    fn ring(&mut self, new_state: bool, moved: u64) {
        let Self {
            doorbell, stats, ..
        } = self;
        match doorbell {
            Doorbell::State(bell) if new_state => {
                let _ = bell.notify();
            }
            Doorbell::State(_) => {}
            Doorbell::Setpoints(bell, watch) => watch.filled(|g, publish_ns| {
                let _ = bell.notify_with_custom_event_id(EventId::new(g));
                if publish_ns > 0 {
                    stats.setpoint(moved.saturating_sub(publish_ns));
                }
            }),
        }
    }

    /// The newest state of this side: its tick (the sim time of the cuts) and, when it is new,
    /// its stamps. True if a new one came.
    fn note_state(&mut self, states: &StateRx, woke: u64, moved: u64) -> bool {
        let Ok(Some(s)) = states.latest() else {
            return false;
        };
        let h = s.user_header();
        if self.last_tick.is_some_and(|t| h.tick <= t) {
            return false;
        }
        self.last_tick = Some(h.tick);
        if h.publish_ns > 0 {
            let since = |t: u64| t.saturating_sub(h.publish_ns);
            self.stats.state(since(woke), since(moved));
        }
        true
    }

    /// Discovers (every [`INTERVAL`]) until every wanted service is bridged; then says the
    /// tunnel is ready, and never discovers again.
    fn discover(&mut self, link: &mut TunnelLink, now: u64) {
        if self.stats.discoveries > 0 && now - self.last_discovery_ns < INTERVAL.as_nanos() as u64 {
            return;
        }
        self.last_discovery_ns = now;
        if let Err(e) = link.discover() {
            self.stats.failures += 1;
            tracing::debug!("discovery failed: {e:?}");
        }
        self.stats.discovered(monotonic_ns() - now);
        let missing = self.wanted.missing(link);
        if missing == 0 {
            self.complete = true;
            let _ = std::fs::write(&self.ready_file, "ready\n");
            tracing::info!(
                services = self.wanted.hashes.len(),
                after_ms = (monotonic_ns() - self.started_ns) as f64 * 1e-6,
                "every service bridged; discovery done"
            );
        } else if !self.warned_missing && now - self.started_ns > MISSING_AFTER_NS {
            self.warned_missing = true;
            tracing::warn!(missing, "not every service of this host is bridged yet");
        }
    }

    /// Live `link_cut`s from `encircle inject` that name this tunnel's link.
    fn injected_cuts(&mut self, now: u64, sim: Option<u64>) {
        let Self {
            faults,
            cuts,
            events,
            ..
        } = self;
        let _ = faults.poll(|_, c| {
            if cuts.is_mine(c) {
                let news = cuts.inject(now, sim, c.duration_ns);
                tracing::warn!(?news, "link cut (injected)");
                report(events, news);
            }
        });
    }

    /// Each refusal of the TLS listener: logged, and published for the record.
    fn report_refusals(&mut self) {
        let count = self.refusals.count();
        if count == self.refusals_seen {
            return;
        }
        self.refusals_seen = count;
        for why in self.refusals.take() {
            self.stats.refused += 1;
            tracing::warn!(reason = %why, "refused a peer without a certificate of the run's CA");
            report(&self.events, Lifecycle::PeerRefused { uav: self.uav });
        }
    }

    fn report(&self, news: Lifecycle) {
        report(&self.events, news);
    }
}

fn report(events: &LifecycleTx, event: Lifecycle) {
    if let Err(e) = events.send(&event) {
        tracing::warn!("cannot report {}: {e}", event.kind().name());
    }
}
