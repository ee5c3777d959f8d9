/*
 * fmi3_other.c -- the FMI 3.0 functions a co-simulation FMU exports but this FMU has
 * no use for: the other interface types (model exchange, scheduled execution), the
 * variable types it has none of, derivatives, configuration mode, and the clock
 * functions for clocks other than its constant input clock.  Each checks its
 * instance and answers fmi3Error with a message saying why (or fmi3OK for a call
 * that asks for nothing, as nValueReferences = 0), so that an importer learns what
 * it did wrong instead of reaching a missing symbol.
 */
#include <stdio.h>
#include <string.h>

#include "fmi3_cosim.h"

#define GET_MODES (M3_INIT | M3_STEP | M3_EVENT | M3_TERMINATED)
#define SET_MODES (M3_INSTANTIATED | M3_INIT | M3_STEP | M3_EVENT)

static fmi3Status refuse(fmi3Instance instance, const char *fn, const char *why) {
    H3_BEGIN(fn, M3_ANY);
    h3_log(S, fmi3Error, "%s: %s", fn, why);
    return fmi3Error;
}

/* A get/set of a type this FMU has no variable of: fine for no variables, else refused. */
static fmi3Status no_such_type(fmi3Instance instance, const char *fn, int modes, const fmi3ValueReference vr[],
                               size_t nvr, const char *type) {
    H3_BEGIN(fn, modes);
    if (nvr == 0) return fmi3OK;
    H3_NOT_NULL(fn, vr);
    h3_log(S, fmi3Error, "%s: this FMU has no %s variables (value reference %u is %s)", fn, type, (unsigned)vr[0],
           vr[0] < (fmi3ValueReference)S->nvars ? S->vars[vr[0]].name : "unknown");
    return fmi3Error;
}

#define NO_TYPE(T, CT) \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CT values[], size_t nValues) { \
        (void)values; (void)nValues; return no_such_type(instance, "fmi3Get" #T, GET_MODES, vr, nvr, #T); } \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const CT values[], size_t nValues) { \
        (void)values; (void)nValues; return no_such_type(instance, "fmi3Set" #T, SET_MODES, vr, nvr, #T); }

NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)
NO_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", GET_MODES, vr, nvr, "Binary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", SET_MODES, vr, nvr, "Binary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3GetClock", M3_ANY, vr, nvr, "output Clock");
}

/* ---------------------------------------------------- the clock's interval */

/* The one clock has a constant interval Ts and no shift: answered for its value reference. */
static fmi3Status clock_values(fmi3Instance instance, const char *fn, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 values[], fmi3IntervalQualifier qualifiers[], int interval) {
    size_t i;
    H3_BEGIN(fn, M3_ANY);
    if (nvr == 0) return fmi3OK;
    H3_NOT_NULL(fn, vr);
    H3_NOT_NULL(fn, values);
    for (i = 0; i < nvr; i++)
        if (!S->clocked || vr[i] != (fmi3ValueReference)(S->nvars - 1)) {
            h3_log(S, fmi3Error, "%s: value reference %u is not a clock of this FMU", fn, (unsigned)vr[i]);
            return fmi3Error;
        }
    for (i = 0; i < nvr; i++) {
        values[i] = interval ? S->clock_interval : 0.0;
        if (qualifiers) qualifiers[i] = fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    return clock_values(instance, "fmi3GetIntervalDecimal", vr, nvr, intervals, qualifiers, 1);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    return clock_values(instance, "fmi3GetShiftDecimal", vr, nvr, shifts, NULL, 0);
}

#define CONSTANT_CLOCK "the clock's interval is constant (Ts), given as a decimal: it has no fraction and cannot be set"

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return refuse(instance, "fmi3GetIntervalFraction", CONSTANT_CLOCK);
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(instance, "fmi3GetShiftFraction", CONSTANT_CLOCK);
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    return refuse(instance, "fmi3SetIntervalDecimal", CONSTANT_CLOCK);
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(instance, "fmi3SetIntervalFraction", CONSTANT_CLOCK);
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    return refuse(instance, "fmi3SetShiftDecimal", CONSTANT_CLOCK);
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(instance, "fmi3SetShiftFraction", CONSTANT_CLOCK);
}

/* ------------------------------------------------------ not supported at all */

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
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
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

#define ME_ONLY "this FMU supports co-simulation only"

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n;
    return refuse(instance, "fmi3GetNumberOfVariableDependencies", "not supported (providesPerElementDependencies = false)");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndices[],
                                       fmi3ValueReference independents[], size_t elementIndicesIndependents[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent; (void)elementIndices; (void)independents; (void)elementIndicesIndependents; (void)kinds; (void)n;
    return refuse(instance, "fmi3GetVariableDependencies", "not supported (providesPerElementDependencies = false)");
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return refuse(instance, "fmi3GetDirectionalDerivative", "not supported (providesDirectionalDerivatives = false)");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return refuse(instance, "fmi3GetAdjointDerivative", "not supported (providesAdjointDerivatives = false)");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return refuse(instance, "fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return refuse(instance, "fmi3EvaluateDiscreteStates", "not supported (a sample executes in fmi3UpdateDiscreteStates)");
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return refuse(instance, "fmi3GetOutputDerivatives", "not supported (maxOutputDerivativeOrder = 0)");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return refuse(instance, "fmi3ActivateModelPartition", "not supported (no scheduled execution)");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return refuse(instance, "fmi3EnterContinuousTimeMode", ME_ONLY);
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return refuse(instance, "fmi3CompletedIntegratorStep", ME_ONLY);
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return refuse(instance, "fmi3SetTime", ME_ONLY);
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return refuse(instance, "fmi3SetContinuousStates", ME_ONLY);
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    (void)dx; (void)nx;
    return refuse(instance, "fmi3GetContinuousStateDerivatives", ME_ONLY);
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    (void)z; (void)nz;
    return refuse(instance, "fmi3GetEventIndicators", ME_ONLY);
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return refuse(instance, "fmi3GetContinuousStates", ME_ONLY);
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    (void)nominals; (void)nx;
    return refuse(instance, "fmi3GetNominalsOfContinuousStates", ME_ONLY);
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    (void)n;
    return refuse(instance, "fmi3GetNumberOfEventIndicators", ME_ONLY);
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    (void)n;
    return refuse(instance, "fmi3GetNumberOfContinuousStates", ME_ONLY);
}
