/*
 * fmi3_state.c -- FMU states of the FMI 3.0 layer (fmi3GetFMUState and friends).
 *
 * An fmi3FMUState is an h3_state: this layer's part (mode, clock time, whether the
 * clock is active) and the FMI 2.0 layer's state object, which holds everything
 * else and is validated completely by that layer.  Serialised (native byte order):
 *
 *   h3_state_header (magic "HSFMI3S1", version, mode, clock_active, clocked, time,
 *   size of the FMI 2.0 part, FNV-1a checksum of the whole with this field zero),
 *   then the FMI 2.0 layer's serialised state.
 *
 * fmi3SetFMUState and fmi3DeserializeFMUState check this layer's part first, then let
 * the FMI 2.0 layer check and apply its own: a refused state changes nothing.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3_cosim.h"

#define H3_STATE_MAGIC "HSFMI3S1"
#define H3_STATE_VERSION 1u

typedef struct {
    char magic[8];
    uint32_t version, mode, clock_active, clocked;
    double t;
    uint64_t inner_size;
    uint64_t checksum;
} h3_state_header;

typedef struct {
    h3_state_header h;       /* inner_size and checksum unused here */
    fmi2FMUstate inner;
} h3_state;


static uint64_t blob_checksum(const unsigned char *blob, size_t size) {
    h3_state_header h;
    memcpy(&h, blob, sizeof h);
    h.checksum = 0;
    return hs_fnv1a(hs_fnv1a(HS_FNV_BASIS, &h, sizeof h), blob + sizeof h, size - sizeof h);
}

static int is_ours(const void *state) {
    return state && memcmp(((const h3_state *)state)->h.magic, H3_STATE_MAGIC, 8) == 0;
}

/* This layer's part of a state: valid for this instance? 0 yes, 1 with a message logged. */
static int check_header(h3_instance *S, const h3_state_header *h, const char *fn) {
    const char *why = NULL;
    if (memcmp(h->magic, H3_STATE_MAGIC, 8) != 0) why = "not a hyperstable FMI 3.0 FMU state (bad magic)";
    else if (h->version != H3_STATE_VERSION) why = "its version is not supported";
    else if ((int)h->clocked != S->clocked) why = "it belongs to an FMU with another clock";
    else if (!(h->mode == M3_INSTANTIATED || h->mode == M3_INIT || h->mode == M3_STEP || h->mode == M3_TERMINATED
               || (h->mode == M3_EVENT && S->clocked)) || h->clock_active > (h->mode == M3_EVENT ? 1u : 0u))
        why = "it has an invalid mode";
    else if (!isfinite(h->t)) why = "it has an invalid time";
    if (!why) return 0;
    h3_log(S, fmi3Error, "%s: the FMU state is refused: %s; nothing was changed", fn, why);
    return 1;
}

static void header_of(const h3_instance *S, h3_state_header *h) {
    memset(h, 0, sizeof *h);
    memcpy(h->magic, H3_STATE_MAGIC, 8);
    h->version = H3_STATE_VERSION;
    h->mode = (uint32_t)S->mode;
    h->clock_active = (uint32_t)S->clock_active;
    h->clocked = (uint32_t)S->clocked;
    h->t = S->t;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    h3_state *st;
    fmi2Status rc;
    H3_BEGIN("fmi3GetFMUState", M3_ANY);
    H3_NOT_NULL("fmi3GetFMUState", FMUState);
    if (*FMUState && !is_ours(*FMUState)) {
        h3_log(S, fmi3Error, "fmi3GetFMUState: *FMUState is neither NULL nor a state of this FMU");
        return fmi3Error;
    }
    st = *FMUState ? (h3_state *)*FMUState : calloc(1, sizeof *st);
    if (!st) { h3_log(S, fmi3Error, "fmi3GetFMUState: out of memory"); return fmi3Error; }
    rc = fmi2GetFMUstate(S->c2, &st->inner);     /* replaces the inner state of a reused object */
    if (rc != fmi2OK) {
        if (!*FMUState) free(st);
        return (fmi3Status)rc;
    }
    header_of(S, &st->h);
    *FMUState = st;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    const h3_state *st = (const h3_state *)FMUState;
    fmi2Status rc;
    H3_BEGIN("fmi3SetFMUState", M3_ANY);
    H3_NOT_NULL("fmi3SetFMUState", FMUState);
    if (check_header(S, &st->h, "fmi3SetFMUState")) return fmi3Error;
    rc = fmi2SetFMUstate(S->c2, st->inner);
    if (rc != fmi2OK) return (fmi3Status)rc;
    S->mode = (int)st->h.mode;
    S->clock_active = (int)st->h.clock_active;
    S->t = st->h.t;
    if (S->mode & (M3_INSTANTIATED | M3_INIT)) S->t_start = S->t;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    h3_state *st;
    H3_BEGIN("fmi3FreeFMUState", M3_ANY);
    if (!FMUState || !*FMUState) return fmi3OK;   /* nothing to free */
    if (!is_ours(*FMUState)) {
        h3_log(S, fmi3Error, "fmi3FreeFMUState: not a state of this FMU");
        return fmi3Error;
    }
    st = (h3_state *)*FMUState;
    fmi2FreeFMUstate(S->c2, &st->inner);
    memset(st->h.magic, 0, 8);
    free(st);
    *FMUState = NULL;
    return fmi3OK;
}

