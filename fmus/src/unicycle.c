/*
 * The unicycle (Sec. III-B): state [x, y, theta, V], command [omega, accel] clamped to
 * [-w_max, w_max] x [-a_max, a_max]; x' = V cos(theta), y' = V sin(theta), theta' = omega,
 * V' = accel. One doStep of h is plant/src/model.rs's Builtin::step for a unicycle, evaluated
 * in the same order (docs/PROTOCOL.md): one RK4 step of h, V held in [v_min, v_max], then a
 * gust or the wash (a_x, a_y) moves the vehicle sideways through a drift velocity that decays
 * with DRIFT_TAU. vx and vy are the velocity with the drift, as the built-in model measures it.
 */
#include <math.h>
#include <stdio.h>

#include "vars.h"

#define DRIFT_TAU 1.0 /* s */

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static void derivative(const double s[4], const double u[2], double out[4]) {
    out[0] = s[3] * cos(s[2]);
    out[1] = s[3] * sin(s[2]);
    out[2] = u[0];
    out[3] = u[1];
}

static void measure(double *v) {
    v[VR_vx] = v[VR_V] * cos(v[VR_theta]) + v[VR_drift_x];
    v[VR_vy] = v[VR_V] * sin(v[VR_theta]) + v[VR_drift_y];
}

int model_initialize(double *v, char *why, size_t len) {
    if (v[VR_v_min] > v[VR_v_max]) {
        snprintf(why, len, "v_min = %g exceeds v_max = %g", v[VR_v_min], v[VR_v_max]);
        return -1;
    }
    if (v[VR_a_max] < 0.0 || v[VR_w_max] < 0.0) {
        snprintf(why, len, "a_max = %g and w_max = %g must not be negative", v[VR_a_max],
                 v[VR_w_max]);
        return -1;
    }
    v[VR_x] = v[VR_x0];
    v[VR_y] = v[VR_y0];
    v[VR_theta] = v[VR_theta0];
    v[VR_V] = v[VR_V0];
    v[VR_drift_x] = v[VR_drift_y] = 0.0;
    measure(v);
    return 0;
}

static void rk4(double s[4], const double u[2], double h) {
    double k[4][4], t[4];
    derivative(s, u, k[0]);
    for (int j = 1; j < 4; ++j) {
        double f = j < 3 ? h / 2.0 : h;
        for (int i = 0; i < 4; ++i) t[i] = s[i] + f * k[j - 1][i];
        derivative(t, u, k[j]);
    }
    for (int i = 0; i < 4; ++i)
        s[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
}

void model_do_step(double *v, double h) {
    const double u[2] = {clamp(v[VR_omega], -v[VR_w_max], v[VR_w_max]),
                         clamp(v[VR_accel], -v[VR_a_max], v[VR_a_max])};
    const double a[2] = {v[VR_a_x], v[VR_a_y]};
    double s[4] = {v[VR_x], v[VR_y], v[VR_theta], v[VR_V]};
    rk4(s, u, h);
    s[3] = clamp(s[3], v[VR_v_min], v[VR_v_max]);
    if (a[0] != 0.0 || a[1] != 0.0 || v[VR_drift_x] != 0.0 || v[VR_drift_y] != 0.0) {
        double dx = v[VR_drift_x], dy = v[VR_drift_y];
        dx += h * (a[0] - dx / DRIFT_TAU);
        dy += h * (a[1] - dy / DRIFT_TAU);
        if (fabs(dx) < 1e-9 && fabs(dy) < 1e-9) dx = dy = 0.0;
        s[0] += h * dx;
        s[1] += h * dy;
        v[VR_drift_x] = dx, v[VR_drift_y] = dy;
    }
    v[VR_x] = s[0], v[VR_y] = s[1], v[VR_theta] = s[2], v[VR_V] = s[3];
    measure(v);
}
