/*
 * fmi2_other.c -- the FMI 2.0 functions of the native FMUs that only answer: the status
 * functions (fmi2Get*Status) and those this co-simulation FMU does not support
 * (directional and input/output derivatives, fmi2CancelStep, model exchange), each
 * after the checks every function begins with and with a logged message.
 */
#include "fmi2_cosim.h"

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", ST_ANY);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    hs_log(S, fmi2Error, "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative = false)");
    return fmi2Error;
}

/* ------------------------------------------------------------ co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    hs_log(S, fmi2Error, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    hs_log(S, fmi2Error, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", ST_ANY);
    hs_log(S, fmi2Error, "fmi2CancelStep: not supported (doStep never returns fmi2Pending)");
    return fmi2Error;
}

/* The fmi2Get*Status functions: the call checks, then the one status kind each can give.
 * FMI 2.0: a status the FMU cannot give is answered with fmi2Discard.  Answered:
 * fmi2LastSuccessfulTime (Real: the end of the last completed step) and fmi2Terminated
 * (Boolean: false, the FMU never asks to end the simulation).  doStep never returns
 * fmi2Pending, so fmi2DoStepStatus and fmi2PendingStatus are not given either. */
static fmi2Status status_of(fmi2Component c, const char *fn, fmi2StatusKind s, int type, void *value) {
    BEGIN(fn, MASK_GetStatus);
    NOT_NULL(fn, value);
    if (type == HS_T_REAL && s == fmi2LastSuccessfulTime) *(fmi2Real *)value = S->time;
    else if (type == HS_T_BOOLEAN && s == fmi2Terminated) *(fmi2Boolean *)value = fmi2False;
    else return fmi2Discard;
    return fmi2OK;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    return status_of(c, "fmi2GetStatus", s, -1, value);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    return status_of(c, "fmi2GetRealStatus", s, HS_T_REAL, value);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    return status_of(c, "fmi2GetIntegerStatus", s, HS_T_INTEGER, value);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    return status_of(c, "fmi2GetBooleanStatus", s, HS_T_BOOLEAN, value);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    return status_of(c, "fmi2GetStringStatus", s, -1, (void *)value);
}

/* ----------------------------------------------- model exchange: not supported */

#define NO_ME(F) \
    do { Instance *S = (Instance *)c; if (!S) return fmi2Error; \
         hs_log(S, fmi2Error, "%s: this FMU supports co-simulation only", F); return fmi2Error; } while (0)

fmi2Status fmi2EnterEventMode(fmi2Component c) { NO_ME("fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    (void)fmi2eventInfo; NO_ME("fmi2NewDiscreteStates");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { NO_ME("fmi2EnterContinuousTimeMode"); }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    NO_ME("fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { (void)time; NO_ME("fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x; (void)nx; NO_ME("fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives; (void)nx; NO_ME("fmi2GetDerivatives");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators; (void)ni; NO_ME("fmi2GetEventIndicators");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x; (void)nx; NO_ME("fmi2GetContinuousStates");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal; (void)nx; NO_ME("fmi2GetNominalsOfContinuousStates");
}
