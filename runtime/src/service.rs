//! The run's domain and its services (docs/ARCHITECTURE.md §2). This is the only module that calls iceoryx2's
//! builders; the plant, the agents and the tools use the small port types defined here.
//!
//! | service              | pattern                       | payload        |
//! |----------------------|-------------------------------|----------------|
//! | `encircle/<run>/state`        | publish-subscribe + event | [`StateHeader`] + n × [`UavState`] |
//! | `encircle/<run>/setpoint/<g>` | publish-subscribe         | up to `batch` × [`Setpoint`] |
//! | `encircle/<run>/setpoint`     | event, id = g             | –              |
//! | `encircle/<run>/control`      | event, ids in [`control`](crate::msg::control) | – |
//! | `encircle/<run>/fault`        | publish-subscribe         | [`FaultCommand`] |
//! | `encircle/<run>/lifecycle`    | publish-subscribe         | [`LifecycleEvent`] |
//!
//! Setpoint service g carries UAVs `g·batch .. (g+1)·batch` (`batch` = `swarm.agents_per_process`,
//! [`Domain::batched`]): an agent host sends one sample per tick for all of its UAVs, and a single
//! agent a sample of one. One event service is shared by all setpoint services, with g as the
//! event id: a plant then waits on one listener whatever N is, and drains only the subscriber
//! that notified.
//!
//! [`sem`] is a second service type for the state, with a semaphore for its event, that
//! `encircle-bench delivery` measures against this one.

use core::time::Duration;
use std::cell::Cell;
use std::fmt;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};

use iceoryx2::service::static_config::StaticConfig;

use crate::diagnose;
use crate::msg::{
    FaultCommand, FaultKind, Lifecycle, LifecycleEvent, Setpoint, StateHeader, UavState,
    UnknownKind,
};
use crate::paths::{NoRun, RunDir, RuntimeRoot};
use crate::private::{Removal, UnsafeDir};

/// The longest run id: the root directory and the Unix socket paths under it must stay within
/// the 107 bytes a socket path may have.
pub const MAX_RUN_ID: usize = 40;

/// The iceoryx2 service flavour of every run: inter-process, single-threaded ports.
pub type Svc = ipc::Service;

/// A process's iceoryx2 node in a run's domain (from [`Domain::node`]).
pub type RunNode = Node<Svc>;

/// A received state sample, read in place in shared memory.
pub type StateSample = Sample<Svc, [UavState], StateHeader>;

/// The state service's factory: a slice of [`UavState`] under a [`StateHeader`].
type StateFactory = PubSubFactory<Svc, [UavState], StateHeader>;
type SetpointFactory = PubSubFactory<Svc, [Setpoint], ()>;

use crate::contract::{
    file_prefix, service_name, DomainFiles, EventSpec, Payload, PubSubParams, PubSubSpec, RunShape,
    TypeInfo, FAULT_BUFFER, LIFECYCLE_BUFFER,
};
pub use crate::contract::{AGENT_BUFFER, RECORDER_BUFFER};

pub mod sem;

/// What went wrong in the transport. The message says what to do next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransportError {
    /// The run id is not usable as a domain name (allowed: 1–40 of `A-Z a-z 0-9 _ -`).
    InvalidRunId(String),
    /// The iceoryx2 node could not be created.
    CreateNode { reason: String },
    /// A service could not be opened or created; a mismatching build or scenario is the usual
    /// cause. `reason` says what differs from what this process asked for.
    OpenService {
        service: String,
        /// The domain's file prefix and root directory: where the service was looked for.
        prefix: String,
        root: String,
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    CreatePort { service: String, reason: String },
    /// Another live process already publishes on this service: a second agent for one UAV, or a
    /// second plant. Stop it first; a dead one is cleaned up by itself.
    Taken { service: String },
    /// A sample could not be loaned or sent.
    Send { service: String, reason: String },
    /// A sample could not be received.
    Receive { service: String, reason: String },
    /// Waiting on events failed.
    Wait { reason: String },
    /// The user's runtime directory, or the run's directory in it, is not safe to use (or
    /// could not be made): it names the path, its owner and mode, and what to do.
    RuntimeDir(UnsafeDir),
    /// A process that joins a run found none of this id for this user on this host.
    NoRun(NoRun),
}

