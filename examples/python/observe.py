#!/usr/bin/env python3
"""Reads a running swarm live: one line per second with each UAV's radius, angular speed and
flags, and the setpoints that arrived.

    python examples/python/observe.py --run-id bench1

Attach it to a realtime run at any time; in lockstep, count it in the plant's expected
subscribers (the plant then also waits for it each tick). It ends on the plant's last sample.
"""

import argparse
import math
import sys

import encircle


def line(state, setpoints: int) -> str:
    t = state.target
    parts = [f"t={state.t_ns / 1e9:7.2f}s"]
    for i, u in enumerate(state.active()):
        dx, dy = u.x - t.x, u.y - t.y
        r = math.hypot(dx, dy)
        phidot = (dx * (u.vy - t.vy) - dy * (u.vx - t.vx)) / (r * r) if r > 0 else 0.0
        parts.append(f"uav{i}: r={r:.3f} phidot={phidot:+.3f} flags={u.flags:#04x}")
    parts.append(f"setpoints={setpoints}")
    return "  ".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--scenario", help="a resolved scenario (default: the one in the run's directory)")
    ap.add_argument("--seconds", type=float, default=math.inf, help="stop after this much sim time")
    args = ap.parse_args()
    try:
        sc = encircle.Scenario.load(args.scenario) if args.scenario else encircle.Scenario.of_run(args.run_id)
    except encircle.ScenarioError as e:
        print(f"observe.py: {e}", file=sys.stderr)
        return 2
    obs = encircle.Observer(args.run_id, sc)
    next_print, setpoints, idle = 0, 0, 0.0
    while not obs.ended:
        if not obs.wait(1.0):
            idle += 1.0
            if idle >= 10.0:
                print("observe.py: no state for 10 s", file=sys.stderr)
                return 1
            continue
        idle = 0.0
        setpoints += len(obs.all_setpoints())
        for s in obs.states():
            if s.t_ns >= next_print or s.is_end():
                print(line(s, setpoints), flush=True)
                next_print, setpoints = s.t_ns + 1_000_000_000, 0
            if s.t_ns / 1e9 >= args.seconds:
                return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
