/*
 * A bench's own plant in C: the Qball-X4 (eq. 36) and the unicycle, RK4, flying the unchanged
 * Encircle agents through libencircle.
 *
 *     encircle run scenarios/paper-lmpc.toml --external-plant --run-id bench1 &
 *     ./plant bench1
 *
 * The library does the protocol and the plant's rules (which setpoint is held, failsafe,
 * removal, faults, lockstep or realtime); this file is only the vehicles. A real bench puts
 * its rig or its simulator behind the same six callbacks. Written so that its record is
 * bit-identical to `encircle plant`'s: the sums are in the order docs/PROTOCOL.md gives, and
 * it is compiled with -ffp-contract=off (no fused multiply-add).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "encircle_lib.h"

#define DRIFT_TAU 1.0 /* s: the unicycle's sideways drift under a gust or the wash decays */

typedef struct Swarm {
    EncirclePlantInfo c;
    double (*s)[4];     /* x, y, vx, vy (Qball-X4) or x, y, theta, V (unicycle) */
    double (*drift)[2]; /* the unicycle's drift velocity */
} Swarm;

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ds/dt of one vehicle, with the input u held and the external acceleration a. */
static void derivative(const Swarm *w, const double s[4], const double u[2], const double a[2],
                       double out[4]) {
    const EncirclePlantInfo *c = &w->c;
    if (c->vehicle == ENCIRCLE_VEHICLE_QBALL) {
        out[0] = s[2];
        out[1] = s[3];
        out[2] = -c->qball_kx * s[0] - c->qball_cx * s[2] + c->qball_bx * u[0] + a[0];
        out[3] = -c->qball_ky * s[1] - c->qball_cy * s[3] + c->qball_by * u[1] + a[1];
    } else {
        out[0] = s[3] * cos(s[2]);
        out[1] = s[3] * sin(s[2]);
        out[2] = u[0];
        out[3] = u[1];
    }
}

