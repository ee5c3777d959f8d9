/*
 * fmi2_state.c -- the FMU state of the native FMUs' FMI 2.0 layer (generic: the
 * model's part is its block, sized and validated through hs_model.h).
 *
 * An fmi2FMUstate is the serialised byte blob itself.  Layout (native byte order;
 * the magic tells a foreign one):
 *   hs_state_header (magic "HSFMUST1", version, sizes, FNV-1a hash of the GUID, kind,
 *   number of variables, phase, warned flag, start time, time, clock t0 and next_k,
 *   model block size, FNV-1a checksum of the whole blob), then one 8-byte value per
 *   variable (double for Real, int64 for Integer/Boolean), then the model block.
 * fmi2SetFMUstate and fmi2DeSerializeFMUstate validate it completely (size, magic,
 * version, checksum, GUID, kind, counts, phase, Booleans 0/1, Integers in range, times
 * finite, clock consistent, the parameters it holds valid, and the model block by
 * hs_model_validate against those parameters) BEFORE anything changes.  The checksum
 * covers every byte (a change of any one byte changes FNV-1a: each step is a
 * bijection).  The instance keeps a registry of the state objects it made and their
 * sizes: a state handed back is recognised by its pointer value before any of its
 * bytes is read, so an unknown, foreign or already freed pointer is fmi2Error (a
 * second fmi2FreeFMUstate too), and a size field the importer overwrote is never
 * trusted (the registry's size is checked against it).  fmi2FreeInstance frees the
 * states the importer left (hs_free_states).
 */
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_cosim.h"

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


static uint64_t blob_checksum(const unsigned char *blob, size_t size) {
    hs_state_header h;
    uint64_t sum;
    memcpy(&h, blob, sizeof h);
    h.checksum = 0;
    sum = hs_fnv1a(HS_FNV_BASIS, &h, sizeof h);
    return hs_fnv1a(sum, blob + sizeof h, size - sizeof h);
}