impl fmt::Display for TransportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidRunId(id) => write!(
                f,
                "run id {id:?} is not valid: use 1 to {MAX_RUN_ID} characters of A-Z, a-z, 0-9, '_' and '-'"
            ),
            Self::CreateNode { reason } => write!(f, "cannot create the iceoryx2 node: {reason}"),
            Self::OpenService {
                service,
                prefix,
                root,
                reason,
            } => write!(
                f,
                "cannot open service {service} (domain prefix {prefix}, root {root}): {reason}"
            ),
            Self::CreatePort { service, reason } => {
                write!(f, "cannot create a port on {service}: {reason}")
            }
            Self::Taken { service } => write!(
                f,
                "{service} already has a live publisher: another process of this run holds it \
                 (a duplicate agent or plant); stop that one first"
            ),
            Self::Send { service, reason } => write!(f, "cannot send on {service}: {reason}"),
            Self::Receive { service, reason } => {
                write!(f, "cannot receive on {service}: {reason}")
            }
            Self::Wait { reason } => write!(f, "waiting for events failed: {reason}"),
            Self::RuntimeDir(e) => e.fmt(f),
            Self::NoRun(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for TransportError {}

/// A run's domain: its id, and the iceoryx2 configuration that isolates it from every other run on
/// the host (its own file prefix in `/dev/shm` and its own root directory).
#[derive(Clone)]
pub struct Domain {
    run_id: String,
    /// What isolates the domain: the run id, or `<run id>.<host>` for another host of a link.
    key: String,
    config: Config,
    /// What the services' parameters are computed from (the contract's table).
    shape: RunShape,
}

impl Domain {
    /// The domain of run `run_id`, for a swarm of `n` UAVs. `lockstep` selects lossless delivery
    /// (publishers wait for slow readers) over realtime delivery (slow readers lose the oldest).
    pub fn new(run_id: &str, n: usize, lockstep: bool) -> Result<Self, TransportError> {
        let valid = !run_id.is_empty()
            && run_id.len() <= MAX_RUN_ID
            && run_id
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !valid {
            return Err(TransportError::InvalidRunId(run_id.into()));
        }
        RuntimeRoot::open().map_err(TransportError::RuntimeDir)?;
        Ok(Self {
            run_id: run_id.into(),
            key: run_id.into(),
            config: Self::config_for(run_id)?,
            shape: RunShape::new(n, lockstep, false),
        })
    }

    /// The domain of run `run_id` as `scenario` shapes it (its N, mode and setpoint batches), on
    /// the plant's host, or on host `host` of a `[deploy]` (the plant's host named is the
    /// plant's domain).
    pub fn of_scenario(
        run_id: &str,
        scenario: &crate::scenario::Scenario,
        host: Option<&str>,
    ) -> Result<Self, TransportError> {
        let lockstep = scenario.timing.mode == crate::scenario::Mode::Lockstep;
        let d = Self::new(run_id, scenario.swarm.n, lockstep)?
            .batched(scenario.swarm.agents_per_process);
        let deploy = &scenario.deploy;
        match host {
            _ if !deploy.is_split() && host.is_some() => {
                Err(TransportError::InvalidRunId(format!(
                "{run_id}: --host joins a host of a run over hosts, and this scenario has none \
                 ([deploy] lists no hosts)"
            )))
            }
            _ if !deploy.is_split() => Ok(d),
            None => d.bridged(None),
            Some(name) => match deploy.find(name) {
                Some((i, _)) if i == deploy.plant_index() => d.bridged(None),
                Some(_) => d.bridged(Some(name)),
                None => Err(TransportError::InvalidRunId(format!(
                    "{run_id}: the deployment has no host {name:?}"
                ))),
            },
        }
    }

    /// This domain with `batch` UAVs per setpoint service (`swarm.agents_per_process`; clamped
    /// to `1..=n`): an agent host publishes one sample per tick for all of its UAVs
    /// (docs/ARCHITECTURE.md §2.2).
    pub fn batched(mut self, batch: usize) -> Self {
        self.shape = self.shape.with_batch(batch);
        self
    }

    /// This domain as one host of a run over a link (docs/ARCHITECTURE.md §8): its services
    /// leave room for a tunnel's ports, and a host other than the plant's (`host` = its name)
    /// is a domain of its own (`<run id>.<name>`) with the same service names, so that the
    /// tunnels can bridge them.
    pub fn bridged(mut self, host: Option<&str>) -> Result<Self, TransportError> {
        self.shape.bridged = true;
        if let Some(name) = host {
            let key = crate::deploy::host_domain_key(&self.run_id, name);
            self.config = Self::config_for(&key)?;
            self.key = key;
        }
        Ok(self)
    }

    /// The key of the two-side form's far host's domain of run `run_id` (`<run id>.far`): its
    /// files are `prefix_for(key)`, its directory `RunDir::new(key)`.
    pub fn far_key(run_id: &str) -> String {
        crate::deploy::host_domain_key(run_id, crate::deploy::FAR)
    }

    pub(crate) fn config_for(key: &str) -> Result<Config, TransportError> {
        Self::config_of(&DomainFiles::of(key))
    }

    /// The iceoryx2 configuration of the domain whose files are `files`.
    pub(crate) fn config_of(files: &DomainFiles) -> Result<Config, TransportError> {
        let mut config = Config::default();
        let bad = |e: &dyn fmt::Debug| TransportError::CreateNode {
            reason: format!("{e:?}"),
        };
        config.global.prefix = FileName::new(files.prefix.as_bytes()).map_err(|e| bad(&e))?;
        config
            .global
            .set_root_path(&Path::new(files.root.as_bytes()).map_err(|e| bad(&e))?);
        Ok(config)
    }

    /// The iceoryx2 configuration of the domain, for a tunnel's node.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// What isolates the domain (the run id, or the far side's key): for [`RunDir::new`] and
    /// [`Domain::remove_files`].
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether the domain is one side of a link.
    pub fn is_bridged(&self) -> bool {
        self.shape.bridged
    }

    /// What the domain's service parameters depend on.
    pub fn shape(&self) -> RunShape {
        self.shape
    }

    /// Where the domain's files are: what an open error names.
    pub fn files(&self) -> DomainFiles {
        DomainFiles::of(&self.key)
    }

    /// The name every service of the run starts with (`encircle/<run id>/`): what a tunnel
    /// bridges.
    pub fn service_prefix(&self) -> String {
        format!("encircle/{}/", self.run_id)
    }

    /// The file prefix of a domain's resources in `/dev/shm` (`iox2_e`, its domain id, `_`;
    /// [`crate::paths`]).
    pub fn prefix_for(key: &str) -> String {
        file_prefix(key)
    }

    /// This side's run directory (iceoryx2's root, and the files of [`RunDir`]).
    pub fn run_dir(&self) -> RunDir {
        RunDir::new(&self.key)
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    pub fn is_lockstep(&self) -> bool {
        self.shape.lockstep
    }

    fn name(&self, suffix: &str) -> Result<ServiceName, TransportError> {
        let full = service_name(&self.run_id, suffix);
        ServiceName::new(&full)
            .map_err(|e| self.open_error(&full, format!("not a service name: {e:?}")))
    }

    /// An [`TransportError::OpenService`] of `service` in this domain.
    fn open_error(&self, service: &str, reason: String) -> TransportError {
        let files = self.files();
        TransportError::OpenService {
            service: service.into(),
            prefix: files.prefix,
            root: files.root,
            reason,
        }
    }

    /// Creates this process's node, removes the resources of dead nodes of the domain, so that a
    /// SIGKILLed run never blocks the next one, and sweeps every other dead domain of the host
    /// ([`crate::sweep`]). It runs once per node, before any loop; the host lock it holds makes
    /// node creation and sweeping exclusive, so a sweeper never sees a node half-created.
    ///
    /// The run's directory is made here (mode 0700, in the user's checked runtime root) if it
    /// does not exist, so that iceoryx2 never makes or follows it: what a launcher does. A
    /// process that must find its run already up calls [`Domain::join`].
    pub fn node(&self, name: &str) -> Result<Node<Svc>, TransportError> {
        let lock = crate::sweep::HostLock::take();
        self.run_dir()
            .ensure(&self.key)
            .map_err(TransportError::RuntimeDir)?;
        let node = self.create_node(name)?;
        if lock.is_some() {
            crate::sweep::sweep_host(&self.key);
        }
        Ok(node)
    }

    /// [`Domain::node`] for a process that joins a run (a plant, an agent, a monitor, an
    /// injector). When this user has no run of this id on the host but one is found elsewhere
    /// (under this user's other runtime root, or another user's), that is a process started in
    /// the wrong environment or as the wrong user, and it is refused with where the run is;
    /// otherwise it joins, or starts, the domain as [`Domain::node`] does (a run composed by
    /// hand, process by process, has no launcher to make it).
    pub fn join(&self, name: &str) -> Result<Node<Svc>, TransportError> {
        let dir = self.run_dir();
        let found = RuntimeRoot::open()
            .and_then(|root| root.open_child(dir.id()))
            .map_err(TransportError::RuntimeDir)?;
        if found.is_none() {
            let elsewhere = NoRun::find(&self.key);
            if elsewhere.elsewhere.is_some() {
                return Err(TransportError::NoRun(elsewhere));
            }
        }
        self.node(name)
    }

    fn create_node(&self, name: &str) -> Result<Node<Svc>, TransportError> {
        let node_name = NodeName::new(name).map_err(|e| TransportError::CreateNode {
            reason: format!("{name:?}: {e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Svc>()
            .map_err(|e| TransportError::CreateNode {
                reason: format!("{e:?}"),
            })?;
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::info!(run = %self.run_id, cleanups = cleaned.cleanups, "removed the resources of dead nodes");
        }
        Ok(node)
    }

    /// Removes the remaining files of domain `key` (`/dev/shm/<prefix>*` and its run directory)
    /// that this user owns, following no link ([`crate::private`]). Call it when every process
    /// of the run has ended. What it left alone (a planted link, another user's file) is logged
    /// and returned.
    pub fn remove_files(key: &str) -> Removal {
        let removal = crate::sweep::remove_domain(&crate::paths::domain_id(key));
        for left in &removal.left {
            tracing::warn!(path = %left.path.display(), why = %left.why, "left alone");
        }
        removal
    }

    fn pubsub<T: Payload>(
        &self,
        node: &Node<Svc>,
        spec: &PubSubSpec<T>,
    ) -> Result<(String, PubSubFactory<Svc, T, ()>), TransportError> {
        let name = self.name(&spec.suffix)?;
        let builder = node.service_builder(&name).publish_subscribe::<T>();
        let types = (spec.payload_type(), spec.header_type());
        let factory = with_params(builder, &spec.params)
            .open_or_create()
            .map_err(|e| self.pubsub_failure(&name, &spec.params, types, &e))?;
        Ok((name.to_string(), factory))
    }

    fn event(
        &self,
        node: &Node<Svc>,
        spec: &EventSpec,
    ) -> Result<(String, EventFactory<Svc>), TransportError> {
        let name = self.name(spec.suffix)?;
        let p = &spec.params;
        let factory = node
            .service_builder(&name)
            .event()
            .max_notifiers(p.max_notifiers)
            .max_listeners(p.max_listeners)
            .max_nodes(p.max_nodes)
            .event_id_max_value(p.event_id_max_value)
            .open_or_create()
            .map_err(|e| {
                self.open_failure(&name, MessagingPattern::Event, &e, |existing| {
                    diagnose::event_differences(existing, p)
                })
            })?;
        Ok((name.to_string(), factory))
    }

    /// The error of a failed `open_or_create` of `name`: what differs between the service that
    /// exists and what this process asked for (`differences`), or iceoryx2's `raw` error when
    /// nothing does (or the service cannot be read).
    /// Why publish-subscribe service `name` would not open with `params` and `types` (payload,
    /// user header): [`Self::open_failure`] with the contract's differences.
    fn pubsub_failure(
        &self,
        name: &ServiceName,
        params: &PubSubParams,
        types: (TypeInfo, TypeInfo),
        raw: &dyn fmt::Debug,
    ) -> TransportError {
        self.open_failure(name, MessagingPattern::PublishSubscribe, raw, |existing| {
            diagnose::pubsub_differences(existing, params, types.0, types.1)
        })
    }

    fn open_failure(
        &self,
        name: &ServiceName,
        pattern: MessagingPattern,
        raw: &dyn fmt::Debug,
        differences: impl FnOnce(&StaticConfig) -> Vec<String>,
    ) -> TransportError {
        let reason = match Svc::details(name, &self.config, pattern) {
            Ok(Some(d)) => {
                let found = differences(&d.static_details);
                if found.is_empty() {
                    format!("{raw:?} (are all processes of the run the same build, started with the same scenario?)")
                } else {
                    format!("{} (iceoryx2: {raw:?})", found.join("; "))
                }
            }
            Ok(None) => format!("{raw:?} (the service vanished while it was opened: a run ending, or another one starting with this id?)"),
            Err(e) => format!("{raw:?} (its configuration cannot be read: {e:?})"),
        };
        self.open_error(name.as_str(), reason)
    }

    fn state_services(
        &self,
        node: &Node<Svc>,
    ) -> Result<(String, StateFactory, EventFactory<Svc>), TransportError> {
        let (name, pubsub) = self.state_pubsub(node)?;
        let (_, event) = self.event(node, &self.shape.state_event())?;
        Ok((name, pubsub, event))
    }

    /// The state's publish-subscribe service: a slice payload under a user header.
    fn state_pubsub(&self, node: &Node<Svc>) -> Result<(String, StateFactory), TransportError> {
        let spec = self.shape.state();
        let name = self.name(&spec.suffix)?;
        let builder = node
            .service_builder(&name)
            .publish_subscribe::<[UavState]>()
            .user_header::<StateHeader>();
        let types = (spec.payload_type(), spec.header_type());
        let factory = with_params(builder, &spec.params)
            .open_or_create()
            .map_err(|e| self.pubsub_failure(&name, &spec.params, types, &e))?;
        Ok((name.to_string(), factory))
    }

    /// Setpoint service `group`: a slice payload, without a user header.
    fn setpoint_service(
        &self,
        node: &Node<Svc>,
        group: usize,
    ) -> Result<(String, SetpointFactory), TransportError> {
        let spec = self.shape.setpoint(group);
        let name = self.name(&spec.suffix)?;
        let builder = node
            .service_builder(&name)
            .publish_subscribe::<[Setpoint]>();
        let types = (spec.payload_type(), spec.header_type());
        let factory = with_params(builder, &spec.params)
            .open_or_create()
            .map_err(|e| self.pubsub_failure(&name, &spec.params, types, &e))?;
        Ok((name.to_string(), factory))
    }

    fn fault_service(
        &self,
        node: &Node<Svc>,
    ) -> Result<(String, PubSubFactory<Svc, FaultCommand, ()>), TransportError> {
        self.pubsub(node, &self.shape.fault())
    }

    fn lifecycle_service(
        &self,
        node: &Node<Svc>,
    ) -> Result<(String, PubSubFactory<Svc, LifecycleEvent, ()>), TransportError> {
        self.pubsub(node, &self.shape.lifecycle())
    }

    fn setpoint_event(&self, node: &Node<Svc>) -> Result<EventFactory<Svc>, TransportError> {
        Ok(self.event(node, &self.shape.setpoint_event())?.1)
    }

    fn control_event(&self, node: &Node<Svc>) -> Result<EventFactory<Svc>, TransportError> {
        Ok(self.event(node, &self.shape.control_event())?.1)
    }

    /// Checks, creating nothing, that every service of the run exists under this domain's
    /// prefix and root with the parameters of this build's contract: what a bench can run before
    /// it joins (`encircle contract --run-id ID --check`). One error per service that is missing
    /// or differs; none when the run is up and compatible.
    pub fn check_services(&self) -> Vec<TransportError> {
        let s = self.shape;
        let state = s.state();
        let state_types = (state.payload_type(), state.header_type());
        let mut problems = vec![
            self.check_types(&state.suffix, &state.params, state_types),
            self.check_event(&s.state_event()),
        ];
        problems.extend((0..s.setpoint_groups()).map(|g| {
            let spec = s.setpoint(g);
            let types = (spec.payload_type(), spec.header_type());
            self.check_types(&spec.suffix, &spec.params, types)
        }));
        problems.extend([
            self.check_event(&s.setpoint_event()),
            self.check_event(&s.control_event()),
            self.check_pubsub(&s.fault()),
            self.check_pubsub(&s.lifecycle()),
        ]);
        problems.into_iter().flatten().collect()
    }

    fn check_pubsub<T: Payload>(&self, spec: &PubSubSpec<T>) -> Option<TransportError> {
        let types = (spec.payload_type(), spec.header_type());
        self.check_types(&spec.suffix, &spec.params, types)
    }

    /// The problem with publish-subscribe service `suffix`, compared with `params` and `types`
    /// (payload, user header), if any.
    fn check_types(
        &self,
        suffix: &str,
        params: &PubSubParams,
        types: (TypeInfo, TypeInfo),
    ) -> Option<TransportError> {
        self.check(suffix, MessagingPattern::PublishSubscribe, |existing| {
            diagnose::pubsub_differences(existing, params, types.0, types.1)
        })
    }

    fn check_event(&self, spec: &EventSpec) -> Option<TransportError> {
        self.check(spec.suffix, MessagingPattern::Event, |existing| {
            diagnose::event_differences(existing, &spec.params)
        })
    }

    /// The problem with service `suffix` of `pattern`, if any: missing, or `differences`.
    fn check(
        &self,
        suffix: &str,
        pattern: MessagingPattern,
        differences: impl FnOnce(&StaticConfig) -> Vec<String>,
    ) -> Option<TransportError> {
        let name = match self.name(suffix) {
            Ok(name) => name,
            Err(e) => return Some(e),
        };
        let reason = match Svc::details(&name, &self.config, pattern) {
            Ok(Some(d)) => {
                Some(differences(&d.static_details).join("; ")).filter(|r| !r.is_empty())
            }
            Ok(None) => Some(self.missing(pattern)),
            Err(e) => Some(format!("its configuration cannot be read: {e:?}")),
        };
        reason.map(|r| self.open_error(name.as_str(), r))
    }

    /// Why a service of `pattern` is not there, with the usual causes.
    fn missing(&self, pattern: MessagingPattern) -> String {
        let pattern = match pattern {
            MessagingPattern::Event => "event",
            _ => "publish-subscribe",
        };
        let up = self.live_nodes("").map_or(0, |l| l.len());
        if up > 1 {
            format!(
                "no {pattern} service of that name under this prefix and root, though processes \
                 of the run are up: has the run's launcher created its services yet (is it \
                 starting?), and is every process of the run the same build?"
            )
        } else {
            format!(
                "no {pattern} service of that name: {}",
                NoRun::find(&self.key)
            )
        }
    }

    /// Creates every service of the run, so that they all exist before the first process starts
    /// its loop. The launcher calls this; each process also opens what it needs.
    pub fn create_all(
        &self,
        node: &Node<Svc>,
    ) -> Result<Vec<Box<dyn std::any::Any>>, TransportError> {
        let mut keep: Vec<Box<dyn std::any::Any>> = Vec::new();
        let (_, s, e) = self.state_services(node)?;
        keep.push(Box::new(s));
        keep.push(Box::new(e));
        for g in 0..self.shape.setpoint_groups() {
            keep.push(Box::new(self.setpoint_service(node, g)?.1));
        }
        keep.push(Box::new(self.setpoint_event(node)?));
        keep.push(Box::new(self.control_event(node)?));
        keep.push(Box::new(self.fault_service(node)?.1));
        keep.push(Box::new(self.lifecycle_service(node)?.1));
        Ok(keep)
    }

    /// A sender of faults: an injector, or the launcher's copy of the timeline.
    pub fn fault_tx(&self, node: &Node<Svc>) -> Result<FaultTx, TransportError> {
        let (name, pubsub) = self.fault_service(node)?;
        let publisher = message_publisher(&name, &pubsub)?;
        Ok(FaultTx {
            name,
            publisher,
            _pubsub: pubsub,
        })
    }

    /// A reader of the `fault` service (the plant, the agents, the tunnel, the monitor, the
    /// launcher). It is polled, once per tick, outside the deadlines.
    pub fn fault_rx(&self, node: &Node<Svc>) -> Result<FaultRx, TransportError> {
        let (name, pubsub) = self.fault_service(node)?;
        let subscriber = message_subscriber(&name, &pubsub, FAULT_BUFFER)?;
        Ok(FaultRx {
            rejects: Rejects::default(),
            name,
            subscriber,
            _pubsub: pubsub,
        })
    }

    /// A sender of lifecycle events: a launcher (its processes, the far side's readiness) or a
    /// tunnel (its link).
    pub fn lifecycle_tx(&self, node: &Node<Svc>) -> Result<LifecycleTx, TransportError> {
        let (name, pubsub) = self.lifecycle_service(node)?;
        let publisher = message_publisher(&name, &pubsub)?;
        Ok(LifecycleTx {
            name,
            publisher,
            _pubsub: pubsub,
        })
    }

    /// A reader of the `lifecycle` service (the monitor; the near launcher, for `side_ready`).
    /// It is polled.
    pub fn lifecycle_rx(&self, node: &Node<Svc>) -> Result<LifecycleRx, TransportError> {
        let (name, pubsub) = self.lifecycle_service(node)?;
        let subscriber = message_subscriber(&name, &pubsub, LIFECYCLE_BUFFER)?;
        Ok(LifecycleRx {
            rejects: Rejects::default(),
            name,
            subscriber,
            _pubsub: pubsub,
        })
    }

    /// The plant's side of the state service.
    pub fn state_tx(&self, node: &Node<Svc>) -> Result<StateTx, TransportError> {
        self.state_tx_with_room(node, self.shape.n)
    }

    /// [`Domain::state_tx`] whose samples may carry up to `entries` UAV entries: a test's
    /// hostile plant, which sends more than the run's N (a plant must send exactly N).
    pub fn state_tx_with_room(
        &self,
        node: &Node<Svc>,
        entries: usize,
    ) -> Result<StateTx, TransportError> {
        let (name, pubsub, event) = self.state_services(node)?;
        let port_err = |e: &dyn fmt::Debug| TransportError::CreatePort {
            service: name.clone(),
            reason: format!("{e:?}"),
        };
        let publisher = pubsub
            .publisher_builder()
            .initial_max_slice_len(entries)
            .max_loaned_samples(1)
            .set_backpressure_handler(lockstep_backpressure)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => TransportError::Taken {
                    service: name.clone(),
                },
                e => port_err(&e),
            })?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| port_err(&e))?;
        Ok(StateTx {
            name,
            pubsub,
            publisher,
            notifier,
        })
    }

    /// A subscriber of the state service, with its wake-up listener. `buffer` is
    /// [`AGENT_BUFFER`] for a controller and [`RECORDER_BUFFER`] for a recorder. The plant starts
    /// once it counts its expected subscribers, so a process creates this port last, when it is
    /// ready for tick 0.
    pub fn state_rx(&self, node: &Node<Svc>, buffer: usize) -> Result<StateRx, TransportError> {
        let (name, pubsub, event) = self.state_services(node)?;
        let port_err = |e: &dyn fmt::Debug| TransportError::CreatePort {
            service: name.clone(),
            reason: format!("{e:?}"),
        };
        // The listener first: the plant starts when it counts the subscribers, and a subscriber
        // must not miss the wake-up of tick 0.
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| port_err(&e))?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, RECORDER_BUFFER))
            .create()
            .map_err(|e| port_err(&e))?;
        Ok(StateRx {
            name,
            subscriber,
            listener,
            _pubsub: pubsub,
        })
    }

    /// The publishing side of setpoint service `group`, for the agent (host) of its UAVs
    /// ([`RunShape::setpoint_uavs`]).
    pub fn setpoint_tx(
        &self,
        node: &Node<Svc>,
        group: usize,
    ) -> Result<SetpointTx, TransportError> {
        let room = self.shape.setpoint_uavs(group).len();
        self.setpoint_tx_with_room(node, group, room)
    }

    /// [`Domain::setpoint_tx`] whose samples hold up to `room` setpoints (at least one per UAV of
    /// the service): `encircle conform`'s flooding agent sends an answer and its copies as one
    /// sample, so that a plant takes them all in the same intake.
    pub fn setpoint_tx_with_room(
        &self,
        node: &Node<Svc>,
        group: usize,
        room: usize,
    ) -> Result<SetpointTx, TransportError> {
        let uavs = self.shape.setpoint_uavs(group);
        let room = room.max(uavs.len()).max(1);
        let (name, pubsub) = self.setpoint_service(node, group)?;
        let event = self.setpoint_event(node)?;
        let port_err = |e: &dyn fmt::Debug| TransportError::CreatePort {
            service: name.clone(),
            reason: format!("{e:?}"),
        };
        let publisher = pubsub
            .publisher_builder()
            .initial_max_slice_len(room)
            .max_loaned_samples(1)
            .set_backpressure_handler(setpoint_backpressure)
            .create()
            .map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => TransportError::Taken {
                    service: name.clone(),
                },
                e => port_err(&e),
            })?;
        let notifier = event
            .notifier_builder()
            .default_event_id(EventId::new(group))
            .create()
            .map_err(|e| port_err(&e))?;
        Ok(SetpointTx {
            name,
            uavs,
            room,
            publisher,
            notifier,
            _pubsub: pubsub,
            _event: event,
        })
    }

    /// Subscribers of every setpoint service, and one listener for all of them.
    /// `with_listener = false` skips the listener, for a reader that polls once per tick.
    pub fn setpoint_rx(
        &self,
        node: &Node<Svc>,
        buffer: usize,
        with_listener: bool,
    ) -> Result<SetpointRx, TransportError> {
        let groups = self.shape.setpoint_groups();
        let mut subscribers = Vec::with_capacity(groups);
        let mut factories = Vec::with_capacity(groups);
        for g in 0..groups {
            let (name, pubsub) = self.setpoint_service(node, g)?;
            let sub = pubsub
                .subscriber_builder()
                .buffer_size(buffer.clamp(1, RECORDER_BUFFER))
                .create()
                .map_err(|e| TransportError::CreatePort {
                    service: name,
                    reason: format!("{e:?}"),
                })?;
            subscribers.push(sub);
            factories.push(pubsub);
        }
        let event = self.setpoint_event(node)?;
        let listener = if with_listener {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| TransportError::CreatePort {
                        service: "setpoint".into(),
                        reason: format!("{e:?}"),
                    })?,
            )
        } else {
            None
        };
        Ok(SetpointRx {
            shape: self.shape,
            subscribers,
            listener,
            factories,
            _event: event,
        })
    }

    /// How many subscribers the state service has now (agents, recorders, a tunnel's relay).
    pub fn state_subscribers(&self, node: &Node<Svc>) -> Result<usize, TransportError> {
        let (_, pubsub, _) = self.state_services(node)?;
        Ok(pubsub.dynamic_config().number_of_subscribers())
    }

    /// A listener on the setpoint event, for a host's tunnel to wake on what its agents publish.
    /// (A tunnel's own relayed notifications skip its node's listeners.)
    pub fn setpoint_listener(&self, node: &Node<Svc>) -> Result<Listener<Svc>, TransportError> {
        self.setpoint_event(node)?
            .listener_builder()
            .create()
            .map_err(|e| TransportError::CreatePort {
                service: "setpoint".into(),
                reason: format!("{e:?}"),
            })
    }

    /// A tunnel's doorbell for what it puts into this domain's memory: the state's readers
    /// (`Bell::State`, on another host) or the setpoints' (`Bell::Setpoint`, on the plant's),
    /// rung only once the relayed sample is there, so that no reader wakes before its sample.
    pub fn bell(&self, node: &Node<Svc>, which: Bell) -> Result<Notifier<Svc>, TransportError> {
        let (service, event) = match which {
            Bell::State => ("state", self.state_services(node)?.2),
            Bell::Setpoint => ("setpoint", self.setpoint_event(node)?),
        };
        event
            .notifier_builder()
            .create()
            .map_err(|e| TransportError::CreatePort {
                service: service.into(),
                reason: format!("{e:?}"),
            })
    }

    /// Subscribers of the setpoint services `groups`, for the plant host's tunnel to tell which
    /// of them it has just filled with another host's setpoints ([`SetpointWatch::filled`]).
    pub fn setpoint_watch(
        &self,
        node: &Node<Svc>,
        groups: &[usize],
    ) -> Result<SetpointWatch, TransportError> {
        let mut subscribers = Vec::with_capacity(groups.len());
        let mut factories = Vec::with_capacity(groups.len());
        for &g in groups {
            let (name, pubsub) = self.setpoint_service(node, g)?;
            let sub = pubsub
                .subscriber_builder()
                .buffer_size(AGENT_BUFFER)
                .create()
                .map_err(|e| TransportError::CreatePort {
                    service: name,
                    reason: format!("{e:?}"),
                })?;
            subscribers.push((g, sub));
            factories.push(pubsub);
        }
        Ok(SetpointWatch {
            subscribers,
            _factories: factories,
        })
    }

    /// The launcher's side of the control service.
    pub fn control_tx(&self, node: &Node<Svc>) -> Result<ControlTx, TransportError> {
        let event = self.control_event(node)?;
        let notifier =
            event
                .notifier_builder()
                .create()
                .map_err(|e| TransportError::CreatePort {
                    service: "control".into(),
                    reason: format!("{e:?}"),
                })?;
        Ok(ControlTx {
            notifier,
            _event: event,
        })
    }

    /// A listener on the control service.
    pub fn control_rx(&self, node: &Node<Svc>) -> Result<ControlRx, TransportError> {
        let event = self.control_event(node)?;
        let listener =
            event
                .listener_builder()
                .create()
                .map_err(|e| TransportError::CreatePort {
                    service: "control".into(),
                    reason: format!("{e:?}"),
                })?;
        Ok(ControlRx {
            listener,
            _event: event,
        })
    }

    /// The pid of a live node of this domain named `name` (`"plant"`, `"agent-I"`, `"monitor"`,
    /// `"launcher"`), or `None` when no live node has that name. `encircle inject` signals it.
    pub fn node_pid(&self, name: &str) -> Result<Option<u32>, TransportError> {
        Ok(self.live_node(|n| n == name)?.map(|(pid, _)| pid))
    }

    /// The live process that controls UAV `uav`: its pid and node name, either an agent of its
    /// own (`agent-<uav>`) or the agent host whose range holds it (`agents-<a>-<b>`, a ≤ uav < b).
    pub fn agent_node(&self, uav: usize) -> Result<Option<(u32, String)>, TransportError> {
        let own = format!("agent-{uav}");
        self.live_node(|name| {
            name == own
                || name
                    .strip_prefix("agents-")
                    .and_then(|r| r.split_once('-'))
                    .and_then(|(a, b)| Some((a.parse::<usize>().ok()?, b.parse::<usize>().ok()?)))
                    .is_some_and(|(a, b)| (a..b).contains(&uav))
        })
    }

    /// A watch on who publishes the swarm's state: an external plant, for the launcher
    /// (docs/PROTOCOL.md). It holds the service open, so that reading it never re-opens it (an
    /// open removes dead nodes' resources, and with them the evidence of a crash).
    pub fn state_watch(&self, node: &Node<Svc>) -> Result<StateWatch, TransportError> {
        let (_, pubsub, _) = self.state_services(node)?;
        Ok(StateWatch {
            domain: self.clone(),
            pubsub,
        })
    }

    /// The live nodes of this domain, but `except` (a node name): the processes that still use
    /// its files. The launcher leaves the files of a run whose bench still runs.
    pub fn live_nodes(&self, except: &str) -> Result<Vec<Peer>, TransportError> {
        let mut live = Vec::new();
        self.list_nodes(|_, alive, pid, name| {
            if alive && name != except {
                live.push(Peer {
                    pid,
                    name: name.to_string(),
                    alive,
                });
            }
        })?;
        Ok(live)
    }

    /// Every node of the domain with details: its id, whether its process lives, pid and name.
    fn list_nodes(
        &self,
        mut f: impl FnMut(&iceoryx2::identifiers::UniqueNodeId, bool, u32, &str),
    ) -> Result<(), TransportError> {
        use iceoryx2::node::NodeView;
        Node::<Svc>::list(&self.config, |state| {
            let (id, details, alive) = match &state {
                NodeState::Alive(v) => (v.id(), v.details(), true),
                NodeState::Dead(v) => (v.id(), v.details(), false),
                _ => return CallbackProgression::Continue,
            };
            if let Some(d) = details {
                let pid = u32::try_from(d.process_id().value()).unwrap_or(0);
                f(id, alive, pid, d.name().as_str());
            }
            CallbackProgression::Continue
        })
        .map_err(|e| TransportError::Receive {
            service: format!("the node list of run {}", self.run_id),
            reason: format!("{e:?}"),
        })
    }

    /// The first live node of this domain whose name `wanted` accepts: its pid and name.
    fn live_node(
        &self,
        wanted: impl Fn(&str) -> bool,
    ) -> Result<Option<(u32, String)>, TransportError> {
        let mut found = None;
        Node::<Svc>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state {
                let details = iceoryx2::node::NodeView::details(&view);
                if let Some(d) = details.as_ref().filter(|d| wanted(d.name().as_str())) {
                    if let Ok(pid) = u32::try_from(d.process_id().value()) {
                        found = Some((pid, d.name().as_str().to_string()));
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| TransportError::Receive {
            service: format!("the node list of run {}", self.run_id),
            reason: format!("{e:?}"),
        })?;
        Ok(found)
    }

    /// Removes the resources of the domain's dead nodes, through `node`; returns how many were
    /// removed. The launcher calls it when a child dies, so that no reader keeps a dead
    /// subscriber's full buffer in the way of a lockstep publisher.
    pub fn remove_dead_nodes(&self, node: &Node<Svc>) -> u64 {
        node.try_cleanup_dead_nodes().cleanups
    }
}

/// Who publishes the swarm's state (from [`Domain::state_watch`]).
pub struct StateWatch {
    domain: Domain,
    pubsub: StateFactory,
}

impl StateWatch {
    /// Whether the state service has a writer (a plant) yet, alive or not.
    pub fn has_writer(&self) -> bool {
        self.pubsub.dynamic_config().number_of_publishers() > 0
    }

    /// The process that publishes the state, if one does. A publisher whose process died
    /// without cleaning up is reported with `alive = false` until its resources are removed; one
    /// whose node is already gone from the list is a process that has just ended, and is not
    /// reported.
    pub fn publisher(&self) -> Result<Option<Peer>, TransportError> {
        let mut owner = None;
        self.pubsub.dynamic_config().list_publishers(|p| {
            owner = Some(p.node_id);
            CallbackProgression::Stop
        });
        let Some(owner) = owner else {
            return Ok(None);
        };
        let mut found = None;
        self.domain.list_nodes(|id, alive, pid, name| {
            if *id == owner {
                found = Some(Peer {
                    pid,
                    name: name.to_string(),
                    alive,
                });
            }
        })?;
        Ok(found)
    }
}

/// A process of the run seen through iceoryx2's node list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    pub pid: u32,
    /// Its node's name.
    pub name: String,
    /// Whether its process lives (a dead one left its resources behind).
    pub alive: bool,
}