/* One classical RK4 step: s += h/6 (k1 + 2 k2 + 2 k3 + k4), u and a held. */
static void rk4(const Swarm *w, double s[4], const double u[2], const double a[2], double h) {
    double k[4][4], t[4];
    derivative(w, s, u, a, k[0]);
    for (int j = 1; j < 4; ++j) {
        double f = j < 3 ? h / 2.0 : h;
        for (int i = 0; i < 4; ++i) t[i] = s[i] + f * k[j - 1][i];
        derivative(w, t, u, a, k[j]);
    }
    for (int i = 0; i < 4; ++i) s[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
}

static void bounded(const Swarm *w, const double u[2], double out[2]) {
    out[0] = clamp(u[0], -w->c.unicycle_w_max, w->c.unicycle_w_max);
    out[1] = clamp(u[1], -w->c.unicycle_a_max, w->c.unicycle_a_max);
}

static void hover(const Swarm *w, double x, double y, double cmd[2]) {
    cmd[0] = w->c.qball_kx * x / w->c.qball_bx;
    cmd[1] = w->c.qball_ky * y / w->c.qball_by;
}

/* ---- The six callbacks the library calls. ---- */

static void initial_command(void *user, uint32_t i, double cmd[2]) {
    Swarm *w = user;
    if (w->c.vehicle == ENCIRCLE_VEHICLE_QBALL) hover(w, w->s[i][0], w->s[i][1], cmd);
    else cmd[0] = cmd[1] = 0.0;
}

static void step(void *user, uint32_t i, const double cmd[2], const double a[2], double h) {
    Swarm *w = user;
    double *s = w->s[i], *d = w->drift[i], u[2];
    if (w->c.vehicle == ENCIRCLE_VEHICLE_QBALL) {
        rk4(w, s, cmd, a, h);
        return;
    }
    static const double none[2] = {0.0, 0.0};
    bounded(w, cmd, u);
    rk4(w, s, u, none, h);
    s[3] = clamp(s[3], w->c.unicycle_v_min, w->c.unicycle_v_max);
    if (a[0] != 0.0 || a[1] != 0.0 || d[0] != 0.0 || d[1] != 0.0) {
        d[0] += h * (a[0] - d[0] / DRIFT_TAU);
        d[1] += h * (a[1] - d[1] / DRIFT_TAU);
        if (fabs(d[0]) < 1e-9 && fabs(d[1]) < 1e-9) d[0] = d[1] = 0.0;
        s[0] += h * d[0];
        s[1] += h * d[1];
    }
}

/* The Qball-X4 hovers at its hover point; the unicycle loiters at its least speed. */
static void failsafe_command(void *user, uint32_t i, const double at[2], double h, double cmd[2]) {
    Swarm *w = user;
    if (w->c.vehicle == ENCIRCLE_VEHICLE_QBALL) {
        hover(w, at[0], at[1], cmd);
    } else {
        cmd[0] = w->c.unicycle_w_max;
        cmd[1] = clamp((w->c.unicycle_v_min - w->s[i][3]) / h, -w->c.unicycle_a_max, w->c.unicycle_a_max);
    }
}

static void land(void *user, uint32_t i) {
    Swarm *w = user;
    w->drift[i][0] = w->drift[i][1] = 0.0;
    if (w->c.vehicle == ENCIRCLE_VEHICLE_QBALL) w->s[i][2] = w->s[i][3] = 0.0;
    else w->s[i][3] = 0.0;
}

static void take_off(void *user, uint32_t i) {
    Swarm *w = user;
    if (w->c.vehicle == ENCIRCLE_VEHICLE_UNICYCLE) w->s[i][3] = fmax(w->s[i][3], w->c.unicycle_v_min);
}

static void measure(void *user, uint32_t i, const double cmd[2], EncircleMeasured *m) {
    Swarm *w = user;
    const double *s = w->s[i];
    m->x = s[0];
    m->y = s[1];
    if (w->c.vehicle == ENCIRCLE_VEHICLE_QBALL) {
        m->vx = s[2], m->vy = s[3], m->speed = hypot(s[2], s[3]), m->theta = atan2(s[3], s[2]);
        m->applied[0] = cmd[0], m->applied[1] = cmd[1];
    } else {
        m->vx = s[3] * cos(s[2]) + w->drift[i][0];
        m->vy = s[3] * sin(s[2]) + w->drift[i][1];
        m->speed = s[3], m->theta = s[2];
        bounded(w, cmd, m->applied);
    }
}

static int fail(const char *what, EncircleStatus st) {
    fprintf(stderr, "plant: %s: %s: %s\n", what, encircle_status_name(st), encircle_last_error());
    return st == ENCIRCLE_INVALID_ARGUMENT || st == ENCIRCLE_NO_RUN || st == ENCIRCLE_TAKEN ? 2 : 1;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s RUN_ID\n", argv[0]);
        return 2;
    }
    EncirclePlant *plant = NULL;
    EncircleStatus st = encircle_plant_open(argv[1], NULL, &plant);
    if (st != ENCIRCLE_OK) return fail("open", st);
    Swarm w;
    encircle_plant_info(plant, &w.c);
    w.s = calloc(w.c.n, sizeof *w.s);
    w.drift = calloc(w.c.n, sizeof *w.drift);
    for (uint32_t i = 0; i < w.c.n; ++i) {
        encircle_plant_initial(plant, i, w.s[i]);
        if (w.c.vehicle == ENCIRCLE_VEHICLE_UNICYCLE) {
            w.s[i][2] = w.c.unicycle_initial_heading;
            w.s[i][3] = w.c.unicycle_initial_speed;
        }
    }
    EncircleVehicleModel model = {&w, initial_command, step, failsafe_command, land, take_off, measure};
    EncirclePlantReport r;
    st = encircle_plant_run(plant, &model, &r);
    int code = st == ENCIRCLE_OK ? 0 : fail("run", st);
    if (st == ENCIRCLE_OK)
        fprintf(stderr, "plant: %s after %llu ticks; failsafe entries %llu, rejected setpoints %llu, "
                        "removals %llu, lockstep timeouts %llu, overruns %llu\n",
                r.completed ? "completed" : "shut down", (unsigned long long)r.ticks,
                (unsigned long long)r.failsafe_entries, (unsigned long long)r.rejected_setpoints,
                (unsigned long long)r.removals, (unsigned long long)r.lockstep_timeouts,
                (unsigned long long)r.overruns);
    encircle_plant_close(plant);
    free(w.s);
    free(w.drift);
    return code;
}
