"""A run's domain and its services, created with exactly the parameters of runtime/src/service.rs.

iceoryx2 refuses to open a service whose static configuration differs from the one it was
created with, so every opener here passes the same numbers as the Rust `Domain`
(`ServiceParams` computes them). Service names are `encircle/<run id>/<service>`.
"""

import dataclasses
import fcntl
import os
import re
import time

import iceoryx2 as iox2

from . import payloads as p

MAX_RUN_ID = 40
RUNS_ROOT = "/tmp/iox2e"
RECORDER_BUFFER = 64
"""Buffer of a recorder's (and the plant's) subscriber, in samples."""
AGENT_BUFFER = 2
SPARE = 4
FAULT_PUBLISHERS = 8
FAULT_BUFFER = 16
LIFECYCLE_PUBLISHERS = 2
LIFECYCLE_READERS = 2
LIFECYCLE_BUFFER = 16
TUNNEL_PORTS = 2

_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,%d}" % MAX_RUN_ID)


class InvalidRunId(ValueError):
    pass


def check_run_id(run_id: str) -> str:
    if not _RUN_ID.fullmatch(run_id):
        raise InvalidRunId(
            f"run id {run_id!r} is not valid: use 1 to {MAX_RUN_ID} characters of A-Z, a-z, 0-9, '_' and '-'"
        )
    return run_id


def prefix_for(key: str) -> str:
    """The file prefix of a domain in /dev/shm: `iox2_e` and a 48-bit FNV-1a hash of the key."""
    h = 0xCBF29CE484222325
    for b in key.encode():
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"iox2_e{h & 0xFFFFFFFFFFFF:012x}_"


def run_dir(key: str) -> str:
    """The run's directory (iceoryx2's root; it holds `scenario.toml` and `plant.epoch`)."""
    return f"{RUNS_ROOT}/{key}"


def domain(run_id: str) -> "iox2.config.Config":
    """The iceoryx2 configuration of run `run_id`: its own file prefix and root directory."""
    check_run_id(run_id)
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(prefix_for(run_id))
    config.global_cfg.root_path = iox2.Path.new(run_dir(run_id) + "/")
    return config


