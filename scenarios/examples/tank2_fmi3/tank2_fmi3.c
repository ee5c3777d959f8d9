/* Tank2FMI3: the two coupled tanks of ../tank2/tank2.c as an FMI 3.0 co-simulation FMU, by hand.
 *
 * A plant FMU of a user's own in FMI 3.0, with array variables: the pumps `pump`
 * (input), the levels `h` (output), the cross-sections `A` and pump gains `k`
 * (parameters) are Float64 arrays of 2 elements, the coupling `c` and the
 * overflow level `h_max` scalars, and the Boolean `terminate_on_overflow` says
 * what an overflow does.  The model is Tank2's:
 *
 *     A[1] dh[1]/dt = k[1] pump[1] - h[1] + c (h[2] - h[1])
 *     A[2] dh[2]/dt = k[2] pump[2] - h[2] + c (h[1] - h[2])
 *
 * with one explicit Euler step over each communication step, written with the
 * same operations in the same order as tank2.c, so that both FMUs give the same
 * numbers.
 *
 * The FMI 3.0 rules it keeps (those of the Reference FMUs' fmi3Functions.c):
 * a mask of the states each function may be called in (a call out of order is
 * fmi3Error, logged); every pointer argument checked; in the getters and setters
 * nValues must equal the elements of the variables named, and a refused call
 * changes nothing; fmi3DoStep at the communication point the last step ended
 * at, with a step > 0.  A non-finite pump value makes fmi3DoStep return
 * fmi3Discard with the levels untouched; a level above h_max is fmi3Error (the
 * tank overflows; the instance then only terminates, resets or is freed), or,
 * with terminate_on_overflow, a step that completes with terminateSimulation
 * (the model asks the importer to end the simulation, as Modelica's terminate()).
 * Value references as in modelDescription.xml.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdbool.h>
#include <string.h>
#include <stdlib.h>

#include "fmi3Functions.h"

#define TOKEN "{2f61c0d4-8e5b-4b7a-9d3e-5a0c7e41b2f9}"
enum { VR_TIME, VR_PUMP, VR_H, VR_A, VR_K, VR_C, VR_HMAX, VR_TERMINATE };   /* VR_TERMINATE: the Boolean */
/* The states of the Reference FMUs that a co-simulation FMU without event mode has. */
enum { INSTANTIATED = 1, INIT_MODE = 2, STEP_MODE = 4, TERMINATED = 8, FAILED = 16 };
#define ANY_STATE (INSTANTIATED | INIT_MODE | STEP_MODE | TERMINATED | FAILED)

typedef struct {
    double time, pump[2], h[2], A[2], k[2], c, h_max;
    bool terminate_on_overflow;
    int state;
    int logging;
    char name[64];
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Tank;

static void logf_(Tank *t, fmi3Status s, const char *cat, const char *fmt, ...) {
    char msg[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (t->log && (t->logging || s >= fmi3Warning)) t->log(t->env, s, cat, msg);
}

static int allowed(Tank *t, int states, const char *fn) {
    if (!t) return 0;
    if (t->state & states) return 1;
    logf_(t, fmi3Error, "logStatusError", "%s: illegal call sequence (state %d)", fn, t->state);
    return 0;
}

/* ------------------------------------------------------------ the model */
static void model_reset(Tank *t) {
    t->time = 0.0;
    t->pump[0] = t->pump[1] = 0.0;
    t->h[0] = t->h[1] = 0.0;
    t->A[0] = 5.0;
    t->A[1] = 6.0;
    t->k[0] = t->k[1] = 1.0;
    t->c = 0.3;
    t->h_max = 100.0;
    t->terminate_on_overflow = false;
}

static void model_step(Tank *t, double h) {
    /* the same expressions as tank2.c's model_step */
    double dh1 = (t->k[0] * t->pump[0] - t->h[0] + t->c * (t->h[1] - t->h[0])) / t->A[0];
    double dh2 = (t->k[1] * t->pump[1] - t->h[1] + t->c * (t->h[0] - t->h[1])) / t->A[1];
    t->h[0] += h * dh1;
    t->h[1] += h * dh2;
}

/* The storage of variable `vr` and its element count; NULL for an unknown one. */
static double *storage(Tank *t, fmi3ValueReference vr, size_t *n) {
    switch (vr) {
    case VR_TIME: *n = 1; return &t->time;
    case VR_PUMP: *n = 2; return t->pump;
    case VR_H: *n = 2; return t->h;
    case VR_A: *n = 2; return t->A;
    case VR_K: *n = 2; return t->k;
    case VR_C: *n = 1; return &t->c;
    case VR_HMAX: *n = 1; return &t->h_max;
    default: *n = 0; return NULL;
    }
}

/* ------------------------------------------------------ FMI: life cycle */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    if (!instance) return fmi3Error;
    ((Tank *)instance)->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (!instanceName || !instantiationToken) return NULL;
    const char *why = strcmp(instantiationToken, TOKEN) != 0 ? "instantiationToken does not match"
                    : eventModeUsed ? "event mode is not supported (hasEventMode is false)" : NULL;
    if (why) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", why);
        return NULL;
    }
    Tank *t = calloc(1, sizeof(Tank));
    if (!t) return NULL;
    snprintf(t->name, sizeof t->name, "%s", instanceName);
    t->env = instanceEnvironment;
    t->log = logMessage;
    t->logging = loggingOn;
    t->state = INSTANTIATED;
    model_reset(t);
    return t;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    Tank *t = instance;
    if (!allowed(t, INSTANTIATED, "fmi3EnterInitializationMode")) return fmi3Error;
    t->time = startTime;
    t->state = INIT_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Tank *t = instance;
    if (!allowed(t, INIT_MODE, "fmi3ExitInitializationMode")) return fmi3Error;
    if (!(t->A[0] > 0 && t->A[1] > 0 && t->h_max > 0)) {
        logf_(t, fmi3Error, "logStatusError", "A = [%g, %g], h_max = %g: cross-sections and h_max must be > 0",
              t->A[0], t->A[1], t->h_max);
        t->state = FAILED;
        return fmi3Error;
    }
    t->state = STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    Tank *t = instance;
    if (!allowed(t, STEP_MODE, "fmi3Terminate")) return fmi3Error;
    t->state = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Tank *t = instance;
    if (!t) return fmi3Error;
    model_reset(t);
    t->state = INSTANTIATED;
    return fmi3OK;
}

