/*
 * fmi2_cosim.c -- the generic FMI 2.0 co-simulation layer of the native hyperstable FMUs,
 * in the manner of the Modelica Reference FMUs (one instance struct, a state mask
 * per function, a NULL check per pointer argument, every failure logged).
 *
 * ONE generic library serves every FMU kind.  At fmi2Instantiate it reads
 * resources/hyperstable_native.txt (hs_fmu_desc.h), which names the kind
 * (controller, plant NAME, pi, reference, passthrough), the GUID and every variable
 * with its value reference and start value -- the interface tables of
 * controller_fmu/interface.py, value reference = index in the table -- and binds
 * the variables to the model by position (hs_model_bind: the description must have
 * exactly the layout the build generated from those tables).  This file holds the
 * generic FMI 2.0 functions; what each kind computes is behind hs_model.h
 * (hs_model.c, hs_vr_map.c); the FMU state is in fmi2_state.c, the status functions
 * and those this FMU does not support in fmi2_other.c.
 *
 * States and the calls they allow (MASK_* in fmi2_cosim.h):
 *   INSTANTIATED  after fmi2Instantiate / fmi2Reset: setup, enter init, set
 *   INIT          initialisation mode: set, get (start values), exit init
 *   STEP_COMPLETE after exit init or a successful doStep
 *   STEP_FAILED   after a doStep that returned fmi2Discard (nothing changed)
 *   TERMINATED    after fmi2Terminate: get, state, reset, free
 *   ERROR         after an internal failure of a model: get, set state, reset, free
 * A call outside its mask returns fmi2Error with a logged message.
 *
 * Decisions (FMI 2.0 leaves them open or this FMU makes them stricter):
 * - An fmi2Error never changes the instance: the call had no effect (call order,
 *   NULL argument, unknown value reference, setting an output or a fixed parameter
 *   after initialisation, h <= 0, a communication point that is not the end of the
 *   last step, a step covering more than HS_MAX_INSTANTS sample periods, a refused
 *   FMU state, an invalid parameter at fmi2ExitInitializationMode (the instance
 *   stays in initialisation mode, so the importer may correct it and exit again).
 *   Only an internal failure of a model (a code this layer does not know) enters
 *   ERROR.
 * - fmi2Discard (a bad input at doStep: the controller's or PI's hs_*_step
 *   refusing r, y; a plant input that is not finite; a plant leaving its domain)
 *   changes nothing either: fmi2LastSuccessfulTime stays at the end of the last
 *   completed step, and the importer may call fmi2DoStep again from that time
 *   (with other inputs) -- FMI 2.0 section 4.2.2 lets a master repeat a step after
 *   a Discard.  fmi2GetBooleanStatus(fmi2Terminated) answers fmi2OK with false;
 *   every status this FMU cannot give answers fmi2Discard (FMI 2.0 section 4.2.3).
 * - Sampled-data semantics equal controller_fmu/fmu/runtime.py::SampleClock:
 *   the controller and PI execute the instants t0 + k Ts in [t, t + h); discrete
 *   plants and the reference table take their transitions at the instants in
 *   (t, t + h]; continuous plants integrate over h (RK4 sub-steps of at most
 *   max_step inside the plant; a step needing more than HS_MAX_INSTANTS sub-steps
 *   is refused); the pass-through copies at every doStep; a warning is logged
 *   once, after the first successful step whose h differs from Ts.  t0 is the
 *   start time of fmi2SetupExperiment.
 * - A plant leaving its domain (hs_plant_step: HS_FAIL, block untouched) is
 *   fmi2Discard with the plant's message, as the python backend's do_step returns
 *   False there: the importer may retry with another input, the FMU is never stuck.
 * - currentCommunicationPoint must equal the end of the last step to within
 *   1e-9 (|t| + Ts) (the Reference FMUs refuse a mismatch with fmi2Error).
 * - Messages of status >= fmi2Discard always reach the logger; the others only with
 *   loggingOn (and the category enabled by fmi2SetDebugLogging).  Categories:
 *   logStatusWarning, logStatusDiscard, logStatusError, logAll.  The message is
 *   passed as the logger's format with every '%' doubled, so a printf-style logger
 *   prints it as it is.
 * - Memory: the instance, its variables and the model blocks come from the
 *   importer's allocateMemory; the blocks are allocated at
 *   fmi2ExitInitializationMode (never in doStep).
 * - FMU state (fmi2GetFMUstate and friends): see fmi2_state.c.
 * - Strings: this FMU has none; fmi2GetString/fmi2SetString with nvr > 0 return
 *   fmi2Error.  Directional derivatives, input/output derivatives and
 *   fmi2CancelStep are not supported: fmi2Error with a message (fmi2_other.c).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_cosim.h"

static const char *const CATEGORIES[CAT_COUNT] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                                  "logAll"};

/* ----------------------------------------------------------------- logging */

