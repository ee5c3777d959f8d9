/*
 * fmi2_cosim.c -- the FMI 2.0 co-simulation layer of the native hyperstable FMUs,
 * in the manner of the Modelica Reference FMUs (one instance struct, a state mask
 * per function, a NULL check per pointer argument, every failure logged).
 *
 * ONE generic library serves every FMU kind.  At fmi2Instantiate it reads
 * resources/hyperstable_native.txt (hs_fmu_desc.h), which names the kind
 * (controller, plant NAME, pi, reference, passthrough), the GUID and every variable
 * with its value reference and start value -- the interface tables of
 * controller_fmu/interface.py, value reference = index in the table.  The models
 * are hs_controller.h (the controller) and hs_plants.h (plants, PI, reference,
 * pass-through); each is one contiguous relocatable block.
 *
 * States and the calls they allow (MASK_* below):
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
 * - FMU state (fmi2GetFMUstate and friends): an fmi2FMUstate is the serialised
 *   byte blob itself.  Layout (native byte order; the magic tells a foreign one):
 *     hs_state_header (magic "HSFMUST1", version, sizes, FNV-1a hash of the GUID,
 *     kind, number of variables, phase, warned flag, start time, time, clock t0
 *     and next_k, model block size, FNV-1a checksum of the whole blob), then one
 *     8-byte value per variable (double for Real, int64 for Integer/Boolean), then
 *     the model block.  fmi2SetFMUstate and fmi2DeSerializeFMUstate validate it
 *     completely (size, magic, version, checksum, GUID, kind, counts, phase,
 *     Booleans 0/1, Integers in range, times finite, clock consistent, the
 *     parameters it holds valid, and the model block by hs_*_validate_block against
 *     those parameters) BEFORE anything changes.  The checksum covers every byte
 *     (a change of any one byte changes FNV-1a: each step is a bijection).  The
 *     instance keeps a registry of the state objects it made and their sizes: a
 *     state handed back is recognised by its pointer value before any of its bytes
 *     is read, so an unknown, foreign or already freed pointer is fmi2Error (a
 *     second fmi2FreeFMUstate too), and a size field the importer overwrote is
 *     never trusted (the registry's size is checked against it).  fmi2FreeInstance
 *     frees the states the importer left.
 * - Strings: this FMU has none; fmi2GetString/fmi2SetString with nvr > 0 return
 *   fmi2Error.  Directional derivatives, input/output derivatives and
 *   fmi2CancelStep are not supported: fmi2Error with a message.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "hs_controller.h"
#include "hs_fmu_desc.h"
#include "hs_plants.h"

/* Most sample periods (or continuous integration sub-steps) one doStep may cover. */
#define HS_MAX_INSTANTS 10000000.0
#define HS_MSG 1024

enum {
    ST_INSTANTIATED = 1 << 0, ST_INIT = 1 << 1, ST_STEP_COMPLETE = 1 << 2, ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4, ST_ERROR = 1 << 5
};
#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define ST_RUN (ST_STEP_COMPLETE | ST_STEP_FAILED)

#define MASK_SetDebugLogging ST_ANY
#define MASK_SetupExperiment ST_INSTANTIATED
#define MASK_EnterInitializationMode ST_INSTANTIATED
#define MASK_ExitInitializationMode ST_INIT
#define MASK_Terminate ST_RUN
#define MASK_Reset ST_ANY
#define MASK_Get (ST_INIT | ST_RUN | ST_TERMINATED | ST_ERROR)
#define MASK_Set (ST_INSTANTIATED | ST_INIT | ST_RUN)
#define MASK_GetFMUstate (ST_INSTANTIATED | ST_INIT | ST_RUN | ST_TERMINATED)
#define MASK_SetFMUstate ST_ANY
#define MASK_FreeFMUstate ST_ANY
#define MASK_Serialize ST_ANY
#define MASK_DoStep ST_RUN
#define MASK_GetStatus (ST_RUN | ST_TERMINATED)

/* log categories, in the order of modelDescription.xml's LogCategories */
enum { CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_ALL, CAT_COUNT };
static const char *const CATEGORIES[CAT_COUNT] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                                  "logAll"};

/* what a variable is to this layer */
enum {
    R_NONE, R_IN_R, R_IN_Y, R_ADAPT, R_OUT, R_TS, R_PARAM, R_IN_U, R_OUT_Y, R_PI_U, R_PI_E, R_REF_R,
    R_PASS_IN, R_PASS_OUT
};

/* controller parameters: interface key -> hs_config member, by hs_controller.h's table
 * hs_config_fields (the one declaration of the settings) */
static int field_type(const hs_config_field *f) {
    return f->kind == HS_FIELD_REAL ? HS_T_REAL : (f->kind == HS_FIELD_BOOL ? HS_T_BOOLEAN : HS_T_INTEGER);
}

/* controller diagnostic outputs: interface key -> hs_controller_value code */
static const struct { const char *key; int which; } OUT_CODES[] = {
    {"u", HS_U}, {"e", HS_E}, {"a_hat", HS_A_HAT}, {"b_hat", HS_B_HAT}, {"f0_hat", HS_F0_HAT},
    {"kp", HS_KP}, {"k1", HS_K1}, {"k2", HS_K2}, {"k3", HS_K3}, {"k4", HS_K4}, {"spr_ok", HS_SPR_OK},
};
#define N_OUT_CODES ((int)(sizeof OUT_CODES / sizeof OUT_CODES[0]))

static const char *const PI_KEYS[4] = {"kp", "ki", "u_min", "u_max"};

typedef struct {
    int role;
    int index;     /* R_OUT: hs_controller_value code; R_PARAM: field / parameter index */
} var_role;

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    int cat_on[CAT_COUNT];
    int state;
    hs_desc d;
    var_role *roles;
    double *r;           /* Real values by value reference */
    long long *iv;       /* Integer / Boolean values by value reference */
    int ts_vr;
    const hs_plant_info *plant;
    /* run time */
    double t_start, time, clock_t0, Ts;
    long long next_k;
    int warned;
    void *blk, *scratch;  /* model block and its copy for roll-back */
    size_t blk_size;
    int adapt_set;        /* adapt flag last given to the controller, -1 unknown */
    int in_vr[3][HS_MAX_CHANNELS];  /* controller/pi: r, y; plant: u; passthrough: inputs */
    char msg[HS_MSG];
    /* the fmi2FMUstates this instance made and has not freed, with their sizes: a state
     * handed back is looked up here by its pointer value before a byte of it is read */
    struct state_entry { void *p; size_t size; } *states;
    size_t nstates, capstates;
} Instance;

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