/* ---------------------------------------------------- FMI: Float64 values */
/* nValues must be the element count of the variables named; 0 when any is unknown. */
static size_t count(Tank *t, const fmi3ValueReference vr[], size_t nvr, const char *fn) {
    size_t total = 0, n;
    for (size_t i = 0; i < nvr; i++) {
        if (!storage(t, vr[i], &n)) {
            logf_(t, fmi3Error, "logStatusError", "%s: no Float64 variable with value reference %u", fn, vr[i]);
            return 0;
        }
        total += n;
    }
    return total;
}

static int checked_call(Tank *t, const fmi3ValueReference vr[], size_t nvr, const void *values, size_t nValues,
                        const char *fn) {
    if (!vr || (nValues && !values)) {
        logf_(t, fmi3Error, "logStatusError", "%s: valueReferences and values must not be NULL", fn);
        return 0;
    }
    size_t want = count(t, vr, nvr, fn);
    if (want == 0) return 0;
    if (want != nValues) {
        logf_(t, fmi3Error, "logStatusError", "%s: nValues = %zu, but the variables have %zu element(s)",
              fn, nValues, want);
        return 0;
    }
    return 1;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    Tank *t = instance;
    if (!allowed(t, INSTANTIATED | INIT_MODE | STEP_MODE | TERMINATED, "fmi3GetFloat64")) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (!checked_call(t, valueReferences, nValueReferences, values, nValues, "fmi3GetFloat64")) return fmi3Error;
    size_t at = 0, n;
    for (size_t i = 0; i < nValueReferences; i++) {
        const double *src = storage(t, valueReferences[i], &n);
        memcpy(values + at, src, n * sizeof(double));
        at += n;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    Tank *t = instance;
    if (!allowed(t, INSTANTIATED | INIT_MODE | STEP_MODE, "fmi3SetFloat64")) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (!checked_call(t, valueReferences, nValueReferences, values, nValues, "fmi3SetFloat64")) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; i++) {     /* all checked before any is written */
        fmi3ValueReference vr = valueReferences[i];
        if (vr == VR_TIME || vr == VR_H) {
            logf_(t, fmi3Error, "logStatusError", "fmi3SetFloat64: value reference %u cannot be set", vr);
            return fmi3Error;
        }
        if (vr >= VR_A && t->state == STEP_MODE) {
            logf_(t, fmi3Error, "logStatusError", "fmi3SetFloat64: parameter %u is fixed after initialisation", vr);
            return fmi3Error;
        }
    }
    size_t at = 0, n;
    for (size_t i = 0; i < nValueReferences; i++) {
        double *dst = storage(t, valueReferences[i], &n);
        memcpy(dst, values + at, n * sizeof(double));
        at += n;
    }
    return fmi3OK;
}

