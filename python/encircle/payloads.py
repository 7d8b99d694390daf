"""The shared-memory payloads of the transport contract, as ctypes structures.

Each mirrors a `#[repr(C)]` type of runtime/src/msg.rs field for field, and `type_name()` returns
its versioned iceoryx2 type name: iceoryx2 compares name, size and alignment when a port
connects, so a layout that drifted from the Rust one is refused instead of misread.
"""

import ctypes
import enum

MAX_UAVS = 4096
"""The largest swarm a run can hold (a state sample carries the run's N entries, not this many)."""
NO_SETPOINT = 2**64 - 1
"""`UavState.setpoint_tick` before the plant has taken any setpoint of the UAV."""
MAX_POSITION = 1.0e4
"""The largest |x|, |y| (m) of a valid state."""
MAX_SPEED = 1.0e3
"""The largest |vx|, |vy| (m/s) of a valid state."""
NO_UAV = 2**32 - 1
"""A setpoint's neighbour field without a neighbour, or a fault for every UAV."""
PLANT = 2**32 - 2
"""`FaultCommand.uav` of a fault of the plant process."""
FLOOD_PER_TICK = 16
"""Setpoints of one UAV answering one tick that a reader takes; more are a flood."""


class flags:  # noqa: N801 (a namespace, as in msg.rs)
    """Per-UAV bits of `UavState.flags`."""

    ACTIVE = 1 << 0
    FAILSAFE = 1 << 1
    STALE_SETPOINT = 1 << 2
    INVALID_SETPOINT = 1 << 3
    INVALID_STATE = 1 << 4
    REMOVED = 1 << 5
    NEAR_MISS = 1 << 6
    LANDING = 1 << 7
    LANDED = 1 << 8


class run_flags:  # noqa: N801
    """Bits of `StateHeader.run_flags`."""

    END = 1 << 0
    LOCKSTEP = 1 << 1
    WAITING = 1 << 2


class setpoint_flags:  # noqa: N801
    """Bits of `Setpoint.flags`."""

    HOLD = 1 << 0
    FALLBACK = 1 << 1
    DELAYED_STATE = 1 << 2
    DROPPED_STATE = 1 << 3
    WAITING = 1 << 4
    FAST_PATH = 1 << 5


class control:  # noqa: N801
    """Event ids of the `control` event service."""

    START = 1
    STOP = 2
    SHUTDOWN = 3


class fault_source:  # noqa: N801
    """`FaultCommand.source`."""

    TIMELINE = 0
    INJECT = 1


class SetpointKind(enum.IntEnum):
    INNER = 0
    MPC = 1
    SKIP = 2


class SolveStatus(enum.IntEnum):
    SOLVED = 0
    ALMOST_SOLVED = 1
    INFEASIBLE = 2
    MAX_ITERATIONS = 3
    MAX_TIME = 4
    NUMERICAL_ERROR = 5
    INVALID_INPUT = 6

    def is_fallback(self) -> bool:
        return self in (SolveStatus.INFEASIBLE, SolveStatus.NUMERICAL_ERROR, SolveStatus.INVALID_INPUT)


class FaultKind(enum.IntEnum):
    """`[[fault]] kind` by wire value (never renumbered); `.name.lower()` is the scenario name."""

    AGENT_CRASH = 1
    AGENT_STALL = 2
    SETPOINT_DROP = 3
    STATE_DROP = 4
    SETPOINT_DELAY = 5
    STATE_DELAY = 6
    SENSOR_NOISE = 7
    SENSOR_BIAS = 8
    SENSOR_STUCK = 9
    GARBAGE = 10
    WIND_GUST = 11
    PLANT_CRASH = 12
    LINK_CUT = 13
    HOST_CRASH = 14


PLANT_FAULTS = frozenset(
    {
        FaultKind.SETPOINT_DROP,
        FaultKind.SETPOINT_DELAY,
        FaultKind.SENSOR_NOISE,
        FaultKind.SENSOR_BIAS,
        FaultKind.SENSOR_STUCK,
        FaultKind.GARBAGE,
        FaultKind.WIND_GUST,
        FaultKind.PLANT_CRASH,
    }
)
"""The kinds the plant itself applies (the others are the agents', the tunnel's or signals)."""


class LifecycleKind(enum.IntEnum):
    PROCESS_EXIT = 1
    PROCESS_RESTART = 2
    LINK_DOWN = 3
    LINK_UP = 4
    SIDE_READY = 5
    PEER_REFUSED = 6


_f64, _u64, _u32, _i32 = ctypes.c_double, ctypes.c_uint64, ctypes.c_uint32, ctypes.c_int32


class _Payload(ctypes.Structure):
    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        return cls._type_name

    def __repr__(self) -> str:
        fields = ", ".join(f"{name}={getattr(self, name)!r}" for name, _ in self._fields_)
        return f"{type(self).__name__}({fields})"


class TargetState(_Payload):
    _type_name = "encircle::msg::TargetState::v1"
    _fields_ = [(name, _f64) for name in ("x", "y", "vx", "vy", "ax", "ay")]