/* The serialised size of a state; 0 (logged) when it is not one of ours. */
static size_t serial_size(h3_instance *S, fmi3FMUState FMUState, const char *fn) {
    size_t inner = 0;
    if (!is_ours(FMUState)) {
        h3_log(S, fmi3Error, "%s: not a hyperstable FMI 3.0 FMU state (bad magic)", fn);
        return 0;
    }
    if (fmi2SerializedFMUstateSize(S->c2, ((h3_state *)FMUState)->inner, &inner) != fmi2OK) return 0;
    return sizeof(h3_state_header) + inner;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    size_t n;
    H3_BEGIN("fmi3SerializedFMUStateSize", M3_ANY);
    H3_NOT_NULL("fmi3SerializedFMUStateSize", FMUState);
    H3_NOT_NULL("fmi3SerializedFMUStateSize", size);
    n = serial_size(S, FMUState, "fmi3SerializedFMUStateSize");
    if (n == 0) return fmi3Error;
    *size = n;
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    h3_state_header h;
    size_t need;
    H3_BEGIN("fmi3SerializeFMUState", M3_ANY);
    H3_NOT_NULL("fmi3SerializeFMUState", FMUState);
    H3_NOT_NULL("fmi3SerializeFMUState", serializedState);
    need = serial_size(S, FMUState, "fmi3SerializeFMUState");
    if (need == 0) return fmi3Error;
    if (size < need) {
        h3_log(S, fmi3Error, "fmi3SerializeFMUState: the buffer has %lu bytes; the state needs %lu",
               (unsigned long)size, (unsigned long)need);
        return fmi3Error;
    }
    if (fmi2SerializeFMUstate(S->c2, ((h3_state *)FMUState)->inner, (fmi2Byte *)serializedState + sizeof h,
                              need - sizeof h) != fmi2OK)
        return fmi3Error;
    h = ((h3_state *)FMUState)->h;
    h.inner_size = need - sizeof h;
    h.checksum = 0;
    memcpy(serializedState, &h, sizeof h);
    h.checksum = blob_checksum(serializedState, need);
    memcpy(serializedState, &h, sizeof h);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    h3_state_header h;
    h3_state *st;
    H3_BEGIN("fmi3DeserializeFMUState", M3_ANY);
    H3_NOT_NULL("fmi3DeserializeFMUState", serializedState);
    H3_NOT_NULL("fmi3DeserializeFMUState", FMUState);
    if (size < sizeof h) {
        h3_log(S, fmi3Error, "fmi3DeserializeFMUState: %lu bytes are fewer than a state's header; nothing was "
               "changed", (unsigned long)size);
        return fmi3Error;
    }
    memcpy(&h, serializedState, sizeof h);
    if (check_header(S, &h, "fmi3DeserializeFMUState")) return fmi3Error;
    if (h.inner_size != size - sizeof h || blob_checksum(serializedState, size) != h.checksum) {
        h3_log(S, fmi3Error, "fmi3DeserializeFMUState: the FMU state is damaged (size or checksum); nothing was "
               "changed");
        return fmi3Error;
    }
    if (*FMUState && !is_ours(*FMUState)) {
        h3_log(S, fmi3Error, "fmi3DeserializeFMUState: *FMUState is neither NULL nor a state of this FMU");
        return fmi3Error;
    }
    st = calloc(1, sizeof *st);
    if (!st) { h3_log(S, fmi3Error, "fmi3DeserializeFMUState: out of memory"); return fmi3Error; }
    if (fmi2DeSerializeFMUstate(S->c2, (const fmi2Byte *)serializedState + sizeof h, size - sizeof h, &st->inner)
        != fmi2OK) {
        free(st);
        return fmi3Error;
    }
    st->h = h;
    if (*FMUState) {
        const char *fn = S->fn;
        fmi3FreeFMUState(instance, FMUState);
        S->fn = fn;
    }
    *FMUState = st;
    return fmi3OK;
}