/* Where the model block of a state of S starts: after the header and one 8-byte value per variable. */
static size_t values_end(const Instance *S) {
    return sizeof(hs_state_header) + (size_t)S->d.nvars * 8;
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
    h.guid_hash = hs_fnv1a(HS_FNV_BASIS, S->d.guid, strlen(S->d.guid));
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

/* The blob (size bytes) is a whole hyperstable FMU state of this version: 0, or 1 with a message. */
static int check_format(const unsigned char *blob, size_t size, hs_state_header *h, char *msg, size_t len) {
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
    return 0;
}

/* A phase a state is taken in (a failed step's state is that of the step before). */
static int valid_phase(uint32_t phase) {
    return phase == ST_INSTANTIATED || phase == ST_INIT || phase == ST_STEP_COMPLETE || phase == ST_TERMINATED;
}

/* Finite times, Ts > 0, next_k in [0, 2^53]. */
static int valid_times(const hs_state_header *h) {
    return isfinite(h->t_start) && isfinite(h->time) && isfinite(h->clock_t0) && isfinite(h->Ts) && h->Ts > 0
           && h->next_k >= 0 && h->next_k <= (int64_t)1 << 53;
}

/* The phase, the times and the sample clock of a header are those of a state this layer can make
 * (before initialisation: no model block and no instant executed). */
static int check_clock(const hs_state_header *h, char *msg, size_t len) {
    int built = h->phase == ST_STEP_COMPLETE || h->phase == ST_TERMINATED;
    if (!valid_phase(h->phase) || h->warned > 1) {
        snprintf(msg, len, "the FMU state has an invalid phase");
        return 1;
    }
    if (!valid_times(h) || (!built && (h->model_size != 0 || h->next_k != 0))) {
        snprintf(msg, len, "the FMU state has an invalid time or clock");
        return 1;
    }
    return 0;
}

/* The header of blob (size bytes) is this FMU's and consistent: 0, or 1 with a message. */
static int check_header(const Instance *S, const unsigned char *blob, size_t size, hs_state_header *h,
                        char *msg, size_t len) {
    if (check_format(blob, size, h, msg, len)) return 1;
    if (h->guid_hash != hs_fnv1a(HS_FNV_BASIS, S->d.guid, strlen(S->d.guid)) || h->kind != (uint32_t)S->d.kind
        || h->nvars != (uint32_t)S->d.nvars) {
        snprintf(msg, len, "the FMU state belongs to another FMU (GUID, kind or variables differ)");
        return 1;
    }
    if (check_clock(h, msg, len)) return 1;
    if (size < values_end(S) || (uint64_t)(size - values_end(S)) != h->model_size) {
        snprintf(msg, len, "the FMU state's model block size does not match");
        return 1;
    }
    return 0;
}

/* The variable values of a blob into r/iv, each valid for its type: 0, or 1 with a message. */
static int read_values(const Instance *S, const unsigned char *p, double *r, long long *iv, char *msg, size_t len) {
    int i;
    for (i = 0; i < S->d.nvars; i++, p += 8) {
        const hs_desc_var *v = &S->d.vars[i];
        if (v->type == HS_T_REAL) {
            memcpy(&r[i], p, 8);
            iv[i] = 0;
            if (v->causality != HS_C_INPUT && !isfinite(r[i]) && !hs_model_param(S, i)) {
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
    return 0;
}

/* Validate blob completely; on success fill r/iv (nvars values) and the header. */
static int check_state(const Instance *S, const unsigned char *blob, size_t size, hs_state_header *h,
                       double *r, long long *iv, hs_model_params *mp, char *msg, size_t len) {
    size_t msize;
    if (check_header(S, blob, size, h, msg, len) || read_values(S, blob + sizeof *h, r, iv, msg, len)) return 1;
    if (!(h->phase == ST_STEP_COMPLETE || h->phase == ST_TERMINATED)) return 0;   /* no model block yet */
    if (hs_check_Ts(r[S->ts_vr], msg, len)) return 1;
    if (r[S->ts_vr] != h->Ts) { snprintf(msg, len, "the FMU state's Ts differs from its parameter"); return 1; }
    msize = hs_model_size(S, r, iv, mp, msg, len);
    if (msize == 0) return 1;
    if (msize != h->model_size) { snprintf(msg, len, "the FMU state's model block has the wrong size for its parameters"); return 1; }
    return hs_model_validate(S, blob + values_end(S), msize, mp, msg, len);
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
                hs_log(S, fmi2Error, "%s: out of memory", fn);
                return fmi2Error;
            }
            hs_free_blocks(S);
        }
        memcpy(blk, blob + sizeof *h + (size_t)S->d.nvars * 8, msize);
        S->blk = blk;
        S->scratch = scratch;
        S->blk_size = msize;
    } else {
        hs_free_blocks(S);
    }
    memcpy(S->r, r, (size_t)S->d.nvars * sizeof(double));
    memcpy(S->iv, iv, (size_t)S->d.nvars * sizeof(long long));
    S->state = (int)h->phase;
    S->warned = (int)h->warned;
    S->t_start = h->t_start; S->time = h->time; S->clock_t0 = h->clock_t0; S->Ts = h->Ts;
    S->next_k = h->next_k;
    S->adapt_set = -1;
    if (S->blk) hs_model_outputs(S, 0);
    return fmi2OK;
}

/* Validate then apply; scratch arrays for the values come from the importer. */
static fmi2Status restore(Instance *S, const unsigned char *blob, size_t size, const char *fn) {
    hs_state_header h;
    hs_model_params mp;
    double *r = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(double));
    long long *iv = S->cb.allocateMemory((size_t)S->d.nvars, sizeof(long long));
    fmi2Status st;
    if (!r || !iv) {
        if (r) S->cb.freeMemory(r);
        if (iv) S->cb.freeMemory(iv);
        hs_log(S, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    if (check_state(S, blob, size, &h, r, iv, &mp, S->msg, HS_MSG)) {
        hs_log(S, fmi2Error, "%s: %s; the instance is unchanged", fn, S->msg);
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

static struct hs_state_entry *find_state(Instance *S, const void *p) {
    size_t i;
    for (i = 0; i < S->nstates; i++)
        if (S->states[i].p == p) return &S->states[i];
    return NULL;
}

/* Room for one more entry (allocated from the importer); 0 when out of memory. */
static int reserve_state(Instance *S) {
    struct hs_state_entry *grown;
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

static void forget_state(Instance *S, struct hs_state_entry *e) {
    *e = S->states[--S->nstates];
}

/* The entry of the state FMUstate handed to fn; NULL (and fmi2Error logged) when this
 * instance did not make it or already freed it. */
static struct hs_state_entry *known_state(Instance *S, const void *p, const char *fn) {
    struct hs_state_entry *e = find_state(S, p);
    if (!e) hs_log(S, fmi2Error, "%s: the FMU state %p was not made by this instance or was already freed "
                   "(fmi2FreeFMUstate); the instance is unchanged", fn, p);
    return e;
}

/* Whether the bytes of a known state are still the ones it was made with (the importer may
 * have written into it): magic, size field and checksum against the registry's size. */
static int state_intact(Instance *S, const struct hs_state_entry *e, const char *fn) {
    hs_state_header h;
    memcpy(&h, e->p, sizeof h);          /* e->size >= sizeof h: this instance made it */
    if (memcmp(h.magic, HS_STATE_MAGIC, 8) != 0) {
        hs_log(S, fmi2Error, "%s: not a hyperstable FMU state (bad magic): its bytes were overwritten", fn);
        return 0;
    }
    if (h.total_size != e->size) {
        hs_log(S, fmi2Error, "%s: the FMU state is damaged (its size field is %llu bytes; it was made with %lu)",
               fn, (unsigned long long)h.total_size, (unsigned long)e->size);
        return 0;
    }
    if (blob_checksum((const unsigned char *)e->p, e->size) != h.checksum) {
        hs_log(S, fmi2Error, "%s: the FMU state is damaged (checksum): its bytes were overwritten", fn);
        return 0;
    }
    return 1;
}

/* Make blob (size bytes) the state *FMUstate: replace the known state there, else register
 * it anew.  A non-NULL *FMUstate this instance does not know is not touched (never freed:
 * it may be anything).  0 when out of memory (blob is then freed). */
static int hand_out(Instance *S, unsigned char *blob, size_t size, fmi2FMUstate *FMUstate) {
    struct hs_state_entry *e = *FMUstate ? find_state(S, *FMUstate) : NULL;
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
        hs_log(S, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state this instance made "
               "(or it was freed)");
        return fmi2Error;
    }
    blob = new_state(S, &size);
    if (!blob || !hand_out(S, blob, size, FMUstate)) {     /* hand_out frees blob when it fails */
        hs_log(S, fmi2Error, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    struct hs_state_entry *e;
    BEGIN("fmi2SetFMUstate", MASK_SetFMUstate);
    NOT_NULL("fmi2SetFMUstate", FMUstate);
    e = known_state(S, FMUstate, "fmi2SetFMUstate");
    if (!e) return fmi2Error;
    /* the registry's size: check_state then refuses a changed size field or changed bytes */
    return restore(S, (const unsigned char *)e->p, e->size, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    struct hs_state_entry *e;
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
    struct hs_state_entry *e;
    BEGIN("fmi2SerializedFMUstateSize", MASK_Serialize);
    NOT_NULL("fmi2SerializedFMUstateSize", FMUstate);
    NOT_NULL("fmi2SerializedFMUstateSize", size);
    e = known_state(S, FMUstate, "fmi2SerializedFMUstateSize");
    if (!e || !state_intact(S, e, "fmi2SerializedFMUstateSize")) return fmi2Error;
    *size = e->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    struct hs_state_entry *e;
    BEGIN("fmi2SerializeFMUstate", MASK_Serialize);
    NOT_NULL("fmi2SerializeFMUstate", FMUstate);
    NOT_NULL("fmi2SerializeFMUstate", serializedState);
    e = known_state(S, FMUstate, "fmi2SerializeFMUstate");
    if (!e || !state_intact(S, e, "fmi2SerializeFMUstate")) return fmi2Error;
    if (size < e->size) {
        hs_log(S, fmi2Error, "fmi2SerializeFMUstate: the buffer has %lu bytes; the state needs %lu",
               (unsigned long)size, (unsigned long)e->size);
        return fmi2Error;
    }
    memcpy(serializedState, e->p, e->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    hs_state_header h;
    hs_model_params mp;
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
        hs_log(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    bad = check_state(S, (const unsigned char *)serializedState, size, &h, r, iv, &mp, S->msg, HS_MSG);
    S->cb.freeMemory(r);
    S->cb.freeMemory(iv);
    if (bad) {
        hs_log(S, fmi2Error, "fmi2DeSerializeFMUstate: %s; nothing was changed", S->msg);
        return fmi2Error;
    }
    blob = S->cb.allocateMemory(size, 1);
    if (!blob) { hs_log(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory"); return fmi2Error; }
    memcpy(blob, serializedState, size);
    /* a known state in *FMUstate is replaced; anything else there is left alone */
    if (*FMUstate && !find_state(S, *FMUstate)) *FMUstate = NULL;
    if (!hand_out(S, blob, size, FMUstate)) {
        hs_log(S, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
        return fmi2Error;
    }
    return fmi2OK;
}

void hs_free_states(Instance *S) {
    size_t i;
    for (i = 0; i < S->nstates; i++) S->cb.freeMemory(S->states[i].p);   /* states the importer did not free */
    if (S->states) S->cb.freeMemory(S->states);
    S->states = NULL;
    S->nstates = S->capstates = 0;
}