/// In lockstep (no safe overflow) a full reader's buffer makes the publisher retry: it yields,
/// and after 10 s gives up on that reader, so that a stopped reader cannot hang a run (a dead one's
/// port is removed at once by the launcher). The wait is long because a busy reader is waited
/// for in a chain: at N = 1000 the recorder encodes ~2000 messages a tick on CPUs it shares with
/// the agent hosts, a host waits for it to take its setpoints, and the plant waits for the host to
/// take its state; a shorter limit drops states or setpoints from the record of a lossless run.
fn lockstep_backpressure(info: &iceoryx2::port::BackpressureInfo) -> BackpressureAction {
    backpressure(info, Duration::from_secs(10))
}

/// An agent's setpoints in lockstep: as [`lockstep_backpressure`].
fn setpoint_backpressure(info: &iceoryx2::port::BackpressureInfo) -> BackpressureAction {
    lockstep_backpressure(info)
}

fn backpressure(info: &iceoryx2::port::BackpressureInfo, give_up: Duration) -> BackpressureAction {
    if info.elapsed_time > give_up {
        BackpressureAction::DiscardData
    } else {
        if info.retries > 64 {
            std::thread::sleep(Duration::from_micros(20));
        } else {
            std::thread::yield_now();
        }
        BackpressureAction::Retry
    }
}

