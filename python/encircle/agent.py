"""A bench's own agent for one UAV: the loop and the stamps of the contract, around a control law.

    agent = encircle.Agent("bench1", uav=1, law=my_law)   # my_law(state, uav) -> Command
    agent.run()                                           # ends on the plant's END or a SHUTDOWN

It speaks the contract as `encircle agent` does (docs/PROTOCOL.md §4): it answers every state
sample with exactly one setpoint, stamped with the sample's tick, a sequence number and the
CLOCK_MONOTONIC times the deadline monitor checks; a sample on the UAV's control grid (every
`controller.dt`, at the phase of `timing.releases`) is an MPC release, the others inner-loop
ticks. While the tactic waits
(`WAITING`) it commands the hover where the vehicle was when the wait began; when its own UAV is
not usable (not `ACTIVE`, removed, stale stamp) it holds its last command, or skips before the
first, and says why once.
"""

import ctypes
import dataclasses
import math
import sys

import iceoryx2 as iox2

from . import domain as d
from . import payloads as p
from .scenario import Scenario


@dataclasses.dataclass
class Command:
    """What a law returns: the vehicle's command (`Xd, Yd` for the Qball-X4, `ω, a` for the
    unicycle), and optionally what it decided from, for the record."""

    cmd: tuple
    phi_di: float = 0.0
    inputs: tuple = (0.0, 0.0, 0.0, 0.0)
    lead: int = p.NO_UAV
    lag: int = p.NO_UAV


def why_not_live(u: "p.UavState", tick: int) -> str | None:
    """Why a UAV's own entry is unusable, as the Rust agents say it (agents/src/liveness.rs)."""
    if u.has(p.flags.REMOVED):
        return "the plant removed it from the swarm (flag REMOVED)"
    if u.has(p.flags.LANDING | p.flags.LANDED):
        return "the plant landed it (flag LANDING or LANDED): a fresh setpoint takes it off"
    if not u.has(p.flags.ACTIVE):
        return "flag ACTIVE is not set: a plant sets it on every vehicle it flies"
    if u.has(p.flags.INVALID_STATE):
        return "the plant flagged its state invalid (INVALID_STATE)"
    if u.stamp_tick != tick:
        return f"its stamp_tick {u.stamp_tick} is not the sample's tick {tick}"
    if not all(math.isfinite(v) for v in (u.x, u.y, u.vx, u.vy)):
        return "its position or velocity is not finite"
    return None