static void logmsg(Instance *S, fmi2Status s, const char *fmt, ...) {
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

static int allowed(Instance *S, int mask, const char *fn) {
    if (S->state & mask) return 1;
    logmsg(S, fmi2Error, "%s: illegal call sequence: not allowed in state '%s'", fn, state_name(S->state));
    return 0;
}

#define BEGIN(F, MASK) \
    Instance *S = (Instance *)c; \
    if (!S) return fmi2Error; \
    if (!allowed(S, MASK, F)) return fmi2Error

#define NOT_NULL(F, p) \
    do { if (!(p)) { logmsg(S, fmi2Error, "%s: argument %s must not be NULL", F, #p); return fmi2Error; } } while (0)

static const char *repr(char *buf, size_t len, double v) {
    hs_repr_double(buf, len, v);
    return buf;
}

/* ----------------------------------------------------------------- helpers */

/* msg = pre + msg, truncated to len. */
static void prefix(char *msg, size_t len, const char *pre) {
    size_t p = strlen(pre), n = strlen(msg);
    if (p + 1 >= len) return;
    if (p + n + 1 > len) n = len - p - 1;
    memmove(msg + p, msg, n);
    memcpy(msg, pre, p);
    msg[p + n] = '\0';
}

static void free_blocks(Instance *S) {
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

static int find_key(const char *key, const char *const *keys, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (strcmp(key, keys[i]) == 0) return i;
    return -1;
}

/* Assign every variable its role; refuse a table this library does not know. */
static int assign_roles(Instance *S, char *msg, size_t len) {
    hs_desc *d = &S->d;
    int i, j, n = d->n;
    int seen_in[3] = {0, 0, 0};
    S->ts_vr = -1;
    if (d->kind == HS_KIND_PLANT) {
        S->plant = hs_plant_find(d->model);
        if (!S->plant) { snprintf(msg, len, "plant '%s' is unknown to this library", d->model); return 1; }
        if (S->plant->n_u != n) {
            snprintf(msg, len, "plant %s has %d inputs; the description says %d", d->model, S->plant->n_u, n);
            return 1;
        }
    }
    if (n > HS_MAX_CHANNELS) { snprintf(msg, len, "n = %d: at most %d channels", n, HS_MAX_CHANNELS); return 1; }
    for (i = 0; i < d->nvars; i++) {
        hs_desc_var *v = &d->vars[i];
        var_role *ro = &S->roles[i];
        int ch = v->channel, real = v->type == HS_T_REAL;
        ro->role = R_NONE;
        ro->index = 0;
        if (strcmp(v->name, "Ts") == 0 && real && v->causality == HS_C_PARAMETER) {
            ro->role = R_TS;
            S->ts_vr = i;
            continue;
        }
        switch (d->kind) {
        case HS_KIND_CONTROLLER:
        case HS_KIND_PI:
            if (v->causality == HS_C_INPUT && real && ch >= 0 && ch < n && (!strcmp(v->key, "r") || !strcmp(v->key, "y"))) {
                int g = v->key[0] == 'r' ? 0 : 1;
                ro->role = g == 0 ? R_IN_R : R_IN_Y;
                S->in_vr[g][ch] = i;
                seen_in[g]++;
            } else if (!strcmp(v->name, "adapt") && v->type == HS_T_BOOLEAN && v->causality == HS_C_INPUT) {
                ro->role = R_ADAPT;
            } else if (v->causality == HS_C_OUTPUT && ch >= 0 && ch < n) {
                if (d->kind == HS_KIND_PI) {
                    if (real && !strcmp(v->key, "u")) ro->role = R_PI_U;
                    else if (real && !strcmp(v->key, "e")) ro->role = R_PI_E;
                } else {
                    for (j = 0; j < N_OUT_CODES; j++)
                        if (!strcmp(v->key, OUT_CODES[j].key)
                            && (v->type == HS_T_REAL) == (OUT_CODES[j].which != HS_SPR_OK)) {
                            ro->role = R_OUT;
                            ro->index = OUT_CODES[j].which;
                        }
                }
            } else if (v->causality == HS_C_PARAMETER) {
                if (d->kind == HS_KIND_PI) {
                    j = find_key(v->key, PI_KEYS, 4);
                    if (j >= 0 && real && ch >= 0 && ch < n) { ro->role = R_PARAM; ro->index = j; }
                } else {
                    for (j = 0; j < hs_config_field_count; j++) {
                        const hs_config_field *f = &hs_config_fields[j];
                        if (!strcmp(v->key, f->name) && v->type == field_type(f)
                            && (f->per_channel ? (ch >= 0 && ch < n) : ch < 0)) {
                            ro->role = R_PARAM;
                            ro->index = j;
                        }
                    }
                    for (j = 0; ro->role == R_PARAM && j < i; j++)
                        if (S->roles[j].role == R_PARAM && S->roles[j].index == ro->index
                            && d->vars[j].channel == ch) {
                            snprintf(msg, len, "variable %s (value reference %d) sets the setting of %s again",
                                     v->name, i, d->vars[j].name);
                            return 1;
                        }
                }
            }
            break;
        case HS_KIND_PLANT:
            if (real && v->causality == HS_C_INPUT && !strcmp(v->key, "u") && ch >= 0 && ch < S->plant->n_u) {
                ro->role = R_IN_U;
                S->in_vr[0][ch] = i;
                seen_in[0]++;
            } else if (real && v->causality == HS_C_OUTPUT && !strcmp(v->key, "y") && ch >= 0 && ch < S->plant->n_y) {
                ro->role = R_OUT_Y;
                ro->index = ch;
            } else if (real && v->causality == HS_C_PARAMETER && ch < 0) {
                for (j = 0; j < S->plant->n_params; j++)
                    if (!strcmp(v->name, S->plant->param_names[j])) { ro->role = R_PARAM; ro->index = j; }
            }
            break;
        case HS_KIND_REFERENCE:
            if (real && v->causality == HS_C_OUTPUT && !strcmp(v->key, "r") && ch >= 0 && ch < n) {
                ro->role = R_REF_R;
                ro->index = ch;
            }
            break;
        case HS_KIND_PASSTHROUGH:
            /* the inputs and outputs count in table order (their names are any FMI names) */
            if (real && v->causality == HS_C_INPUT && seen_in[0] < n) {
                ro->role = R_PASS_IN;
                ro->index = seen_in[0];
                S->in_vr[0][seen_in[0]++] = i;
            } else if (real && v->causality == HS_C_OUTPUT && seen_in[1] < d->n_source) {
                ro->role = R_PASS_OUT;
                ro->index = seen_in[1]++;
            }
            break;
        }
        if (ro->role == R_NONE) {
            snprintf(msg, len, "variable %s (value reference %d) is unknown to this library", v->name, i);
            return 1;
        }
    }
    if (S->ts_vr < 0) { snprintf(msg, len, "the description has no parameter Ts"); return 1; }
    if ((d->kind == HS_KIND_CONTROLLER || d->kind == HS_KIND_PI) && (seen_in[0] != n || seen_in[1] != n)) {
        snprintf(msg, len, "the description needs r[1..%d] and y[1..%d]", n, n);
        return 1;
    }
    if (d->kind == HS_KIND_PASSTHROUGH && seen_in[1] != d->n_source) {
        snprintf(msg, len, "the description needs %d outputs", d->n_source);
        return 1;
    }
    if ((d->kind == HS_KIND_PLANT || d->kind == HS_KIND_PASSTHROUGH) && seen_in[0] != n) {
        snprintf(msg, len, "the description needs %d inputs", n);
        return 1;
    }
    if (d->kind == HS_KIND_CONTROLLER) {   /* every setting (of every channel), once */
        for (j = 0; j < hs_config_field_count; j++) {
            const hs_config_field *f = &hs_config_fields[j];
            int count = 0;
            for (i = 0; i < d->nvars; i++) count += S->roles[i].role == R_PARAM && S->roles[i].index == j;
            if (count != (f->per_channel ? n : 1)) {
                snprintf(msg, len, "the description lacks the controller parameter %s%s (it has %d of %d)",
                         f->name, f->per_channel ? "[..]" : "", count, f->per_channel ? n : 1);
                return 1;
            }
        }
    }
    if (d->kind == HS_KIND_PLANT) {   /* every parameter of the plant, once */
        int count = 0;
        for (i = 0; i < d->nvars; i++) count += S->roles[i].role == R_PARAM;
        if (count != S->plant->n_params) {
            snprintf(msg, len, "plant %s has %d parameters; the description gives %d", d->model,
                     S->plant->n_params, count);
            return 1;
        }
    }
    return 0;
}

/* ------------------------------------------------------- building the model */

/* The controller configuration from values r/iv (of this instance or of a state). */
static int build_config(const Instance *S, const double *r, const long long *iv, hs_config *cfg,
                        char *msg, size_t len) {
    int i;
    memset(cfg, 0, sizeof *cfg);
    cfg->n = S->d.n;
    for (i = 0; i < S->d.nvars; i++) {
        const hs_config_field *f;
        char *base = (char *)cfg;
        int ch = S->d.vars[i].channel;
        if (S->roles[i].role != R_PARAM) continue;
        f = &hs_config_fields[S->roles[i].index];
        switch (f->kind) {
        case HS_FIELD_INT:
            if (f->per_channel) ((int *)(base + f->offset))[ch] = (int)iv[i];
            else *(int *)(base + f->offset) = (int)iv[i];
            break;
        case HS_FIELD_BOOL: *(int *)(base + f->offset) = (int)iv[i]; break;
        case HS_FIELD_OUTPUT:
            if (iv[i] < 0 || iv[i] > 2) {
                snprintf(msg, len, "invalid parameter: output = %lld is out of range; allowed: 0 (bipolar), 1 (sigmoid), 2 (linear)",
                         iv[i]);
                return 1;
            }
            *(int *)(base + f->offset) = (int)iv[i];
            break;
        case HS_FIELD_SEED:
            if (iv[i] < 0) {
                snprintf(msg, len, "invalid parameter: seed = %lld is out of range; allowed: [0, 9.22337e+18]", iv[i]);
                return 1;
            }
            *(unsigned long long *)(base + f->offset) = (unsigned long long)iv[i];
            break;
        case HS_FIELD_REAL:
            if (f->per_channel) ((double *)(base + f->offset))[ch] = r[i];
            else *(double *)(base + f->offset) = r[i];
            break;
        }
    }
    if (hs_config_check(cfg, msg, len) != 0) {
        prefix(msg, len, "invalid parameter: ");
        return 1;
    }
    return 0;
}

/* Ts in [HS_TS_MIN, HS_TS_MAX] s (controller_fmu/variables.py TS_RANGE): below 1 ns a
 * step covers more sample instants than any doStep may execute and t0 + k Ts no longer
 * tells instants apart at the times a run reaches; above 1e9 s (32 years) nothing is
 * sampled.  Both ends keep k Ts finite and exact enough for every k a run can reach. */
#define HS_TS_MIN 1e-9
#define HS_TS_MAX 1e9
static int check_Ts(double Ts, char *msg, size_t len) {
    char b[40];
    if (Ts >= HS_TS_MIN && Ts <= HS_TS_MAX) return 0;
    snprintf(msg, len, "Ts = %s is out of range; allowed: [1e-09, 1e+09] seconds", repr(b, sizeof b, Ts));
    return 1;
}

static void gather(const Instance *S, const double *r, int g, int count, double *out) {
    int i;
    for (i = 0; i < count; i++) out[i] = r[S->in_vr[g][i]];
}

static void params_of(const Instance *S, const double *r, int key, double *out) {
    int i;
    for (i = 0; i < S->d.nvars; i++)
        if (S->roles[i].role == R_PARAM && (key < 0 || S->roles[i].index == key)) {
            if (key < 0) out[S->roles[i].index] = r[i];
            else out[S->d.vars[i].channel] = r[i];
        }
}

/* Size of the model block for values r/iv; 0 with a message when they are invalid. */
static size_t model_size(const Instance *S, const double *r, const long long *iv, hs_config *cfg,
                         char *msg, size_t len) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER:
        if (build_config(S, r, iv, cfg, msg, len)) return 0;
        return hs_controller_size(cfg);
    case HS_KIND_PLANT: return hs_plant_size(S->plant);
    case HS_KIND_PI: return hs_pi_size(S->d.n);
    case HS_KIND_REFERENCE: return hs_ref_size(S->d.n, S->d.rows);
    default: return hs_pass_size(S->d.n_source);
    }
}

/* Initialise blk (size bytes) from values r/iv. */
static int model_init(const Instance *S, void *blk, size_t size, const double *r, const hs_config *cfg,
                      char *msg, size_t len) {
    double Ts = r[S->ts_vr];
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER:
        if (hs_controller_init(blk, size, cfg, msg, len) != 0) {
            prefix(msg, len, "invalid parameter: ");
            return 1;
        }
        return 0;
    case HS_KIND_PLANT: {
        double p[HS_PLANT_MAX_PARAMS];
        params_of(S, r, -1, p);
        if (hs_plant_init(blk, size, S->plant, p, Ts, msg, len) != HS_OK) {
            prefix(msg, len, "invalid parameter: ");
            return 1;
        }
        return 0;
    }
    case HS_KIND_PI: {
        double g[4][HS_MAX_CHANNELS];
        int k;
        for (k = 0; k < 4; k++) params_of(S, r, k, g[k]);
        return hs_pi_init(blk, size, S->d.n, g[0], g[1], g[2], g[3], msg, len) != HS_OK;
    }
    case HS_KIND_REFERENCE:
        return hs_ref_init(blk, size, S->d.n, S->d.rows, S->d.table, msg, len) != HS_OK;
    default:
        return hs_pass_init(blk, size, S->d.n, S->d.n_source, S->d.source, msg, len) != HS_OK;
    }
}

static int model_validate(const Instance *S, const void *blk, size_t size, const hs_config *cfg,
                          char *msg, size_t len) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER: return hs_controller_validate_block(blk, size, cfg, msg, len) != 0;
    case HS_KIND_PLANT: return hs_plant_validate_block(blk, size, S->plant, msg, len) != HS_OK;
    case HS_KIND_PI: return hs_pi_validate_block(blk, size, S->d.n, msg, len) != HS_OK;
    case HS_KIND_REFERENCE:
        if (hs_ref_validate_block(blk, size, msg, len) != HS_OK) return 1;
        if (hs_ref_channels(blk) != S->d.n || hs_ref_rows(blk) != S->d.rows) {
            snprintf(msg, len, "the reference block does not hold this FMU's table");
            return 1;
        }
        return 0;
    default: return hs_pass_validate_block(blk, size, msg, len) != HS_OK;
    }
}