/// Sends [`FaultCommand`]s.
pub struct FaultTx {
    name: String,
    publisher: Publisher<Svc, FaultCommand, ()>,
    _pubsub: PubSubFactory<Svc, FaultCommand, ()>,
}

impl FaultTx {
    /// Sends `cmd`, stamping `sent_ns`.
    pub fn send(&self, cmd: &FaultCommand) -> Result<(), TransportError> {
        let mut out = *cmd;
        out.sent_ns = crate::clock::monotonic_ns();
        send_message(&self.name, &self.publisher, out)
    }

    /// Readers connected: the plant, agents and monitors of the run.
    pub fn readers(&self) -> usize {
        self._pubsub.dynamic_config().number_of_subscribers()
    }
}

/// Messages of unknown kind a reader dropped: the first is logged (with its value), the rest
/// only counted, so that a peer of another build cannot flood the log of a loop.
#[derive(Debug, Default)]
struct Rejects(Cell<u64>);

impl Rejects {
    fn note(&self, service: &str, e: UnknownKind) {
        let n = self.0.get();
        if n == 0 {
            tracing::warn!(%service, "dropped a message: {e}; further ones are dropped silently");
        }
        self.0.set(n + 1);
    }
}

/// The publisher of a polled message service (`fault`, `lifecycle`): one sample on loan at a
/// time, and in lockstep a stopped reader's full buffer does not hang the sender for good.
fn message_publisher<T: std::fmt::Debug + ZeroCopySend>(
    name: &str,
    pubsub: &PubSubFactory<Svc, T, ()>,
) -> Result<Publisher<Svc, T, ()>, TransportError> {
    pubsub
        .publisher_builder()
        .max_loaned_samples(1)
        .set_backpressure_handler(lockstep_backpressure)
        .create()
        .map_err(|e| TransportError::CreatePort {
            service: name.into(),
            reason: format!("{e:?}"),
        })
}

