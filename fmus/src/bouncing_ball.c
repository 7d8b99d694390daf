/*
 * Our bouncing ball: h'' = -g above the floor h = 0; at the floor the ball bounces back with e
 * times its speed, and a bounce slower than v_min leaves it at rest (h = 0, v = 0).
 *
 * Co-simulation: the flight between bounces is a parabola, so doStep locates each bounce inside
 * the step exactly (the time of impact is the positive root of h + v t - g t^2 / 2 = 0),
 * applies it, and flies on for the rest of the step: any number of bounces per step, none
 * missed or smeared over a step, whatever the step size. Model exchange: the states are h and
 * v, the event indicator is h while the ball is in the air, and the event is the bounce.
 */
#include <math.h>
#include <stdio.h>

#include "vars.h"

static int at_rest(const double *v) { return v[VR_h] <= 0.0 && v[VR_v] == 0.0; }

static void derivatives(double *v) {
    v[VR_der_h] = v[VR_v];
    v[VR_der_v] = at_rest(v) ? 0.0 : -v[VR_g];
}

int model_initialize(double *v, char *why, size_t len) {
    if (v[VR_h0] < 0.0 || v[VR_g] <= 0.0 || v[VR_e] < 0.0 || v[VR_e] > 1.0 ||
        v[VR_v_min] <= 0.0) {
        snprintf(why, len,
                 "h0 = %g, g = %g, e = %g, v_min = %g: the ball needs h0 >= 0, g > 0, "
                 "0 <= e <= 1 and v_min > 0", v[VR_h0], v[VR_g], v[VR_e], v[VR_v_min]);
        return -1;
    }
    v[VR_h] = v[VR_h0];
    v[VR_v] = v[VR_v0];
    if (v[VR_h] <= 0.0 && v[VR_v] < 0.0) model_event(v);
    derivatives(v);
    return 0;
}

/* The bounce: the ball at the floor moving down leaves it upwards, or stays. */
void model_event(double *v) {
    if (v[VR_h] > 0.0 || v[VR_v] > 0.0) return;
    v[VR_h] = 0.0;
    v[VR_v] = -v[VR_e] * v[VR_v];
    if (v[VR_v] < v[VR_v_min]) v[VR_v] = 0.0;
    derivatives(v);
}

void model_do_step(double *v, double step) {
    const double g = v[VR_g];
    double left = step;
    while (left > 0.0 && !at_rest(v)) {
        double h = v[VR_h], u = v[VR_v];
        double impact = (u + sqrt(u * u + 2.0 * g * h)) / g; /* from now, s */
        if (impact > left) {
            v[VR_h] = h + u * left - 0.5 * g * left * left;
            v[VR_v] = u - g * left;
            break;
        }
        v[VR_h] = 0.0;
        v[VR_v] = u - g * impact;
        model_event(v);
        left -= impact;
    }
    derivatives(v);
}

void model_derivatives(double *v) { derivatives(v); }

void model_event_indicators(const double *v, double *z) { z[0] = at_rest(v) ? 1.0 : v[VR_h]; }
