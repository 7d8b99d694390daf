/*
 * The FMI 3.0 wrapper over a model (model.h): every function of the standard, for a
 * co-simulation FMU without event mode, intermediate update or clocks. The model-exchange and
 * scheduled-execution functions exist, so that an importer that binds every symbol can load the
 * library, and refuse. Every variable is a Float64.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3_abi.h"
#include "instance.h"

static fmi3Status status_of(int rc) { return rc ? fmi3Error : fmi3OK; }

static void sink(const Instance *in, int error, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)in->logger;
    if (logger)
        logger(in->env, error ? fmi3Error : fmi3OK, error ? "logStatusError" : "logAll", message);
}

static Instance *self(fmi3Instance c) { return (Instance *)c; }

/* Logs that `function` does not apply to this FMU and returns fmi3Error. */
static fmi3Status refuse(fmi3Instance c, const char *function, const char *why) {
    Instance *in = self(c);
    return in ? status_of(instance_fail(in, function, "%s", why)) : fmi3Error;
}

#define NO_ME "this FMU has no model-exchange interface"
#define NO_CLOCKS "this FMU has no clocks"

const char *fmi3GetVersion(void) { return ENCIRCLE_FMI3_VERSION; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories, (void)categories;
    if (!self(c)) return fmi3Error;
    self(c)->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables, (void)intermediateUpdate;
    const char *f = "fmi3InstantiateCoSimulation";
    Instance probe = {.sink = sink, .logger = (void (*)(void))logMessage, .env = env};
    instance_start(&probe, instanceName, loggingOn);
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        instance_fail(&probe, f,
                      "instantiation token %s is not this binary's %s: the modelDescription.xml "
                      "is of another build",
                      instantiationToken ? instantiationToken : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    if (eventModeUsed || nRequiredIntermediateVariables) {
        instance_fail(&probe, f, "event mode and intermediate variables are not provided "
                                 "(hasEventMode=false, providesIntermediateUpdate=false)");
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) {
        instance_fail(&probe, f, "out of memory");
        return NULL;
    }
    *in = probe;
    in->release = free;
    instance_debug(in, f, "instantiated");
    return in;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken, (void)resourcePath, (void)visible;
    Instance probe = {.sink = sink, .logger = (void (*)(void))logMessage, .env = env};
    instance_start(&probe, instanceName, loggingOn);
    instance_fail(&probe, "fmi3InstantiateModelExchange", NO_ME);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken, (void)resourcePath, (void)visible;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    Instance probe = {.sink = sink, .logger = (void (*)(void))logMessage, .env = env};
    instance_start(&probe, instanceName, loggingOn);
    instance_fail(&probe, "fmi3InstantiateScheduledExecution",
                  "this FMU has no scheduled-execution interface");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = self(c);
    if (in && in->release) in->release(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi3EnterInitializationMode", MODE_INSTANTIATED)) return fmi3Error;
    in->v[VR_time] = startTime;
    in->mode = MODE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *in = self(c);
    const char *f = "fmi3ExitInitializationMode";
    if (!in || instance_in(in, f, MODE_INITIALIZATION) || instance_initialize(in, f))
        return fmi3Error;
    in->mode = MODE_STEP; /* no event mode: straight into Step Mode */
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    return refuse(c, "fmi3EnterEventMode", "this FMU has no event mode (hasEventMode=false)");
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    Instance *in = self(c);
    if (!in || instance_in(in, "fmi3Terminate", MODES_RUNNING)) return fmi3Error;
    in->mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *in = self(c);
    if (!in) return fmi3Error;
    instance_start(in, in->name, in->logging);
    return fmi3OK;
}

/* An FMU of scalars: one value per value reference. */
static int scalar_counts(Instance *in, const char *function, size_t nvr, size_t nValues) {
    if (nvr == nValues) return 0;
    return instance_fail(in, function, "%zu values for %zu value references: every variable is a "
                         "scalar", nValues, nvr);
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Instance *in = self(c);
    const char *f = "fmi3GetFloat64";
    if (!in || scalar_counts(in, f, nvr, nValues)) return fmi3Error;
    return status_of(instance_get(in, f, vr, nvr, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Instance *in = self(c);
    const char *f = "fmi3SetFloat64";
    if (!in || scalar_counts(in, f, nvr, nValues)) return fmi3Error;
    return status_of(instance_set(in, f, vr, nvr, values));
}

/* Every other type: no variable of this FMU has it. */
#define NONE_OF(T)                                                                            \
    fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,          \
                          fmi3##T values[], size_t nValues) {                                 \
        (void)values, (void)nValues;                                                          \
        Instance *in = self(c);                                                               \
        return in ? status_of(instance_none(in, "fmi3Get" #T, #T, vr, nvr)) : fmi3Error;      \
    }                                                                                         \
    fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,          \
                          const fmi3##T values[], size_t nValues) {                           \
        (void)values, (void)nValues;                                                          \
        Instance *in = self(c);                                                               \
        return in ? status_of(instance_none(in, "fmi3Set" #T, #T, vr, nvr)) : fmi3Error;      \
    }
NONE_OF(Float32)
NONE_OF(Int8)
NONE_OF(UInt8)
NONE_OF(Int16)
NONE_OF(UInt16)
NONE_OF(Int32)
NONE_OF(UInt32)
NONE_OF(Int64)
NONE_OF(UInt64)
NONE_OF(Boolean)
NONE_OF(String)

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    Instance *in = self(c);
    return in ? status_of(instance_none(in, "fmi3GetBinary", "Binary", vr, nvr)) : fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    Instance *in = self(c);
    return in ? status_of(instance_none(in, "fmi3SetBinary", "Binary", vr, nvr)) : fmi3Error;
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)values;
    Instance *in = self(c);
    return in ? status_of(instance_none(in, "fmi3GetClock", "Clock", vr, nvr)) : fmi3Error;
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)values;
    Instance *in = self(c);
    return in ? status_of(instance_none(in, "fmi3SetClock", "Clock", vr, nvr)) : fmi3Error;
}

/* Dependencies are not declared in the modelDescription (every output depends on all). */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr,
                                               size_t *nDependencies) {
    (void)vr, (void)nDependencies;
    return refuse(c, "fmi3GetNumberOfVariableDependencies", "dependencies are not provided");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return refuse(c, "fmi3GetVariableDependencies", "dependencies are not provided");
}

/* ---- FMU state: a snapshot of the instance, and its bytes. ---- */

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *in = self(c);
    if (!in || !state) return fmi3Error;
    Snapshot *s = *state ? *state : calloc(1, sizeof *s);
    if (!s) return status_of(instance_fail(in, "fmi3GetFMUState", "out of memory"));
    instance_save(in, s);
    *state = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    Instance *in = self(c);
    return in ? status_of(instance_restore(in, "fmi3SetFMUState", state)) : fmi3Error;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    (void)c;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    (void)state;
    if (!self(c) || !size) return fmi3Error;
    *size = sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte serialized[],
                                 size_t size) {
    Instance *in = self(c);
    if (!in) return fmi3Error;
    if (!state || !serialized || size != sizeof(Snapshot))
        return status_of(instance_fail(in, "fmi3SerializeFMUState",
                                       "needs a state and a buffer of %zu bytes",
                                       sizeof(Snapshot)));
    memcpy(serialized, state, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serialized[], size_t size,
                                   fmi3FMUState *state) {
    Instance *in = self(c);
    const char *f = "fmi3DeserializeFMUState";
    if (!in || !state) return fmi3Error;
    if (!serialized || size != sizeof(Snapshot))
        return status_of(instance_fail(in, f, "%zu bytes are not a state of this FMU", size));
    Snapshot probe, *s;
    memcpy(&probe, serialized, sizeof probe);
    Instance check = *in;
    if (instance_restore(&check, f, &probe)) return fmi3Error;
    if (!(s = *state ? *state : malloc(sizeof *s)))
        return status_of(instance_fail(in, f, "out of memory"));
    *s = probe;
    *state = s;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return refuse(c, "fmi3GetDirectionalDerivative",
                  "not provided (providesDirectionalDerivatives=false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    return refuse(c, "fmi3GetAdjointDerivative",
                  "not provided (providesAdjointDerivatives=false)");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return refuse(c, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return refuse(c, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)intervals, (void)qualifiers;
    return refuse(c, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    return refuse(c, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    return refuse(c, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return refuse(c, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    return refuse(c, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return refuse(c, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    return refuse(c, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return refuse(c, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return refuse(c, "fmi3EvaluateDiscreteStates", "this FMU has no discrete states");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate, (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged, (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined, (void)nextEventTime;
    return refuse(c, "fmi3UpdateDiscreteStates", "this FMU has no event mode");
}

/* ---- Model exchange: not this FMU's. ---- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    return refuse(c, "fmi3EnterContinuousTimeMode", NO_ME);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrent,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrent, (void)enterEventMode, (void)terminateSimulation;
    return refuse(c, "fmi3CompletedIntegratorStep", NO_ME);
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    (void)time;
    return refuse(c, "fmi3SetTime", NO_ME);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    (void)x, (void)nx;
    return refuse(c, "fmi3SetContinuousStates", NO_ME);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                             size_t nx) {
    (void)derivatives, (void)nx;
    return refuse(c, "fmi3GetContinuousStateDerivatives", NO_ME);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 indicators[], size_t ni) {
    (void)indicators, (void)ni;
    return refuse(c, "fmi3GetEventIndicators", NO_ME);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    (void)x, (void)nx;
    return refuse(c, "fmi3GetContinuousStates", NO_ME);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t nx) {
    (void)nominals, (void)nx;
    return refuse(c, "fmi3GetNominalsOfContinuousStates", NO_ME);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *ni) {
    (void)ni;
    return refuse(c, "fmi3GetNumberOfEventIndicators", NO_ME);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nx) {
    (void)nx;
    return refuse(c, "fmi3GetNumberOfContinuousStates", NO_ME);
}

/* ---- Co-simulation. ---- */

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    return refuse(c, "fmi3EnterStepMode", "this FMU has no event mode: it is in Step Mode");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr, (void)orders, (void)values, (void)nValues;
    if (self(c) && nvr == 0) return fmi3OK;
    return refuse(c, "fmi3GetOutputDerivatives", "not provided (maxOutputDerivativeOrder=0)");
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *in = self(c);
    if (!in) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return status_of(instance_fail(in, "fmi3DoStep", "null argument"));
    int rc = instance_do_step(in, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    /* Events are handled inside the step (the bouncing ball's bounce): none is left over. */
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = false;
    *lastSuccessfulTime = in->v[VR_time];
    return status_of(rc);
}

/* ---- Scheduled execution: not this FMU's. ---- */

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    return refuse(c, "fmi3ActivateModelPartition",
                  "this FMU has no scheduled-execution interface");
}
