"""A run's domain and its services, created with exactly the parameters of runtime/src/service.rs.

iceoryx2 refuses to open a service whose static configuration differs from the one it was
created with, so every opener here passes the same numbers as the Rust `Domain`
(`ServiceParams` computes them). Service names are `encircle/<run id>/<service>`.
"""

import dataclasses
import fcntl
import os
import pwd
import re
import stat
import time

import iceoryx2 as iox2

from . import payloads as p

# iceoryx2 warns on stderr that it loaded no config file whenever something reads its global
# config; a run's processes all use the run's own config (`domain`), so that warning only
# misleads a bench's user. Its own IOX2_LOG_LEVEL still overrides this.
iox2.set_log_level_from_env_or(iox2.LogLevel.Error)

MAX_RUN_ID = 40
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
SHM_DIR = "/dev/shm"
MAX_ROOT_LEN = 107 - 13 - 19 - 30 - 6
"""The longest runtime root (with its trailing /) under which iceoryx2's socket paths fit."""

_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,%d}" % MAX_RUN_ID)


class InvalidRunId(ValueError):
    pass


class UnsafeRuntimeDir(RuntimeError):
    """The user's runtime directory, or a run's directory in it, is not private to this user."""


class NoRun(RuntimeError):
    """No run of this id for this user on this host (it may be another user's)."""


def check_run_id(run_id: str) -> str:
    if not _RUN_ID.fullmatch(run_id):
        raise InvalidRunId(
            f"run id {run_id!r} is not valid: use 1 to {MAX_RUN_ID} characters of A-Z, a-z, 0-9, '_' and '-'"
        )
    return run_id


def fnv1a_48(data: bytes) -> int:
    """The low 48 bits of the 64-bit FNV-1a hash of `data`."""
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h & 0xFFFFFFFFFFFF


def domain_id(key: str, uid: int | None = None) -> str:
    """The 12 hex digits naming domain `key` of user `uid` (default: this process's effective
    user): FNV-1a-48 of `<uid>:<key>`. The run's directory and its file prefix carry them."""
    uid = os.geteuid() if uid is None else uid
    return f"{fnv1a_48(f'{uid}:{key}'.encode()):012x}"


def prefix_for(key: str, uid: int | None = None) -> str:
    """The file prefix of a domain in /dev/shm: `iox2_e`, its domain id and `_`."""
    return f"iox2_e{domain_id(key, uid)}_"


def runtime_root() -> str:
    """The directory of this user's runs: `$XDG_RUNTIME_DIR/encircle` when that is an absolute
    path, else `/tmp/encircle-<uid>` (docs/PROTOCOL.md §2)."""
    xdg = os.environ.get("XDG_RUNTIME_DIR", "")
    if xdg.startswith("/"):
        return os.path.join(xdg, "encircle")
    return f"/tmp/encircle-{os.geteuid()}"


def _user(uid: int) -> str:
    try:
        return f"{pwd.getpwuid(uid).pw_name} (uid {uid})"
    except KeyError:
        return f"uid {uid}"


def check_private_dir(path: str) -> None:
    """Raises UnsafeRuntimeDir unless `path` is a real directory (not a link) of this user's
    that group and others may not write to: the check every Encircle process makes."""
    st = os.lstat(path)
    facts = f"owner {_user(st.st_uid)}, mode {stat.S_IMODE(st.st_mode):04o}"
    if stat.S_ISLNK(st.st_mode):
        raise UnsafeRuntimeDir(f"refusing {path} ({facts}): it is a symbolic link; remove it and run again")
    if not stat.S_ISDIR(st.st_mode):
        raise UnsafeRuntimeDir(f"refusing {path} ({facts}): it is not a directory")
    if st.st_uid != os.geteuid():
        raise UnsafeRuntimeDir(
            f"refusing {path} ({facts}): it belongs to {_user(st.st_uid)}, not to {_user(os.geteuid())}; "
            "have it removed or set XDG_RUNTIME_DIR to a directory of your own"
        )
    if st.st_mode & 0o022:
        raise UnsafeRuntimeDir(f"refusing {path} ({facts}): group or others may write to it")


