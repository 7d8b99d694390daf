"""The reference plant's rules without transport, as plant/src/plant.rs tests them."""

import math
import os
import unittest

from encircle import payloads as p
from encircle.scenario import Scenario, round_half_away
from encircle.vehicles import UnsupportedScenario, Vehicles

HERE = os.path.dirname(os.path.abspath(__file__))


def scenario(**changes) -> Scenario:
    sc = Scenario.load(os.path.join(HERE, "paper-lmpc-resolved.toml"))
    for key, value in changes.items():
        section, _, name = key.rpartition("__")
        node = sc.data
        for part in section.split("__") if section else []:
            node = node.setdefault(part, {})
        node[name] = value
    return sc


def setpoint(uav, tick, seq, cmd, kind=p.SetpointKind.INNER, reply=0):
    sp = p.Setpoint(uav=uav, tick=tick, seq=seq, kind=kind, reply_tick=reply)
    sp.cmd[0], sp.cmd[1] = cmd
    return sp


class VehiclesTest(unittest.TestCase):
    def test_stale_setpoints_put_the_uav_in_failsafe_and_a_fresh_one_takes_it_out(self):
        v = Vehicles(scenario())
        timeout = v.timeout_ticks
        self.assertTrue(v.accept(setpoint(0, 0, 0, (1.0, 0.0))))
        for k in range(timeout - 1):
            v.step(k)
            self.assertFalse(v.flags[0] & p.flags.FAILSAFE, k + 1)
        v.step(timeout - 1)
        self.assertTrue(v.flags[0] & p.flags.FAILSAFE)
        self.assertEqual(v.counts["failsafe_entries"], 3)
        x, y = v.failsafe[0]
        self.assertEqual(v.cmd[0], v.model.hover_command(x, y))
        self.assertTrue(v.accept(setpoint(0, 0, 1, (0.5, 0.5))))
        self.assertTrue(v.flags[0] & p.flags.FAILSAFE, "newer but too old")
        self.assertTrue(v.accept(setpoint(0, timeout, 2, (0.5, 0.5))))
        self.assertFalse(v.flags[0] & p.flags.FAILSAFE)
        self.assertEqual(v.cmd[0], [0.5, 0.5])

    def test_a_silent_uav_is_removed_and_rejoins_on_a_fresh_setpoint(self):
        v = Vehicles(scenario())
        for k in range(v.removal_ticks + 5):
            for i in (1, 2):
                self.assertTrue(v.accept(setpoint(i, k, k, v.cmd[i])))
            v.step(k)
            self.assertEqual(bool(v.flags[0] & p.flags.REMOVED), k + 1 >= v.removal_ticks, k + 1)
        self.assertEqual(v.counts["removals"], 1)
        self.assertTrue(v.accept(setpoint(0, v.tick, 0, (0.1, 0.1))))
        self.assertFalse(v.flags[0] & (p.flags.REMOVED | p.flags.FAILSAFE))
        self.assertEqual(v.counts["rejoins"], 1)

    def test_a_silent_uav_lands_and_takes_off_once_the_air_above_is_clear(self):
        v = Vehicles(scenario())
        after, descent = v.landing
        self.assertEqual((after, descent), (100, 100))

        def fly(frm, to):
            for k in range(frm, to):
                for i in (1, 2):
                    self.assertTrue(v.accept(setpoint(i, k, k, v.cmd[i])))
                v.step(k)

        fly(0, after)
        self.assertTrue(v.flags[0] & p.flags.LANDING and v.flags[0] & p.flags.REMOVED)
        fly(after, after + descent)
        self.assertTrue(v.flags[0] & p.flags.LANDED and not v.flags[0] & p.flags.LANDING)
        self.assertEqual(v.counts["landings"], 1)
        at = list(v.s[0])
        self.assertEqual((at[2], at[3], v.cmd[0]), (0.0, 0.0, [0.0, 0.0]))
        fly(after + descent, after + descent + 50)
        self.assertEqual(v.s[0], at, "no dynamics on the ground")
        k = v.tick
        self.assertTrue(v.accept(setpoint(0, k, 0, v.model.hover_command(at[0], at[1]))))
        self.assertTrue(v.flags[0] & p.flags.LANDED and not v.flags[0] & p.flags.REMOVED)
        v.s[1] = [at[0] + 0.1, at[1], 0.0, 0.0]
        v.step(k)
        self.assertTrue(v.flags[0] & p.flags.LANDED, "UAV 1 is 0.1 m away: it waits")
        v.s[1] = [at[0] + 0.81, at[1], 0.0, 0.0]
        v.step(k + 1)
        self.assertFalse(v.flags[0] & p.flags.LANDED)

    def test_under_hover_a_silent_uav_holds_to_the_end(self):
        v = Vehicles(scenario(plant__failsafe="hover"))
        self.assertIsNone(v.landing)
        for k in range(2000):
            for i in (1, 2):
                v.accept(setpoint(i, k, k, v.cmd[i]))
            v.step(k)
        self.assertFalse(v.flags[0] & (p.flags.LANDING | p.flags.LANDED))
        with self.assertRaisesRegex(UnsupportedScenario, "plant.failsafe = 'drop'"):
            Vehicles(scenario(plant__failsafe="drop"))

    def test_hostile_setpoints_are_rejected_at_the_intake(self):
        v = Vehicles(scenario())
        v.step(0)
        self.assertFalse(v.admit(range(2, 3), setpoint(0, 1, 0, (9.0, 9.0))), "another UAV's service")
        self.assertFalse(v.admit(range(0, 1), setpoint(0, 0, 1, (0.0, 0.0), p.SetpointKind.SKIP, 2**64 - 1)))
        passed = sum(v.admit(range(1, 2), setpoint(1, 1 - q % 2, q, (0.1, 0.1))) for q in range(3 * p.FLOOD_PER_TICK))
        self.assertEqual(passed, p.FLOOD_PER_TICK)

    def test_invalid_old_and_future_setpoints_are_rejected_and_a_skip_only_answers(self):
        v = Vehicles(scenario())
        self.assertFalse(v.accept(setpoint(0, 5, 0, (1.0, 1.0))), "from the future")
        self.assertFalse(v.accept(setpoint(0, 0, 0, (float("nan"), 0.0))))
        self.assertTrue(v.flags[0] & p.flags.INVALID_SETPOINT)
        self.assertFalse(v.accept(setpoint(0, 0, 0, (1e9, 0.0))))
        self.assertFalse(v.accept(setpoint(1, 0, 0, (0.0, 0.0), p.SetpointKind.SKIP)))
        self.assertEqual(v.answered[1], 0)
        for k in range(5):
            v.step(k)
        self.assertTrue(v.accept(setpoint(0, 5, 3, (1.0, 1.0))))
        self.assertFalse(v.accept(setpoint(0, 4, 9, (2.0, 2.0))), "older tick")
        self.assertTrue(v.accept(setpoint(0, 5, 4, (3.0, 3.0))), "same tick, later sequence")
        self.assertEqual(v.cmd[0], [3.0, 3.0])

    def test_vehicles_closer_than_d_min_are_flagged(self):
        v = Vehicles(scenario())
        self.assertFalse(any(f & p.flags.NEAR_MISS for f in v.flags))
        v.s[1] = [v.s[0][0], v.s[0][1] + 0.5, 0.0, 0.0]
        v.step(0)
        self.assertEqual([bool(f & p.flags.NEAR_MISS) for f in v.flags], [True, True, False])

    def test_the_near_miss_distance_is_rusts_to_the_last_bit(self):
        # Two pairs 0.8 m apart to within one ulp, where hypot and √(dx² + dy²) round to the two
        # neighbouring doubles around d_min: runtime/src/grid.rs `distance` (and so this plant)
        # flags the second and not the first; hypot would decide both the other way.
        # plant/src/separation.rs tests the same two pairs.
        v = Vehicles(scenario())
        self.assertEqual(v.d_min, 0.8)
        for (dx, dy), near in [((0.253041415443653, 0.7589269016646284), False),
                               ((0.11742447254492078, 0.7913352597019465), True)]:
            self.assertNotEqual(math.hypot(dx, dy) < v.d_min, near, "not a boundary pair")
            v.s[0] = [dx, dy, 0.0, 0.0]
            v.s[1] = [0.0, 0.0, 0.0, 0.0]
            v.s[2] = [-5.0, -5.0, 0.0, 0.0]
            v.separate()
            got = [bool(f & p.flags.NEAR_MISS) for f in v.flags]
            self.assertEqual(got, [near, near, False], (dx, dy))

    def test_what_the_plant_does_not_implement_is_refused_by_key(self):
        with self.assertRaisesRegex(UnsupportedScenario, r"\[plant.wash\]"):
            Vehicles(scenario(plant__wash__strength=0.3))
        faults = [{"kind": "agent_crash", "uav": 0, "at": 1.0}, {"kind": "wind_gust", "uav": 1, "at": 2.0}]
        with self.assertRaisesRegex(UnsupportedScenario, r"fault\[1\].kind = 'wind_gust'"):
            Vehicles(scenario(fault=faults))
        Vehicles(scenario(fault=faults[:1]))

    def test_rounding_is_rusts(self):
        self.assertEqual([round_half_away(x) for x in (0.5, 1.5, 2.5, 2.4999)], [1, 2, 3, 2])


if __name__ == "__main__":
    unittest.main()
