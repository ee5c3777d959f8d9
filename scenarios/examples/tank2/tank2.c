/* Tank2: two coupled tanks as an FMI 2.0 co-simulation FMU, written by hand.
 *
 * A plant FMU "the project's exporter did not make", with names of its own, for
 * `hyperstable inspect` and scenarios with [plant] fmu = ... .  The model:
 *
 *     A1 dh1/dt = k1 pump1 - h1 + c (h2 - h1)
 *     A2 dh2/dt = k2 pump2 - h2 + c (h1 - h2)
 *
 * integrated with one explicit Euler step over each communication step h, so
 * that the result depends on h (a master must step it at the step it asks for).
 * Value references as in modelDescription.xml.  Calls out of order return
 * fmi2Error; a non-finite input or a non-positive step returns fmi2Discard or
 * fmi2Error, logged.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#define GUID "{6d3c1e0a-7f0b-4c55-9a41-2b8f3f0e7a11}"
enum { VR_PUMP1, VR_PUMP2, VR_H1, VR_H2, VR_A1, VR_A2, VR_K1, VR_K2, VR_C, N_VR };
enum { INSTANTIATED = 1, INIT_MODE = 2, STEP_MODE = 4, TERMINATED = 8, FAILED = 16 };

typedef struct {
    double v[N_VR];
    double time;
    int mode;
    int logging;
    char name[64];
    fmi2CallbackFunctions cb;
} Tank;

static void logf_(Tank *t, fmi2Status s, const char *cat, const char *fmt, ...) {
    char msg[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (t->cb.logger && (t->logging || s >= fmi2Discard))
        /* the formatted message as the format (as the Reference FMUs do: some hosts, fmpy among them,
         * do not expand the arguments); the messages written here hold no '%' */
        t->cb.logger(t->cb.componentEnvironment, t->name, s, cat, msg);
}

static int allowed(Tank *t, int modes, const char *fn) {
    if (!t) return 0;
    if (t->mode & modes) return 1;
    logf_(t, fmi2Error, "logStatusError", "%s: not allowed in this state (mode %d)", fn, t->mode);
    return 0;
}

/* A call that moves the instance from one of `modes` to `to`; fmi2Error, logged, in any other mode. */
static fmi2Status move(fmi2Component c, int modes, int to, const char *fn) {
    Tank *t = c;
    if (!allowed(t, modes, fn)) return fmi2Error;
    t->mode = to;
    return fmi2OK;
}

/* fmi2OK when the status query `s` is the one `kind` answered (value not NULL): the caller writes it. */
static fmi2Status status_query(fmi2Component c, const void *value, fmi2StatusKind s, fmi2StatusKind kind) {
    if (!c || !value) return fmi2Error;
    return s == kind ? fmi2OK : fmi2Discard;
}

/* ------------------------------------------------------------ the model */
static void model_step(Tank *t, double h) {
    double *v = t->v;
    double dh1 = (v[VR_K1] * v[VR_PUMP1] - v[VR_H1] + v[VR_C] * (v[VR_H2] - v[VR_H1])) / v[VR_A1];
    double dh2 = (v[VR_K2] * v[VR_PUMP2] - v[VR_H2] + v[VR_C] * (v[VR_H1] - v[VR_H2])) / v[VR_A2];
    v[VR_H1] += h * dh1;
    v[VR_H2] += h * dh2;
}

static void model_reset(Tank *t) {
    static const double start[N_VR] = {0.0, 0.0, 0.0, 0.0, 5.0, 6.0, 1.0, 1.0, 0.3};
    memcpy(t->v, start, sizeof start);
    t->time = 0.0;
}

/* -------------------------------------------------------------- FMI API */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible;
    if (!cb || !cb->allocateMemory || !cb->freeMemory || !name || !guid) return NULL;
    if (type != fmi2CoSimulation || strcmp(guid, GUID) != 0) {
        if (cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                   "fmi2Instantiate: %s", type != fmi2CoSimulation ?
                                   "only co-simulation is supported" : "GUID does not match");
        return NULL;
    }
    Tank *t = cb->allocateMemory(1, sizeof(Tank));
    if (!t) return NULL;
    t->cb = *cb;
    snprintf(t->name, sizeof t->name, "%s", name);
    t->logging = logging;
    t->mode = INSTANTIATED;
    model_reset(t);
    return t;
}

