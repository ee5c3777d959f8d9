/*
 * fmi3_cosim.c -- the FMI 3.0 co-simulation layer: instantiation, initialisation,
 * terminate and reset, variable access (see fmi3_cosim.h for how it sits on the FMI
 * 2.0 layer).  Stepping and the input clock are in fmi3_step.c, FMU states in
 * fmi3_state.c, the functions this FMU does not support in fmi3_other.c.
 *
 * Decisions (where FMI 3.0 leaves room):
 * - A refused call (fmi3Error) changes nothing, as in the FMI 2.0 layer; a
 *   fmi3Discard from fmi3DoStep (or, clocked, fmi3UpdateDiscreteStates) leaves the
 *   state as it was before the call, and lastSuccessfulTime is the end of the last
 *   completed step; the importer may step again from there.
 * - The unclocked FMU declares no Event Mode (hasEventMode absent): instantiating
 *   it with eventModeUsed = true is refused.  The clocked FMU needs Event Mode
 *   ("For FMUs that have clocks, eventModeUsed = fmi3True is required"): without
 *   it instantiation is refused.
 * - Clocked FMU: its clocked inputs can be set before initialisation ends and, after
 *   that, only in Event Mode while the clock is active; fmi3DoStep must neither skip
 *   a tick nor pass the next one (both fmi3Error); Ts must keep the clock's interval.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3_cosim.h"

/* ----------------------------------------------------------------- logging */

void h3_log(h3_instance *S, fmi3Status status, const char *fmt, ...) {
    char text[H3_MSG];
    va_list ap;
    if (!S || !S->logger) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    S->logger(S->env, status, status >= fmi3Error ? "logStatusError"
              : status == fmi3Discard ? "logStatusDiscard" : status == fmi3Warning ? "logStatusWarning"
              : "logAll", text);
}

/* The FMI 2.0 layer's logger: its message is a format with every '%' doubled and no
 * argument; a leading "fmi2Name" becomes the fmi3 function running. */
static void bridge_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                          fmi2String category, fmi2String message, ...) {
    h3_instance *S = (h3_instance *)env;
    char text[2 * H3_MSG];
    size_t i = 0, n = 0;
    (void)instanceName;
    if (!S || !S->logger || !message) return;
    if (S->fn && strncmp(message, "fmi2", 4) == 0) {
        while (message[i] && message[i] != ':' && message[i] != ' ') i++;
        n = strlen(S->fn) < sizeof text / 2 ? strlen(S->fn) : 0;
        memcpy(text, S->fn, n);
    }
    for (; message[i] && n + 1 < sizeof text; i++) {
        if (message[i] == '%' && message[i + 1] == '%') i++;
        text[n++] = message[i];
    }
    text[n] = '\0';
    S->logger(S->env, (fmi3Status)status, category ? category : "logAll", text);
}

static const char *mode_name(int m) {
    switch (m) {
    case M3_INSTANTIATED: return "instantiated";
    case M3_INIT: return "initialization mode";
    case M3_STEP: return "step mode";
    case M3_EVENT: return "event mode";
    default: return "terminated";
    }
}

int h3_allowed(h3_instance *S, int modes, const char *fn) {
    if (S->mode & modes) return 1;
    h3_log(S, fmi3Error, "%s: illegal call sequence: not allowed in state '%s'", fn, mode_name(S->mode));
    return 0;
}

double h3_inner_time(h3_instance *S) {
    fmi2Real t = S->t_start;
    const char *fn = S->fn;
    S->fn = NULL;
    if (fmi2GetRealStatus(S->c2, fmi2LastSuccessfulTime, &t) != fmi2OK) t = S->t_start;
    S->fn = fn;
    return t;
}

double h3_current_time(h3_instance *S) {
    if (S->clocked || (S->mode & (M3_INSTANTIATED | M3_INIT))) return S->t;
    return h3_inner_time(S);
}

/* ---------------------------------------------------------- instantiation */

