/*
 * The FMI 2.0 wrapper over a model (model.h): every function of the standard's common,
 * co-simulation and model-exchange interfaces. The interface this build declares in its
 * modelDescription.xml (HAS_CO_SIMULATION, HAS_MODEL_EXCHANGE) is the one fmi2Instantiate
 * accepts; the other's functions exist, so that an importer that binds every symbol can load
 * the library, and refuse. Every variable is a Real.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_abi.h"
#include "instance.h"

static fmi2Status status_of(int rc) { return rc ? fmi2Error : fmi2OK; }

/* The FMI 2.0 logger is printf-like: the text reaches it with no '%' left (instance.c). */
static void sink(const Instance *in, int error, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)in->logger;
    if (logger)
        logger(in->env, in->name, error ? fmi2Error : fmi2OK, error ? "logStatusError" : "logAll",
               message);
}

/* The instance, or NULL for a null handle (nothing to log through). */
static Instance *self(fmi2Component c) { return (Instance *)c; }

const char *fmi2GetTypesPlatform(void) { return ENCIRCLE_FMI2_TYPES_PLATFORM; }

const char *fmi2GetVersion(void) { return ENCIRCLE_FMI2_VERSION; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories, (void)categories;
    if (!self(c)) return fmi2Error;
    self(c)->logging = loggingOn != 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation, (void)visible;
    if (!functions) return NULL;
    Instance probe = {.sink = sink, .logger = (void (*)(void))functions->logger,
                      .env = functions->componentEnvironment};
    instance_start(&probe, instanceName, loggingOn);
    int wanted = fmuType == fmi2CoSimulation ? HAS_CO_SIMULATION
                 : fmuType == fmi2ModelExchange ? HAS_MODEL_EXCHANGE : 0;
    if (!wanted) {
        instance_fail(&probe, "fmi2Instantiate", "this FMU has no %s interface",
                      fmuType == fmi2CoSimulation ? "co-simulation" : "model-exchange");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        instance_fail(&probe, "fmi2Instantiate",
                      "GUID %s is not this binary's %s: the modelDescription.xml is of another "
                      "build", fmuGUID ? fmuGUID : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    Instance *in = functions->allocateMemory ? functions->allocateMemory(1, sizeof *in)
                                             : calloc(1, sizeof *in);
    if (!in) {
        instance_fail(&probe, "fmi2Instantiate", "out of memory");
        return NULL;
    }
    *in = probe;
    in->release = functions->allocateMemory ? functions->freeMemory : free;
    instance_debug(in, "fmi2Instantiate", "instantiated");
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = self(c);
    if (in && in->release) in->release(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi2SetupExperiment", MODE_INSTANTIATED)) return fmi2Error;
    in->v[VR_time] = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi2EnterInitializationMode", MODE_INSTANTIATED)) return fmi2Error;
    in->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = self(c);
    const char *f = "fmi2ExitInitializationMode";
    if (!in || instance_in(in, f, MODE_INITIALIZATION) || instance_initialize(in, f))
        return fmi2Error;
    in->mode = HAS_CO_SIMULATION ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi2Terminate", MODES_RUNNING)) return fmi2Error;
    in->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = self(c);
    if (!in) return fmi2Error;
    instance_start(in, in->name, in->logging);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *in = self(c);
    return in ? status_of(instance_get(in, "fmi2GetReal", vr, nvr, value)) : fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *in = self(c);
    return in ? status_of(instance_set(in, "fmi2SetReal", vr, nvr, value)) : fmi2Error;
}

/* No variable of this FMU is an Integer, a Boolean or a String. */
#define NONE(function, type)                                                     \
    Instance *in = self(c);                                                      \
    (void)value;                                                                 \
    return in ? status_of(instance_none(in, function, type, vr, nvr)) : fmi2Error;

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    NONE("fmi2GetInteger", "Integer")
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    NONE("fmi2GetBoolean", "Boolean")
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    NONE("fmi2GetString", "String")
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    NONE("fmi2SetInteger", "Integer")
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    NONE("fmi2SetBoolean", "Boolean")
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    NONE("fmi2SetString", "String")
}

/* ---- FMU state: a snapshot of the instance, and its bytes. ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = self(c);
    if (!in || !state) return fmi2Error;
    Snapshot *s = *state ? *state : calloc(1, sizeof *s);
    if (!s) return status_of(instance_fail(in, "fmi2GetFMUstate", "out of memory"));
    instance_save(in, s);
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *in = self(c);
    return in ? status_of(instance_restore(in, "fmi2SetFMUstate", state)) : fmi2Error;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)state;
    if (!self(c) || !size) return fmi2Error;
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                 size_t size) {
    Instance *in = self(c);
    if (!in) return fmi2Error;
    if (!state || !serialized || size != sizeof(Snapshot))
        return status_of(instance_fail(in, "fmi2SerializeFMUstate",
                                       "needs a state and a buffer of %zu bytes",
                                       sizeof(Snapshot)));
    memcpy(serialized, state, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    Instance *in = self(c);
    const char *f = "fmi2DeSerializeFMUstate";
    if (!in || !state) return fmi2Error;
    if (!serialized || size != sizeof(Snapshot))
        return status_of(instance_fail(in, f, "%zu bytes are not a state of this FMU", size));
    Snapshot probe, *s;
    memcpy(&probe, serialized, sizeof probe);
    Instance check = *in;
    if (instance_restore(&check, f, &probe)) return fmi2Error;
    if (!(s = *state ? *state : malloc(sizeof *s)))
        return status_of(instance_fail(in, f, "out of memory"));
    *s = probe;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknowns[],
                                        size_t nUnknown, const fmi2ValueReference knowns[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)unknowns, (void)nUnknown, (void)knowns, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    Instance *in = self(c);
    return in ? status_of(instance_fail(in, "fmi2GetDirectionalDerivative",
                                        "not provided (providesDirectionalDerivative=false)"))
              : fmi2Error;
}

/* ---- Co-simulation. ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    Instance *in = self(c);
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return status_of(instance_fail(in, "fmi2SetRealInputDerivatives",
                                   "inputs are held over a step (canInterpolateInputs=false)"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    Instance *in = self(c);
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    return status_of(instance_fail(in, "fmi2GetRealOutputDerivatives",
                                   "not provided (maxOutputDerivativeOrder=0)"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *in = self(c);
    if (!in) return fmi2Error;
#if HAS_CO_SIMULATION
    return status_of(instance_do_step(in, "fmi2DoStep", currentCommunicationPoint,
                                      communicationStepSize));
#else
    (void)currentCommunicationPoint, (void)communicationStepSize;
    return status_of(instance_fail(in, "fmi2DoStep", "this FMU has no co-simulation interface"));
#endif
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *in = self(c);
    return in ? status_of(instance_fail(in, "fmi2CancelStep", "doStep never returns fmi2Pending"))
              : fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *in = self(c);
    if (!in || !value) return fmi2Error;
    if (s != fmi2DoStepStatus)
        return status_of(instance_fail(in, "fmi2GetStatus", "status kind %d is not provided", s));
    *value = fmi2OK; /* doStep is synchronous: it has finished when it returns */
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *in = self(c);
    if (!in || !value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime)
        return status_of(instance_fail(in, "fmi2GetRealStatus", "status kind %d is not a Real", s));
    *value = in->v[VR_time];
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)value;
    Instance *in = self(c);
    return in ? status_of(instance_fail(in, "fmi2GetIntegerStatus", "kind %d: none", s))
              : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *in = self(c);
    if (!in || !value) return fmi2Error;
    if (s != fmi2Terminated)
        return status_of(instance_fail(in, "fmi2GetBooleanStatus", "kind %d: none", s));
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)value;
    Instance *in = self(c);
    return in ? status_of(instance_fail(in, "fmi2GetStringStatus", "kind %d: none", s))
              : fmi2Error;
}

