/*
 * The FMI 2.0 binary interface our FMUs export, declared in our own words from the FMI 2.0.x
 * standard (the "default" platform types, the status and type enumerations, the callback
 * structure and every function of the common, model-exchange and co-simulation interfaces).
 *
 * Checked against the standard's own headers: `make -C fmus abi-check OFFICIAL=<dir>` compiles
 * our wrapper with the official fmi2Functions.h force-included before this file. Then the
 * scalar and callback typedefs below are re-declarations that C11 accepts only if they name the
 * same type, every prototype must be compatible with the official one, and the enumerations and
 * the structures, which C cannot declare twice, are checked value by value and field by field
 * with static assertions instead.
 */
#ifndef ENCIRCLE_FMI2_ABI_H
#define ENCIRCLE_FMI2_ABI_H

#include <stddef.h>

/* Our functions are the only symbols the shared library exports (-fvisibility=hidden). */
#define FMI2_EXPORT __attribute__((visibility("default")))

/* Platform types ("default"). */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0

#define ENCIRCLE_FMI2_TYPES_PLATFORM "default"
#define ENCIRCLE_FMI2_VERSION "2.0"

/* The enumerations, each value written once: X(name, value). */
#define ENCIRCLE_FMI2_STATUS(X) \
    X(fmi2OK, 0) X(fmi2Warning, 1) X(fmi2Discard, 2) X(fmi2Error, 3) X(fmi2Fatal, 4) X(fmi2Pending, 5)
#define ENCIRCLE_FMI2_TYPE(X) X(fmi2ModelExchange, 0) X(fmi2CoSimulation, 1)
#define ENCIRCLE_FMI2_STATUS_KIND(X) \
    X(fmi2DoStepStatus, 0) X(fmi2PendingStatus, 1) X(fmi2LastSuccessfulTime, 2) X(fmi2Terminated, 3)

#define ENCIRCLE_FMI_ENUMERATOR(name, value) name = value,
#define ENCIRCLE_FMI_SAME_VALUE(name, value) \
    _Static_assert(name == value, #name " differs from the standard's value");

#ifndef fmi2Functions_h
typedef enum { ENCIRCLE_FMI2_STATUS(ENCIRCLE_FMI_ENUMERATOR) } fmi2Status;
typedef enum { ENCIRCLE_FMI2_TYPE(ENCIRCLE_FMI_ENUMERATOR) } fmi2Type;
typedef enum { ENCIRCLE_FMI2_STATUS_KIND(ENCIRCLE_FMI_ENUMERATOR) } fmi2StatusKind;
#else
ENCIRCLE_FMI2_STATUS(ENCIRCLE_FMI_SAME_VALUE)
ENCIRCLE_FMI2_TYPE(ENCIRCLE_FMI_SAME_VALUE)
ENCIRCLE_FMI2_STATUS_KIND(ENCIRCLE_FMI_SAME_VALUE)
#endif

/* The environment's callbacks. The logger formats its message like printf. */
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment env, fmi2String instanceName,
                                   fmi2Status status, fmi2String category, fmi2String message,
                                   ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t nobj, size_t size);
typedef void (*fmi2CallbackFreeMemory)(void *obj);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment env, fmi2Status status);

struct encircle_fmi2_callbacks {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
};

struct encircle_fmi2_event_info {
    fmi2Boolean newDiscreteStatesNeeded;
    fmi2Boolean terminateSimulation;
    fmi2Boolean nominalsOfContinuousStatesChanged;
    fmi2Boolean valuesOfContinuousStatesChanged;
    fmi2Boolean nextEventTimeDefined;
    fmi2Real nextEventTime;
};

#ifndef fmi2Functions_h
typedef struct encircle_fmi2_callbacks fmi2CallbackFunctions;
typedef struct encircle_fmi2_event_info fmi2EventInfo;
#else
#define ENCIRCLE_SAME_FIELD(ours, theirs, field)                                     \
    _Static_assert(offsetof(struct ours, field) == offsetof(theirs, field) &&         \
                       sizeof(((struct ours *)0)->field) == sizeof(((theirs *)0)->field), \
                   #theirs "." #field " differs from the standard's layout");
_Static_assert(sizeof(struct encircle_fmi2_callbacks) == sizeof(fmi2CallbackFunctions),
               "fmi2CallbackFunctions differs in size");
ENCIRCLE_SAME_FIELD(encircle_fmi2_callbacks, fmi2CallbackFunctions, logger)
ENCIRCLE_SAME_FIELD(encircle_fmi2_callbacks, fmi2CallbackFunctions, allocateMemory)
ENCIRCLE_SAME_FIELD(encircle_fmi2_callbacks, fmi2CallbackFunctions, freeMemory)
ENCIRCLE_SAME_FIELD(encircle_fmi2_callbacks, fmi2CallbackFunctions, stepFinished)
ENCIRCLE_SAME_FIELD(encircle_fmi2_callbacks, fmi2CallbackFunctions, componentEnvironment)
_Static_assert(sizeof(struct encircle_fmi2_event_info) == sizeof(fmi2EventInfo),
               "fmi2EventInfo differs in size");
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, newDiscreteStatesNeeded)
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, terminateSimulation)
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, nominalsOfContinuousStatesChanged)
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, valuesOfContinuousStatesChanged)
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, nextEventTimeDefined)
ENCIRCLE_SAME_FIELD(encircle_fmi2_event_info, fmi2EventInfo, nextEventTime)
#endif

/* Common functions. */
FMI2_EXPORT const char *fmi2GetTypesPlatform(void);
FMI2_EXPORT const char *fmi2GetVersion(void);
FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[]);
FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn);
FMI2_EXPORT void fmi2FreeInstance(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime);
FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   fmi2Real value[]);
FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[]);
FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[]);
FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[]);
FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]);
FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[]);
FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[]);
FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[]);
FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state);
FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state);
FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state);
FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state,
                                                  size_t *size);
FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state,
                                             fmi2Byte serialized[], size_t size);
FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[],
                                               size_t size, fmi2FMUstate *state);
FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                                    const fmi2ValueReference unknowns[],
                                                    size_t nUnknown,
                                                    const fmi2ValueReference knowns[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[]);

/* Model exchange. */
FMI2_EXPORT fmi2Status fmi2EnterEventMode(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info);
FMI2_EXPORT fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                                   fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi2Boolean *enterEventMode,
                                                   fmi2Boolean *terminateSimulation);
FMI2_EXPORT fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time);
FMI2_EXPORT fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx);
FMI2_EXPORT fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx);
FMI2_EXPORT fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real indicators[], size_t ni);
FMI2_EXPORT fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx);
FMI2_EXPORT fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real nominal[],
                                                         size_t nx);

/* Co-simulation. */
FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c,
                                                   const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[],
                                                   const fmi2Real value[]);
FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c,
                                                    const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]);
FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentPoint);
FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c);
FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value);
FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value);
FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s,
                                            fmi2Integer *value);
FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s,
                                            fmi2Boolean *value);
FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s,
                                           fmi2String *value);

#endif /* ENCIRCLE_FMI2_ABI_H */