static int category_of(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return CAT_WARNING;
    case fmi2Discard: return CAT_DISCARD;
    case fmi2Error: case fmi2Fatal: return CAT_ERROR;
    default: return CAT_ALL;
    }
}

static void emit(const fmi2CallbackFunctions *cb, const char *name, fmi2Status s, const char *text) {
    char esc[2 * HS_MSG + 8];
    size_t i, n = 0;
    if (!cb || !cb->logger) return;
    for (i = 0; text[i] && n + 2 < sizeof esc; i++) {
        if (text[i] == '%') esc[n++] = '%';
        esc[n++] = text[i];
    }
    esc[n] = '\0';
    cb->logger(cb->componentEnvironment, name ? name : "", s, CATEGORIES[category_of(s)], esc);
}

void hs_log(Instance *S, fmi2Status s, const char *fmt, ...) {
    char text[HS_MSG];
    va_list ap;
    int cat = category_of(s);
    if (s < fmi2Discard && !(S->logging && S->cat_on[cat])) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(&S->cb, S->name, s, text);
}

static const char *state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initialization mode";
    case ST_STEP_COMPLETE: return "step complete";
    case ST_STEP_FAILED: return "step failed";
    case ST_TERMINATED: return "terminated";
    default: return "error";
    }
}

int hs_allowed(Instance *S, int mask, const char *fn) {
    if (S->state & mask) return 1;
    hs_log(S, fmi2Error, "%s: illegal call sequence: not allowed in state '%s'", fn, state_name(S->state));
    return 0;
}

const char *hs_repr(char *buf, size_t len, double v) {
    hs_repr_double(buf, len, v);
    return buf;
}

/* ----------------------------------------------------------------- helpers */

/* msg = pre + msg, truncated to len. */
void hs_prefix(char *msg, size_t len, const char *pre) {
    size_t p = strlen(pre), n = strlen(msg);
    if (p + 1 >= len) return;
    if (p + n + 1 > len) n = len - p - 1;
    memmove(msg + p, msg, n);
    memcpy(msg, pre, p);
    msg[p + n] = '\0';
}

void hs_free_blocks(Instance *S) {
    if (S->blk) S->cb.freeMemory(S->blk);
    if (S->scratch) S->cb.freeMemory(S->scratch);
    S->blk = S->scratch = NULL;
    S->blk_size = 0;
}

static void set_starts(Instance *S) {
    int i;
    for (i = 0; i < S->d.nvars; i++) {
        S->r[i] = S->d.vars[i].start_r;
        S->iv[i] = S->d.vars[i].start_i;
    }
}


/* Ts in [HS_TS_MIN, HS_TS_MAX] s (controller_fmu/variables.py TS_RANGE): below 1 ns a
 * step covers more sample instants than any doStep may execute and t0 + k Ts no longer
 * tells instants apart at the times a run reaches; above 1e9 s (32 years) nothing is
 * sampled.  Both ends keep k Ts finite and exact enough for every k a run can reach. */
#define HS_TS_MIN 1e-9
#define HS_TS_MAX 1e9
int hs_check_Ts(double Ts, char *msg, size_t len) {
    char b[40];
    if (Ts >= HS_TS_MIN && Ts <= HS_TS_MAX) return 0;
    snprintf(msg, len, "Ts = %s is out of range; allowed: [1e-09, 1e+09] seconds", hs_repr(b, sizeof b, Ts));
    return 1;
}