/// A publish-subscribe builder with the contract's creation parameters `p`, for a service of any
/// iceoryx2 service type (the delivery bench's own as well).
pub fn with_params<S, P, H>(b: PubSubBuilder<P, H, S>, p: &PubSubParams) -> PubSubBuilder<P, H, S>
where
    S: iceoryx2::service::Service,
    P: fmt::Debug + ?Sized + IceoryxSend,
    H: fmt::Debug + ZeroCopySend,
{
    b.max_publishers(p.max_publishers)
        .max_subscribers(p.max_subscribers)
        .max_nodes(p.max_nodes)
        .subscriber_max_buffer_size(p.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(p.subscriber_max_borrowed_samples)
        .history_size(p.history_size)
        .enable_safe_overflow(p.safe_overflow)
}

/// A reader of a polled message service, holding up to `buffer` unread messages.
fn message_subscriber<T: std::fmt::Debug + ZeroCopySend>(
    name: &str,
    pubsub: &PubSubFactory<Svc, T, ()>,
    buffer: usize,
) -> Result<Subscriber<Svc, T, ()>, TransportError> {
    pubsub
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| TransportError::CreatePort {
            service: name.into(),
            reason: format!("{e:?}"),
        })
}

/// Sends one message by copy.
fn send_message<T: std::fmt::Debug + ZeroCopySend>(
    name: &str,
    publisher: &Publisher<Svc, T, ()>,
    payload: T,
) -> Result<(), TransportError> {
    let err = |e: &dyn fmt::Debug| TransportError::Send {
        service: name.into(),
        reason: format!("{e:?}"),
    };
    let sample = publisher.loan_uninit().map_err(|e| err(&e))?;
    sample.write_payload(payload).send().map_err(|e| err(&e))?;
    Ok(())
}

