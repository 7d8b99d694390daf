/*
 * The Qball-X4 with its autopilot in the loop (eq. 36): per axis x'' = -k x - c x' + b u + a,
 * state s = [x, y, vx, vy], command u = [X_d, Y_d] and external acceleration a = [a_x, a_y]
 * held over the step. One doStep of h is one classical RK4 step of h, written to evaluate
 * exactly as plant/src/dynamics.rs's Qball::rk4_step_disturbed does (docs/PROTOCOL.md gives
 * the order): the same products and sums in the same order, and no fused multiply-add
 * (-ffp-contract=off), so a run through this FMU is bit-identical to the built-in model.
 */
#include "vars.h"

/* ds/dt = f(s, u) + [0, 0, a_x, a_y]. */
static void derivative(const double *v, const double s[4], const double u[2], const double a[2],
                       double out[4]) {
    out[0] = s[2];
    out[1] = s[3];
    out[2] = -v[VR_kx] * s[0] - v[VR_cx] * s[2] + v[VR_bx] * u[0] + a[0];
    out[3] = -v[VR_ky] * s[1] - v[VR_cy] * s[3] + v[VR_by] * u[1] + a[1];
}

int model_initialize(double *v, char *why, size_t len) {
    (void)why, (void)len; /* every finite value of a constant is a model */
    v[VR_x] = v[VR_x0];
    v[VR_y] = v[VR_y0];
    v[VR_vx] = 0.0;
    v[VR_vy] = 0.0;
    return 0;
}

void model_do_step(double *v, double h) {
    const double u[2] = {v[VR_X_d], v[VR_Y_d]}, a[2] = {v[VR_a_x], v[VR_a_y]};
    double s[4] = {v[VR_x], v[VR_y], v[VR_vx], v[VR_vy]}, k[4][4], t[4];
    derivative(v, s, u, a, k[0]);
    for (int j = 1; j < 4; ++j) {
        double f = j < 3 ? h / 2.0 : h; /* s + h/2 k1, s + h/2 k2, s + h k3 */
        for (int i = 0; i < 4; ++i) t[i] = s[i] + f * k[j - 1][i];
        derivative(v, t, u, a, k[j]);
    }
    for (int i = 0; i < 4; ++i)
        s[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    v[VR_x] = s[0], v[VR_y] = s[1], v[VR_vx] = s[2], v[VR_vy] = s[3];
}
