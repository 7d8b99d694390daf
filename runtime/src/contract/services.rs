//! The services of a run and every parameter they are created with, as a function of the run's
//! [`RunShape`]. [`crate::service::Domain`] creates and opens its services from these specs, so
//! a bench that creates or opens one with the same numbers is compatible by construction.

use core::marker::PhantomData;
use core::mem::{align_of, size_of};

use crate::msg::{FaultCommand, LifecycleEvent, Setpoint, StateHeader, UavState, MAX_UAVS};
use crate::ZeroCopySend;

use super::Payload;

/// The run id in a service name listed without a run: `encircle/<run>/state`.
pub const RUN_PLACEHOLDER: &str = "<run>";

/// Buffer a recorder's subscriber may hold, in samples (0.64 s of state at 100 Hz). It is every
/// publish-subscribe service's `subscriber_max_buffer_size`.
pub const RECORDER_BUFFER: usize = 64;
/// Buffer of an agent's state subscriber: it only ever wants the newest sample.
pub const AGENT_BUFFER: usize = 2;
/// Spare ports on every service, for monitors attaching to a running bench and restarted agents.
pub const SPARE: usize = 4;
/// Publishers of the `fault` service: injectors and the launcher.
pub const FAULT_PUBLISHERS: usize = 8;
/// Faults a reader of the `fault` service may have pending.
pub const FAULT_BUFFER: usize = 16;
/// Publishers of the `lifecycle` service: the launcher and the tunnel of a side (the peer side's
/// events come through the tunnel's relay, counted in [`TUNNEL_PORTS`]).
pub const LIFECYCLE_PUBLISHERS: usize = 2;
/// Readers of the `lifecycle` service: the monitor and the launcher.
pub const LIFECYCLE_READERS: usize = 2;
/// Events a reader of the `lifecycle` service may have pending: a restart storm of every agent
/// host fits, and the far side's repeated `side_ready` (every 200 ms) never fills it.
pub const LIFECYCLE_BUFFER: usize = 16;
/// The ports a tunnel adds to each service it bridges (its relay's, and its wake listener).
pub const TUNNEL_PORTS: usize = 2;
/// Samples a subscriber may hold at once: a reader keeps at most the newest and the one before.
pub const BORROWED_SAMPLES: usize = 2;
/// No history for late joiners: a sample is about its own tick, and a late one misleads.
pub const HISTORY_SIZE: usize = 0;

/// The full name of service `suffix` of run `run_id`: `encircle/<run id>/<suffix>`.
pub fn service_name(run_id: &str, suffix: &str) -> String {
    format!("encircle/{run_id}/{suffix}")
}

/// What a run's service parameters depend on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct RunShape {
    /// UAVs in the swarm (`swarm.n`), within `1..=MAX_UAVS`.
    pub n: usize,
    /// `timing.mode = "lockstep"`: lossless delivery (no safe overflow: a publisher waits for a
    /// slow reader) instead of realtime delivery (a slow reader loses the oldest samples).
    pub lockstep: bool,
    /// One side of a run over a link (`deploy.far_agents` set): every service leaves room for
    /// the tunnel's ports.
    pub bridged: bool,
    /// UAVs per setpoint service (`swarm.agents_per_process`, 1 for one agent per UAV), within
    /// `1..=n`: setpoint service g carries the setpoints of UAVs `g·batch .. (g+1)·batch` (the
    /// last one fewer), as one sample per tick from the agent (host) that controls them.
    pub batch: usize,
}

/// How a publish-subscribe service is created. Every process opens it with exactly these
/// numbers; iceoryx2 refuses an opener that asks for more, or for another overflow mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct PubSubParams {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub max_nodes: usize,
    pub subscriber_max_buffer_size: usize,
    pub subscriber_max_borrowed_samples: usize,
    pub history_size: usize,
    /// Whether a full reader's buffer drops its oldest sample (realtime) or makes the publisher
    /// wait (lockstep).
    pub safe_overflow: bool,
}

/// How an event service is created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct EventParams {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_nodes: usize,
    pub event_id_max_value: usize,
}

/// The marker of a spec's payload and header types: covariant in both, owning neither, and
/// `Send + Sync` whatever they are (a spec is data about a service, not a sample).
type PayloadMarker<T, H> = PhantomData<fn() -> (Box<T>, H)>;