def create_node(run_id: str, name: str) -> "iox2.Node":
    """A node of the run (`plant`, `agent-I`, `monitor`, …) that turns SIGINT/SIGTERM into requests.

    It is made under the host lock of the Rust processes (`/tmp/iox2e/.lock`, flock), which sweep
    dead runs' files under it: a sweeper then never sees this domain half-created."""
    config = domain(run_id)
    os.makedirs(RUNS_ROOT, exist_ok=True)
    with open(os.path.join(RUNS_ROOT, ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
    node.try_cleanup_dead_nodes()
    return node


@dataclasses.dataclass(frozen=True)
class PubSub:
    name: str
    payload: type
    max_publishers: int
    max_subscribers: int
    max_nodes: int
    subscriber_max_buffer_size: int
    subscriber_max_borrowed_samples: int
    history_size: int
    safe_overflow: bool
    pattern: str = "publish_subscribe"
    slice_len: int | None = None
    """A slice payload's length (the state's: N entries of `payload`); None for one value."""
    user_header: type | None = None
    """The user header's ctypes type (the state's `StateHeader`); None for none, `()`."""

    def payload_type(self):
        """What iceoryx2 is given: the payload, or a slice of it."""
        return self.payload if self.slice_len is None else iox2.Slice[self.payload]


@dataclasses.dataclass(frozen=True)
class Event:
    name: str
    max_notifiers: int
    max_listeners: int
    max_nodes: int
    event_id_max_value: int
    pattern: str = "event"


class ServiceParams:
    """Every service's creation parameters for a swarm of `n` (service.rs `Domain`), with `batch`
    UAVs per setpoint service (`swarm.agents_per_process`): setpoint service g carries UAVs
    g·batch .. (g+1)·batch, the last one fewer."""

    def __init__(self, n: int, lockstep: bool, bridged: bool = False, batch: int = 1):
        self.n = min(max(n, 1), p.MAX_UAVS)
        self.lockstep = lockstep
        self.extra = TUNNEL_PORTS if bridged else 0
        self.batch = min(max(batch, 1), self.n)

    @classmethod
    def of(cls, sc) -> "ServiceParams":
        """The parameters of a run of scenario `sc` (a `Scenario`)."""
        return cls(sc.n, sc.lockstep, batch=int(sc.get("swarm.agents_per_process", 1)))

    def groups(self) -> int:
        """How many setpoint services the run has."""
        return -(-self.n // self.batch)

    def uavs(self, group: int) -> range:
        """The UAVs of setpoint service `group`."""
        start = min(group * self.batch, self.n)
        return range(start, min(start + self.batch, self.n))

    def group_of(self, uav: int) -> int:
        return uav // self.batch

    def _pubsub(self, name, payload, publishers, subscribers, nodes) -> PubSub:
        e = self.extra
        return PubSub(name, payload, publishers + e, subscribers + e, nodes + e,
                      RECORDER_BUFFER, 2, 0, not self.lockstep)

    def _event(self, name, notifiers, listeners) -> Event:
        notifiers, listeners = notifiers + self.extra, listeners + self.extra
        return Event(name, notifiers, listeners, notifiers + listeners, p.MAX_UAVS)

    def state(self) -> PubSub:
        subs = self.n + SPARE + 2
        spec = self._pubsub("state", p.UavState, 1, subs, subs + 2)
        return dataclasses.replace(spec, slice_len=self.n, user_header=p.StateHeader)

    def state_event(self) -> Event:
        return self._event("state", 2 + SPARE, self.n + SPARE + 2)

    def setpoint(self, group: int) -> PubSub:
        """Setpoint service `group`: samples of up to `batch` setpoints, one per UAV that answered."""
        spec = self._pubsub(f"setpoint/{group}", p.Setpoint, 1, 2 + SPARE, 4 + SPARE)
        return dataclasses.replace(spec, slice_len=self.batch)

    def setpoint_event(self) -> Event:
        return self._event("setpoint", self.groups() + SPARE, 2 + SPARE)

    def control(self) -> Event:
        return self._event("control", 1 + SPARE, self.n + 2 + SPARE)

    def fault(self) -> PubSub:
        subs = self.n + SPARE + 2
        return self._pubsub("fault", p.FaultCommand, FAULT_PUBLISHERS, subs, subs + FAULT_PUBLISHERS)

    def lifecycle(self) -> PubSub:
        pubs, readers = LIFECYCLE_PUBLISHERS + SPARE, LIFECYCLE_READERS + SPARE
        return self._pubsub("lifecycle", p.LifecycleEvent, pubs, readers, pubs + readers)

    def all(self, n_setpoints: int | None = None) -> list:
        """Every service of the run (its setpoint services, or the first `n_setpoints`)."""
        count = self.groups() if n_setpoints is None else n_setpoints
        return [self.state(), self.state_event(), *(self.setpoint(i) for i in range(count)),
                self.setpoint_event(), self.control(), self.fault(), self.lifecycle()]


def service_name(run_id: str, suffix: str) -> "iox2.ServiceName":
    return iox2.ServiceName.new(f"encircle/{run_id}/{suffix}")


def _open_pubsub(node, run_id: str, s: PubSub):
    builder = node.service_builder(service_name(run_id, s.name)).publish_subscribe(s.payload_type())
    if s.user_header is not None:
        builder = builder.user_header(s.user_header)
    return (
        builder
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .max_nodes(s.max_nodes)
        .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(s.subscriber_max_borrowed_samples)
        .history_size(s.history_size)
        .enable_safe_overflow(s.safe_overflow)
        .open_or_create()
    )


def _open_event(node, run_id: str, s: Event):
    return (
        node.service_builder(service_name(run_id, s.name))
        .event()
        .max_notifiers(s.max_notifiers)
        .max_listeners(s.max_listeners)
        .max_nodes(s.max_nodes)
        .event_id_max_value(s.event_id_max_value)
        .open_or_create()
    )


def open_state(node, run_id: str, params: ServiceParams):
    """The `state` publish-subscribe service and its event service: (pubsub, event)."""
    return _open_pubsub(node, run_id, params.state()), _open_event(node, run_id, params.state_event())


def open_setpoint(node, run_id: str, params: ServiceParams, group: int):
    """The `setpoint/<group>` publish-subscribe service (the UAVs `params.uavs(group)`)."""
    return _open_pubsub(node, run_id, params.setpoint(group))


def read_setpoints(sample) -> list:
    """The setpoints of a sample of a setpoint service, as copies, in the order sent."""
    entries = sample.payload()
    count = entries.len()
    return list((p.Setpoint * count).from_buffer_copy(entries.as_memory_view())) if count else []


def open_setpoint_event(node, run_id: str, params: ServiceParams):
    """The `setpoint` event service shared by every setpoint service (event id = its index)."""
    return _open_event(node, run_id, params.setpoint_event())


def open_control(node, run_id: str, params: ServiceParams):
    """The `control` event service (ids in `payloads.control`)."""
    return _open_event(node, run_id, params.control())


def open_fault(node, run_id: str, params: ServiceParams):
    return _open_pubsub(node, run_id, params.fault())


def open_lifecycle(node, run_id: str, params: ServiceParams):
    return _open_pubsub(node, run_id, params.lifecycle())


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC, ns: the clock of every `*_ns` stamp of the contract."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def verify_services(node, run_id: str, params: ServiceParams, n_setpoints: int | None = None) -> list:
    """Opens every service of a run that exists (a launcher made them) and compares each one's
    static configuration with `params`; returns the differences as sentences (empty: agreement)."""
    diffs = []
    for s in params.all(n_setpoints):
        if s.pattern == "event":
            cfg = _open_event(node, run_id, s).static_config
            have = dict(max_notifiers=cfg.max_notifiers, max_listeners=cfg.max_listeners,
                        max_nodes=cfg.max_nodes, event_id_max_value=cfg.event_id_max_value)
        else:
            cfg = _open_pubsub(node, run_id, s).static_config
            have = dict(max_publishers=cfg.max_publishers, max_subscribers=cfg.max_subscribers,
                        max_nodes=cfg.max_nodes, subscriber_max_buffer_size=cfg.subscriber_max_buffer_size,
                        subscriber_max_borrowed_samples=cfg.subscriber_max_borrowed_samples,
                        history_size=cfg.history_size, safe_overflow=cfg.has_safe_overflow)
        for k, v in have.items():
            if getattr(s, k) != v:
                diffs.append(f"service {s.name}: {k} is {v} in the run, {getattr(s, k)} here")
    return diffs