/* --------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    int on[CAT_COUNT] = {0, 0, 0, 0};
    size_t i;
    int k;
    BEGIN("fmi2SetDebugLogging", MASK_SetDebugLogging);
    if (nCategories > 0) {
        NOT_NULL("fmi2SetDebugLogging", categories);
        for (i = 0; i < nCategories; i++) {
            NOT_NULL("fmi2SetDebugLogging", categories[i]);
            for (k = 0; k < CAT_COUNT; k++)
                if (!strcmp(categories[i], CATEGORIES[k])) break;
            if (k == CAT_COUNT) {
                hs_log(S, fmi2Error, "fmi2SetDebugLogging: unknown log category '%.100s'; allowed: "
                       "logStatusWarning, logStatusDiscard, logStatusError, logAll", categories[i]);
                return fmi2Error;
            }
            on[k] = 1;
        }
    } else {
        for (k = 0; k < CAT_COUNT; k++) on[k] = 1;
    }
    S->logging = loggingOn != fmi2False;
    for (k = 0; k < CAT_COUNT; k++) S->cat_on[k] = nCategories > 0 ? on[k] : 1;
    return fmi2OK;
}

static void release_instance(Instance *S) {
    fmi2CallbackFreeMemory release = S->cb.freeMemory;
    hs_free_states(S);
    hs_free_blocks(S);
    hs_desc_free(&S->d, release);
    if (S->roles) release(S->roles);
    if (S->r) release(S->r);
    if (S->iv) release(S->iv);
    if (S->name) release(S->name);
    release(S);
}

/* What is wrong with the arguments of fmi2Instantiate (but the resource location); NULL if nothing. */
static const char *instantiate_error(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     const fmi2CallbackFunctions *functions) {
    if (!functions->allocateMemory || !functions->freeMemory)
        return "fmi2Instantiate: the callbacks allocateMemory and freeMemory must not be NULL";
    if (!instanceName || !*instanceName) return "fmi2Instantiate: instanceName must not be NULL or empty";
    if (fmuType != fmi2CoSimulation)
        return "fmi2Instantiate: this FMU supports co-simulation only (fmuType = fmi2CoSimulation)";
    if (!fmuGUID || !*fmuGUID) return "fmi2Instantiate: fmuGUID must not be NULL or empty";
    return NULL;
}

/* A zeroed instance with its callbacks and name; NULL when out of memory. */
static Instance *new_instance(fmi2String instanceName, const fmi2CallbackFunctions *functions,
                              fmi2Boolean loggingOn) {
    size_t n = strlen(instanceName);
    int k;
    Instance *S = functions->allocateMemory(1, sizeof(Instance));
    if (!S) return NULL;
    memset(S, 0, sizeof *S);
    S->cb = *functions;
    S->name = functions->allocateMemory(n + 1, 1);
    if (!S->name) {
        functions->freeMemory(S);
        return NULL;
    }
    memcpy(S->name, instanceName, n + 1);
    S->logging = loggingOn != fmi2False;
    for (k = 0; k < CAT_COUNT; k++) S->cat_on[k] = 1;
    return S;
}

/* Read the description at path into S, check its GUID, allocate the values and bind them to
 * the model.  0, or 1 with msg. */
