"""The simulated swarm of plant/src/plant.rs `Vehicles`, without transport: setpoint intake with
the accept rules, failsafe, landing and removal, the RK4 step, the near-miss check, and the state it
publishes. Every rule here is the Rust plant's, in the same order, so a lockstep run reproduces
ours bit for bit.
"""

import math

from . import payloads as p
from .dynamics import Qball, TargetPath, Unicycle, hypot


class UnsupportedScenario(ValueError):
    """The scenario asks for something this plant does not implement; the message names the key."""


def check_supported(sc) -> None:
    """Refuses what the reference plant does not implement, naming the key."""
    wash = sc.get("plant.wash", {})
    if float(wash.get("strength", 0.0)) > 0.0:
        raise UnsupportedScenario("[plant.wash] strength > 0: the rotor wash is not implemented by this plant")
    if sc.get("plant.vehicle") not in ("qball", "unicycle"):
        raise UnsupportedScenario(f"plant.vehicle = {sc.get('plant.vehicle')!r} is not implemented")
    for j, fault in enumerate(sc.get("fault", [])):
        kind = str(fault.get("kind", ""))
        if kind.upper() in p.FaultKind.__members__ and p.FaultKind[kind.upper()] in p.PLANT_FAULTS:
            raise UnsupportedScenario(
                f"fault[{j}].kind = {kind!r}: faults the plant applies are not implemented by this plant"
            )
    if len(sc.get("plant.initial")) != sc.n:
        raise UnsupportedScenario("plant.initial: one position per UAV is needed (a scatter is not resolved)")


class Phase:
    """The tactic's phase (plant.rs `Phase`): waiting, encircling or stopped."""

    WAITING, ENCIRCLING, STOPPED = "waiting", "encircling", "stopped"

    @staticmethod
    def next(phase: str, start_at_ns, t_ns: int, command=None) -> str:
        timed = phase
        if phase == Phase.WAITING and start_at_ns is not None and t_ns >= start_at_ns:
            timed = Phase.ENCIRCLING
        if command == p.control.START:
            return Phase.ENCIRCLING
        if command == p.control.STOP:
            return Phase.STOPPED
        return timed

    @staticmethod
    def run_flags(phase: str) -> int:
        return 0 if phase == Phase.ENCIRCLING else p.run_flags.WAITING


class Schedule:
    """`timing.commands` (plant.rs `Schedule`): the STOPs and STARTs the plant applies itself. The
    sample of sim time t carries the phase after `timing.start`'s rule and then every command
    with `at` <= t not applied yet, in order."""

    _IDS = {"start": p.control.START, "stop": p.control.STOP}

    def __init__(self, sc):
        from .scenario import round_half_away
        self.start_at = sc.start_at_ns()
        self.commands = [(round_half_away(float(c["at"]) * 1e9), self._IDS[c["command"]])
                         for c in sc.get("timing.commands", [])]
        self.next = 0

    def phase_at(self, phase: str, t_ns: int) -> str:
        phase = Phase.next(phase, self.start_at, t_ns)
        while self.next < len(self.commands) and self.commands[self.next][0] <= t_ns:
            phase = Phase.next(phase, self.start_at, t_ns, self.commands[self.next][1])
            self.next += 1
        return phase


AIRBORNE, DESCENDING, LANDED = "airborne", "descending", "landed"
"""A vehicle's part in a failsafe landing (plant.rs `Ground`)."""


def landing_ticks(sc):
    """`plant.failsafe = "land"`: (the setpoint age at which the landing starts, its descent) in
    ticks; None for `hover`."""
    policy = sc.get("plant.failsafe")
    if policy == "hover":
        return None
    if policy != "land":
        raise UnsupportedScenario(f"plant.failsafe = {policy!r} is not implemented")
    return sc.ticks("plant.landing.after"), sc.ticks("plant.landing.descent")