/// Calls `f` with every pending sample of `subscriber`, oldest first. Non-blocking.
fn drain_pending<T: std::fmt::Debug + ZeroCopySend>(
    name: &str,
    subscriber: &Subscriber<Svc, T, ()>,
    mut f: impl FnMut(&T),
) -> Result<(), TransportError> {
    loop {
        match subscriber.receive() {
            Ok(Some(s)) => f(s.payload()),
            Ok(None) => return Ok(()),
            Err(e) => {
                return Err(TransportError::Receive {
                    service: name.into(),
                    reason: format!("{e:?}"),
                })
            }
        }
    }
}

/// Receives [`FaultCommand`]s.
pub struct FaultRx {
    name: String,
    rejects: Rejects,
    subscriber: Subscriber<Svc, FaultCommand, ()>,
    _pubsub: PubSubFactory<Svc, FaultCommand, ()>,
}

impl FaultRx {
    /// Calls `f` with every pending fault, oldest first, and its decoded kind. Non-blocking. A
    /// command of unknown kind is dropped (the first one logged).
    pub fn poll(&self, mut f: impl FnMut(FaultKind, &FaultCommand)) -> Result<(), TransportError> {
        drain_pending(&self.name, &self.subscriber, |c| match c.fault_kind() {
            Ok(kind) => f(kind, c),
            Err(e) => self.rejects.note(&self.name, e),
        })
    }

    /// Commands of unknown kind dropped so far.
    pub fn rejected(&self) -> u64 {
        self.rejects.0.get()
    }
}

/// Sends [`Lifecycle`] events.
pub struct LifecycleTx {
    name: String,
    publisher: Publisher<Svc, LifecycleEvent, ()>,
    _pubsub: PubSubFactory<Svc, LifecycleEvent, ()>,
}

impl LifecycleTx {
    /// Sends `event`, stamping `sent_ns`.
    pub fn send(&self, event: &Lifecycle) -> Result<(), TransportError> {
        let mut out = event.event();
        out.sent_ns = crate::clock::monotonic_ns();
        send_message(&self.name, &self.publisher, out)
    }
}

