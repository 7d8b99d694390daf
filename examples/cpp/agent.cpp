// A bench's own controller for one UAV, in C++, in place of Encircle's MPC agent.
//
//     encircle run scenarios/paper-lmpc.toml --external-agent 1 --run-id bench1 &
//     ./agent bench1 1
//
// The law is the paper's spacing rule with a PD loop instead of the MPC: the angular-speed
// reference is phi_Di = phi_D + (gamma/3)(gap_lead - gap_lag) (eq. 33), from the gaps to the
// neighbours ahead and behind; the radius is pulled to R_D and the angular speed to phi_Di within
// the MPC's input bounds; the Qball-X4's linear model (x'' = -kx x - cx x' + bx Xd) is inverted
// for the command. The library does the seat: the accept rules on each state, one answer per
// state (an MPC setpoint on the UAV's releases, an inner-loop one between), the stamps.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "encircle_lib.h"

namespace {

constexpr double K_R = 1.0, D_R = 1.8, K_W = 1.5;  // radius stiffness, damping; speed gain
constexpr double TAU = 6.283185307179586;

struct Polar {
    double r, phi, rdot, phidot;
};

Polar polar(const EncircleUavState &u, const EncircleTargetState &t) {
    double x = u.x - t.x, y = u.y - t.y, vx = u.vx - t.vx, vy = u.vy - t.vy;
    double r = std::hypot(x, y);
    return {r, std::atan2(y, x), (x * vx + y * vy) / r, (x * vy - y * vx) / (r * r)};
}

bool live(const EncircleUavState &u) {
    return (u.flags & ENCIRCLE_UAV_ACTIVE) && !(u.flags & ENCIRCLE_UAV_REMOVED);
}

// The angles to the live neighbours just ahead and just behind, rad (pi each when alone).
void gaps(const EncircleView &v, uint32_t me, double phi_me, double &lead, double &lag) {
    double ahead = TAU, behind = 0.0;
    bool any = false;
    for (uint32_t i = 0; i < v.n; ++i) {
        if (i == me || !live(v.uavs[i])) continue;
        double a = std::fmod(polar(v.uavs[i], v.header->target).phi - phi_me + 2 * TAU, TAU);
        ahead = std::min(ahead, a);
        behind = std::max(behind, a);
        any = true;
    }
    lead = any ? ahead : M_PI;
    lag = any ? TAU - behind : M_PI;
}

void law(const EncircleAgentInfo &c, const EncircleView &v, double cmd[2]) {
    const EncircleUavState &u = v.uavs[c.uav];
    const EncircleTargetState &t = v.header->target;
    Polar p = polar(u, t);
    double lead, lag;
    gaps(v, c.uav, p.phi, lead, lag);
    double phi_di = c.phi_d + c.gamma / 3 * (lead - lag);
    double r_dd = std::clamp(-K_R * (p.r - c.r_d) - D_R * p.rdot, -c.v1_max, c.v1_max);
    double phi_dd = std::clamp(-K_W * (p.phidot - phi_di), -c.v2_max, c.v2_max);
    double radial = r_dd - p.r * p.phidot * p.phidot, tangential = p.r * phi_dd + 2 * p.rdot * p.phidot;
    double ax = radial * std::cos(p.phi) - tangential * std::sin(p.phi) + t.ax;
    double ay = radial * std::sin(p.phi) + tangential * std::cos(p.phi) + t.ay;
    cmd[0] = (ax + c.model_kx * u.x + c.model_cx * u.vx) / c.model_bx;
    cmd[1] = (ay + c.model_ky * u.y + c.model_cy * u.vy) / c.model_by;
}

int fail(const char *what, EncircleStatus st) {
    std::fprintf(stderr, "agent: %s: %s: %s\n", what, encircle_status_name(st), encircle_last_error());
    return st == ENCIRCLE_INVALID_ARGUMENT || st == ENCIRCLE_NO_RUN || st == ENCIRCLE_TAKEN ? 2 : 1;
}

}  // namespace

int main(int argc, char **argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: %s RUN_ID UAV\n", argv[0]);
        return 2;
    }
    EncircleAgent *agent = nullptr;
    EncircleStatus st = encircle_agent_open(argv[1], (uint32_t)std::atoi(argv[2]), &agent);
    if (st != ENCIRCLE_OK) return fail("open", st);
    EncircleAgentInfo c;
    encircle_agent_info(agent, &c);
    if (c.vehicle != ENCIRCLE_VEHICLE_QBALL) {
        encircle_agent_close(agent);
        std::fprintf(stderr, "agent: this example's law is for the Qball-X4 (plant.vehicle = \"qball\")\n");
        return 2;
    }
    unsigned long answers = 0, releases = 0;
    double hold[2] = {0, 0};
    bool holding = false;
    EncircleView v;
    // Twice the start-up timeout of a run is ample for its first state; then one per tick.
    while ((st = encircle_agent_wait(agent, 60.0, &v)) == ENCIRCLE_OK) {
        double cmd[2];
        const EncircleUavState &u = v.uavs[c.uav];
        if (v.header->run_flags & ENCIRCLE_RUN_WAITING) {
            // Before the start, or after a STOP: hover where the wait found the vehicle.
            if (!holding) hold[0] = u.x, hold[1] = u.y, holding = true;
            cmd[0] = c.model_kx * hold[0] / c.model_bx;
            cmd[1] = c.model_ky * hold[1] / c.model_by;
        } else if (u.flags & ENCIRCLE_UAV_ACTIVE) {
            holding = false;
            law(c, v, cmd);
        } else {
            // The plant does not fly it (not ACTIVE): answer without a command.
            st = encircle_agent_skip(agent);
            if (st != ENCIRCLE_OK) break;
            ++answers;
            continue;
        }
        st = encircle_agent_publish(agent, cmd);
        if (st != ENCIRCLE_OK) break;
        ++answers;
        releases += v.release;
    }
    int code = st == ENCIRCLE_ENDED ? 0 : fail("run", st);
    std::fprintf(stderr, "agent: UAV %u: %lu answers, %lu releases; %s\n", c.uav, answers, releases,
                 st == ENCIRCLE_ENDED ? "the run ended" : "stopped on an error");
    encircle_agent_close(agent);
    return code;
}