static int load_instance(Instance *S, const char *path, fmi2String fmuGUID, char *msg, size_t len) {
    if (hs_desc_load(&S->d, path, S->cb.allocateMemory, S->cb.freeMemory, msg, len)) return 1;
    if (strcmp(S->d.guid, fmuGUID) != 0) {
        snprintf(msg, len, "fmuGUID '%.100s' does not match this FMU's GUID %s", fmuGUID, S->d.guid);
        return 1;
    }
    S->roles = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(hs_var_role));
    S->r = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(double));
    S->iv = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(long long));
    if (!S->roles || !S->r || !S->iv) {
        snprintf(msg, len, "out of memory");
        return 1;
    }
    if (hs_model_bind(S, msg, len)) return 1;
    set_starts(S);
    S->Ts = S->r[S->ts_vr];
    S->adapt_set = -1;
    S->state = ST_INSTANTIATED;
    return 0;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *S;
    char path[4096], msg[HS_MSG], full[HS_MSG + 32];
    const char *bad;
    (void)visible;
    if (!functions) return NULL;
    if ((bad = instantiate_error(instanceName, fmuType, fmuGUID, functions)) != NULL) {
        emit(functions, instanceName, fmi2Error, bad);
        return NULL;
    }
    if (hs_uri_to_path(fmuResourceLocation, path, sizeof path - 32, msg, sizeof msg)) {
        emit(functions, instanceName, fmi2Error, msg);
        return NULL;
    }
    strcat(path, "/hyperstable_native.txt");
    S = new_instance(instanceName, functions, loggingOn);
    if (!S) {
        emit(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    if (load_instance(S, path, fmuGUID, msg, sizeof msg)) {
        snprintf(full, sizeof full, "fmi2Instantiate: %s", msg);
        emit(functions, instanceName, fmi2Error, full);
        release_instance(S);
        return NULL;
    }
    return S;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *S = (Instance *)c;
    if (!S) return;
    release_instance(S);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    char b[40];
    BEGIN("fmi2SetupExperiment", MASK_SetupExperiment);
    (void)toleranceDefined; (void)tolerance;
    if (!isfinite(startTime)) {
        hs_log(S, fmi2Error, "fmi2SetupExperiment: startTime = %s; allowed: a finite time", hs_repr(b, sizeof b, startTime));
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        hs_log(S, fmi2Error, "fmi2SetupExperiment: stopTime = %s is before startTime", hs_repr(b, sizeof b, stopTime));
        return fmi2Error;
    }
    S->t_start = startTime;
    return fmi2OK;
}

/* A call that only moves the instance to another state (after the call-sequence check). */
static fmi2Status move_to(fmi2Component c, const char *fn, int mask, int state) {
    BEGIN(fn, mask);
    S->state = state;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return move_to(c, "fmi2EnterInitializationMode", MASK_EnterInitializationMode, ST_INIT);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    hs_model_params mp;
    size_t size;
    void *blk, *scratch;
    char *msg;
    BEGIN("fmi2ExitInitializationMode", MASK_ExitInitializationMode);
    msg = S->msg;
    if (hs_check_Ts(S->r[S->ts_vr], msg, HS_MSG)) {
        hs_log(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    size = hs_model_size(S, S->r, S->iv, &mp, msg, HS_MSG);
    if (size == 0) {
        hs_log(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    blk = S->cb.allocateMemory(size, 1);
    scratch = S->cb.allocateMemory(size, 1);
    if (!blk || !scratch) {
        if (blk) S->cb.freeMemory(blk);
        if (scratch) S->cb.freeMemory(scratch);
        hs_log(S, fmi2Error, "fmi2ExitInitializationMode: out of memory (%lu bytes)", (unsigned long)size);
        return fmi2Error;
    }
    if (hs_model_init(S, blk, size, S->r, &mp, msg, HS_MSG)) {
        S->cb.freeMemory(blk);
        S->cb.freeMemory(scratch);
        hs_log(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    hs_free_blocks(S);
    S->blk = blk;
    S->scratch = scratch;
    S->blk_size = size;
    S->Ts = S->r[S->ts_vr];
    S->clock_t0 = S->t_start;
    S->time = S->t_start;
    S->next_k = 0;
    S->warned = 0;
    S->adapt_set = -1;
    hs_model_outputs(S, 0);
    S->state = ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return move_to(c, "fmi2Terminate", MASK_Terminate, ST_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", MASK_Reset);
    hs_free_blocks(S);
    set_starts(S);
    S->t_start = S->time = S->clock_t0 = 0.0;
    S->next_k = 0;
    S->warned = 0;
    S->adapt_set = -1;
    S->Ts = S->r[S->ts_vr];
    S->state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------ get and set */

static int check_vrs(Instance *S, const char *fn, const fmi2ValueReference vr[], size_t nvr, int type) {
    size_t i;
    static const char *const TN[] = {"", "Real", "Integer", "Boolean"};
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= (fmi2ValueReference)S->d.nvars) {
            hs_log(S, fmi2Error, "%s: unknown value reference %u (this FMU has 0 .. %d)", fn, (unsigned)vr[i],
                   S->d.nvars - 1);
            return 0;
        }
        if (S->d.vars[vr[i]].type != type) {
            hs_log(S, fmi2Error, "%s: value reference %u is %s, a %s variable", fn, (unsigned)vr[i],
                   S->d.vars[vr[i]].name, TN[S->d.vars[vr[i]].type]);
            return 0;
        }
    }
    return 1;
}

/* May the importer set vr now?  Inputs always; parameters before exit init; outputs never. */
static int check_settable(Instance *S, const char *fn, const fmi2ValueReference vr[], size_t nvr) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        const hs_desc_var *v = &S->d.vars[vr[i]];
        if (v->causality == HS_C_OUTPUT) {
            hs_log(S, fmi2Error, "%s: %s is an output; it cannot be set", fn, v->name);
            return 0;
        }
        if (v->causality == HS_C_PARAMETER && !(S->state & (ST_INSTANTIATED | ST_INIT))) {
            hs_log(S, fmi2Error, "%s: %s is a fixed parameter: it can only be set before initialisation "
                   "(fmi2ExitInitializationMode)", fn, v->name);
            return 0;
        }
    }
    return 1;
}

/* fmi2Get/Set{Real,Integer,Boolean}: the state allows the call (a get under MASK_Get, a set under
   MASK_Set), the arguments are not NULL, every vr names a variable of `type` and, for a set, one that
   may be set now; then copy the values (`value` is the caller's fmi2Real/fmi2Integer/fmi2Boolean
   array, only read for a set).  A Boolean is stored as 0/1 and read back as fmi2True/fmi2False. */
static fmi2Status access_values(fmi2Component c, const char *fn, int set, int type,
                                const fmi2ValueReference vr[], size_t nvr, void *value) {
    size_t i;
    BEGIN(fn, set ? MASK_Set : MASK_Get);
    if (nvr == 0) return fmi2OK;
    NOT_NULL(fn, vr);
    NOT_NULL(fn, value);
    if (!check_vrs(S, fn, vr, nvr, type) || (set && !check_settable(S, fn, vr, nvr))) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        double *r = &S->r[vr[i]];
        long long *iv = &S->iv[vr[i]];
        if (type == HS_T_REAL && set) *r = ((const fmi2Real *)value)[i];
        else if (type == HS_T_REAL) ((fmi2Real *)value)[i] = *r;
        else if (type == HS_T_INTEGER && set) *iv = ((const fmi2Integer *)value)[i];
        else if (type == HS_T_INTEGER) ((fmi2Integer *)value)[i] = (fmi2Integer)*iv;
        else if (set) *iv = ((const fmi2Boolean *)value)[i] != fmi2False;
        else ((fmi2Boolean *)value)[i] = *iv ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return access_values(c, "fmi2GetReal", 0, HS_T_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return access_values(c, "fmi2GetInteger", 0, HS_T_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return access_values(c, "fmi2GetBoolean", 0, HS_T_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN("fmi2GetString", MASK_Get);
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    hs_log(S, fmi2Error, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}

/* the setters pass their const array as `value`: access_values only reads it when `set` is 1 */
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return access_values(c, "fmi2SetReal", 1, HS_T_REAL, vr, nvr, (void *)value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return access_values(c, "fmi2SetInteger", 1, HS_T_INTEGER, vr, nvr, (void *)value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return access_values(c, "fmi2SetBoolean", 1, HS_T_BOOLEAN, vr, nvr, (void *)value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN("fmi2SetString", MASK_Set);
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    hs_log(S, fmi2Error, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}


/* SampleClock.instants of controller_fmu/fmu/runtime.py: the instants t0 + k Ts in
 * [t, t + h) (right = 0) or (t, t + h] (right = 1), from next_k on.  0 ok, 1 when
 * the step covers more than HS_MAX_INSTANTS instants. */
static int clock_instants(const Instance *S, double t, double h, int right, long long *count, long long *next_k) {
    const double tol = 1e-9;
    double x0 = (t - S->clock_t0) / S->Ts, x1 = (t + h - S->clock_t0) / S->Ts, first, end, nk;
    if (right) { first = floor(x0 + tol) + 1; end = floor(x1 + tol) + 1; }
    else { first = ceil(x0 - tol); end = ceil(x1 - tol); }
    nk = (double)S->next_k;
    if (first < nk) first = nk;
    if (!(end - first <= HS_MAX_INSTANTS) || !(fabs(end) < 9.0e15)) return 1;
    *count = end > first ? (long long)(end - first) : 0;
    *next_k = end > nk ? (long long)end : S->next_k;
    return 0;
}

static void warn_step(Instance *S, double h) {
    char b1[40], b2[40];
    if (S->warned || !(fabs(h - S->Ts) > 1e-9 * S->Ts)) return;
    S->warned = 1;
    hs_log(S, fmi2Warning, "communication step %s s differs from the sample period Ts = %s s: the FMU executes "
           "each sample instant k*Ts in the step and holds its output in between (logged once)",
           hs_repr(b1, sizeof b1, h), hs_repr(b2, sizeof b2, S->Ts));
}

/* The instants a doStep from t over h covers (count, and next_k after them); 0, or 1 with
 * the refusal logged when there are too many. */
static int step_instants(Instance *S, double t, double h, long long *count, long long *next_k) {
    char b1[40], b2[40];
    int clock = hs_model_clock(S);
    *count = 0;
    *next_k = S->next_k;
    if (clock == HS_CLOCK_CONTINUOUS) {
        double sub = hs_model_max_step(S);
        if (h / sub <= HS_MAX_INSTANTS) return 0;
        hs_log(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s needs more than %.0f integration steps of "
               "%s s; at most that many per call", hs_repr(b1, sizeof b1, h), HS_MAX_INSTANTS, hs_repr(b2, sizeof b2, sub));
        return 1;
    }
    if (clock == HS_CLOCK_NONE || !clock_instants(S, t, h, clock == HS_CLOCK_RIGHT, count, next_k)) return 0;
    hs_log(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s covers more than %.0f sample periods of Ts = "
           "%s s; at most that many per call", hs_repr(b1, sizeof b1, h), HS_MAX_INSTANTS, hs_repr(b2, sizeof b2, S->Ts));
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    char b1[40], b2[40];
    long long count, next_k;
    int clock;
    fmi2Status st;
    BEGIN("fmi2DoStep", MASK_DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(h > 0) || !isfinite(h)) {
        hs_log(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s; allowed: a finite step > 0", hs_repr(b1, sizeof b1, h));
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - S->time) > 1e-9 * (fabs(S->time) + S->Ts)) {
        hs_log(S, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %s, expected %s (the end of the last completed "
               "step)", hs_repr(b1, sizeof b1, t), hs_repr(b2, sizeof b2, S->time));
        return fmi2Error;
    }
    if (step_instants(S, t, h, &count, &next_k)) return fmi2Error;
    st = hs_model_step(S, t, h, count);
    if (st != fmi2OK) {
        /* a refused input changes nothing (the importer may retry); an internal failure is final */
        S->state = st == fmi2Discard ? ST_STEP_FAILED : ST_ERROR;
        return st;
    }
    clock = hs_model_clock(S);
    if (clock == HS_CLOCK_LEFT || clock == HS_CLOCK_RIGHT)
        warn_step(S, h);   /* after success: a refused step changes nothing, not even this flag */
    S->next_k = next_k;
    S->time = t + h;
    hs_model_outputs(S, 1);
    S->state = ST_STEP_COMPLETE;
    return fmi2OK;
}