void fmi2FreeInstance(fmi2Component c) {
    Tank *t = c;
    if (t) t->cb.freeMemory(t);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    if (!c) return fmi2Error;
    ((Tank *)c)->logging = on;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    Tank *t = c;
    if (!allowed(t, INSTANTIATED, "fmi2SetupExperiment")) return fmi2Error;
    t->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return move(c, INSTANTIATED, INIT_MODE, "fmi2EnterInitializationMode"); }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Tank *t = c;
    if (!allowed(t, INIT_MODE, "fmi2ExitInitializationMode")) return fmi2Error;
    if (!(t->v[VR_A1] > 0 && t->v[VR_A2] > 0)) {
        logf_(t, fmi2Error, "logStatusError", "A1 = %g, A2 = %g: cross-sections must be > 0",
              t->v[VR_A1], t->v[VR_A2]);
        t->mode = FAILED;
        return fmi2Error;
    }
    t->mode = STEP_MODE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { return move(c, STEP_MODE, TERMINATED, "fmi2Terminate"); }

fmi2Status fmi2Reset(fmi2Component c) {
    Tank *t = c;
    if (!t) return fmi2Error;
    model_reset(t);
    t->mode = INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Tank *t = c;
    if (!allowed(t, INIT_MODE | STEP_MODE | TERMINATED | INSTANTIATED, "fmi2GetReal")) return fmi2Error;
    if (n && (!vr || !value)) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) {
            logf_(t, fmi2Error, "logStatusError", "fmi2GetReal: no variable with value reference %u", vr[i]);
            return fmi2Error;
        }
        value[i] = t->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Tank *t = c;
    if (!allowed(t, INSTANTIATED | INIT_MODE | STEP_MODE, "fmi2SetReal")) return fmi2Error;
    if (n && (!vr || !value)) return fmi2Error;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR || vr[i] == VR_H1 || vr[i] == VR_H2) {
            logf_(t, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u cannot be set", vr[i]);
            return fmi2Error;
        }
        if (vr[i] >= VR_A1 && t->mode == STEP_MODE) {
            logf_(t, fmi2Error, "logStatusError", "fmi2SetReal: parameter %u is fixed after initialisation",
                  vr[i]);
            return fmi2Error;
        }
        t->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real now, fmi2Real h, fmi2Boolean noPrior) {
    (void)noPrior;
    Tank *t = c;
    if (!allowed(t, STEP_MODE, "fmi2DoStep")) return fmi2Error;
    if (!(h > 0)) {
        logf_(t, fmi2Error, "logStatusError", "fmi2DoStep: communication step %g must be > 0", h);
        return fmi2Error;
    }
    if (!isfinite(t->v[VR_PUMP1]) || !isfinite(t->v[VR_PUMP2])) {
        logf_(t, fmi2Discard, "logStatusDiscard", "fmi2DoStep at t = %g: pump1 = %g, pump2 = %g: inputs must "
              "be finite", now, t->v[VR_PUMP1], t->v[VR_PUMP2]);
        return fmi2Discard;
    }
    model_step(t, h);
    t->time = now + h;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    fmi2Status st = status_query(c, value, s, fmi2LastSuccessfulTime);
    if (st == fmi2OK) *value = ((Tank *)c)->time;
    return st;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    fmi2Status st = status_query(c, value, s, fmi2Terminated);
    if (st == fmi2OK) *value = fmi2False;
    return st;
}

/* nothing of these: no Integer/Boolean/String variables, no FMU state, no derivatives */
#define UNSUPPORTED(c, fn) do { if (c) logf_((Tank *)(c), fmi2Error, "logStatusError", fn ": not supported"); \
                                return fmi2Error; } while (0)
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2GetInteger"); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2GetBoolean"); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2GetString"); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2SetInteger"); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2SetBoolean"); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v; if (n == 0 && c) return fmi2OK; UNSUPPORTED(c, "fmi2SetString"); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; UNSUPPORTED(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; UNSUPPORTED(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; UNSUPPORTED(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n; UNSUPPORTED(c, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; UNSUPPORTED(c, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; UNSUPPORTED(c, "fmi2DeSerializeFMUstate"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; UNSUPPORTED(c, "fmi2GetDirectionalDerivative"); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v; UNSUPPORTED(c, "fmi2SetRealInputDerivatives"); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v; UNSUPPORTED(c, "fmi2GetRealOutputDerivatives"); }
fmi2Status fmi2CancelStep(fmi2Component c) { UNSUPPORTED(c, "fmi2CancelStep"); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)s; (void)v; return c ? fmi2Discard : fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v; return c ? fmi2Discard : fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v; return c ? fmi2Discard : fmi2Error; }