/// A publish-subscribe service of payload `T` (one value, or a slice `[E]`) with user header
/// `H`: the types tie the builder's payload to the table's, so that a service cannot be created
/// with a payload the contract does not list.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PubSubSpec<T: ?Sized, H = ()> {
    /// The name after `encircle/<run>/`.
    pub suffix: String,
    pub params: PubSubParams,
    /// A slice payload's length: the entries every sample carries (its publisher's
    /// `initial_max_slice_len`). `None` for a payload of one value.
    pub slice_len: Option<usize>,
    payload: PayloadMarker<T, H>,
}

/// An event service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EventSpec {
    /// The name after `encircle/<run>/` (an event service may share it with a
    /// publish-subscribe one: the pattern is part of a service's identity).
    pub suffix: &'static str,
    pub params: EventParams,
}

impl RunShape {
    /// A run of `n` UAVs (clamped to `1..=MAX_UAVS`, as a domain does).
    pub fn new(n: usize, lockstep: bool, bridged: bool) -> Self {
        Self {
            n: n.clamp(1, MAX_UAVS),
            lockstep,
            bridged,
            batch: 1,
        }
    }

    /// The same run with `batch` UAVs per setpoint service (clamped to `1..=n`).
    pub fn with_batch(self, batch: usize) -> Self {
        Self {
            batch: batch.clamp(1, self.n),
            ..self
        }
    }

    /// How many setpoint services the run has: ⌈n / batch⌉.
    pub fn setpoint_groups(self) -> usize {
        self.n.div_ceil(self.batch)
    }

    /// The UAVs of setpoint service `group` (empty past the last).
    pub fn setpoint_uavs(self, group: usize) -> core::ops::Range<usize> {
        let start = (group * self.batch).min(self.n);
        start..(start + self.batch).min(self.n)
    }

    /// The setpoint service of UAV `uav`.
    pub fn setpoint_group_of(self, uav: usize) -> usize {
        uav / self.batch
    }

    /// Ports every service adds for a tunnel.
    fn tunnel_ports(self) -> usize {
        if self.bridged {
            TUNNEL_PORTS
        } else {
            0
        }
    }

    /// Readers of the state and the fault services: every agent, the recorder and the launcher,
    /// and spares.
    fn swarm_readers(self) -> usize {
        self.n + SPARE + 2
    }

    fn pubsub<T: ?Sized, H>(
        self,
        suffix: String,
        publishers: usize,
        subscribers: usize,
        nodes: usize,
    ) -> PubSubSpec<T, H> {
        let extra = self.tunnel_ports();
        PubSubSpec {
            suffix,
            params: PubSubParams {
                max_publishers: publishers + extra,
                max_subscribers: subscribers + extra,
                max_nodes: nodes + extra,
                subscriber_max_buffer_size: RECORDER_BUFFER,
                subscriber_max_borrowed_samples: BORROWED_SAMPLES,
                history_size: HISTORY_SIZE,
                safe_overflow: !self.lockstep,
            },
            slice_len: None,
            payload: PhantomData,
        }
    }

    /// An event service; its nodes are its notifiers and listeners. Every event service takes
    /// ids up to [`MAX_UAVS`], the setpoint event's largest (a UAV index).
    fn event(self, suffix: &'static str, notifiers: usize, listeners: usize) -> EventSpec {
        let extra = self.tunnel_ports();
        let (max_notifiers, max_listeners) = (notifiers + extra, listeners + extra);
        EventSpec {
            suffix,
            params: EventParams {
                max_notifiers,
                max_listeners,
                max_nodes: max_notifiers + max_listeners,
                event_id_max_value: MAX_UAVS,
            },
        }
    }

    /// `state`: the plant publishes the swarm every tick, a [`StateHeader`] and the n entries.
    pub fn state(self) -> PubSubSpec<[UavState], StateHeader> {
        let readers = self.swarm_readers();
        PubSubSpec {
            slice_len: Some(self.n),
            ..self.pubsub("state".into(), 1, readers, readers + 2)
        }
    }

    /// `state` (event): the plant, and a restarted one, wake the state's readers.
    pub fn state_event(self) -> EventSpec {
        self.event("state", 2 + SPARE, self.swarm_readers())
    }