/* ---------------------------------------------------- FMI: the Boolean */
static int boolean_call(Tank *t, const fmi3ValueReference vr[], size_t nvr, const void *values, size_t nValues,
                        const char *fn) {
    if (!vr || !values) {
        logf_(t, fmi3Error, "logStatusError", "%s: valueReferences and values must not be NULL", fn);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] != VR_TERMINATE) {
            logf_(t, fmi3Error, "logStatusError", "%s: no Boolean variable with value reference %u", fn, vr[i]);
            return 0;
        }
    if (nValues != nvr) {
        logf_(t, fmi3Error, "logStatusError", "%s: nValues = %zu, but the variables have %zu element(s)",
              fn, nValues, nvr);
        return 0;
    }
    return 1;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    Tank *t = instance;
    if (!allowed(t, INSTANTIATED | INIT_MODE | STEP_MODE | TERMINATED, "fmi3GetBoolean")) return fmi3Error;
    if (nValueReferences == 0) return fmi3OK;
    if (!boolean_call(t, valueReferences, nValueReferences, values, nValues, "fmi3GetBoolean")) return fmi3Error;
    for (size_t i = 0; i < nValues; i++) values[i] = t->terminate_on_overflow;
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    Tank *t = instance;
    if (!allowed(t, INSTANTIATED | INIT_MODE, "fmi3SetBoolean")) return fmi3Error;   /* a fixed parameter */
    if (nValueReferences == 0) return fmi3OK;
    if (!boolean_call(t, valueReferences, nValueReferences, values, nValues, "fmi3SetBoolean")) return fmi3Error;
    t->terminate_on_overflow = values[nValues - 1];
    return fmi3OK;
}

/* ------------------------------------------------------- FMI: stepping */
static int close_to(double a, double b) { return fabs(a - b) <= 1e-9 * fmax(1.0, fmax(fabs(a), fabs(b))); }

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Tank *t = instance;
    if (!allowed(t, STEP_MODE, "fmi3DoStep")) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        logf_(t, fmi3Error, "logStatusError", "fmi3DoStep: the output arguments must not be NULL");
        return fmi3Error;
    }
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
    *lastSuccessfulTime = t->time;
    if (!(communicationStepSize > 0)) {
        logf_(t, fmi3Error, "logStatusError", "fmi3DoStep: communication step %g must be > 0", communicationStepSize);
        return fmi3Error;
    }
    if (!close_to(currentCommunicationPoint, t->time)) {
        logf_(t, fmi3Error, "logStatusError", "fmi3DoStep: currentCommunicationPoint = %.17g, but the last step "
              "ended at %.17g", currentCommunicationPoint, t->time);
        return fmi3Error;
    }
    if (!isfinite(t->pump[0]) || !isfinite(t->pump[1])) {
        logf_(t, fmi3Discard, "logStatusDiscard", "fmi3DoStep at t = %g: pump = [%g, %g]: inputs must be finite",
              currentCommunicationPoint, t->pump[0], t->pump[1]);
        return fmi3Discard;
    }
    model_step(t, communicationStepSize);
    t->time = currentCommunicationPoint + communicationStepSize;
    *lastSuccessfulTime = t->time;
    for (int i = 0; i < 2; i++)
        if (t->h[i] > t->h_max) {
            if (t->terminate_on_overflow) {   /* the step is done; the model asks for the end */
                logf_(t, fmi3Warning, "logEvents", "fmi3DoStep at t = %g: h[%d] = %g > h_max = %g: the tank "
                      "overflows; terminateSimulation", currentCommunicationPoint, i + 1, t->h[i], t->h_max);
                *terminateSimulation = fmi3True;
                return fmi3OK;
            }
            logf_(t, fmi3Error, "logStatusError", "fmi3DoStep at t = %g: h[%d] = %g > h_max = %g: the tank "
                  "overflows", currentCommunicationPoint, i + 1, t->h[i], t->h_max);
            t->state = FAILED;
            return fmi3Error;
        }
    return fmi3OK;
}

/* ------------------------------------------- FMI: what this FMU has not */
/* An FMU exports every function of the standard; these answer fmi3Error, logged (or fmi3OK when
 * asked for nothing, as the getters and setters may be). */
#define REFUSE(instance, fn) do { if (instance) logf_((Tank *)(instance), fmi3Error, "logStatusError", \
                                  fn ": not supported by this FMU"); return fmi3Error; } while (0)
