#!/usr/bin/env python3
"""A bench's own controller for one UAV, in place of Encircle's MPC agent.

    encircle run --external-agent 1 --run-id bench1 &        # every other process, as usual
    python examples/python/agent.py --run-id bench1 --uav 1   # this one flies UAV 1

The law is the paper's spacing rule with a PD loop instead of the MPC: the UAV's angular-speed
reference is φ_Di = φ_D + (γ/3)(Δlead − Δlag) (eq. 33), from the gaps to its neighbours ahead
and behind; the radius is pulled to R_D and the angular speed to φ_Di, within the MPC's input
bounds; and the Qball-X4's linear model (ẍ = −k_x x − c_x ẋ + b_x X_d) is inverted for the
command. The unchanged agents of the other UAVs see it as any neighbour.
"""

import argparse
import math
import sys

import encircle

K_R, D_R, K_W = 1.0, 1.8, 1.5  # radius stiffness, damping (1/s², 1/s), angular-speed gain (1/s)


def polar(u, t):
    """r, φ, ṙ, φ̇ of a UAV about the target."""
    x, y, vx, vy = u.x - t.x, u.y - t.y, u.vx - t.vx, u.vy - t.vy
    r = math.hypot(x, y)
    return r, math.atan2(y, x), (x * vx + y * vy) / r, (x * vy - y * vx) / r**2


def gaps(s, me):
    """The angles to the live neighbours just ahead and just behind (rad), and who they are."""
    phi = {i: polar(u, s.target)[1] for i, u in enumerate(s.active())
           if u.has(encircle.flags.ACTIVE) and not u.has(encircle.flags.REMOVED)}
    ahead = {i: (a - phi[me]) % (2 * math.pi) for i, a in phi.items() if i != me}
    if not ahead:
        return math.pi, math.pi, encircle.NO_UAV, encircle.NO_UAV
    lead, lag = min(ahead, key=ahead.get), max(ahead, key=ahead.get)
    return ahead[lead], 2 * math.pi - ahead[lag], lead, lag


def make_law(sc):
    r_d, phi_d, gamma = (float(sc.get(k)) for k in ("swarm.r_d", "swarm.phi_d", "swarm.gamma"))
    v1, v2 = float(sc.get("controller.v1_max")), float(sc.get("controller.v2_max"))
    q = sc.section("controller.model")

    def law(s, me):
        u, t = s.uavs[me], s.target
        r, phi, rdot, phidot = polar(u, t)
        d_lead, d_lag, lead, lag = gaps(s, me)
        phi_di = phi_d + gamma / 3 * (d_lead - d_lag)
        r_dd = max(-v1, min(v1, -K_R * (r - r_d) - D_R * rdot))
        phi_dd = max(-v2, min(v2, -K_W * (phidot - phi_di)))
        radial, tangential = r_dd - r * phidot**2, r * phi_dd + 2 * rdot * phidot
        ax = radial * math.cos(phi) - tangential * math.sin(phi) + t.ax
        ay = radial * math.sin(phi) + tangential * math.cos(phi) + t.ay
        cmd = ((ax + q["kx"] * u.x + q["cx"] * u.vx) / q["bx"], (ay + q["ky"] * u.y + q["cy"] * u.vy) / q["by"])
        return encircle.Command(cmd, phi_di, (r, phi, d_lead, d_lag), lead, lag)

    return law


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-id", required=True, help="the run to join")
    ap.add_argument("--uav", type=int, required=True, help="the UAV this agent flies")
    args = ap.parse_args()
    try:
        sc = encircle.Scenario.of_run(args.run_id)
        if sc.get("plant.vehicle") != "qball":
            print("agent.py: this example's law is for the Qball-X4 (plant.vehicle = \"qball\")", file=sys.stderr)
            return 2
        end = encircle.Agent(args.run_id, args.uav, make_law(sc), sc).run()
    except (encircle.ScenarioError, ValueError) as e:
        print(f"agent.py: {e}", file=sys.stderr)
        return 2
    print(f"agent.py: UAV {args.uav}: {end}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