def run_dir(key: str) -> str:
    """The run's directory (iceoryx2's root; it holds `scenario.toml` and `plant.epoch`)."""
    return f"{runtime_root()}/{domain_id(key)}"


def find_run(run_id: str, create: bool = True) -> str:
    """The checked directory of this user's run `run_id`. When there is none: NoRun if the run is
    found elsewhere (under this user's other runtime root, or another user's: a bench started in
    the wrong environment or as the wrong user) or `create` is false; else the directory is made
    (mode 0700), as Encircle's processes do for a run composed by hand."""
    root = runtime_root()
    if len(root) + 1 > MAX_ROOT_LEN:
        raise UnsafeRuntimeDir(f"refusing {root}: longer than the {MAX_ROOT_LEN - 1} bytes iceoryx2's socket paths leave")
    directory = run_dir(run_id)
    if not os.path.lexists(root):
        os.mkdir(root, 0o700)
    check_private_dir(root)
    if os.path.lexists(directory):
        check_private_dir(directory)
        return directory
    why = _no_run(run_id, directory)
    if not create or why.elsewhere:
        raise NoRun(why.text)
    os.mkdir(directory, 0o700)
    check_private_dir(directory)
    with open(os.path.join(directory, "key"), "w") as f:
        f.write(run_id + "\n")
    return directory


@dataclasses.dataclass(frozen=True)
class _Why:
    text: str
    elsewhere: bool


def _no_run(run_id: str, directory: str) -> _Why:
    me = _user(os.geteuid())
    text = f"there is no run {run_id} of {me} on this host (its directory would be {directory})"
    for other in (f"/tmp/encircle-{os.geteuid()}", f"/run/user/{os.geteuid()}/encircle"):
        if other != runtime_root() and os.path.isdir(f"{other}/{domain_id(run_id)}"):
            return _Why(f"{text}; it is under {other}: the run's launcher and this process disagree about "
                        "XDG_RUNTIME_DIR: start every process of a run with the same XDG_RUNTIME_DIR", True)
    owners = {}
    for name in os.listdir(SHM_DIR):
        if name.startswith("iox2_e"):
            try:
                owners.setdefault(os.lstat(os.path.join(SHM_DIR, name)).st_uid, []).append(name)
            except FileNotFoundError:
                pass
    for uid, names in sorted(owners.items()):
        if uid != os.geteuid() and any(n.startswith(prefix_for(run_id, uid)) for n in names):
            return _Why(f"{text}; a run {run_id} of {_user(uid)} is up, and this process runs as {me}: a run's "
                        "files are private to the user who started it, so start this process as that user", True)
    return _Why(f"{text}: is the run id right, and has the run started (and not ended)?", False)


def domain(run_id: str) -> "iox2.config.Config":
    """The iceoryx2 configuration of run `run_id`: its own file prefix and root directory."""
    check_run_id(run_id)
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(prefix_for(run_id))
    config.global_cfg.root_path = iox2.Path.new(run_dir(run_id) + "/")
    return config


def create_node(run_id: str, name: str) -> "iox2.Node":
    """A node of run `run_id` (`plant`, `agent-I`, `monitor`, …) that turns SIGINT/SIGTERM into
    requests. NoRun when this user has no such run but it is found elsewhere (another user's, or
    under this user's other runtime root): see `find_run`.

    It is made under the user's lock of the Rust processes (`<runtime root>/.lock`, flock),
    which sweep dead runs' files under it: a sweeper then never sees this domain half-created."""
    config = domain(run_id)
    find_run(run_id)
    lock_path = os.path.join(runtime_root(), ".lock")
    fd = os.open(lock_path, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    with os.fdopen(fd, "w") as lock:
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
    count, ptr = p.slice_of(sample, p.Setpoint)
    return list((p.Setpoint * count).from_buffer_copy((p.Setpoint * count).from_address(ptr))) if count else []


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