/* ---- Model exchange. ---- */

#if HAS_MODEL_EXCHANGE
static const unsigned STATE_VR[N_STATES] = STATE_VRS;
static const unsigned DERIVATIVE_VR[N_STATES] = DERIVATIVE_VRS;
#define ME_ONLY(function) \
    if (!in) return fmi2Error;
#else
#define ME_ONLY(function)   \
    if (!in) return fmi2Error; \
    return status_of(instance_fail(in, function, "this FMU has no model-exchange interface"));
#endif

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    Instance *in = self(c);
    ME_ONLY("fmi2EnterEventMode")
    if (instance_in(in, "fmi2EnterEventMode", MODE_EVENT | MODE_CONTINUOUS)) return fmi2Error;
    in->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Instance *in = self(c);
    ME_ONLY("fmi2NewDiscreteStates")
    if (!info || instance_in(in, "fmi2NewDiscreteStates", MODE_EVENT)) return fmi2Error;
#if HAS_MODEL_EXCHANGE
    double before[N_STATES];
    for (int i = 0; i < N_STATES; ++i) before[i] = in->v[STATE_VR[i]];
    model_event(in->v);
    int changed = 0;
    for (int i = 0; i < N_STATES; ++i) changed |= before[i] != in->v[STATE_VR[i]];
    *info = (fmi2EventInfo){.valuesOfContinuousStatesChanged = changed};