/// Receives [`Lifecycle`] events.
pub struct LifecycleRx {
    name: String,
    rejects: Rejects,
    subscriber: Subscriber<Svc, LifecycleEvent, ()>,
    _pubsub: PubSubFactory<Svc, LifecycleEvent, ()>,
}

impl LifecycleRx {
    /// Calls `f` with every pending event, oldest first. Non-blocking. An event of unknown kind
    /// is dropped (the first one logged).
    pub fn poll(&self, mut f: impl FnMut(Lifecycle)) -> Result<(), TransportError> {
        drain_pending(
            &self.name,
            &self.subscriber,
            |e| match Lifecycle::try_from(e) {
                Ok(event) => f(event),
                Err(e) => self.rejects.note(&self.name, e),
            },
        )
    }
}

/// Publishes the swarm state and wakes its subscribers.
pub struct StateTx {
    name: String,
    pubsub: StateFactory,
    publisher: Publisher<Svc, [UavState], StateHeader>,
    notifier: Notifier<Svc>,
}

impl StateTx {
    /// Publishes the sample of header `head` and `n` entries: loans exactly `n` entries, writes
    /// entry `i` as `entry(i)` in place, writes the header with `n` and `publish_ns` set, sends
    /// and notifies. Nothing but the header and the `n` entries is written.
    pub fn publish(
        &self,
        head: StateHeader,
        n: usize,
        entry: impl FnMut(usize) -> UavState,
    ) -> Result<(), TransportError> {
        let head = StateHeader {
            n: n as u32,
            ..head
        };
        self.publish_as_is(head, n, entry)
    }

    /// As [`Self::publish`], but with the header's `n` as given, whatever the `entries` sent:
    /// what a plant that is not ours can do, and the readers must reject (the hostile bench).
    pub fn publish_as_is(
        &self,
        head: StateHeader,
        entries: usize,
        entry: impl FnMut(usize) -> UavState,
    ) -> Result<(), TransportError> {
        let err = |e: &dyn fmt::Debug| TransportError::Send {
            service: self.name.clone(),
            reason: format!("{e:?}"),
        };
        let sample = self
            .publisher
            .loan_slice_uninit(entries)
            .map_err(|e| err(&e))?;
        let mut sample = sample.write_from_fn(entry);
        *sample.user_header_mut() = StateHeader {
            publish_ns: crate::clock::monotonic_ns(),
            ..head
        };
        sample.send().map_err(|e| err(&e))?;
        self.notifier.notify().map_err(|e| err(&e))?;
        Ok(())
    }

    /// The largest `n` [`Self::publish`] takes: the run's N, which sizes the service's samples.
    pub fn max_len(&self) -> usize {
        self.publisher.initial_max_slice_len()
    }

    /// Start-up, before the first sample: connects to every subscriber now, and wakes them
    /// without a sample, so that each connects to this publisher's memory on that (empty) wake-up
    /// rather than on the first deadline. Cheap, but not free: off the hot path.
    pub fn announce(&self) -> Result<(), TransportError> {
        let err = |e: &dyn fmt::Debug| TransportError::Send {
            service: self.name.clone(),
            reason: format!("{e:?}"),
        };
        self.publisher.update_connections().map_err(|e| err(&e))?;
        self.notifier.notify().map_err(|e| err(&e))?;
        Ok(())
    }

    /// Number of subscribers currently connected (agents, recorder, monitors).
    pub fn subscribers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }

    /// Start-up only: waits until `expected` subscribers are connected, for at most `limit`.
    /// Returns the number connected on a time-out or a termination request.
    pub fn wait_for_subscribers(&self, expected: usize, limit: Duration) -> Result<(), usize> {
        let start = crate::clock::monotonic_ns();
        while self.subscribers() < expected {
            let waited = crate::clock::monotonic_ns() - start;
            if waited > limit.as_nanos() as u64 || termination_requested() {
                return Err(self.subscribers());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }
}

/// Receives the swarm state.
pub struct StateRx {
    name: String,
    subscriber: Subscriber<Svc, [UavState], StateHeader>,
    listener: Listener<Svc>,
    _pubsub: StateFactory,
}

impl StateRx {
    /// The next buffered sample, oldest first.
    pub fn receive(&self) -> Result<Option<StateSample>, TransportError> {
        self.subscriber
            .receive()
            .map_err(|e| TransportError::Receive {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })
    }

    /// Attaches to the plant's memory now (if it publishes yet): until a reader has attached, a
    /// lockstep writer drops what overflows its buffer (docs/ARCHITECTURE.md §2.3).
    pub fn connect(&self) -> Result<(), TransportError> {
        self.subscriber
            .update_connections()
            .map_err(|e| TransportError::Receive {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })
    }

    /// Whether a sample is buffered, without taking it (a reader polling for one).
    pub fn has_sample(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// The newest buffered sample, dropping older ones.
    pub fn latest(&self) -> Result<Option<StateSample>, TransportError> {
        let mut newest = None;
        while let Some(s) = self.receive()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }
}

/// Publishes the setpoints of one setpoint service's UAVs, one sample for all of them, and wakes
/// the plant once.
pub struct SetpointTx {
    name: String,
    /// The UAVs whose setpoints this service carries.
    uavs: core::ops::Range<usize>,
    /// The most setpoints one sample holds: the UAVs', unless made with more room.
    room: usize,
    publisher: Publisher<Svc, [Setpoint], ()>,
    notifier: Notifier<Svc>,
    _pubsub: SetpointFactory,
    _event: EventFactory<Svc>,
}

impl SetpointTx {
    /// Sends `batch` (at most one setpoint per UAV of the service, or the room it was made with)
    /// as one sample, stamping every `publish_ns` with the same instant, and notifies once with
    /// the service's event id. An empty batch sends nothing. More entries than that is an
    /// error, and nothing is sent.
    pub fn publish(&self, batch: &[Setpoint]) -> Result<(), TransportError> {
        let err = |e: &dyn fmt::Debug| TransportError::Send {
            service: self.name.clone(),
            reason: format!("{e:?}"),
        };
        if batch.is_empty() {
            return Ok(());
        }
        if batch.len() > self.room {
            let (len, room) = (batch.len(), self.room);
            return Err(err(&format_args!(
                "{len} setpoints in one sample, and its samples hold {room}"
            )));
        }
        let sample = self
            .publisher
            .loan_slice_uninit(batch.len())
            .map_err(|e| err(&e))?;
        let now = crate::clock::monotonic_ns();
        let sample = sample.write_from_fn(|i| Setpoint {
            publish_ns: now,
            ..batch[i]
        });
        sample.send().map_err(|e| err(&e))?;
        self.notifier.notify().map_err(|e| err(&e))?;
        Ok(())
    }

    /// The UAVs whose setpoints this service carries.
    pub fn uavs(&self) -> core::ops::Range<usize> {
        self.uavs.clone()
    }

    /// Start-up: connects to every subscriber (the plant, the recorder) now, not on the first
    /// publish inside a deadline.
    pub fn connect(&self) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| TransportError::Send {
                service: self.name.clone(),
                reason: format!("{e:?}"),
            })
    }
}

/// Receives the setpoints of every agent: one subscriber per setpoint service.
pub struct SetpointRx {
    shape: RunShape,
    subscribers: Vec<Subscriber<Svc, [Setpoint], ()>>,
    listener: Option<Listener<Svc>>,
    factories: Vec<SetpointFactory>,
    _event: EventFactory<Svc>,
}

