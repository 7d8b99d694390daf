#!/usr/bin/env python3
"""A bench's simulator in Python, flying the unchanged Encircle agents.

    encircle run SCENARIO --external-plant --run-id bench1 &      # agents, monitor, record
    python examples/python/plant.py --run-id bench1                # this plant takes its place

It reads the resolved scenario the launcher left in the run's directory (or `--scenario`),
simulates the vehicles as `encircle plant` does (RK4 at the scenario's rate, the accept rules,
failsafe and removal), and publishes the swarm state every tick in the scenario's mode. A real
bench replaces `encircle.Vehicles` with its bridge to the vehicles or its simulator.
"""

import argparse
import sys

import encircle


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-id", required=True, help="the run to join")
    ap.add_argument("--scenario", help="a resolved scenario (default: the one in the run's directory)")
    ap.add_argument("--expect-subscribers", type=int,
                    help="state subscribers to wait for before tick 0 (default: the launcher's expect_subscribers, else agent processes + the recorder)")
    ap.add_argument("--node-name", default="plant",
                    help="the iceoryx2 node's name (any: encircle start/stop find the state's publisher)")
    ap.add_argument("--omit-active", action="store_true",
                    help="test only: publish the UAVs without their ACTIVE flag (a buggy bench)")
    args = ap.parse_args()
    try:
        scenario = (encircle.Scenario.load(args.scenario) if args.scenario
                    else encircle.Scenario.of_run(args.run_id))
        plant = encircle.Plant(args.run_id, scenario, args.expect_subscribers, args.omit_active,
                               node_name=args.node_name)
        end = plant.run()
    except (encircle.ScenarioError, encircle.UnsupportedScenario, encircle.StartupTimeout) as e:
        print(f"plant.py: {e}", file=sys.stderr)
        return 2
    r = plant.report()
    print(f"plant.py: {end} after {r['ticks']} ticks; median {r['median_tick_us']:.1f} µs per tick; "
          f"failsafe entries {r['failsafe_entries']}, rejected setpoints {r['rejected_setpoints']}, "
          f"removals {r['removals']}, lockstep timeouts {r['lockstep_timeouts']}, overruns {r['overruns']}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