class UavState(_Payload):
    _type_name = "encircle::msg::UavState::v2"
    _fields_ = [
        ("x", _f64),
        ("y", _f64),
        ("vx", _f64),
        ("vy", _f64),
        ("theta", _f64),
        ("speed", _f64),
        ("applied", _f64 * 2),
        ("setpoint_tick", _u64),
        ("setpoint_mpc_tick", _u64),
        ("stamp_tick", _u64),
        ("flags", _u32),
        ("dropped_setpoints", _u32),
    ]

    def has(self, flag: int) -> bool:
        return self.flags & flag != 0


class StateHeader(_Payload):
    """The header of a state sample (the state service's user header); the sample's slice
    payload holds exactly `n` `UavState` entries."""

    _type_name = "encircle::msg::StateHeader::v1"
    _fields_ = [
        ("tick", _u64),
        ("t_ns", _u64),
        ("wake_ns", _u64),
        ("publish_ns", _u64),
        ("ideal_ns", _u64),
        ("n", _u32),
        ("run_flags", _u32),
        ("target", TargetState),
    ]

    def is_end(self) -> bool:
        return self.run_flags & run_flags.END != 0


class SliceOverrun(ValueError):
    """A received sample claims more elements than its payload holds."""


def slice_of(sample, element) -> tuple:
    """(count, address) of the elements of a received slice sample of `element`s.

    The count is the sample header's `number_of_elements`, never `payload().len()`: iceoryx2
    0.10's Python `Slice` of a *received* sample reports its length in bytes, so sizing an array
    by it reads far past the sample (a `Setpoint` slice of 1 reads 176 "setpoints"). The byte
    length still bounds the count from above, whichever of the two `len()` returns, so a count
    that does not fit in the payload is refused instead of read.
    """
    entries = sample.payload()
    count = int(sample.header.number_of_elements)
    if count > entries.len():
        raise SliceOverrun(
            f"a sample of {element.__name__} claims {count} elements but its payload holds at most "
            f"{entries.len()}")
    return count, entries.as_ptr()


class SwarmState:
    """A state sample read off the service: its header's fields (`tick`, `n`, `target`, ...)
    and `uavs`, its entries. `copy_of` copies a received sample, `view_of` reads it in place
    (valid until the sample is released)."""

    def __init__(self, head: StateHeader, uavs):
        self.head, self.uavs = head, uavs

    @classmethod
    def copy_of(cls, sample) -> "SwarmState":
        count, ptr = slice_of(sample, UavState)
        head = StateHeader.from_buffer_copy(sample.user_header().contents)
        uavs = (UavState * count).from_buffer_copy((UavState * count).from_address(ptr)) if count else []
        return cls(head, uavs)

    @classmethod
    def view_of(cls, sample) -> "SwarmState":
        count, ptr = slice_of(sample, UavState)
        uavs = (UavState * count).from_address(ptr) if count else []
        return cls(sample.user_header().contents, uavs)

    def __getattr__(self, name):
        return getattr(self.head, name)

    def active(self):
        """The UAVs of this run (the first `n` entries)."""
        return self.uavs[: min(self.head.n, len(self.uavs))]

    def is_end(self) -> bool:
        return self.head.is_end()

    def __repr__(self) -> str:
        return f"SwarmState(tick={self.tick}, n={self.n}, run_flags={self.run_flags:#x})"


class Setpoint(_Payload):
    _type_name = "encircle::msg::Setpoint::v2"
    _fields_ = [
        ("uav", _u32),
        ("kind", _u32),
        ("reply_tick", _u64),
        ("seq", _u64),
        ("tick", _u64),
        ("mpc_tick", _u64),
        ("state_publish_ns", _u64),
        ("release_ns", _u64),
        ("finish_ns", _u64),
        ("publish_ns", _u64),
        ("solve_ns", _u64),
        ("status", _u32),
        ("iterations", _u32),
        ("cmd", _f64 * 2),
        ("v", _f64 * 2),
        ("phi_di", _f64),
        ("input", _f64 * 4),
        ("lead", _u32),
        ("lag", _u32),
        ("absent", _u32),
        ("flags", _u32),
    ]

    def is_skip(self) -> bool:
        return self.kind == SetpointKind.SKIP

    def answered_tick(self) -> int:
        """The tick this setpoint answers (its state's, or the newer one it replies to)."""
        return max(self.tick, self.reply_tick)


class FaultCommand(_Payload):
    _type_name = "encircle::msg::FaultCommand::v2"
    _fields_ = [
        ("kind", _u32),
        ("uav", _u32),
        ("at_ns", _u64),
        ("duration_ns", _u64),
        ("seed", _u64),
        ("params", _f64 * 4),
        ("source", _u32),
        ("_reserved", _u32),
        ("sent_ns", _u64),
    ]


class LifecycleEvent(_Payload):
    _type_name = "encircle::msg::LifecycleEvent::v1"
    _fields_ = [
        ("kind", _u32),
        ("uav", _u32),
        ("pid", _u32),
        ("signal", _u32),
        ("exit_code", _i32),
        ("far_agents", _u32),
        ("at_ns", _u64),
        ("duration_ns", _u64),
        ("sent_ns", _u64),
    ]


PAYLOADS = (TargetState, UavState, StateHeader, Setpoint, FaultCommand, LifecycleEvent)
"""Every payload type of the contract."""
