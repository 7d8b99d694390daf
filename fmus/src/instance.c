/* The state machine and the value checks both FMI wrappers share (instance.h). */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define VARIABLE_TABLES
#include "instance.h"

#define SNAPSHOT_MAGIC 0x454e4331u /* "ENC1": a snapshot of this build's layout */

static const char *mode_name(Mode m) {
    switch (m) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INITIALIZATION: return "Initialization Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_EVENT: return "Event Mode";
    case MODE_CONTINUOUS: return "Continuous-Time Mode";
    case MODE_TERMINATED: return "Terminated";
    default: return "the error state (reset or free the instance)";
    }
}

void instance_start(Instance *in, const char *name, int logging) {
    if (name != in->name) snprintf(in->name, sizeof in->name, "%s", name ? name : "");
    in->mode = MODE_INSTANTIATED;
    in->logging = logging;
    in->stale = 1;
    for (int i = 0; i < N_VARIABLES; ++i) in->v[i] = VARIABLES[i].start;
}

/* The importer's logger may treat the message as a printf format (FMI 2.0's does): the text
 * handed to it has no '%' left. */
static void emit(const Instance *in, int error, char *text) {
    for (char *p = text; *p; ++p)
        if (*p == '%') *p = '?';
    if (in->sink) in->sink(in, error, text);
}

int instance_fail(const Instance *in, const char *function, const char *fmt, ...) {
    char text[512];
    int k = snprintf(text, sizeof text, "%s: ", function);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text + k, sizeof text - (size_t)k, fmt, ap);
    va_end(ap);
    emit(in, 1, text);
    return -1;
}

void instance_debug(const Instance *in, const char *function, const char *what) {
    if (!in->logging) return;
    char text[256];
    snprintf(text, sizeof text, "%s: %s", function, what);
    emit(in, 0, text);
}

int instance_in(const Instance *in, const char *function, unsigned modes) {
    if (in->mode & modes) return 0;
    return instance_fail(in, function, "not allowed in %s", mode_name(in->mode));
}

static int known(const Instance *in, const char *function, unsigned vr) {
    if (vr < N_VARIABLES) return 0;
    return instance_fail(in, function, "unknown value reference %u (this FMU has 0..%d)", vr,
                         N_VARIABLES - 1);
}

/* May `vr` be set now? A fixed parameter until Initialization Mode ends, an input until the
 * instance terminates; a calculated variable never. */
static int settable(const Instance *in, const char *function, unsigned vr, double value) {
    if (known(in, function, vr)) return -1;
    const VariableInfo *var = &VARIABLES[vr];
    if (!isfinite(value))
        return instance_fail(in, function, "%s = %g is not a finite number", var->name, value);
    switch (var->causality) {
    case CAUSALITY_PARAMETER:
        if (in->mode & (MODE_INSTANTIATED | MODE_INITIALIZATION)) return 0;
        return instance_fail(in, function,
                             "%s is a fixed parameter: set it before Initialization Mode ends "
                             "(the instance is in %s)", var->name, mode_name(in->mode));
    case CAUSALITY_INPUT:
        if (in->mode & (MODE_INSTANTIATED | MODE_INITIALIZATION | MODES_RUNNING)) return 0;
        return instance_fail(in, function, "input %s cannot be set in %s", var->name,
                             mode_name(in->mode));
    default:
        return instance_fail(in, function, "%s is calculated by the FMU: it cannot be set",
                             var->name);
    }
}

int instance_set(Instance *in, const char *function, const unsigned vr[], size_t n,
                 const double values[]) {
    if (n > 0 && (!vr || !values)) return instance_fail(in, function, "null argument");
    /* Every value is checked before any is written: a refused call changes nothing. */
    for (size_t i = 0; i < n; ++i)
        if (settable(in, function, vr[i], values[i])) return -1;
    for (size_t i = 0; i < n; ++i) {
        in->v[vr[i]] = values[i];
        if (VARIABLES[vr[i]].causality == CAUSALITY_PARAMETER) in->stale = 1;
    }
    return 0;
}

/* Derives the calculated variables from the parameters, if a parameter changed since. */
static int refresh(Instance *in, const char *function) {
    if (!in->stale) return 0;
    char why[256];
    if (model_initialize(in->v, why, sizeof why)) return instance_fail(in, function, "%s", why);
    in->stale = 0;
    return 0;
}

int instance_get(Instance *in, const char *function, const unsigned vr[], size_t n,
                 double values[]) {
    if (n > 0 && (!vr || !values)) return instance_fail(in, function, "null argument");
    for (size_t i = 0; i < n; ++i) {
        if (known(in, function, vr[i])) return -1;
        Causality c = VARIABLES[vr[i]].causality;
        int calculated = c == CAUSALITY_OUTPUT || c == CAUSALITY_LOCAL;
        if (calculated && in->mode == MODE_INSTANTIATED)
            return instance_fail(in, function,
                                 "%s is calculated: read it from Initialization Mode on",
                                 VARIABLES[vr[i]].name);
        if (calculated && in->mode == MODE_INITIALIZATION && refresh(in, function)) return -1;
    }
    for (size_t i = 0; i < n; ++i) values[i] = in->v[vr[i]];
    return 0;
}

int instance_none(const Instance *in, const char *function, const char *type, const unsigned vr[],
                  size_t n) {
    if (n == 0) return 0;
    if (!vr) return instance_fail(in, function, "null argument");
    return instance_fail(in, function,
                         "value reference %u is not a %s variable: every variable of this FMU "
                         "is a floating-point number", vr[0], type);
}

int instance_initialize(Instance *in, const char *function) {
    in->stale = 1;
    return refresh(in, function);
}

int instance_do_step(Instance *in, const char *function, double t, double h) {
    if (instance_in(in, function, MODE_STEP)) return -1;
    if (!isfinite(t) || !isfinite(h) || h <= 0.0)
        return instance_fail(in, function,
                             "communication point %g and step size %g: the step must be a "
                             "positive finite number", t, h);
    double before[N_VARIABLES];
    memcpy(before, in->v, sizeof before);
    in->v[VR_time] = t;
    model_do_step(in->v, h);
    in->v[VR_time] = t + h;
    for (int i = 0; i < N_VARIABLES; ++i) {
        if (isfinite(in->v[i])) continue;
        const char *name = VARIABLES[i].name;
        memcpy(in->v, before, sizeof before);
        return instance_fail(in, function,
                             "%s is no longer finite after the step from t = %g: the state "
                             "before it is kept", name, t);
    }
    return 0;
}

void instance_save(const Instance *in, Snapshot *s) {
    s->magic = SNAPSHOT_MAGIC;
    s->mode = in->mode;
    s->stale = in->stale;
    memcpy(s->v, in->v, sizeof s->v);
}

int instance_restore(Instance *in, const char *function, const Snapshot *s) {
    if (!s || s->magic != SNAPSHOT_MAGIC)
        return instance_fail(in, function, "not an FMU state of this FMU");
    in->mode = s->mode;
    in->stale = s->stale;
    memcpy(in->v, s->v, sizeof in->v);
    return 0;
}
