/*
 * fmi3_step.c -- stepping and the input clock of the FMI 3.0 layer: fmi3DoStep,
 * Event Mode (fmi3EnterEventMode, fmi3SetClock, fmi3UpdateDiscreteStates,
 * fmi3EnterStepMode).
 *
 * Unclocked, fmi3DoStep is the FMI 2.0 layer's doStep (every sample instant in
 * [t, t + h), the status rules, the Discard that changes nothing).  Clocked, a sample
 * executes in fmi3UpdateDiscreteStates at a tick the importer activated, as the FMI
 * 2.0 layer's doStep over [t, t + Ts), which holds that one instant; fmi3DoStep then
 * only advances time, and must neither skip a tick nor pass the next one.
 */
#include <math.h>

#include "fmi3_cosim.h"

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    H3_BEGIN("fmi3EnterEventMode", M3_STEP);
    if (!S->clocked) {
        h3_log(S, fmi3Error, "fmi3EnterEventMode: this FMU has no Event Mode (hasEventMode = false)");
        return fmi3Error;
    }
    S->mode = M3_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    H3_BEGIN("fmi3EnterStepMode", M3_EVENT);
    if (S->clock_active) {
        h3_log(S, fmi3Error, "fmi3EnterStepMode: the clock is active; call fmi3UpdateDiscreteStates first");
        return fmi3Error;
    }
    S->mode = M3_STEP;
    return fmi3OK;
}

/* --------------------------------------------------------- stepping, clock */

static double tolerance(const h3_instance *S, double t) { return 1e-9 * (fabs(t) + S->clock_interval); }

/* Clocked: the sample at S->t is due (activated or not yet executed) when the FMI 2.0 layer's
 * next instant is S->t. */
static int tick_due(h3_instance *S) { return fabs(h3_inner_time(S) - S->t) <= tolerance(S, S->t); }

static fmi3Status clocked_step(h3_instance *S, fmi3Float64 t, fmi3Float64 h) {
    double next = h3_inner_time(S);
    if (!(h > 0) || !isfinite(h) || !isfinite(t) || fabs(t - S->t) > tolerance(S, S->t)) {
        h3_log(S, fmi3Error, "fmi3DoStep: currentCommunicationPoint = %.17g, communicationStepSize = %.17g; allowed: "
               "the current time %.17g and a finite step > 0", t, h, S->t);
        return fmi3Error;
    }
    if (tick_due(S)) {
        h3_log(S, fmi3Error, "fmi3DoStep: the clock ticks at t = %.17g: activate it in Event Mode (fmi3SetClock, "
               "fmi3UpdateDiscreteStates) before stepping on", S->t);
        return fmi3Error;
    }
    if (t + h > next + tolerance(S, next)) {
        h3_log(S, fmi3Error, "fmi3DoStep: the step to %.17g passes the clock's next tick at %.17g; allowed: a step "
               "ending at that tick at most", t + h, next);
        return fmi3Error;
    }
    S->t = fabs(t + h - next) <= tolerance(S, next) ? next : t + h;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    fmi3Status st;
    H3_BEGIN("fmi3DoStep", M3_STEP);
    H3_NOT_NULL("fmi3DoStep", eventHandlingNeeded);
    H3_NOT_NULL("fmi3DoStep", terminateSimulation);
    H3_NOT_NULL("fmi3DoStep", earlyReturn);
    H3_NOT_NULL("fmi3DoStep", lastSuccessfulTime);
    if (S->clocked) st = clocked_step(S, currentCommunicationPoint, communicationStepSize);
    else st = (fmi3Status)fmi2DoStep(S->c2, currentCommunicationPoint, communicationStepSize,
                                     noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    *eventHandlingNeeded = fmi3False;    /* the input clock's ticks are the importer's to handle */
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = h3_current_time(S);
    return st;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    size_t i;
    int active = 0;
    H3_BEGIN("fmi3SetClock", M3_EVENT);
    if (nvr == 0) return fmi3OK;
    H3_NOT_NULL("fmi3SetClock", vr);
    H3_NOT_NULL("fmi3SetClock", values);
    for (i = 0; i < nvr; i++) {
        if (vr[i] != (fmi3ValueReference)(S->nvars - 1)) {
            h3_log(S, fmi3Error, "fmi3SetClock: value reference %u is not the clock (%d)", (unsigned)vr[i], S->nvars - 1);
            return fmi3Error;
        }
        active = values[i] ? 1 : 0;
    }
    if (active && !tick_due(S)) {
        h3_log(S, fmi3Error, "fmi3SetClock: the clock ticks at t0 + k Ts (Ts = %.17g s); at t = %.17g it does not "
               "tick (the next tick is at %.17g)", S->clock_interval, S->t, h3_inner_time(S));
        return fmi3Error;
    }
    S->clock_active = active;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    H3_BEGIN("fmi3UpdateDiscreteStates", M3_EVENT);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", discreteStatesNeedUpdate);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", terminateSimulation);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", nominalsOfContinuousStatesChanged);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", valuesOfContinuousStatesChanged);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", nextEventTimeDefined);
    H3_NOT_NULL("fmi3UpdateDiscreteStates", nextEventTime);
    if (S->clock_active) {
        /* the sample at the tick: the FMI 2.0 layer's step over [t, t + Ts) holds exactly that instant;
           a Discard leaves everything as it was, the clock still active */
        fmi2Status st = fmi2DoStep(S->c2, S->t, S->clock_interval, fmi2False);
        if (st != fmi2OK) return (fmi3Status)st;
        S->clock_active = 0;
    }
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;   /* the FMU has no time events of its own */
    *nextEventTime = 0.0;
    return fmi3OK;
}