/* The FMI 3.0 variables from the description's scalars (the rule of fmi3_cosim.h). */
static int group_variables(h3_instance *S, const hs_desc *d, char *msg, size_t len) {
    int i, g = 0;
    S->vars = calloc((size_t)d->nvars + 2, sizeof(h3_var));
    if (!S->vars) { snprintf(msg, len, "out of memory"); return 1; }
    strcpy(S->vars[0].name, "time");
    S->vars[0].type = HS_T_REAL;
    S->ts_scalar = -1;
    for (i = 0; i < d->nvars; i++) {
        const hs_desc_var *v = &d->vars[i];
        h3_var *last = &S->vars[g];
        if (!strcmp(v->name, "Ts")) { S->ts_scalar = i; S->clock_interval = v->start_r; }
        if (g > 0 && v->channel >= 0 && v->channel == last->count && !strcmp(last->name, v->key)
            && last->type == v->type && last->causality == v->causality && d->vars[last->first].channel == 0) {
            last->count++;
            continue;
        }
        if (v->channel > 0) {
            snprintf(msg, len, "variable %s: its array does not start at channel 1", v->name);
            return 1;
        }
        last = &S->vars[++g];
        last->first = i;
        last->count = 1;
        last->type = v->type;
        last->causality = v->causality;
        strcpy(last->name, v->channel >= 0 ? v->key : v->name);
    }
    S->nvars = g + 1;
    if (S->clocked) {   /* the clock: value reference nvars */
        h3_var *c = &S->vars[S->nvars++];
        strcpy(c->name, "clock");
        c->type = 0;
        c->causality = HS_C_INPUT;
    }
    if (S->ts_scalar < 0) { snprintf(msg, len, "the description has no parameter Ts"); return 1; }
    return 0;
}

/* resources/hyperstable_fmi3.txt: "hyperstable_fmi3 1\nclock none|periodic\nend\n". */
static int read_variant(h3_instance *S, const char *dir, char *msg, size_t len) {
    char path[4200], text[128], clock[32];
    FILE *f;
    size_t n;
    snprintf(path, sizeof path, "%s/%s", dir, H3_FMI3_FILE);
    f = fopen(path, "rb");
    if (!f) { snprintf(msg, len, "cannot read %.900s", path); return 1; }
    n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[n] = '\0';
    if (sscanf(text, "hyperstable_fmi3 1\nclock %31s\nend", clock) != 1
        || (strcmp(clock, "none") && strcmp(clock, "periodic"))) {
        snprintf(msg, len, "%.900s is not a version 1 FMI 3.0 description (clock none|periodic)", path);
        return 1;
    }
    S->clocked = !strcmp(clock, "periodic");
    return 0;
}

/* file: URI of a folder (for the FMI 2.0 layer): '\' as '/', bytes outside [A-Za-z0-9-._~/:] escaped. */
static void folder_uri(const char *dir, char *uri, size_t len) {
    size_t n = 0;
    const char *p;
    n = (size_t)snprintf(uri, len, dir[0] == '/' ? "file://" : "file:///");
    for (p = dir; *p && n + 4 < len; p++) {
        unsigned char c = (unsigned char)*p;
        if (c == '\\') c = '/';
        if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || strchr("-._~/:", c))
            uri[n++] = (char)c;
        else n += (size_t)snprintf(uri + n, len - n, "%%%02X", c);
    }
    uri[n] = '\0';
}

static void release(h3_instance *S) {
    if (S->c2) fmi2FreeInstance(S->c2);
    free(S->vars);
    free(S);
}

static int setup(h3_instance *S, fmi3String resourcePath, fmi3Boolean eventModeUsed, char *msg, size_t len) {
    char dir[4096], path[4200];
    hs_desc d;
    size_t n;
    if (!resourcePath || !*resourcePath) { snprintf(msg, len, "resourcePath must not be NULL or empty"); return 1; }
    n = strlen(resourcePath);
    if (n >= sizeof dir) { snprintf(msg, len, "resourcePath is longer than %u characters", (unsigned)sizeof dir); return 1; }
    memcpy(dir, resourcePath, n + 1);
    while (n > 1 && (dir[n - 1] == '/' || dir[n - 1] == '\\')) dir[--n] = '\0';
    if (read_variant(S, dir, msg, len)) return 1;
    if (S->clocked && !eventModeUsed) {
        snprintf(msg, len, "this FMU has a clock: it needs eventModeUsed = true");
        return 1;
    }
    if (!S->clocked && eventModeUsed) {
        snprintf(msg, len, "this FMU has no Event Mode (hasEventMode = false): eventModeUsed must be false");
        return 1;
    }
    snprintf(path, sizeof path, "%s/hyperstable_native.txt", dir);
    memset(&d, 0, sizeof d);
    if (hs_desc_load(&d, path, calloc, free, msg, len)) return 1;
    n = (size_t)group_variables(S, &d, msg, len);
    hs_desc_free(&d, free);
    return n ? 1 : 0;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    h3_instance *S = calloc(1, sizeof(h3_instance));
    char msg[H3_MSG], uri[3 * 4096 + 16];
    (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;   /* never an early return */
    if (!S) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    S->env = instanceEnvironment;
    S->logger = logMessage;
    S->fn = "fmi3InstantiateCoSimulation";
    if (setup(S, resourcePath, eventModeUsed, msg, sizeof msg)) {
        h3_log(S, fmi3Error, "fmi3InstantiateCoSimulation: %s", msg);
        release(S);
        return NULL;
    }
    folder_uri(resourcePath, uri, sizeof uri);
    S->cb2.logger = bridge_logger;
    S->cb2.allocateMemory = calloc;
    S->cb2.freeMemory = free;
    S->cb2.componentEnvironment = S;
    /* the FMI 2.0 layer checks the name, the token (its GUID) and reads the description again */
    S->c2 = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, uri, &S->cb2, fmi2False,
                            loggingOn ? fmi2True : fmi2False);
    if (!S->c2) { release(S); return NULL; }
    S->mode = M3_INSTANTIATED;
    return S;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (instance) release((h3_instance *)instance);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    H3_BEGIN("fmi3SetDebugLogging", M3_ANY);
    return (fmi3Status)fmi2SetDebugLogging(S->c2, loggingOn ? fmi2True : fmi2False, nCategories, categories);
}

