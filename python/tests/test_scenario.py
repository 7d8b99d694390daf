"""The scenario helpers a bench's own agent relies on, against the Rust side's rules."""

import os
import unittest

from encircle.scenario import Scenario

HERE = os.path.dirname(os.path.abspath(__file__))


def scenario(releases=None) -> Scenario:
    sc = Scenario.load(os.path.join(HERE, "paper-lmpc-resolved.toml"))
    if releases is not None:
        sc.data.setdefault("timing", {})["releases"] = releases
    return sc


class ReleasePhaseTest(unittest.TestCase):
    """runtime/src/timing.rs, ReleaseGrid: UAV i releases on the ticks k with k mod P = phase."""

    def test_every_uav_has_phase_zero_unless_the_releases_are_spread(self):
        for sc in (scenario(), scenario("aligned")):
            self.assertEqual([sc.release_phase(i) for i in (0, 3, 13)], [0, 0, 0])

    def test_spread_releases_take_the_uavs_index_modulo_the_control_period(self):
        sc = scenario("spread")
        self.assertEqual(sc.ticks("controller.dt"), 10)
        self.assertEqual([sc.release_phase(i) for i in (0, 3, 13, 29)], [0, 3, 3, 9])


if __name__ == "__main__":
    unittest.main()