#endif
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    Instance *in = self(c);
    ME_ONLY("fmi2EnterContinuousTimeMode")
    if (instance_in(in, "fmi2EnterContinuousTimeMode", MODE_EVENT)) return fmi2Error;
    in->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrent,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrent;
    Instance *in = self(c);
    ME_ONLY("fmi2CompletedIntegratorStep")
    if (!enterEventMode || !terminateSimulation) return fmi2Error;
    *enterEventMode = *terminateSimulation = fmi2False; /* no step events */
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    Instance *in = self(c);
    ME_ONLY("fmi2SetTime")
    if (instance_in(in, "fmi2SetTime", MODE_EVENT | MODE_CONTINUOUS)) return fmi2Error;
    in->v[VR_time] = time;
    return fmi2OK;
}

/* The continuous states, in and out: nx must be the FMU's number of states. */
static int states_io(Instance *in, const char *function, double *x, size_t nx, int set) {
#if HAS_MODEL_EXCHANGE
    if (nx != N_STATES || (nx && !x))
        return instance_fail(in, function, "nx = %zu, but this FMU has %d states", nx, N_STATES);
    for (size_t i = 0; i < nx; ++i) {
        if (set && !isfinite(x[i]))
            return instance_fail(in, function, "state %zu = %g is not finite", i, x[i]);
    }
    for (size_t i = 0; i < nx; ++i) {
        if (set) in->v[STATE_VR[i]] = x[i];
        else x[i] = in->v[STATE_VR[i]];
    }
    if (set) model_derivatives(in->v);
    return 0;
#else
    (void)x, (void)nx, (void)set;
    return instance_fail(in, function, "this FMU has no model-exchange interface");
#endif
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi2SetContinuousStates", MODE_CONTINUOUS)) return fmi2Error;
    return status_of(states_io(in, "fmi2SetContinuousStates", (double *)x, nx, 1));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi2GetContinuousStates", MODES_ANY & ~MODE_INSTANTIATED))
        return fmi2Error;
    return status_of(states_io(in, "fmi2GetContinuousStates", x, nx, 0));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    Instance *in = self(c);
    ME_ONLY("fmi2GetDerivatives")
    if (nx != N_STATES || (nx && !derivatives))
        return status_of(instance_fail(in, "fmi2GetDerivatives", "nx = %zu, but this FMU has "
                                       "%d states", nx, N_STATES));
#if HAS_MODEL_EXCHANGE
    model_derivatives(in->v);
    for (size_t i = 0; i < nx; ++i) derivatives[i] = in->v[DERIVATIVE_VR[i]];
#endif
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real indicators[], size_t ni) {
    Instance *in = self(c);
    ME_ONLY("fmi2GetEventIndicators")
    if (ni != N_EVENT_INDICATORS || (ni && !indicators))
        return status_of(instance_fail(in, "fmi2GetEventIndicators", "ni = %zu, but this FMU "
                                       "has %d event indicators", ni, N_EVENT_INDICATORS));
#if HAS_MODEL_EXCHANGE
    if (ni) model_event_indicators(in->v, indicators);
#endif
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real nominal[], size_t nx) {
    Instance *in = self(c);
    ME_ONLY("fmi2GetNominalsOfContinuousStates")
    if (nx != N_STATES || (nx && !nominal))
        return status_of(instance_fail(in, "fmi2GetNominalsOfContinuousStates",
                                       "nx = %zu, but this FMU has %d states", nx, N_STATES));
    for (size_t i = 0; i < nx; ++i) nominal[i] = 1.0;
    return fmi2OK;
}