class Agent:
    def __init__(self, run_id: str, uav: int, law, scenario: Scenario | None = None):
        self.run_id = d.check_run_id(run_id)
        self.sc = scenario if scenario is not None else Scenario.of_run(run_id)
        if not 0 <= uav < self.sc.n:
            raise ValueError(f"uav {uav} is out of range: the scenario has UAVs 0..{self.sc.n}")
        self.uav, self.law = uav, law
        self.per_release = self.sc.ticks("controller.dt")
        self.phase = self.sc.release_phase(uav)
        q = self.sc.section("controller.model")
        self.hover_gain = (q["kx"] / q["bx"], q["ky"] / q["by"])
        self.seq, self.last_tick, self.mpc_tick = 0, None, 0
        self.last_good: p.Setpoint | None = None
        self.hover: tuple | None = None
        self.said: set = set()
        self._open()

    def _open(self) -> None:
        params = d.ServiceParams.of(self.sc)
        self.group = params.group_of(self.uav)
        if len(params.uavs(self.group)) != 1:
            raise ValueError(f"UAV {self.uav} shares setpoint/{self.group} with UAVs {params.uavs(self.group)} "
                             "(swarm.agents_per_process > 1): an agent of one UAV needs swarm.agents_per_process = 1")
        node = self.node = d.create_node(self.run_id, f"agent-{self.uav}")
        state, state_event = d.open_state(node, self.run_id, params)
        setpoint = d.open_setpoint(node, self.run_id, params, self.group)
        strategy = (iox2.BackpressureStrategy.RetryUntilDelivered if self.sc.lockstep
                    else iox2.BackpressureStrategy.DiscardData)
        self.publisher = (setpoint.publisher_builder().initial_max_slice_len(1).max_loaned_samples(1)
                          .backpressure_strategy(strategy).create())
        self.notifier = d.open_setpoint_event(node, self.run_id, params).notifier_builder().create()
        # The listener before the subscriber: a plant starts when it counts the subscribers.
        self.listener = state_event.listener_builder().create()
        self.subscriber = state.subscriber_builder().buffer_size(d.AGENT_BUFFER).create()
        self.control = d.open_control(node, self.run_id, params).listener_builder().create()
        self._keep = (state, state_event, setpoint)

    def run(self) -> str:
        """Answers the plant's samples until its END ("completed") or a SHUTDOWN ("shutdown")."""
        ws = iox2.WaitSetBuilder.new().signal_handling_mode(
            iox2.SignalHandlingMode.HandleTerminationRequests).create(iox2.ServiceType.Ipc)
        guards = (ws.attach_notification(self.listener), ws.attach_notification(self.control))
        second = iox2.Duration.from_secs_f64(1.0)
        while True:
            ids, result = ws.wait_and_process_with_timeout(second)
            if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
                return "shutdown"
            for attachment in ids:
                if attachment.has_event_from(guards[1]):
                    if any(a.id.as_value == p.control.SHUTDOWN for a in self.control.try_wait()):
                        return "shutdown"
                elif attachment.has_event_from(guards[0]):
                    self.listener.try_wait()
                    if self._on_state():
                        return "completed"

    def _on_state(self) -> bool:
        """Answers the newest sample; True on the END sample."""
        release_ns = d.monotonic_ns()
        newest = None
        while (sample := self.subscriber.receive()) is not None:
            if newest is not None:
                newest.delete()
            newest = sample
        if newest is None:
            self.publisher.update_connections()  # the plant's announcement: connect now
            return False
        s = p.SwarmState.view_of(newest)
        try:
            if self.last_tick is not None and s.tick <= self.last_tick:
                return False
            self.last_tick = s.tick
            if s.is_end():
                return True
            self._answer(s, release_ns)
            return False
        finally:
            newest.delete()

    def _answer(self, s: "p.SwarmState", release_ns: int) -> None:
        own = s.uavs[self.uav]
        why = why_not_live(own, s.tick)
        if why is not None:
            if why not in self.said:
                self.said.add(why)
                print(f"agent {self.uav}: UAV {self.uav} is not live at tick {s.tick}: {why}", file=sys.stderr)
            self._send(self._hold(s), s, release_ns)
            return
        if s.run_flags & p.run_flags.WAITING:
            self.hover = self.hover or (own.x, own.y)
            cmd = Command((self.hover_gain[0] * self.hover[0], self.hover_gain[1] * self.hover[1]))
            self._send(self._setpoint(s, cmd, p.SetpointKind.INNER, p.setpoint_flags.WAITING), s, release_ns)
            return
        self.hover = None
        release = s.tick % self.per_release == self.phase or self.last_good is None
        began = d.monotonic_ns()
        cmd = self.law(s, self.uav)
        kind = p.SetpointKind.MPC if release else p.SetpointKind.INNER
        sp = self._setpoint(s, cmd, kind, 0)
        if release:
            self.mpc_tick = s.tick
            sp.mpc_tick, sp.solve_ns = s.tick, d.monotonic_ns() - began
        self.last_good = sp
        self._send(sp, s, release_ns)

    def _setpoint(self, s, c: Command, kind, flags: int) -> "p.Setpoint":
        sp = p.Setpoint()
        sp.uav, sp.kind, sp.flags = self.uav, int(kind), flags
        sp.mpc_tick, sp.status = self.mpc_tick, int(p.SolveStatus.SOLVED)
        sp.cmd[0], sp.cmd[1] = c.cmd
        sp.phi_di, sp.lead, sp.lag = c.phi_di, c.lead, c.lag
        for j, v in enumerate(c.inputs):
            sp.input[j] = v
        return sp

    def _hold(self, s) -> "p.Setpoint":
        """The last good command, held (as an inner-loop setpoint), or a skip before the first."""
        if self.last_good is None:
            sp = p.Setpoint()
            sp.uav, sp.kind = self.uav, int(p.SetpointKind.SKIP)
        else:
            sp = p.Setpoint.from_buffer_copy(self.last_good)
            sp.kind, sp.solve_ns = int(p.SetpointKind.INNER), 0
        sp.flags |= p.setpoint_flags.HOLD
        return sp

    def _send(self, sp: "p.Setpoint", s, release_ns: int) -> None:
        """Stamps `sp` as the answer to sample `s`, publishes it and wakes the plant."""
        sp.tick = sp.reply_tick = s.tick
        sp.seq, self.seq = self.seq, self.seq + 1
        sp.state_publish_ns, sp.release_ns = s.publish_ns, release_ns
        sp.finish_ns = d.monotonic_ns()
        sample = self.publisher.loan_slice_uninit(1)
        sp.publish_ns = d.monotonic_ns()
        ctypes.memmove(sample.payload().as_ptr(), ctypes.addressof(sp), ctypes.sizeof(sp))
        sample.assume_init().send()
        self.notifier.notify_with_custom_event_id(iox2.EventId.new(self.group))