/* Outputs from the model block into S->r / S->iv (after init, a step or a state).
 * The pass-through copies only in doStep (its outputs are held values, as in
 * PassThroughRuntime). */
static void refresh_outputs(Instance *S, int in_step) {
    int i;
    double y[HS_PLANT_MAX_IO], u[HS_MAX_CHANNELS], e[HS_MAX_CHANNELS], rr[HS_MAX_CHANNELS],
        in[HS_MAX_CHANNELS], out[HS_MAX_CHANNELS];
    int kind = S->d.kind;
    if (!S->blk || (kind == HS_KIND_PASSTHROUGH && !in_step)) return;
    if (kind == HS_KIND_PLANT) hs_plant_output(S->blk, y);
    else if (kind == HS_KIND_PI) hs_pi_output(S->blk, u, e);
    else if (kind == HS_KIND_REFERENCE) hs_ref_output(S->blk, S->next_k, rr);
    else if (kind == HS_KIND_PASSTHROUGH) {
        gather(S, S->r, 0, S->d.n, in);
        hs_pass_output(S->blk, in, out);
    }
    for (i = 0; i < S->d.nvars; i++) {
        const var_role *ro = &S->roles[i];
        int ch = S->d.vars[i].channel;
        switch (ro->role) {
        case R_OUT:
            if (ro->index == HS_SPR_OK) S->iv[i] = hs_controller_value(S->blk, HS_SPR_OK, ch) != 0.0;
            else S->r[i] = hs_controller_value(S->blk, ro->index, ch);
            break;
        case R_OUT_Y: S->r[i] = y[ch]; break;
        case R_PI_U: S->r[i] = u[ch]; break;
        case R_PI_E: S->r[i] = e[ch]; break;
        case R_REF_R: S->r[i] = rr[ch]; break;
        case R_PASS_OUT: S->r[i] = out[ro->index]; break;
        default: break;
        }
    }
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
                logmsg(S, fmi2Error, "fmi2SetDebugLogging: unknown log category '%.100s'; allowed: "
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
    size_t i;
    for (i = 0; i < S->nstates; i++) release(S->states[i].p);   /* states the importer did not free */
    if (S->states) release(S->states);
    free_blocks(S);
    hs_desc_free(&S->d, release);
    if (S->roles) release(S->roles);
    if (S->r) release(S->r);
    if (S->iv) release(S->iv);
    if (S->name) release(S->name);
    release(S);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *S;
    char path[4096], msg[HS_MSG];
    size_t n;
    int k;
    (void)visible;
    if (!functions) return NULL;
    if (!functions->allocateMemory || !functions->freeMemory) {
        emit(functions, instanceName, fmi2Error,
             "fmi2Instantiate: the callbacks allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (!instanceName || !*instanceName) {
        emit(functions, "", fmi2Error, "fmi2Instantiate: instanceName must not be NULL or empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(functions, instanceName, fmi2Error,
             "fmi2Instantiate: this FMU supports co-simulation only (fmuType = fmi2CoSimulation)");
        return NULL;
    }
    if (!fmuGUID || !*fmuGUID) {
        emit(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuGUID must not be NULL or empty");
        return NULL;
    }
    if (hs_uri_to_path(fmuResourceLocation, path, sizeof path - 32, msg, sizeof msg)) {
        emit(functions, instanceName, fmi2Error, msg);
        return NULL;
    }
    strcat(path, "/hyperstable_native.txt");
    S = functions->allocateMemory(1, sizeof(Instance));
    if (!S) {
        emit(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(S, 0, sizeof *S);
    S->cb = *functions;
    n = strlen(instanceName);
    S->name = functions->allocateMemory(n + 1, 1);
    if (!S->name) {
        emit(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        functions->freeMemory(S);
        return NULL;
    }
    memcpy(S->name, instanceName, n + 1);
    S->logging = loggingOn != fmi2False;
    for (k = 0; k < CAT_COUNT; k++) S->cat_on[k] = 1;
    if (hs_desc_load(&S->d, path, functions->allocateMemory, functions->freeMemory, msg, sizeof msg)) {
        char full[HS_MSG + 32];
        snprintf(full, sizeof full, "fmi2Instantiate: %s", msg);
        emit(functions, instanceName, fmi2Error, full);
        release_instance(S);
        return NULL;
    }
    if (strcmp(S->d.guid, fmuGUID) != 0) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: fmuGUID '%.100s' does not match this FMU's GUID %s",
                 fmuGUID, S->d.guid);
        emit(functions, instanceName, fmi2Error, msg);
        release_instance(S);
        return NULL;
    }
    S->roles = functions->allocateMemory((size_t)S->d.nvars, sizeof(var_role));
    S->r = functions->allocateMemory((size_t)S->d.nvars, sizeof(double));
    S->iv = functions->allocateMemory((size_t)S->d.nvars, sizeof(long long));
    if (!S->roles || !S->r || !S->iv) {
        emit(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        release_instance(S);
        return NULL;
    }
    if (assign_roles(S, msg, sizeof msg)) {
        char full[HS_MSG + 32];
        snprintf(full, sizeof full, "fmi2Instantiate: %s", msg);
        emit(functions, instanceName, fmi2Error, full);
        release_instance(S);
        return NULL;
    }
    set_starts(S);
    S->Ts = S->r[S->ts_vr];
    S->adapt_set = -1;
    S->state = ST_INSTANTIATED;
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
        logmsg(S, fmi2Error, "fmi2SetupExperiment: startTime = %s; allowed: a finite time", repr(b, sizeof b, startTime));
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        logmsg(S, fmi2Error, "fmi2SetupExperiment: stopTime = %s is before startTime", repr(b, sizeof b, stopTime));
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
    hs_config cfg;
    size_t size;
    void *blk, *scratch;
    char *msg;
    BEGIN("fmi2ExitInitializationMode", MASK_ExitInitializationMode);
    msg = S->msg;
    if (check_Ts(S->r[S->ts_vr], msg, HS_MSG)) {
        logmsg(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    size = model_size(S, S->r, S->iv, &cfg, msg, HS_MSG);
    if (size == 0) {
        logmsg(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    blk = S->cb.allocateMemory(size, 1);
    scratch = S->cb.allocateMemory(size, 1);
    if (!blk || !scratch) {
        if (blk) S->cb.freeMemory(blk);
        if (scratch) S->cb.freeMemory(scratch);
        logmsg(S, fmi2Error, "fmi2ExitInitializationMode: out of memory (%lu bytes)", (unsigned long)size);
        return fmi2Error;
    }
    if (model_init(S, blk, size, S->r, &cfg, msg, HS_MSG)) {
        S->cb.freeMemory(blk);
        S->cb.freeMemory(scratch);
        logmsg(S, fmi2Error, "%s", msg);
        return fmi2Error;
    }
    free_blocks(S);
    S->blk = blk;
    S->scratch = scratch;
    S->blk_size = size;
    S->Ts = S->r[S->ts_vr];
    S->clock_t0 = S->t_start;
    S->time = S->t_start;
    S->next_k = 0;
    S->warned = 0;
    S->adapt_set = -1;
    refresh_outputs(S, 0);
    S->state = ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return move_to(c, "fmi2Terminate", MASK_Terminate, ST_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", MASK_Reset);
    free_blocks(S);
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
            logmsg(S, fmi2Error, "%s: unknown value reference %u (this FMU has 0 .. %d)", fn, (unsigned)vr[i],
                   S->d.nvars - 1);
            return 0;
        }
        if (S->d.vars[vr[i]].type != type) {
            logmsg(S, fmi2Error, "%s: value reference %u is %s, a %s variable", fn, (unsigned)vr[i],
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
            logmsg(S, fmi2Error, "%s: %s is an output; it cannot be set", fn, v->name);
            return 0;
        }
        if (v->causality == HS_C_PARAMETER && !(S->state & (ST_INSTANTIATED | ST_INIT))) {
            logmsg(S, fmi2Error, "%s: %s is a fixed parameter: it can only be set before initialisation "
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
    logmsg(S, fmi2Error, "fmi2GetString: this FMU has no String variables");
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
    logmsg(S, fmi2Error, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* ---------------------------------------------------------------- FMU state */

#define HS_STATE_MAGIC "HSFMUST1"
#define HS_STATE_VERSION 1u

typedef struct {
    char magic[8];
    uint32_t version, header_size;
    uint64_t total_size;
    uint64_t guid_hash;
    uint32_t kind, nvars;
    uint32_t phase, warned;
    double t_start, time, clock_t0, Ts;
    int64_t next_k;
    uint64_t model_size;
    uint64_t checksum;     /* FNV-1a of the blob with this field zero */
} hs_state_header;

static uint64_t fnv1a(uint64_t h, const void *data, size_t n) {
    const unsigned char *p = (const unsigned char *)data;
    size_t i;
    for (i = 0; i < n; i++) { h ^= p[i]; h *= 1099511628211ull; }
    return h;
}
#define FNV_BASIS 14695981039346656037ull

static uint64_t blob_checksum(const unsigned char *blob, size_t size) {
    hs_state_header h;
    uint64_t sum;
    memcpy(&h, blob, sizeof h);
    h.checksum = 0;
    sum = fnv1a(FNV_BASIS, &h, sizeof h);
    return fnv1a(sum, blob + sizeof h, size - sizeof h);
}

static size_t state_size(const Instance *S) {
    return sizeof(hs_state_header) + (size_t)S->d.nvars * 8 + (S->blk ? S->blk_size : 0);
}

static void write_state(const Instance *S, unsigned char *blob, size_t size) {
    hs_state_header h;
    unsigned char *p = blob + sizeof h;
    int i;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, HS_STATE_MAGIC, 8);
    h.version = HS_STATE_VERSION;
    h.header_size = (uint32_t)sizeof h;
    h.total_size = size;
    h.guid_hash = fnv1a(FNV_BASIS, S->d.guid, strlen(S->d.guid));
    h.kind = (uint32_t)S->d.kind;
    h.nvars = (uint32_t)S->d.nvars;
    h.phase = (uint32_t)(S->state == ST_STEP_FAILED ? ST_STEP_COMPLETE : S->state);
    h.warned = (uint32_t)S->warned;
    h.t_start = S->t_start; h.time = S->time; h.clock_t0 = S->clock_t0; h.Ts = S->Ts;
    h.next_k = S->next_k;
    h.model_size = S->blk ? S->blk_size : 0;
    for (i = 0; i < S->d.nvars; i++, p += 8) {
        if (S->d.vars[i].type == HS_T_REAL) memcpy(p, &S->r[i], 8);
        else { int64_t x = S->iv[i]; memcpy(p, &x, 8); }
    }
    if (S->blk) memcpy(p, S->blk, S->blk_size);
    memcpy(blob, &h, sizeof h);
    h.checksum = blob_checksum(blob, size);
    memcpy(blob, &h, sizeof h);
}

/* Validate blob completely; on success fill r/iv (nvars values) and the header. */
static int check_state(Instance *S, const unsigned char *blob, size_t size, hs_state_header *h,
                       double *r, long long *iv, hs_config *cfg, char *msg, size_t len) {
    const unsigned char *p;
    int i, built;
    size_t expect;
    if (size < sizeof *h) { snprintf(msg, len, "the FMU state has %lu bytes, fewer than its header", (unsigned long)size); return 1; }
    memcpy(h, blob, sizeof *h);
    if (memcmp(h->magic, HS_STATE_MAGIC, 8) != 0) { snprintf(msg, len, "not a hyperstable FMU state (bad magic)"); return 1; }
    if (h->version != HS_STATE_VERSION || h->header_size != sizeof *h) {
        snprintf(msg, len, "FMU state version %u is not supported (this library: %u)", (unsigned)h->version, HS_STATE_VERSION);
        return 1;
    }
    if (h->total_size != size) {
        snprintf(msg, len, "the FMU state says %llu bytes but has %lu (truncated or padded)",
                 (unsigned long long)h->total_size, (unsigned long)size);
        return 1;
    }
    if (blob_checksum(blob, size) != h->checksum) { snprintf(msg, len, "the FMU state is damaged (checksum)"); return 1; }
    if (h->guid_hash != fnv1a(FNV_BASIS, S->d.guid, strlen(S->d.guid)) || h->kind != (uint32_t)S->d.kind
        || h->nvars != (uint32_t)S->d.nvars) {
        snprintf(msg, len, "the FMU state belongs to another FMU (GUID, kind or variables differ)");
        return 1;
    }
    if (!(h->phase == ST_INSTANTIATED || h->phase == ST_INIT || h->phase == ST_STEP_COMPLETE || h->phase == ST_TERMINATED)
        || h->warned > 1) {
        snprintf(msg, len, "the FMU state has an invalid phase");
        return 1;
    }
    built = h->phase == ST_STEP_COMPLETE || h->phase == ST_TERMINATED;
    if (!isfinite(h->t_start) || !isfinite(h->time) || !isfinite(h->clock_t0) || !isfinite(h->Ts) || h->Ts <= 0
        || h->next_k < 0 || h->next_k > (int64_t)1 << 53 || (!built && (h->model_size != 0 || h->next_k != 0))) {
        snprintf(msg, len, "the FMU state has an invalid time or clock");
        return 1;
    }
    expect = sizeof *h + (size_t)S->d.nvars * 8;
    if (size < expect || (uint64_t)(size - expect) != h->model_size) {
        snprintf(msg, len, "the FMU state's model block size does not match");
        return 1;
    }
    p = blob + sizeof *h;
    for (i = 0; i < S->d.nvars; i++, p += 8) {
        const hs_desc_var *v = &S->d.vars[i];
        if (v->type == HS_T_REAL) {
            memcpy(&r[i], p, 8);
            iv[i] = 0;
            if (v->causality != HS_C_INPUT && !isfinite(r[i]) && S->roles[i].role != R_PARAM) {
                snprintf(msg, len, "the FMU state holds %s = non-finite", v->name);
                return 1;
            }
        } else {
            int64_t x;
            memcpy(&x, p, 8);
            iv[i] = x;
            r[i] = 0.0;
            if ((v->type == HS_T_BOOLEAN && (x < 0 || x > 1)) || (v->type == HS_T_INTEGER && (x < INT_MIN || x > INT_MAX))) {
                snprintf(msg, len, "the FMU state holds %s = %lld, out of its type's range", v->name, (long long)x);
                return 1;
            }
        }
    }
    if (built) {
        size_t msize;
        if (check_Ts(r[S->ts_vr], msg, len)) return 1;
        if (r[S->ts_vr] != h->Ts) { snprintf(msg, len, "the FMU state's Ts differs from its parameter"); return 1; }
        msize = model_size(S, r, iv, cfg, msg, len);
        if (msize == 0) return 1;
        if (msize != h->model_size) { snprintf(msg, len, "the FMU state's model block has the wrong size for its parameters"); return 1; }
        if (model_validate(S, blob + expect, msize, cfg, msg, len)) return 1;
    }
    return 0;
}

/* Apply a validated blob: allocate first (nothing changes if that fails). */
static fmi2Status apply_state(Instance *S, const unsigned char *blob, const hs_state_header *h,
                              const double *r, const long long *iv, const char *fn) {
    void *blk = NULL, *scratch = NULL;
    size_t msize = (size_t)h->model_size;
    if (msize) {
        if (S->blk && S->blk_size == msize) {
            blk = S->blk;
            scratch = S->scratch;
        } else {
            blk = S->cb.allocateMemory(msize, 1);
            scratch = S->cb.allocateMemory(msize, 1);
            if (!blk || !scratch) {
                if (blk) S->cb.freeMemory(blk);
                if (scratch) S->cb.freeMemory(scratch);
                logmsg(S, fmi2Error, "%s: out of memory", fn);
                return fmi2Error;
            }
            free_blocks(S);
        }
        memcpy(blk, blob + sizeof *h + (size_t)S->d.nvars * 8, msize);
        S->blk = blk;
        S->scratch = scratch;
        S->blk_size = msize;
    } else {
        free_blocks(S);
    }
    memcpy(S->r, r, (size_t)S->d.nvars * sizeof(double));
    memcpy(S->iv, iv, (size_t)S->d.nvars * sizeof(long long));
    S->state = (int)h->phase;
    S->warned = (int)h->warned;
    S->t_start = h->t_start; S->time = h->time; S->clock_t0 = h->clock_t0; S->Ts = h->Ts;
    S->next_k = h->next_k;
    S->adapt_set = -1;
    if (S->blk) refresh_outputs(S, 0);
    return fmi2OK;
}

/* Validate then apply; scratch arrays for the values come from the importer. */
static fmi2Status restore(Instance *S, const unsigned char *blob, size_t size, const char *fn) {
    hs_state_header h;
    hs_config cfg;
    double *r = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(double));
    long long *iv = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(long long));
    fmi2Status st;
    if (!r || !iv) {
        if (r) S->cb.freeMemory(r);
        if (iv) S->cb.freeMemory(iv);
        logmsg(S, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    if (check_state(S, blob, size, &h, r, iv, &cfg, S->msg, HS_MSG)) {
        logmsg(S, fmi2Error, "%s: %s; the instance is unchanged", fn, S->msg);
        st = fmi2Error;
    } else {
        st = apply_state(S, blob, &h, r, iv, fn);
    }
    S->cb.freeMemory(r);
    S->cb.freeMemory(iv);
    return st;
}

static unsigned char *new_state(Instance *S, size_t *size) {
    unsigned char *blob;
    *size = state_size(S);
    blob = S->cb.allocateMemory(*size, 1);
    if (blob) write_state(S, blob, *size);
    return blob;
}

/* ---- the registry of the states this instance made (FMI 2.0: an fmi2FMUstate is opaque
 * to the importer and handed back as it was given; this FMU checks that by its pointer value
 * alone, so a stale, freed or foreign pointer is refused without reading the memory it names).
 * The size of a state comes from here, never from the object. */

static struct state_entry *find_state(Instance *S, const void *p) {
    size_t i;
    for (i = 0; i < S->nstates; i++)
        if (S->states[i].p == p) return &S->states[i];
    return NULL;
}

/* Room for one more entry (allocated from the importer); 0 when out of memory. */
static int reserve_state(Instance *S) {
    struct state_entry *grown;
    size_t cap;
    if (S->nstates < S->capstates) return 1;
    cap = S->capstates ? 2 * S->capstates : 8;
    grown = S->cb.allocateMemory(cap, sizeof *grown);
    if (!grown) return 0;
    if (S->nstates) memcpy(grown, S->states, S->nstates * sizeof *grown);
    if (S->states) S->cb.freeMemory(S->states);
    S->states = grown;
    S->capstates = cap;
    return 1;
}

static void forget_state(Instance *S, struct state_entry *e) {
    *e = S->states[--S->nstates];
}

/* The entry of the state FMUstate handed to fn; NULL (and fmi2Error logged) when this
 * instance did not make it or already freed it. */
static struct state_entry *known_state(Instance *S, const void *p, const char *fn) {
    struct state_entry *e = find_state(S, p);
    if (!e) logmsg(S, fmi2Error, "%s: the FMU state %p was not made by this instance or was already freed "
                   "(fmi2FreeFMUstate); the instance is unchanged", fn, p);
    return e;
}

/* Whether the bytes of a known state are still the ones it was made with (the importer may
 * have written into it): magic, size field and checksum against the registry's size. */
static int state_intact(Instance *S, const struct state_entry *e, const char *fn) {
    hs_state_header h;
    memcpy(&h, e->p, sizeof h);          /* e->size >= sizeof h: this instance made it */
    if (memcmp(h.magic, HS_STATE_MAGIC, 8) != 0) {
        logmsg(S, fmi2Error, "%s: not a hyperstable FMU state (bad magic): its bytes were overwritten", fn);
        return 0;
    }
    if (h.total_size != e->size) {
        logmsg(S, fmi2Error, "%s: the FMU state is damaged (its size field is %llu bytes; it was made with %lu)",
               fn, (unsigned long long)h.total_size, (unsigned long)e->size);
        return 0;
    }
    if (blob_checksum((const unsigned char *)e->p, e->size) != h.checksum) {
        logmsg(S, fmi2Error, "%s: the FMU state is damaged (checksum): its bytes were overwritten", fn);
        return 0;
    }
    return 1;
}

/* Make blob (size bytes) the state *FMUstate: replace the known state there, else register
 * it anew.  A non-NULL *FMUstate this instance does not know is not touched (never freed:
 * it may be anything).  0 when out of memory (blob is then freed). */
static int hand_out(Instance *S, unsigned char *blob, size_t size, fmi2FMUstate *FMUstate) {
    struct state_entry *e = *FMUstate ? find_state(S, *FMUstate) : NULL;
    if (e) {
        S->cb.freeMemory(e->p);
    } else {
        if (!reserve_state(S)) { S->cb.freeMemory(blob); return 0; }
        e = &S->states[S->nstates++];
    }
    e->p = blob;
    e->size = size;
    *FMUstate = blob;
    return 1;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    unsigned char *blob;
    size_t size;
    BEGIN("fmi2GetFMUstate", MASK_GetFMUstate);
    NOT_NULL("fmi2GetFMUstate", FMUstate);
    if (*FMUstate && !find_state(S, *FMUstate)) {
        logmsg(S, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state this instance made "
               "(or it was freed)");
        return fmi2Error;
    }
    blob = new_state(S, &size);
    if (!blob || !hand_out(S, blob, size, FMUstate)) {     /* hand_out frees blob when it fails */
        logmsg(S, fmi2Error, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    struct state_entry *e;
    BEGIN("fmi2SetFMUstate", MASK_SetFMUstate);
    NOT_NULL("fmi2SetFMUstate", FMUstate);
    e = known_state(S, FMUstate, "fmi2SetFMUstate");
    if (!e) return fmi2Error;
    /* the registry's size: check_state then refuses a changed size field or changed bytes */
    return restore(S, (const unsigned char *)e->p, e->size, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    struct state_entry *e;
    BEGIN("fmi2FreeFMUstate", MASK_FreeFMUstate);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;   /* FMI 2.0: nothing to free, ignored */
    e = known_state(S, *FMUstate, "fmi2FreeFMUstate");
    if (!e) return fmi2Error;                                    /* a second free of the same state */
    S->cb.freeMemory(e->p);
    forget_state(S, e);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    struct state_entry *e;
    BEGIN("fmi2SerializedFMUstateSize", MASK_Serialize);
    NOT_NULL("fmi2SerializedFMUstateSize", FMUstate);
    NOT_NULL("fmi2SerializedFMUstateSize", size);
    e = known_state(S, FMUstate, "fmi2SerializedFMUstateSize");
    if (!e || !state_intact(S, e, "fmi2SerializedFMUstateSize")) return fmi2Error;
    *size = e->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    struct state_entry *e;
    BEGIN("fmi2SerializeFMUstate", MASK_Serialize);
    NOT_NULL("fmi2SerializeFMUstate", FMUstate);
    NOT_NULL("fmi2SerializeFMUstate", serializedState);
    e = known_state(S, FMUstate, "fmi2SerializeFMUstate");
    if (!e || !state_intact(S, e, "fmi2SerializeFMUstate")) return fmi2Error;
    if (size < e->size) {
        logmsg(S, fmi2Error, "fmi2SerializeFMUstate: the buffer has %lu bytes; the state needs %lu",
               (unsigned long)size, (unsigned long)e->size);
        return fmi2Error;
    }
    memcpy(serializedState, e->p, e->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    hs_state_header h;
    hs_config cfg;
    double *r;
    long long *iv;
    int bad;
    unsigned char *blob;
    BEGIN("fmi2DeSerializeFMUstate", MASK_Serialize);
    NOT_NULL("fmi2DeSerializeFMUstate", serializedState);
    NOT_NULL("fmi2DeSerializeFMUstate", FMUstate);
    r = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(double));
    iv = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(long long));
    if (!r || !iv) {
        if (r) S->cb.freeMemory(r);
        if (iv) S->cb.freeMemory(iv);
        logmsg(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    bad = check_state(S, (const unsigned char *)serializedState, size, &h, r, iv, &cfg, S->msg, HS_MSG);
    S->cb.freeMemory(r);
    S->cb.freeMemory(iv);
    if (bad) {
        logmsg(S, fmi2Error, "fmi2DeSerializeFMUstate: %s; nothing was changed", S->msg);
        return fmi2Error;
    }
    blob = S->cb.allocateMemory(size, 1);
    if (!blob) { logmsg(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory"); return fmi2Error; }
    memcpy(blob, serializedState, size);
    /* a known state in *FMUstate is replaced; anything else there is left alone */
    if (*FMUstate && !find_state(S, *FMUstate)) *FMUstate = NULL;
    if (!hand_out(S, blob, size, FMUstate)) {
        logmsg(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", ST_ANY);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    logmsg(S, fmi2Error, "fmi2GetDirectionalDerivative: not supported (providesDirectionalDerivative = false)");
    return fmi2Error;
}

/* ------------------------------------------------------------ co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    logmsg(S, fmi2Error, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs = false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    logmsg(S, fmi2Error, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", ST_ANY);
    logmsg(S, fmi2Error, "fmi2CancelStep: not supported (doStep never returns fmi2Pending)");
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
    logmsg(S, fmi2Warning, "communication step %s s differs from the sample period Ts = %s s: the FMU executes "
           "each sample instant k*Ts in the step and holds its output in between (logged once)",
           repr(b1, sizeof b1, h), repr(b2, sizeof b2, S->Ts));
}

static fmi2Status step_failed(Instance *S, fmi2Status st, const char *fmt, const char *t, const char *what) {
    logmsg(S, st, fmt, t, what);
    if (st == fmi2Discard) S->state = ST_STEP_FAILED;
    return st;
}

/* 1 + the index of the first non-finite of x[0..n), 0 when all are finite. */
static int first_non_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return i + 1;
    return 0;
}

static fmi2Status do_controller(Instance *S, double t, long long count) {
    double r[HS_MAX_CHANNELS], y[HS_MAX_CHANNELS], u[HS_MAX_CHANNELS];
    char tb[40];
    long long k;
    int adapt = -1, i, copied = 0, old_adapt = S->adapt_set;
    if (count == 0) return fmi2OK;
    for (i = 0; i < S->d.nvars; i++)
        if (S->roles[i].role == R_ADAPT) adapt = S->iv[i] != 0;
    gather(S, S->r, 0, S->d.n, r);
    gather(S, S->r, 1, S->d.n, y);
    if (count > 1 || (adapt >= 0 && adapt != S->adapt_set)) {
        memcpy(S->scratch, S->blk, S->blk_size);
        copied = 1;
    }
    if (adapt >= 0 && adapt != S->adapt_set) {
        hs_controller_set_adapt(S->blk, adapt);
        S->adapt_set = adapt;
    }
    for (k = 0; k < count; k++) {
        int rc = hs_controller_step(S->blk, r, y, u, S->msg, HS_MSG);
        if (rc == 0 && (rc = first_non_finite(u, S->d.n)) != 0) {
            /* no setting in its range gives this: a guard, never an OK with a NaN output */
            char ub[40];
            if (copied) memcpy(S->blk, S->scratch, S->blk_size);
            S->adapt_set = old_adapt;
            logmsg(S, fmi2Error, "doStep at t = %s: the controller's output u[%d] = %s is not finite; the instance "
                   "is in the error state (fmi2SetFMUstate or fmi2Reset)", repr(tb, sizeof tb, t), rc,
                   repr(ub, sizeof ub, u[rc - 1]));
            S->state = ST_ERROR;
            return fmi2Error;
        }
        if (rc != 0) {
            if (copied) memcpy(S->blk, S->scratch, S->blk_size);
            S->adapt_set = old_adapt;
            if (rc != 1) {
                logmsg(S, fmi2Error, "doStep at t = %s: the controller failed (code %d): %s", repr(tb, sizeof tb, t), rc, S->msg);
                S->state = ST_ERROR;
                return fmi2Error;
            }
            return step_failed(S, fmi2Discard, "doStep at t = %s: input %s; step discarded, state unchanged",
                               repr(tb, sizeof tb, t), S->msg);
        }
    }
    return fmi2OK;
}

static fmi2Status do_pi(Instance *S, double t, long long count) {
    double r[HS_MAX_CHANNELS], y[HS_MAX_CHANNELS], u[HS_MAX_CHANNELS];
    char tb[40];
    long long k;
    if (count == 0) return fmi2OK;
    gather(S, S->r, 0, S->d.n, r);
    gather(S, S->r, 1, S->d.n, y);
    if (count > 1) memcpy(S->scratch, S->blk, S->blk_size);
    for (k = 0; k < count; k++) {
        int rc = hs_pi_step(S->blk, r, y, u, S->msg, HS_MSG);
        if (rc != HS_OK) {
            if (count > 1) memcpy(S->blk, S->scratch, S->blk_size);
            return step_failed(S, fmi2Discard, "doStep at t = %s: input %s; step discarded, state unchanged",
                               repr(tb, sizeof tb, t), S->msg);
        }
    }
    return fmi2OK;
}

static fmi2Status do_plant(Instance *S, double t, double h, long long count) {
    double u[HS_PLANT_MAX_IO];
    char tb[40], ub[40];
    int i, rc = HS_OK;
    long long k;
    gather(S, S->r, 0, S->plant->n_u, u);
    for (i = 0; i < S->plant->n_u; i++)
        if (!isfinite(u[i])) {
            char what[HS_MSG];
            snprintf(what, sizeof what, "u[%d] = %s", i + 1, repr(ub, sizeof ub, u[i]));
            return step_failed(S, fmi2Discard, "doStep at t = %s: input %s is not finite; allowed: finite values; "
                               "step discarded, state unchanged", repr(tb, sizeof tb, t), what);
        }
    if (S->plant->discrete) {
        if (count > 1) memcpy(S->scratch, S->blk, S->blk_size);
        for (k = 0; k < count && rc == HS_OK; k++) rc = hs_plant_step(S->blk, u, S->Ts, S->msg, HS_MSG);
        if (rc != HS_OK && count > 1) memcpy(S->blk, S->scratch, S->blk_size);
    } else {
        rc = hs_plant_step(S->blk, u, h, S->msg, HS_MSG);
    }
    if (rc == HS_OK) return fmi2OK;
    if (rc == HS_FAIL || rc == HS_BAD_INPUT)
        return step_failed(S, fmi2Discard, "doStep at t = %s: %s", repr(tb, sizeof tb, t), S->msg);
    logmsg(S, fmi2Error, "doStep at t = %s: the plant failed (code %d): %s", repr(tb, sizeof tb, t), rc, S->msg);
    S->state = ST_ERROR;
    return fmi2Error;
}

/* The largest integration step of a continuous plant (its max_step parameter), else Ts. */
static double sub_step(const Instance *S) {
    int i;
    for (i = 0; i < S->d.nvars; i++)
        if (S->roles[i].role == R_PARAM && !strcmp(S->d.vars[i].name, "max_step")) return S->r[i];
    return S->Ts;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    char b1[40], b2[40];
    long long count = 0, next_k;
    int kind, right;
    fmi2Status st = fmi2OK;
    BEGIN("fmi2DoStep", MASK_DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    kind = S->d.kind;
    if (!(h > 0) || !isfinite(h)) {
        logmsg(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s; allowed: a finite step > 0", repr(b1, sizeof b1, h));
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - S->time) > 1e-9 * (fabs(S->time) + S->Ts)) {
        logmsg(S, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %s, expected %s (the end of the last completed "
               "step)", repr(b1, sizeof b1, t), repr(b2, sizeof b2, S->time));
        return fmi2Error;
    }
    right = kind == HS_KIND_PLANT || kind == HS_KIND_REFERENCE;
    next_k = S->next_k;
    if (kind == HS_KIND_PLANT && !S->plant->discrete) {
        double sub = sub_step(S);
        if (!(h / sub <= HS_MAX_INSTANTS)) {
            logmsg(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s needs more than %.0f integration steps of "
                   "%s s; at most that many per call", repr(b1, sizeof b1, h), HS_MAX_INSTANTS, repr(b2, sizeof b2, sub));
            return fmi2Error;
        }
    } else if (kind != HS_KIND_PASSTHROUGH) {
        if (clock_instants(S, t, h, right, &count, &next_k)) {
            logmsg(S, fmi2Error, "fmi2DoStep: communicationStepSize = %s covers more than %.0f sample periods of Ts = "
                   "%s s; at most that many per call", repr(b1, sizeof b1, h), HS_MAX_INSTANTS, repr(b2, sizeof b2, S->Ts));
            return fmi2Error;
        }
    }
    switch (kind) {
    case HS_KIND_CONTROLLER: st = do_controller(S, t, count); break;
    case HS_KIND_PI: st = do_pi(S, t, count); break;
    case HS_KIND_PLANT: st = do_plant(S, t, h, count); break;
    default: break;
    }
    if (st != fmi2OK) return st;
    if (kind != HS_KIND_PASSTHROUGH && !(kind == HS_KIND_PLANT && !S->plant->discrete))
        warn_step(S, h);   /* after success: a refused step changes nothing, not even this flag */
    S->next_k = next_k;
    S->time = t + h;
    refresh_outputs(S, 1);
    S->state = ST_STEP_COMPLETE;
    return fmi2OK;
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
         logmsg(S, fmi2Error, "%s: this FMU supports co-simulation only", F); return fmi2Error; } while (0)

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
