"""A live reader of a run: the swarm states the plant publishes and the agents' setpoints.

It is one more subscriber, like `encircle monitor`: start it before the plant's tick 0 and count
it in the plant's expected subscribers to see every sample, or attach to a swarm already flying.
A realtime run drops the oldest samples of a reader that falls behind; a lockstep run waits for it.
"""

import iceoryx2 as iox2

from . import domain as d
from . import payloads as p
from .scenario import Scenario


class Observer:
    def __init__(self, run_id: str, scenario: Scenario | None = None, name: str = "observer"):
        self.run_id = d.check_run_id(run_id)
        self.sc = scenario if scenario is not None else Scenario.of_run(run_id)
        params = self.params = d.ServiceParams.of(self.sc)
        node = self.node = d.create_node(run_id, name)
        self.setpoints = [d.open_setpoint(node, run_id, params, g).subscriber_builder()
                          .buffer_size(d.RECORDER_BUFFER).create() for g in range(params.groups())]
        # Setpoints read off a service of several UAVs, until asked for by UAV.
        self._pending: dict = {}
        self._state, event = d.open_state(node, run_id, params)
        # The listener before the subscriber: a plant starts when it counts the subscribers.
        self.listener = event.listener_builder().create()
        self.subscriber = self._state.subscriber_builder().buffer_size(d.RECORDER_BUFFER).create()
        self._keep = event
        self.ended = False

    def wait(self, timeout_s: float) -> bool:
        """Blocks until the plant publishes (or `timeout_s` passes); True if it did."""
        return bool(self.listener.timed_wait(iox2.Duration.from_secs_f64(timeout_s)))

    def states(self) -> list:
        """Every state sample received since the last call, oldest first, as copies."""
        out = []
        while (sample := self.subscriber.receive()) is not None:
            s = p.SwarmState.copy_of(sample)
            sample.delete()
            self.ended |= s.is_end()
            out.append(s)
        return out

    def _read(self, group: int) -> None:
        sub = self.setpoints[group]
        while (sample := sub.receive()) is not None:
            for sp in d.read_setpoints(sample):
                self._pending.setdefault(sp.uav, []).append(sp)
            sample.delete()

    def setpoints_of(self, uav: int) -> list:
        """Every setpoint of `uav` received since the last call, oldest first, as copies."""
        self._read(self.params.group_of(uav))
        return self._pending.pop(uav, [])

    def all_setpoints(self) -> list:
        return [sp for i in range(self.sc.n) for sp in self.setpoints_of(i)]