impl SetpointRx {
    /// Calls `f` with every setpoint of every buffered sample of setpoint service `group`,
    /// oldest sample first, in the order each sample holds them. Which UAV a setpoint names is
    /// the reader's to check ([`crate::accept::accept_setpoint`]): a hostile publisher may name
    /// any.
    pub fn drain(&self, group: usize, mut f: impl FnMut(&Setpoint)) -> Result<(), TransportError> {
        let Some(sub) = self.subscribers.get(group) else {
            return Ok(());
        };
        loop {
            match sub.receive() {
                Ok(Some(s)) => s.payload().iter().for_each(&mut f),
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(TransportError::Receive {
                        service: format!("setpoint/{group}"),
                        reason: format!("{e:?}"),
                    })
                }
            }
        }
    }

    /// The UAVs of setpoint service `group`.
    pub fn uavs(&self, group: usize) -> core::ops::Range<usize> {
        self.shape.setpoint_uavs(group)
    }

    /// Start-up: connects to every agent's publisher (maps its memory) now, not on the first
    /// receive inside a deadline.
    pub fn connect(&self) -> Result<(), TransportError> {
        for (group, sub) in self.subscribers.iter().enumerate() {
            sub.update_connections()
                .map_err(|e| TransportError::Receive {
                    service: format!("setpoint/{group}"),
                    reason: format!("{e:?}"),
                })?;
        }
        Ok(())
    }

    /// Whether setpoint service `group` has a writer (its agent, or a tunnel's relay) yet.
    pub fn has_writer(&self, group: usize) -> bool {
        self.factories
            .get(group)
            .is_some_and(|f| f.dynamic_config().number_of_publishers() > 0)
    }

    /// The setpoint services read: ⌈n / batch⌉.
    pub fn groups(&self) -> usize {
        self.subscribers.len()
    }

    pub fn listener(&self) -> Option<&Listener<Svc>> {
        self.listener.as_ref()
    }
}

/// Which readers a tunnel's doorbell wakes ([`Domain::bell`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bell {
    State,
    Setpoint,
}

/// A subscriber of one setpoint service.
type SetpointSub = Subscriber<Svc, [Setpoint], ()>;

/// A tunnel's subscribers of some setpoint services ([`Domain::setpoint_watch`]).
pub struct SetpointWatch {
    subscribers: Vec<(usize, SetpointSub)>,
    _factories: Vec<SetpointFactory>,
}

impl SetpointWatch {
    /// Takes every sample that arrived, and calls `f` with the group of each service that had
    /// some and the newest one's `publish_ns` (its agent's stamp, CLOCK_MONOTONIC of its host; 0
    /// for an empty sample). Taking them keeps the watch from holding a lossless publisher back.
    pub fn filled(&self, mut f: impl FnMut(usize, u64)) {
        for (g, sub) in &self.subscribers {
            let mut newest = None;
            while let Ok(Some(sample)) = sub.receive() {
                newest = Some(sample.payload().first().map_or(0, |s| s.publish_ns));
            }
            if let Some(publish_ns) = newest {
                f(*g, publish_ns);
            }
        }
    }
}

/// Sends control events.
pub struct ControlTx {
    notifier: Notifier<Svc>,
    _event: EventFactory<Svc>,
}

impl ControlTx {
    pub fn send(&self, id: usize) -> Result<(), TransportError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(id))
            .map(|_| ())
            .map_err(|e| TransportError::Send {
                service: "control".into(),
                reason: format!("{e:?}"),
            })
    }
}

/// Receives control events.
pub struct ControlRx {
    listener: Listener<Svc>,
    _event: EventFactory<Svc>,
}

impl ControlRx {
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }
}

/// What woke a [`react`] loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Source `source` fired, with event id `id`.
    Event { source: usize, id: usize },
    /// Source `source` had a deadline attached and no event arrived in time.
    MissedDeadline { source: usize },
    /// Nothing arrived within the loop's timeout.
    Timeout,
}

/// Whether a [`react`] loop goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// How a [`react`] loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReactEnd {
    /// The callback returned [`Flow::Stop`].
    Stopped,
    /// SIGINT or SIGTERM arrived.
    TerminationRequest,
}

/// One thing a [`react`] loop waits on: a listener, and optionally a deadline by which it must
/// fire (a missed deadline is reported before the late event arrives).
pub struct Source<'a> {
    pub listener: &'a Listener<Svc>,
    pub deadline: Option<Duration>,
}

/// Blocks on a WaitSet over `sources` (no busy polling), and calls `on_wake` for every event,
/// every missed deadline, and every `timeout` without either. The WaitSet and its attachments are
/// built once, before the loop.
pub fn react(
    sources: &[Source<'_>],
    timeout: Duration,
    on_wake: impl FnMut(Wake) -> Flow,
) -> Result<ReactEnd, TransportError> {
    react_with(sources, timeout, || None, on_wake)
}

/// As [`react`], but before each wait `before_wait` may find what the wait is for (a sample it
/// slept and polled for, `crate::wake`): its [`Wake`] is handled at once. The notification that
/// came with it is still taken by the next wait, which resets the source's deadline as usual.
pub fn react_with(
    sources: &[Source<'_>],
    timeout: Duration,
    mut before_wait: impl FnMut() -> Option<Wake>,
    mut on_wake: impl FnMut(Wake) -> Flow,
) -> Result<ReactEnd, TransportError> {
    let wait_err = |e: &dyn fmt::Debug| TransportError::Wait {
        reason: format!("{e:?}"),
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Svc>()
        .map_err(|e| wait_err(&e))?;
    let mut guards = Vec::with_capacity(sources.len());
    for s in sources {
        let guard = match s.deadline {
            Some(d) => waitset.attach_deadline(s.listener, d),
            None => waitset.attach_notification(s.listener),
        }
        .map_err(|e| wait_err(&e))?;
        guards.push(guard);
    }
    let mut stop = false;
    loop {
        if let Some(wake) = before_wait() {
            if on_wake(wake) == Flow::Stop {
                return Ok(ReactEnd::Stopped);
            }
        }
        if termination_requested() {
            return Ok(ReactEnd::TerminationRequest);
        }
        let mut woke = false;
        let result = waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    woke = true;
                    stop = dispatch(&id, sources, &guards, stop, &mut on_wake);
                    if stop {
                        CallbackProgression::Stop
                    } else {
                        CallbackProgression::Continue
                    }
                },
                timeout,
            )
            .map_err(|e| wait_err(&e))?;
        if stop {
            return Ok(ReactEnd::Stopped);
        }
        if result == WaitSetRunResult::TerminationRequest {
            return Ok(ReactEnd::TerminationRequest);
        }
        if !woke && on_wake(Wake::Timeout) == Flow::Stop {
            return Ok(ReactEnd::Stopped);
        }
    }
}

/// Hands what attachment `id` reports to `on_wake`: every event of its listener, or its missed
/// deadline. Returns whether the loop stops (`stop` already, or `on_wake` said so).
fn dispatch(
    id: &WaitSetAttachmentId<Svc>,
    sources: &[Source<'_>],
    guards: &[WaitSetGuard<'_, '_, Svc>],
    mut stop: bool,
    on_wake: &mut impl FnMut(Wake) -> Flow,
) -> bool {
    for (i, g) in guards.iter().enumerate() {
        if id.has_event_from(g) {
            let _ = sources[i].listener.try_wait(|act| {
                let wake = Wake::Event {
                    source: i,
                    id: act.id.as_value(),
                };
                if !stop && on_wake(wake) == Flow::Stop {
                    stop = true;
                }
            });
        } else if id.has_missed_deadline(g)
            && !stop
            && on_wake(Wake::MissedDeadline { source: i }) == Flow::Stop
        {
            stop = true;
        }
    }
    stop
}

/// Sets iceoryx2's own log level to errors, unless `IOX2_LOG_LEVEL` says otherwise: iceoryx2
/// warns on stderr that it loaded no config file whenever something reads its global config,
/// and every process of a run uses the run's own config ([`Domain`]), so that warning only
/// misleads a bench's user. For libencircle, in a host process that set no level of its own.
pub fn quiet_iceoryx2_warnings() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Whether SIGINT or SIGTERM has arrived (iceoryx2's signal handler records them).
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}
