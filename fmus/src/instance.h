/*
 * What the FMI 2.0 and 3.0 wrappers share: one instance of a model, its FMI state machine, and
 * the checks on every value read or written. Each function returns 0, or logs an error naming
 * the function and the variable and returns -1; the wrapper maps that onto its fmi2Status or
 * fmi3Status. Nothing here allocates: an instance is one block, allocated by the wrapper.
 */
#ifndef ENCIRCLE_FMU_INSTANCE_H
#define ENCIRCLE_FMU_INSTANCE_H

#include <stddef.h>

#include "vars.h"

/* The FMI states an instance goes through (both versions name them alike). */
typedef enum {
    MODE_INSTANTIATED = 1 << 0,
    MODE_INITIALIZATION = 1 << 1,
    MODE_STEP = 1 << 2,       /* co-simulation: step complete, ready for doStep */
    MODE_EVENT = 1 << 3,      /* model exchange */
    MODE_CONTINUOUS = 1 << 4, /* model exchange: continuous-time mode */
    MODE_TERMINATED = 1 << 5,
    MODE_ERROR = 1 << 6       /* after a step that failed: only reset or free */
} Mode;

#define MODES_RUNNING (MODE_STEP | MODE_EVENT | MODE_CONTINUOUS)
#define MODES_ANY 0x7f

typedef struct Instance Instance;

/* The wrapper's logger: `error` is 1 for an error, 0 for a debug message. */
typedef void (*LogSink)(const Instance *in, int error, const char *message);

struct Instance {
    char name[64];
    Mode mode;
    int logging;         /* debug messages on (errors are always logged) */
    int stale;           /* a parameter changed since the calculated variables were derived */
    double v[N_VARIABLES];
    LogSink sink;
    void *env;           /* the importer's environment pointer, handed back to its logger */
    void (*logger)(void); /* the importer's logger, as a generic function pointer (the wrapper
                           * knows its type) */
    void (*release)(void *); /* frees this block (FMI 2.0's freeMemory, or free) */
};

/* What get/set FMU state saves: everything the behaviour depends on. */
typedef struct {
    unsigned magic;
    Mode mode;
    int stale;
    double v[N_VARIABLES];
} Snapshot;

/* Start values, Instantiated (also fmi2Reset / fmi3Reset, with the instance's own name). */
void instance_start(Instance *in, const char *name, int logging);
int instance_fail(const Instance *in, const char *function, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
void instance_debug(const Instance *in, const char *function, const char *what);
int instance_in(const Instance *in, const char *function, unsigned modes);
int instance_set(Instance *in, const char *function, const unsigned vr[], size_t n,
                 const double values[]);
int instance_get(Instance *in, const char *function, const unsigned vr[], size_t n,
                 double values[]);
int instance_none(const Instance *in, const char *function, const char *type, const unsigned vr[],
                  size_t n);
int instance_initialize(Instance *in, const char *function);
int instance_do_step(Instance *in, const char *function, double t, double h);
void instance_save(const Instance *in, Snapshot *s);
int instance_restore(Instance *in, const char *function, const Snapshot *s);

#endif
