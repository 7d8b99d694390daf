"""A reference plant: a bench's simulator in Python that flies the unchanged agents.

It speaks the contract as `encircle plant` does: it waits for its state subscribers, connects and
announces, then publishes the swarm state every tick, in realtime at the scenario's rate (tick 0
100 ms after the start-up) or in lockstep (it steps once every live agent has answered the
current tick). The last sample carries `END`; SHUTDOWN on `control`, SIGINT or SIGTERM end it
early. The model is `vehicles.Vehicles`.
"""

import ctypes
import os
import signal
import sys
import time

import iceoryx2 as iox2

from . import domain as d
from . import payloads as p
from .scenario import Scenario
from .vehicles import Phase, Schedule, UnsupportedScenario, Vehicles  # noqa: F401 (re-exported)

START_SETTLE_NS = 100_000_000
"""Realtime: tick 0 comes this long after the last expected subscriber connected."""
LOCKSTEP_POLL_NS = 300_000
"""Lockstep: how long the plant polls for the answers (yielding) before it blocks."""


class StartupTimeout(RuntimeError):
    pass


class Plant:
    """The plant of run `run_id` with scenario `scenario` (a resolved `Scenario`).

    `vehicles` is the model (default: `Vehicles(scenario)`, the simulation of `encircle plant`); a
    bench passes its bridge, an object with the same methods (`admit`, `accept`, `step`, `write`)
    and attributes (`n`, `tick`, `answered`, `counts`). `node_name` is free: Encircle finds the
    plant as the publisher of the run's state.
    """

    def __init__(self, run_id: str, scenario: Scenario, expect_subscribers: int | None = None,
                 omit_active: bool = False, vehicles=None, node_name: str = "plant"):
        self.run_id = d.check_run_id(run_id)
        self.sc = scenario
        self.vehicles = Vehicles(scenario) if vehicles is None else vehicles
        self.omit_active = omit_active
        self.node_name = node_name
        self.applies_faults = getattr(self.vehicles, "applies_faults", ())
        self.expect = expected_subscribers(run_id, scenario) if expect_subscribers is None else expect_subscribers
        self.lockstep = scenario.lockstep
        self.tick_ns = scenario.tick_ns()
        self.total = scenario.total_ticks()
        self.start_at = scenario.start_at_ns()
        self.schedule = Schedule(scenario)
        self.phase = self.schedule.phase_at(Phase.WAITING, 0)
        self.stop_requested = False
        self.tick_cost_ns = []
        self.overruns = 0
        self.lockstep_timeouts = 0
        self._open()

    def _open(self) -> None:
        params = self.params = d.ServiceParams.of(self.sc)
        node = self.node = d.create_node(self.run_id, self.node_name)
        self.state, state_event = d.open_state(node, self.run_id, params)
        self.publisher = (self.state.publisher_builder().initial_max_slice_len(self.sc.n).max_loaned_samples(1)
                          .backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered).create())
        self.notifier = state_event.notifier_builder().create()
        self.setpoints = [d.open_setpoint(node, self.run_id, params, g).subscriber_builder()
                          .buffer_size(d.RECORDER_BUFFER).create() for g in range(params.groups())]
        self.setpoint_listener = d.open_setpoint_event(node, self.run_id, params).listener_builder().create()
        self.control = d.open_control(node, self.run_id, params).listener_builder().create()
        self.faults = d.open_fault(node, self.run_id, params).subscriber_builder().buffer_size(d.FAULT_BUFFER).create()
        # The plant-side fault kinds it applies (docs/PROTOCOL.md §3.8): none. The monitor then
        # measures no recovery from an injected one, which had no effect here.
        with open(d.run_dir(self.run_id) + "/plant_faults", "w") as f:
            f.write("".join(f"{k}\n" for k in self.applies_faults))
        self._keep = (state_event,)

    def publish(self, k: int, wake_ns: int, ideal_ns: int, extra_flags: int) -> None:
        """Loans a sample of the swarm's N entries, zeroes them, writes tick k into the header and
        the entries, sends it and notifies."""
        n = self.sc.n
        sample = self.publisher.loan_slice_uninit(n)
        entries = sample.payload()
        ctypes.memset(entries.as_ptr(), 0, n * ctypes.sizeof(p.UavState))
        head = sample.user_header().contents
        ctypes.memset(ctypes.addressof(head), 0, ctypes.sizeof(p.StateHeader))
        head.tick, head.t_ns, head.wake_ns, head.ideal_ns = k, k * self.tick_ns, wake_ns, ideal_ns
        mode = p.run_flags.LOCKSTEP if self.lockstep else 0
        head.run_flags = mode | extra_flags | Phase.run_flags(self.phase)
        self.vehicles.write(head, (p.UavState * n).from_address(entries.as_ptr()), self.omit_active)
        head.publish_ns = d.monotonic_ns()
        sample.assume_init().send()
        self.notifier.notify()

    def take(self, group: int) -> None:
        """Takes every buffered sample of setpoint service `group` through the accept rules (per UAV,
        the newest valid setpoint wins)."""
        sub, v, service = self.setpoints[group], self.vehicles, self.params.uavs(group)
        while (sample := sub.receive()) is not None:
            batch = d.read_setpoints(sample)
            sample.delete()
            for sp in batch:
                if v.admit(service, sp):
                    v.accept(sp)

    def wait_for_subscribers(self) -> None:
        limit = float(self.sc.get("timing.startup_timeout")) * 1e9
        start = d.monotonic_ns()
        while (have := self.state.dynamic_config.number_of_subscribers) < self.expect:
            if d.monotonic_ns() - start > limit or self.stop_requested:
                raise StartupTimeout(
                    f"only {have} of {self.expect} state subscribers connected within "
                    f"{limit / 1e9} s (timing.startup_timeout): are the agents running with the same run id?")
            time.sleep(0.001)
        self.publisher.update_connections()
        self.notifier.notify()

    def _drain_faults(self) -> None:
        """Live faults: this plant applies none, and says so for those meant for it."""
        while (sample := self.faults.receive()) is not None:
            c = p.FaultCommand.from_buffer_copy(sample.payload().contents)
            sample.delete()
            if c.source == p.fault_source.INJECT and c.kind in set(map(int, p.PLANT_FAULTS)):
                print(f"plant: ignored an injected {p.FaultKind(c.kind).name.lower()}: "
                      "this plant applies no faults", file=sys.stderr)

    def _poll_outside(self) -> bool:
        """Realtime, between ticks: faults and control; True on SHUTDOWN."""
        self._drain_faults()
        return self._control(self.control.try_wait())

    def _control(self, activations) -> bool:
        shutdown = False
        for a in activations:
            if a.id.as_value == p.control.SHUTDOWN:
                shutdown = True
            else:
                self.phase = Phase.next(self.phase, self.start_at, self.vehicles.tick * self.tick_ns, a.id.as_value)
        return shutdown

    def report(self) -> dict:
        """What the plant saw: ticks, the counts of the accept rules, overruns, timeouts, and the
        median cost of a tick (µs, from the wake-up, or the answers, to the publish)."""
        costs = sorted(self.tick_cost_ns)
        median = costs[len(costs) // 2] / 1e3 if costs else 0.0
        return dict(ticks=self.vehicles.tick, **self.vehicles.counts, overruns=self.overruns,
                    lockstep_timeouts=self.lockstep_timeouts, median_tick_us=median)

    def run(self) -> str:
        """Flies the run; returns "completed" or "shutdown"."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        self.wait_for_subscribers()
        return self._run_lockstep() if self.lockstep else self._run_realtime()

    def _on_signal(self, *_):
        self.stop_requested = True

    def _run_realtime(self) -> str:
        v, total, tick_ns = self.vehicles, self.total, self.tick_ns
        start = d.monotonic_ns() + max(tick_ns, START_SETTLE_NS)
        with open(d.run_dir(self.run_id) + "/plant.epoch", "w") as f:
            f.write(f"{start}\n")
        sleep_until(start)
        self.publish(0, d.monotonic_ns(), start, p.run_flags.END if total == 0 else 0)
        shutdown = False
        for k in range(total):
            ideal = start + (k + 1) * tick_ns
            sleep_until(ideal)
            wake = d.monotonic_ns()
            self.overruns += wake > ideal + tick_ns
            for g in range(len(self.setpoints)):
                self.take(g)
            v.step(k)
            end = k + 1 == total or shutdown
            self.phase = self.schedule.phase_at(self.phase, (k + 1) * tick_ns)
            self.publish(k + 1, wake, ideal, p.run_flags.END if end else 0)
            self.tick_cost_ns.append(d.monotonic_ns() - wake)
            if end:
                break
            shutdown |= self._poll_outside() or self.stop_requested
        return "shutdown" if shutdown else "completed"

    def _run_lockstep(self) -> str:
        v = self.vehicles
        self.publish(0, d.monotonic_ns(), 0, p.run_flags.END if self.total == 0 else 0)
        if self.total == 0:
            return "completed"
        self.live = [True] * v.n
        ws = iox2.WaitSetBuilder.new().signal_handling_mode(
            iox2.SignalHandlingMode.HandleTerminationRequests).create(iox2.ServiceType.Ipc)
        guards = (ws.attach_notification(self.setpoint_listener), ws.attach_notification(self.control))
        timeout = iox2.Duration.from_secs_f64(float(self.sc.get("timing.lockstep_timeout")))
        shutdown, k = False, 0
        while True:
            timed_out = False
            if not (shutdown or self._all_answered(k)):
                shutdown, timed_out = self._wait(ws, guards, timeout, k)
            while shutdown or self._all_answered(k) or timed_out:
                began = d.monotonic_ns()
                last = self._lockstep_tick(k, shutdown)
                self.tick_cost_ns.append(d.monotonic_ns() - began)
                k += 1
                if last:
                    return "shutdown" if shutdown or self.stop_requested else "completed"
                if not any(self.live):
                    break
                self._poll_answers(k)
                timed_out = False

    def _all_answered(self, k: int) -> bool:
        a = self.vehicles.answered
        live = self.live
        return any(live) and all(not live[i] or (a[i] is not None and a[i] >= k) for i in range(len(live)))

    def _wait(self, ws, guards, timeout, k: int):
        """Blocks for setpoints or control; returns (shutdown, timed out)."""
        ids, result = ws.wait_and_process_with_timeout(timeout)
        if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt) \
                or self.stop_requested:
            return True, False
        shutdown = False
        for attachment in ids:
            if attachment.has_event_from(guards[0]):
                for a in self.setpoint_listener.try_wait():
                    group = a.id.as_value
                    if group < len(self.setpoints):
                        self.take(group)
                        for uav in self.params.uavs(group):
                            if self.vehicles.answered[uav] is not None:
                                self.live[uav] = True
            elif attachment.has_event_from(guards[1]):
                shutdown |= self._control(self.control.try_wait())
        if ids:
            return shutdown, False
        self._drop_silent(k)
        return shutdown, not any(self.live)

    def _drop_silent(self, k: int) -> None:
        """After a timeout: dead nodes' ports go, and the agents that did not answer are left out."""
        self.node.try_cleanup_dead_nodes()
        a = self.vehicles.answered
        for i, live in enumerate(self.live):
            if live and (a[i] is None or a[i] < k):
                self.live[i] = False
                self.lockstep_timeouts += 1
                print(f"plant: agent {i} did not answer tick {k} within timing.lockstep_timeout", file=sys.stderr)

    def _poll_answers(self, k: int) -> None:
        """The answers usually come within tens of µs, sooner than a blocked process wakes."""
        since = d.monotonic_ns()
        a = self.vehicles.answered
        while not self._all_answered(k) and d.monotonic_ns() - since < LOCKSTEP_POLL_NS:
            os.sched_yield()
            for g in range(len(self.setpoints)):
                if any(self.live[i] and (a[i] is None or a[i] < k) for i in self.params.uavs(g)):
                    self.take(g)

    def _lockstep_tick(self, k: int, shutdown: bool) -> bool:
        """Steps to tick k + 1 and publishes it; True if it was the last."""
        v = self.vehicles
        v.step(k)
        self._drain_faults()
        last = k + 1 == self.total or shutdown or self.stop_requested
        self.phase = self.schedule.phase_at(self.phase, (k + 1) * self.tick_ns)
        self.publish(k + 1, d.monotonic_ns(), 0, p.run_flags.END if last else 0)
        return last


def expected_subscribers(run_id: str, scenario: Scenario) -> int:
    """The state subscribers to wait for: what the launcher wrote into the run's directory
    (`expect_subscribers`), else one per agent process and the recorder."""
    try:
        with open(d.run_dir(run_id) + "/expect_subscribers") as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return scenario.agent_processes() + 1


def sleep_until(t_ns: int) -> None:
    """Sleeps to an absolute CLOCK_MONOTONIC time, the last 200 µs yielding for precision."""
    while (left := t_ns - d.monotonic_ns()) > 200_000:
        time.sleep((left - 200_000) / 1e9)
    while d.monotonic_ns() < t_ns:
        os.sched_yield()