class Vehicles:
    def __init__(self, sc):
        check_supported(sc)
        n = sc.n
        self.n = n
        self.unicycle = sc.get("plant.vehicle") == "unicycle"
        if self.unicycle:
            uc = sc.section("plant.unicycle")
            self.model = Unicycle(uc)
            self.s = [[float(x), float(y), float(uc["initial_heading"]), float(uc["initial_speed"])]
                      for x, y in sc.get("plant.initial")]
            self.cmd = [[0.0, 0.0] for _ in range(n)]
        else:
            self.model = Qball(sc.section("plant.qball"))
            self.s = [[float(x), float(y), 0.0, 0.0] for x, y in sc.get("plant.initial")]
            self.cmd = [self.model.hover_command(v[0], v[1]) for v in self.s]
        self.target = TargetPath(sc.section("target"))
        self.sp_tick = [None] * n
        self.sp_seq = [None] * n
        self.sp_mpc_tick = [None] * n
        self.answered = [None] * n
        self.failsafe = [None] * n
        self.ground = [AIRBORNE] * n
        self.down_at = [0] * n
        self.landing = landing_ticks(sc)
        self.flags = [p.flags.ACTIVE] * n
        self.per_tick = [(0, 0)] * n
        self.max_command = float(sc.get("plant.max_command"))
        self.timeout_ticks = sc.ticks("timing.setpoint_timeout")
        self.removal_ticks = sc.ticks("timing.removal_timeout")
        self.h = sc.tick_s()
        self.tick_ns = sc.tick_ns()
        self.tick = 0
        self.origin_tick = 0
        self.d_min = sc.d_min()
        self.zero = [0.0, 0.0]
        self.counts = dict(failsafe_entries=0, rejected_setpoints=0, removals=0, rejoins=0, landings=0, hostile=0)
        self.separate()

    def start_at(self, k: int) -> None:
        """Starts the bookkeeping at tick k: the target moves on to k, setpoint ages count from k."""
        for j in range(self.tick, k):
            self.target.advance(j, self.h)
        self.tick = self.origin_tick = k

    def separate(self) -> None:
        """Flags every vehicle closer than d_min to another (from the true positions); a landed
        one takes no part."""
        if self.d_min <= 0.0:
            return
        near = [False] * self.n
        s = self.s
        up = [self.ground[i] != LANDED and math.isfinite(s[i][0]) and math.isfinite(s[i][1])
              for i in range(self.n)]
        for i in range(self.n):
            if not up[i]:
                continue
            for j in range(i + 1, self.n):
                if up[j]:
                    dx, dy = s[i][0] - s[j][0], s[i][1] - s[j][1]
                    # runtime/src/grid.rs `distance`: √(dx² + dy²), not hypot.
                    if math.sqrt(dx * dx + dy * dy) < self.d_min:
                        near[i] = near[j] = True
        for i in range(self.n):
            self.flags[i] = self.flags[i] | p.flags.NEAR_MISS if near[i] else self.flags[i] & ~p.flags.NEAR_MISS

    def admit(self, service: range, sp) -> bool:
        """The transport's accept rules (runtime/src/accept.rs) for `sp`, read from the setpoint
        service of the UAVs `service`: one of its UAVs, no future tick, no flood."""
        uav = sp.uav
        last, taken = self.per_tick[uav] if uav < self.n else (0, 0)
        answers = max(sp.tick, sp.reply_tick)
        taken = taken if answers <= last else 0
        if uav not in service or uav >= self.n or answers > self.tick or taken >= p.FLOOD_PER_TICK:
            self.counts["rejected_setpoints"] += 1
            self.counts["hostile"] += 1
            return False
        self.per_tick[uav] = (max(answers, last), taken + 1)
        return True

    def note_answer(self, sp) -> None:
        i, reply = sp.uav, max(sp.reply_tick, sp.tick)
        if self.answered[i] is None or reply > self.answered[i]:
            self.answered[i] = reply

    def accept(self, sp) -> bool:
        """Takes `sp` if it is valid and newer than the held one; a fresh one ends a failsafe."""
        i = sp.uav
        if i >= self.n or sp.tick > self.tick:
            self.counts["rejected_setpoints"] += 1
            return False
        self.note_answer(sp)
        if sp.kind == p.SetpointKind.SKIP:
            return False
        c0, c1 = sp.cmd[0], sp.cmd[1]
        m = self.max_command
        if not (math.isfinite(c0) and math.isfinite(c1) and abs(c0) <= m and abs(c1) <= m):
            self.flags[i] |= p.flags.INVALID_SETPOINT
            self.counts["rejected_setpoints"] += 1
            return False
        t, q = self.sp_tick[i], self.sp_seq[i]
        if t is not None and q is not None and not (sp.tick > t or (sp.tick == t and sp.seq > q)):
            return False
        self.flags[i] &= ~p.flags.INVALID_SETPOINT
        self.sp_tick[i], self.sp_seq[i], self.sp_mpc_tick[i] = sp.tick, sp.seq, sp.mpc_tick
        if self.is_stale(i):
            return True
        self.cmd[i] = [c0, c1]
        if self.failsafe[i] is not None:
            self.failsafe[i] = None
            self.flags[i] &= ~(p.flags.STALE_SETPOINT | p.flags.FAILSAFE)
        self.take_off(i)
        if self.flags[i] & p.flags.REMOVED:
            self.flags[i] &= ~p.flags.REMOVED
            self.counts["rejoins"] += 1
        return True

    def age(self, i: int) -> int:
        newest = self.sp_tick[i] if self.sp_tick[i] is not None else self.origin_tick
        return self.tick - min(max(newest, self.origin_tick), self.tick)

    def is_stale(self, i: int) -> bool:
        return self.age(i) >= self.timeout_ticks

    def step(self, k: int) -> None:
        """Integrates every vehicle over [k, k+1], then applies removal and failsafe at k+1."""
        h, model = self.h, self.model
        for i in range(self.n):
            if self.ground[i] == LANDED:
                continue
            if self.unicycle:
                if self.failsafe[i] is not None:
                    self.cmd[i] = model.loiter_command(self.s[i], h)
                model.rk4_step(self.s[i], self.cmd[i], h)
            else:
                model.rk4_step(self.s[i], self.cmd[i], self.zero, h)
        self.target.advance(k, h)
        self.tick = k + 1
        for i in range(self.n):
            if self.age(i) >= self.removal_ticks and not self.flags[i] & p.flags.REMOVED:
                self.flags[i] |= p.flags.REMOVED
                self.counts["removals"] += 1
            if self.is_stale(i) and self.failsafe[i] is None:
                self.counts["failsafe_entries"] += 1
                x, y = self.s[i][0], self.s[i][1]
                self.failsafe[i] = (x, y)
                self.flags[i] |= p.flags.STALE_SETPOINT | p.flags.FAILSAFE
                self.cmd[i] = model.loiter_command(self.s[i], h) if self.unicycle else model.hover_command(x, y)
            self.land(i)
        if self.counts["landings"] > 0:
            self.take_off_where_clear()
        self.separate()

    def land(self, i: int) -> None:
        """`plant.failsafe = "land"`: from failsafe at setpoint age `after`, LANDING (holding the
        failsafe command); `descent` later LANDED, at rest, applying no command."""
        if self.landing is None:
            return
        after, descent = self.landing
        if self.ground[i] == AIRBORNE and self.failsafe[i] is not None and self.age(i) >= after:
            self.ground[i], self.down_at[i] = DESCENDING, self.tick + descent
            self.flags[i] |= p.flags.LANDING
        if self.ground[i] == DESCENDING and self.tick >= self.down_at[i]:
            self.ground[i] = LANDED
            self.flags[i] = (self.flags[i] & ~p.flags.LANDING) | p.flags.LANDED
            self.counts["landings"] += 1
            self.cmd[i] = [0.0, 0.0]
            if self.unicycle:
                self.s[i][3] = 0.0
            else:
                self.s[i][2], self.s[i][3] = 0.0, 0.0

    def take_off(self, i: int) -> None:
        """A fresh setpoint: a vehicle still landing flies it at once; a landed one waits for a
        clear airspace (`take_off_where_clear`)."""
        if self.ground[i] == DESCENDING:
            self.ground[i] = AIRBORNE
            self.flags[i] &= ~p.flags.LANDING

    def take_off_where_clear(self) -> None:
        """Every landed vehicle with a fresh setpoint takes off if no vehicle in the air is within
        d_min of it (d² < d_min²); a unicycle at rest starts at v_min."""
        d2 = self.d_min * self.d_min
        s = self.s
        for i in range(self.n):
            if self.ground[i] != LANDED or self.failsafe[i] is not None:
                continue
            x, y = s[i][0], s[i][1]
            if any(j != i and self.ground[j] != LANDED and (s[j][0] - x) * (s[j][0] - x) + (s[j][1] - y) * (s[j][1] - y) < d2
                   for j in range(self.n)):
                continue
            self.ground[i] = AIRBORNE
            self.flags[i] &= ~p.flags.LANDED
            if self.unicycle:
                s[i][3] = max(s[i][3], self.model.v_min)

    def write(self, head, uavs, omit_active: bool = False) -> None:
        """Writes the swarm into a zeroed state sample: its header's `n` and target, and its N
        entries `uavs` (`omit_active`: a bench's bug, for tests)."""
        head.n = self.n
        t = head.target
        t.x, t.y, t.vx, t.vy, t.ax, t.ay = self.target.state
        for i in range(self.n):
            u, s, cmd = uavs[i], self.s[i], self.cmd[i]
            u.x, u.y = s[0], s[1]
            if self.unicycle:
                # + 0.0: the drift velocity of plant.rs, zero without gusts or wash.
                u.vx = s[3] * math.cos(s[2]) + 0.0
                u.vy = s[3] * math.sin(s[2]) + 0.0
                u.speed, u.theta = s[3], s[2]
                u.applied[0], u.applied[1] = self.model.clamp(cmd)
            else:
                u.vx, u.vy = s[2], s[3]
                u.speed = hypot(s[2], s[3])
                u.theta = math.atan2(s[3], s[2])
                u.applied[0], u.applied[1] = cmd
            u.stamp_tick = self.tick
            u.setpoint_tick = p.NO_SETPOINT if self.sp_tick[i] is None else self.sp_tick[i]
            u.setpoint_mpc_tick = p.NO_SETPOINT if self.sp_mpc_tick[i] is None else self.sp_mpc_tick[i]
            u.flags = self.flags[i] & ~p.flags.ACTIVE if omit_active else self.flags[i]