/* ------------------------------------------------------------------ modes */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi2Status st;
    H3_BEGIN("fmi3EnterInitializationMode", M3_INSTANTIATED);
    st = fmi2SetupExperiment(S->c2, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
    if (st == fmi2OK) st = fmi2EnterInitializationMode(S->c2);
    if (st != fmi2OK) return (fmi3Status)st;
    S->t = S->t_start = startTime;
    S->mode = M3_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    fmi2ValueReference vr;
    fmi2Real Ts = 0.0;
    fmi2Status st;
    H3_BEGIN("fmi3ExitInitializationMode", M3_INIT);
    vr = (fmi2ValueReference)S->ts_scalar;
    if (S->clocked && (fmi2GetReal(S->c2, &vr, 1, &Ts) != fmi2OK || Ts != S->clock_interval)) {
        h3_log(S, fmi3Error, "fmi3ExitInitializationMode: Ts = %.17g differs from the interval %.17g s of the "
               "clock (intervalVariability = constant); allowed: Ts = %.17g", Ts, S->clock_interval,
               S->clock_interval);
        return fmi3Error;
    }
    st = fmi2ExitInitializationMode(S->c2);
    if (st != fmi2OK) return (fmi3Status)st;
    S->t = S->t_start;
    S->clock_active = 0;
    S->mode = S->clocked ? M3_EVENT : M3_STEP;   /* FMI 3.0: Event Mode when eventModeUsed */
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    fmi2Status st;
    H3_BEGIN("fmi3Terminate", M3_STEP | M3_EVENT);
    st = fmi2Terminate(S->c2);
    if (st == fmi2OK) S->mode = M3_TERMINATED;
    return (fmi3Status)st;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    fmi2Status st;
    H3_BEGIN("fmi3Reset", M3_ANY);
    st = fmi2Reset(S->c2);
    if (st != fmi2OK) return (fmi3Status)st;
    S->t = S->t_start = 0.0;
    S->clock_active = 0;
    S->mode = M3_INSTANTIATED;
    return fmi3OK;
}

/* ------------------------------------------------------------ get and set */

static const char *type_name(int type) {
    return type == HS_T_REAL ? "Float64" : type == HS_T_INTEGER ? "Int32" : type == HS_T_BOOLEAN ? "Boolean" : "Clock";
}

/* Check the value references of a get/set of `type`; the number of values they hold. */
static int count_values(h3_instance *S, const char *fn, int set, int type, const fmi3ValueReference vr[],
                        size_t nvr, size_t *total) {
    size_t i;
    *total = 0;
    for (i = 0; i < nvr; i++) {
        const h3_var *v;
        if (vr[i] >= (fmi3ValueReference)S->nvars) {
            h3_log(S, fmi3Error, "%s: unknown value reference %u (this FMU has 0 .. %d)", fn, (unsigned)vr[i], S->nvars - 1);
            return 1;
        }
        v = &S->vars[vr[i]];
        if (v->type != type) {
            h3_log(S, fmi3Error, "%s: value reference %u is %s, a %s variable", fn, (unsigned)vr[i], v->name,
                   type_name(v->type));
            return 1;
        }
        if (set && vr[i] == 0) {
            h3_log(S, fmi3Error, "%s: time is the independent variable; it cannot be set", fn);
            return 1;
        }
        if (set && S->clocked && v->causality == HS_C_INPUT && !(S->mode & (M3_INSTANTIATED | M3_INIT))
            && !(S->mode == M3_EVENT && S->clock_active)) {
            h3_log(S, fmi3Error, "%s: %s is clocked: set it in Event Mode while its clock is active", fn, v->name);
            return 1;
        }
        *total += vr[i] == 0 ? 1 : (size_t)v->count;
    }
    return 0;
}