    /// `setpoint/<g>`: the agent (or agent host) of the UAVs [`Self::setpoint_uavs`]`(g)`
    /// publishes one sample per state sample it answers, a slice of at most `batch` setpoints,
    /// one per UAV that answered; the plant and the recorder read.
    pub fn setpoint(self, group: usize) -> PubSubSpec<[Setpoint]> {
        self.setpoint_named(format!("setpoint/{group}"))
    }

    fn setpoint_named(self, suffix: String) -> PubSubSpec<[Setpoint]> {
        PubSubSpec {
            slice_len: Some(self.batch),
            ..self.pubsub(suffix, 1, 2 + SPARE, 4 + SPARE)
        }
    }

    /// `setpoint` (event): every agent (host) wakes the plant with its setpoint service's index
    /// as the event id.
    pub fn setpoint_event(self) -> EventSpec {
        self.event("setpoint", self.setpoint_groups() + SPARE, 2 + SPARE)
    }

    /// `control` (event): the launcher and `encircle start`/`stop` tell every process.
    pub fn control_event(self) -> EventSpec {
        self.event("control", 1 + SPARE, self.n + 2 + SPARE)
    }

    /// `fault`: injectors and the launcher send faults to every process.
    pub fn fault(self) -> PubSubSpec<FaultCommand> {
        let readers = self.swarm_readers();
        self.pubsub(
            "fault".into(),
            FAULT_PUBLISHERS,
            readers,
            readers + FAULT_PUBLISHERS,
        )
    }

    /// `lifecycle`: launchers and tunnels report processes and the link to the monitor.
    pub fn lifecycle(self) -> PubSubSpec<LifecycleEvent> {
        let (publishers, readers) = (LIFECYCLE_PUBLISHERS + SPARE, LIFECYCLE_READERS + SPARE);
        self.pubsub(
            "lifecycle".into(),
            publishers,
            readers,
            publishers + readers,
        )
    }

    /// Every service of the run, named for `run_id` ([`RUN_PLACEHOLDER`] for none). The
    /// setpoint services, alike but for their index, are one entry `setpoint/<g>` of `count`
    /// ⌈n / batch⌉.
    pub fn services(self, run_id: &str) -> Vec<ServiceEntry> {
        let events = |s: EventSpec, ids: &'static str| s.entry(run_id, ids);
        vec![
            self.state().entry(run_id, 1),
            events(
                self.state_event(),
                "one wake-up per sample (the default id 0)",
            ),
            self.setpoint_named("setpoint/<g>".into())
                .entry(run_id, self.setpoint_groups()),
            events(
                self.setpoint_event(),
                "the index g of setpoint/<g>, whose UAVs are g·batch .. (g+1)·batch",
            ),
            events(self.control_event(), "flags.control: START, STOP, SHUTDOWN"),
            self.fault().entry(run_id, 1),
            self.lifecycle().entry(run_id, 1),
        ]
    }
}

/// The iceoryx2 type of a user header or payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct TypeInfo {
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// A slice's element (iceoryx2's `TypeVariant::Dynamic`) rather than one value. Not in the
    /// contract's JSON, whose `slice_len` says it; kept for the open check's diagnosis.
    #[serde(skip)]
    pub slice: bool,
}

impl TypeInfo {
    fn of<T: ZeroCopySend>() -> Self {
        Self {
            // SAFETY: `type_name` is unsafe for its implementors only; calling it has no
            // precondition.
            type_name: unsafe { <T as ZeroCopySend>::type_name() },
            size: size_of::<T>(),
            align: align_of::<T>(),
            slice: false,
        }
    }

    /// The iceoryx2 type of a slice of `T`: that of one element, of the dynamic variant.
    fn slice_of<T: ZeroCopySend>() -> Self {
        Self {
            slice: true,
            ..Self::of::<T>()
        }
    }

    /// No user header, `()`: every publish-subscribe service's but the state's.
    pub fn no_header() -> Self {
        Self::of::<()>()
    }
}

/// One service (or family of services) of a run, as `encircle contract` lists it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ServiceEntry {
    /// The full name, or the pattern of the family (`encircle/r1/setpoint/<i>`).
    pub name: String,
    #[serde(flatten)]
    pub kind: ServiceKind,
    /// Services of this entry: ⌈n / batch⌉ for `setpoint/<g>`, else 1.
    pub count: usize,
}

