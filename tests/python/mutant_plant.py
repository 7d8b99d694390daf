#!/usr/bin/env python3
"""The reference plant with one deliberate change, for the tests of `encircle conform plant`:
each mutant is a plant a bench could plausibly write from a looser protocol, and conform must
name where it first differs.

    mutant_plant.py --mutant rk4-order --run-id ID     # h·(k1 + 2k2 + 2k3 + k4)/6, not h/6·(…)
    mutant_plant.py --mutant failsafe-late --run-id ID # failsafe one tick after the timeout
    mutant_plant.py --mutant no-flood-limit ...        # takes every setpoint of a tick
    mutant_plant.py --mutant no-command-check ...      # flies commands above plant.max_command
    mutant_plant.py --mutant stale-stamp ...           # stamp_tick one tick behind the sample
"""

import argparse
import sys

import encircle
from encircle import dynamics, vehicles


def rk4_reordered(self, s, u, a, h):
    """The Qball-X4's RK4 with the sum scaled after it: algebraically the same step."""
    f = self.derivative
    k1 = f(s, u, a)
    k2 = f([s[i] + h / 2.0 * k1[i] for i in range(4)], u, a)
    k3 = f([s[i] + h / 2.0 * k2[i] for i in range(4)], u, a)
    k4 = f([s[i] + h * k3[i] for i in range(4)], u, a)
    for i in range(4):
        s[i] += h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0


def failsafe_late(self, i):
    """Stale only one tick after the setpoint timeout."""
    return self.age(i) >= self.timeout_ticks + 1


def no_command_check():
    """Commands above plant.max_command are flown (NaN is still refused)."""
    init = vehicles.Vehicles.__init__

    def patched(self, sc):
        init(self, sc)
        self.max_command = float("inf")

    vehicles.Vehicles.__init__ = patched


def stale_stamp():
    """Every entry stamped one tick old (a plant that stamps the tick it read its sensors on)."""
    write = vehicles.Vehicles.write

    def patched(self, head, uavs, omit_active=False):
        write(self, head, uavs, omit_active)
        for i in range(self.n):
            uavs[i].stamp_tick = max(self.tick - 1, 0)

    vehicles.Vehicles.write = patched


MUTANTS = {
    "rk4-order": lambda: setattr(dynamics.Qball, "rk4_step", rk4_reordered),
    "failsafe-late": lambda: setattr(vehicles.Vehicles, "is_stale", failsafe_late),
    "no-flood-limit": lambda: setattr(vehicles.p, "FLOOD_PER_TICK", 1 << 62),
    "no-command-check": no_command_check,
    "stale-stamp": stale_stamp,
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mutant", required=True, choices=sorted(MUTANTS))
    ap.add_argument("--run-id", required=True)
    args = ap.parse_args()
    MUTANTS[args.mutant]()
    plant = encircle.Plant(args.run_id, encircle.Scenario.of_run(args.run_id))
    plant.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
