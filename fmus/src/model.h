/*
 * The seam between an FMU's model and the FMI wrappers (fmi2.c, fmi3.c): a model is a table of
 * variables (vars.h, written by describe.py from fmus/models/<model>.json) and the functions
 * below. The state of an instance is one array `v` of every variable's value, indexed by value
 * reference (v[VR_time] is the time); a model reads its parameters and inputs from it and writes
 * its outputs and locals into it. The wrappers own the FMI state machine, the checks on every
 * value set (finite numbers, causality) and the logging; a model only computes.
 */
#ifndef ENCIRCLE_FMU_MODEL_H
#define ENCIRCLE_FMU_MODEL_H

#include <stddef.h>

typedef enum {
    CAUSALITY_INDEPENDENT,
    CAUSALITY_PARAMETER,
    CAUSALITY_INPUT,
    CAUSALITY_OUTPUT,
    CAUSALITY_LOCAL
} Causality;

typedef struct {
    const char *name;
    Causality causality;
    double start; /* 0 for a calculated variable */
} VariableInfo;

/* Derives every calculated variable from the parameters (leaving Initialization Mode, and
 * whenever a calculated value is read in it). Returns 0, or writes a message naming the
 * parameter that is out of its range into `why` (`len` bytes) and returns -1. */
int model_initialize(double *v, char *why, size_t len);

/* Co-simulation: advances the instance from v[VR_time] by h > 0 with the inputs held. */
void model_do_step(double *v, double h);

/* Model exchange (a model with continuous states, HAS_MODEL_EXCHANGE): writes the derivatives
 * into their variables, the event indicators into z, and updates the state at an event. */
void model_derivatives(double *v);
void model_event_indicators(const double *v, double *z);
void model_event(double *v);

#endif
