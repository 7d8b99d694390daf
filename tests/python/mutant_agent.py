#!/usr/bin/env python3
"""The example agent (examples/python/agent.py) with one deliberate breach of the answer rules,
for the tests of `encircle conform agent`.

    mutant_agent.py --mutant never-release --run-id ID --uav I   # no MPC release after the first
"""

import argparse
import os
import sys

import encircle

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "examples", "python"))
import agent as example  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mutant", required=True, choices=["never-release"])
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--uav", type=int, required=True)
    args = ap.parse_args()
    sc = encircle.Scenario.of_run(args.run_id)
    a = encircle.Agent(args.run_id, args.uav, example.make_law(sc), sc)
    a.per_release, a.phase = 1 << 62, -1
    a.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