/* fmi3Get/Set{Float64,Int32,Boolean}: one call of the FMI 2.0 layer with the scalars of every
 * variable named, so that a refused set changes nothing. */
static fmi3Status access_values(fmi3Instance instance, const char *fn, int set, int type,
                                const fmi3ValueReference vr[], size_t nvr, void *values, size_t nValues) {
    size_t total, i, m = 0, k = 0;
    fmi2ValueReference *list;
    double *buf;
    fmi2Status st = fmi2OK;
    int j;
    H3_BEGIN(fn, set ? (M3_INSTANTIATED | M3_INIT | M3_STEP | M3_EVENT) : (M3_INIT | M3_STEP | M3_EVENT | M3_TERMINATED));
    if (nvr > 0) H3_NOT_NULL(fn, vr);
    if (nValues > 0) H3_NOT_NULL(fn, values);
    if (count_values(S, fn, set, type, vr, nvr, &total)) return fmi3Error;
    if (total != nValues) {
        h3_log(S, fmi3Error, "%s: nValues = %lu, but the %lu variable(s) named hold %lu value(s)", fn,
               (unsigned long)nValues, (unsigned long)nvr, (unsigned long)total);
        return fmi3Error;
    }
    if (total == 0) return fmi3OK;
    list = malloc(total * sizeof *list);
    buf = malloc(total * sizeof *buf);     /* room for doubles, ints and fmi2Booleans alike */
    if (!list || !buf) {
        free(list); free(buf);
        h3_log(S, fmi3Error, "%s: out of memory", fn);
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++)
        for (j = 0; vr[i] != 0 && j < S->vars[vr[i]].count; j++) list[m++] = (fmi2ValueReference)(S->vars[vr[i]].first + j);
    if (set) {
        for (i = 0; i < total; i++) {
            if (type == HS_T_REAL) buf[i] = ((const fmi3Float64 *)values)[i];
            else if (type == HS_T_INTEGER) ((fmi2Integer *)buf)[i] = ((const fmi3Int32 *)values)[i];
            else ((fmi2Boolean *)buf)[i] = ((const fmi3Boolean *)values)[i] ? fmi2True : fmi2False;
        }
        st = type == HS_T_REAL ? fmi2SetReal(S->c2, list, m, buf)
           : type == HS_T_INTEGER ? fmi2SetInteger(S->c2, list, m, (fmi2Integer *)buf)
           : fmi2SetBoolean(S->c2, list, m, (fmi2Boolean *)buf);
    } else if (m > 0) {
        st = type == HS_T_REAL ? fmi2GetReal(S->c2, list, m, buf)
           : type == HS_T_INTEGER ? fmi2GetInteger(S->c2, list, m, (fmi2Integer *)buf)
           : fmi2GetBoolean(S->c2, list, m, (fmi2Boolean *)buf);
    }
    if (!set && st == fmi2OK) {   /* scatter, with time where it was asked for */
        for (i = 0, m = 0; i < nvr; i++) {
            int count = vr[i] == 0 ? 1 : S->vars[vr[i]].count;
            for (j = 0; j < count; j++, k++) {
                if (type == HS_T_REAL) ((fmi3Float64 *)values)[k] = vr[i] == 0 ? h3_current_time(S) : buf[m++];
                else if (type == HS_T_INTEGER) ((fmi3Int32 *)values)[k] = ((fmi2Integer *)buf)[m++];
                else ((fmi3Boolean *)values)[k] = ((fmi2Boolean *)buf)[m++] != fmi2False;
            }
        }
    }
    free(list);
    free(buf);
    return (fmi3Status)st;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    return access_values(instance, "fmi3GetFloat64", 0, HS_T_REAL, vr, nvr, values, nValues);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    return access_values(instance, "fmi3GetInt32", 0, HS_T_INTEGER, vr, nvr, values, nValues);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues) {
    return access_values(instance, "fmi3GetBoolean", 0, HS_T_BOOLEAN, vr, nvr, values, nValues);
}

/* the setters pass their const array: access_values only reads it when `set` is 1 */
fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    return access_values(instance, "fmi3SetFloat64", 1, HS_T_REAL, vr, nvr, (void *)values, nValues);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    return access_values(instance, "fmi3SetInt32", 1, HS_T_INTEGER, vr, nvr, (void *)values, nValues);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    return access_values(instance, "fmi3SetBoolean", 1, HS_T_BOOLEAN, vr, nvr, (void *)values, nValues);
}
