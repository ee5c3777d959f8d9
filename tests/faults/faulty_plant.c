/* Faulty: a one-channel plant FMU (FMI 2.0 co-simulation) that misbehaves on demand.
 *
 * The model is a first-order lag, y += h (u - y) per fmi2DoStep.  The fault:
 *   parameter `fault` (value reference 2): 0 none, 1 SIGSEGV, 2 abort(), 3 exit(3), 4 stack overflow,
 *             5 an endless loop, 6 sleep 30 s;
 *   parameter `where` (3): 1 fmi2DoStep (once t >= `at`, value reference 4), 2 fmi2Terminate,
 *             3 fmi2FreeInstance;
 *   environment variable HS_FAULT_INSTANTIATE: the same codes inside fmi2Instantiate, and 7: return NULL.
 * Compiled with -DOMIT_DOSTEP the library lacks fmi2DoStep.  Built by faulty_plant.py for the tests of
 * the master's process isolation (tests/faults/test_foreign_fmu.py).
 */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#ifndef GUID
#define GUID "{1b7e4c3a-9f20-4d8e-8a55-0c6f3e2d1a90}"
#endif
enum { VR_U, VR_Y, VR_FAULT, VR_WHERE, VR_AT, N_VR };
enum { IN_DO_STEP = 1, IN_TERMINATE = 2, IN_FREE = 3 };

typedef struct {
    double v[N_VR];
    fmi2CallbackFunctions cb;
    char name[64];
} Plant;

static volatile int sink;

/* a frame the compiler cannot fold away: the stack overflows after a few hundred thousand calls */
static int recurse(int n) {
    volatile char frame[256];
    frame[0] = (char)n;
    return recurse(n + 1) + frame[0];
}

static void misbehave(int code) {
    switch (code) {
    case 1: raise(SIGSEGV); break;
    case 2: abort();
    case 3: exit(3);
    case 4: sink = recurse(0); break;
    case 5: for (;;) sink++;
    case 6: sleep(30); break;
    default: break;
    }
}

static void fault_at(Plant *p, int where) {
    if ((int)p->v[VR_WHERE] == where) misbehave((int)p->v[VR_FAULT]);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    (void)resources; (void)visible; (void)logging;
    const char *env = getenv("HS_FAULT_INSTANTIATE");
    int code = env ? atoi(env) : 0;
    if (code == 7) return NULL;
    misbehave(code);
    if (!cb || !cb->allocateMemory || !name || !guid || type != fmi2CoSimulation) return NULL;
    if (strcmp(guid, GUID) != 0) {
        if (cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                   "fmi2Instantiate: GUID does not match");
        return NULL;
    }
    Plant *p = cb->allocateMemory(1, sizeof(Plant));
    if (!p) return NULL;
    p->cb = *cb;
    snprintf(p->name, sizeof p->name, "%s", name);
    p->v[VR_AT] = 0.0;
    return p;
}

void fmi2FreeInstance(fmi2Component c) {
    Plant *p = c;
    if (!p) return;
    fault_at(p, IN_FREE);
    p->cb.freeMemory(p);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)c; (void)on; (void)n; (void)cats; return fmi2OK; }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start, fmi2Boolean sd,
                               fmi2Real stop) {
    (void)c; (void)td; (void)tol; (void)start; (void)sd; (void)stop; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Terminate(fmi2Component c) {
    fault_at(c, IN_TERMINATE);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) return fmi2Error;
        value[i] = p->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Plant *p = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR || vr[i] == VR_Y) return fmi2Error;
        p->v[vr[i]] = value[i];
    }
    return fmi2OK;
}

#ifndef OMIT_DOSTEP
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real now, fmi2Real h, fmi2Boolean noPrior) {
    (void)noPrior;
    Plant *p = c;
    if (now >= p->v[VR_AT]) fault_at(p, IN_DO_STEP);
    p->v[VR_Y] += h * (p->v[VR_U] - p->v[VR_Y]);   /* y' = u - y, explicit Euler */
    return fmi2OK;
}
#endif

/* everything else: nothing to give */
#define NONE(c) do { (void)(c); return fmi2Error; } while (0)
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { (void)s; (void)v; NONE(c); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)s; (void)v; NONE(c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)s; (void)v; NONE(c); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)s; (void)v; NONE(c); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)s; (void)v; NONE(c); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)vr; (void)v; if (n == 0) return fmi2OK; NONE(c); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; NONE(c); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; NONE(c); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; NONE(c); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; NONE(c); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n; NONE(c); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)s; (void)b; (void)n; NONE(c); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; NONE(c); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v; NONE(c); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
    (void)vr; (void)n; (void)order; (void)v; NONE(c); }
fmi2Status fmi2CancelStep(fmi2Component c) { NONE(c); }