/// The messaging pattern of a [`ServiceEntry`] and its creation parameters.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "pattern", rename_all = "snake_case")]
pub enum ServiceKind {
    PublishSubscribe {
        /// The payload's Rust name (a key of `payloads`); of the elements, for a slice.
        payload: &'static str,
        type_name: &'static str,
        /// A slice payload's length (every sample carries this many `payload` entries); null
        /// for a payload of one value.
        slice_len: Option<usize>,
        /// The user header: `()` (size 0), or a payload of the table (`StateHeader`).
        user_header: TypeInfo,
        /// The user header's Rust name (a key of `payloads`), null for none.
        user_header_payload: Option<&'static str>,
        #[serde(flatten)]
        params: PubSubParams,
    },
    Event {
        #[serde(flatten)]
        params: EventParams,
        /// What the event ids mean.
        event_ids: &'static str,
    },
}

impl ServiceKind {
    /// What a publish-subscribe service carries, as the tables say it: `Setpoint`, or
    /// `StateHeader + 3 × UavState` for a slice under a header.
    pub fn carries(&self) -> Option<String> {
        let Self::PublishSubscribe {
            payload,
            slice_len,
            user_header_payload,
            ..
        } = self
        else {
            return None;
        };
        let body = match slice_len {
            Some(len) => format!("{len} × {payload}"),
            None => payload.to_string(),
        };
        Some(match user_header_payload {
            Some(header) => format!("{header} + {body}"),
            None => body,
        })
    }
}

impl<T: Payload> PubSubSpec<T> {
    /// The payload's iceoryx2 type.
    pub fn payload_type(&self) -> TypeInfo {
        TypeInfo::of::<T>()
    }

    /// The user header's: none.
    pub fn header_type(&self) -> TypeInfo {
        TypeInfo::no_header()
    }

    fn entry(self, run_id: &str, count: usize) -> ServiceEntry {
        let name = service_name(run_id, &self.suffix);
        pubsub_entry::<T>(name, None, None, self.params, count)
    }
}

impl<T: Payload> PubSubSpec<[T]> {
    /// The payload's iceoryx2 type, as iceoryx2 records a slice: that of one element.
    pub fn payload_type(&self) -> TypeInfo {
        TypeInfo::slice_of::<T>()
    }

    /// The user header's: none.
    pub fn header_type(&self) -> TypeInfo {
        TypeInfo::no_header()
    }

    fn entry(self, run_id: &str, count: usize) -> ServiceEntry {
        let name = service_name(run_id, &self.suffix);
        pubsub_entry::<T>(name, self.slice_len, None, self.params, count)
    }
}

impl<T: Payload, H: Payload> PubSubSpec<[T], H> {
    /// The payload's iceoryx2 type, as iceoryx2 records a slice: that of one element.
    pub fn payload_type(&self) -> TypeInfo {
        TypeInfo::slice_of::<T>()
    }

    /// The user header's iceoryx2 type.
    pub fn header_type(&self) -> TypeInfo {
        TypeInfo::of::<H>()
    }

    fn entry(self, run_id: &str, count: usize) -> ServiceEntry {
        let name = service_name(run_id, &self.suffix);
        let header = Some((TypeInfo::of::<H>(), H::NAME));
        pubsub_entry::<T>(name, self.slice_len, header, self.params, count)
    }
}

/// The entry of a publish-subscribe service of payload `T` (or a slice of `slice_len` of them)
/// under `header` (its type and name; none for `()`).
fn pubsub_entry<T: Payload>(
    name: String,
    slice_len: Option<usize>,
    header: Option<(TypeInfo, &'static str)>,
    params: PubSubParams,
    count: usize,
) -> ServiceEntry {
    ServiceEntry {
        name,
        kind: ServiceKind::PublishSubscribe {
            payload: T::NAME,
            type_name: <T as Payload>::type_name(),
            slice_len,
            user_header: header.map_or_else(TypeInfo::no_header, |h| h.0),
            user_header_payload: header.map(|h| h.1),
            params,
        },
        count,
    }
}

impl EventSpec {
    fn entry(self, run_id: &str, event_ids: &'static str) -> ServiceEntry {
        ServiceEntry {
            name: service_name(run_id, self.suffix),
            kind: ServiceKind::Event {
                params: self.params,
                event_ids,
            },
            count: 1,
        }
    }
}