#define NO_VARIABLES(T, F, V)                                                                              \
    fmi3Status fmi3##F##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],              \
                          size_t nValueReferences, V values[], size_t nValues) {                          \
        (void)valueReferences; (void)values; (void)nValues;                                               \
        if (instance && nValueReferences == 0) return fmi3OK;                                             \
        REFUSE(instance, "fmi3" #F #T " (no " #T " variables)");                                          \
    }
#define BOTH(T) NO_VARIABLES(T, Get, fmi3##T) NO_VARIABLES(T, Set, const fmi3##T)
BOTH(Float32) BOTH(Int8) BOTH(UInt8) BOTH(Int16) BOTH(UInt16) BOTH(Int32) BOTH(UInt32) BOTH(Int64) BOTH(UInt64)
BOTH(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    REFUSE(instance, "fmi3GetBinary"); }
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    REFUSE(instance, "fmi3SetBinary"); }
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values; REFUSE(instance, "fmi3GetClock"); }
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values; REFUSE(instance, "fmi3SetClock"); }

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "co-simulation only");
    return NULL;
}
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "co-simulation only");
    return NULL;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { REFUSE(instance, "fmi3EnterEventMode"); }
fmi3Status fmi3EnterStepMode(fmi3Instance instance) { REFUSE(instance, "fmi3EnterStepMode"); }
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { REFUSE(instance, "fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { REFUSE(instance, "fmi3ExitConfigurationMode"); }
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { REFUSE(instance, "fmi3EvaluateDiscreteStates"); }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { REFUSE(instance, "fmi3EnterContinuousTimeMode"); }
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies; REFUSE(instance, "fmi3GetNumberOfVariableDependencies"); }
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies; REFUSE(instance, "fmi3GetVariableDependencies"); }
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState; REFUSE(instance, "fmi3GetFMUState"); }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    (void)FMUState; REFUSE(instance, "fmi3SetFMUState"); }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)FMUState; REFUSE(instance, "fmi3FreeFMUState"); }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState; (void)size; REFUSE(instance, "fmi3SerializedFMUStateSize"); }
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    (void)FMUState; (void)serializedState; (void)size; REFUSE(instance, "fmi3SerializeFMUState"); }
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    (void)FMUState; (void)serializedState; (void)size; REFUSE(instance, "fmi3DeserializeFMUState"); }
#define DERIVATIVE(F)                                                                                      \
    fmi3Status F(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,              \
                 const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, \
                 fmi3Float64 sensitivity[], size_t nSensitivity) {                                          \
        (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;             \
        (void)sensitivity; (void)nSensitivity; REFUSE(instance, #F);                                        \
    }
DERIVATIVE(fmi3GetDirectionalDerivative)
DERIVATIVE(fmi3GetAdjointDerivative)
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    REFUSE(instance, "fmi3GetIntervalDecimal"); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    REFUSE(instance, "fmi3GetIntervalFraction"); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts; REFUSE(instance, "fmi3GetShiftDecimal"); }
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    REFUSE(instance, "fmi3GetShiftFraction"); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; REFUSE(instance, "fmi3SetIntervalDecimal"); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    REFUSE(instance, "fmi3SetIntervalFraction"); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts; REFUSE(instance, "fmi3SetShiftDecimal"); }
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    REFUSE(instance, "fmi3SetShiftFraction"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    REFUSE(instance, "fmi3UpdateDiscreteStates"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    REFUSE(instance, "fmi3CompletedIntegratorStep"); }
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { (void)time; REFUSE(instance, "fmi3SetTime"); }
#define STATE_VECTOR(F, V)                                                                                 \
    fmi3Status F(fmi3Instance instance, V x[], size_t n) { (void)x; (void)n; REFUSE(instance, #F); }
STATE_VECTOR(fmi3SetContinuousStates, const fmi3Float64)
STATE_VECTOR(fmi3GetContinuousStateDerivatives, fmi3Float64)
STATE_VECTOR(fmi3GetEventIndicators, fmi3Float64)
STATE_VECTOR(fmi3GetContinuousStates, fmi3Float64)
STATE_VECTOR(fmi3GetNominalsOfContinuousStates, fmi3Float64)
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators; REFUSE(instance, "fmi3GetNumberOfEventIndicators"); }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates; REFUSE(instance, "fmi3GetNumberOfContinuousStates"); }
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    REFUSE(instance, "fmi3GetOutputDerivatives"); }
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime; REFUSE(instance, "fmi3ActivateModelPartition"); }
