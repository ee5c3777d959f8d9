/*
 * hs_model.h -- the internal interface between the generic FMI 2.0 layer of the
 * native FMUs and their models (as the Reference FMUs' model.h: the instance
 * struct, and what a model does at instantiation, initialisation, step, get and in
 * its FMU state).
 *
 * Generic (fmi2_cosim.c, fmi2_state.c): the FMI 2.0 functions, their state machine
 * and masks, argument checks, logging, get/set of the value arrays, the FMU state
 * blobs and their registry, doStep's timing (sample instants, the step checks) and
 * the status functions.  They know nothing of what an FMU kind computes.
 *
 * Model (hs_vr_map.c, hs_model.c): the controller (hs_controller.h), the plants, PI,
 * reference and pass-through (hs_plants.h).  hs_vr_map.c gives every variable of the
 * description its role by position, from the layout the build generates into
 * hs_vr_layout.h (controller_fmu/native/vrmap.py, from the interface tables of
 * controller_fmu/interface.py); hs_model.c sizes, initialises, validates and steps
 * the model block and copies its outputs into the value arrays.
 */
#ifndef HS_MODEL_H
#define HS_MODEL_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "hs_controller.h"
#include "hs_fmu_desc.h"
#include "hs_plants.h"

/* Most sample periods (or continuous integration sub-steps) one doStep may cover. */
#define HS_MAX_INSTANTS 10000000.0
#define HS_MSG 1024

/* the states of an instance (the masks of fmi2_cosim.c combine them) */
enum {
    ST_INSTANTIATED = 1 << 0, ST_INIT = 1 << 1, ST_STEP_COMPLETE = 1 << 2, ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4, ST_ERROR = 1 << 5
};

/* log categories, in the order of modelDescription.xml's LogCategories */
enum { CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_ALL, CAT_COUNT };

/* ---------------------------------------------------------- the layout */

/* What a variable is to the model. */
enum {
    HS_R_NONE, HS_R_TS, HS_R_IN_R, HS_R_IN_Y, HS_R_ADAPT, HS_R_SIGNAL, HS_R_SETTING, HS_R_IN_U, HS_R_OUT_Y,
    HS_R_PI_U, HS_R_PI_E, HS_R_PI_GAIN, HS_R_REF_R, HS_R_PASS_IN, HS_R_PASS_OUT, HS_R_PLANT_PARAM
};

/* How many variables a group has: one; one per channel (the description's n); one per
 * plant output, plant parameter (named by the plant table) or pass-through output. */
enum { HS_COUNT_ONE, HS_COUNT_N, HS_COUNT_NY, HS_COUNT_PARAMS, HS_COUNT_SOURCE };

/* A run of variables in value-reference order (hs_vr_layout.h).  key: the FMI name of
 * a scalar, the name before "[ch]" of a per-channel run, NULL where any name will do
 * (the pass-through's) or the plant table names them.  index: HS_R_SETTING's index in
 * hs_config_fields, HS_R_SIGNAL's hs_controller_value code, HS_R_PI_GAIN's gain. */
typedef struct {
    const char *key;
    int type, causality, count, role, index;
} hs_vr_group;

typedef struct {
    int role;
    int index;     /* HS_R_SIGNAL: signal code; HS_R_SETTING: field; HS_R_PI_GAIN: gain; else the
                      place in its group (channel, output, parameter) */
} hs_var_role;

/* ---------------------------------------------------------- the instance */

struct hs_state_entry { void *p; size_t size; };

typedef struct {
    fmi2CallbackFunctions cb;
    char *name;
    int logging;
    int cat_on[CAT_COUNT];
    int state;
    hs_desc d;
    hs_var_role *roles;
    double *r;           /* Real values by value reference */
    long long *iv;       /* Integer / Boolean values by value reference */
    int ts_vr;           /* the parameter Ts */
    int adapt_vr;        /* the input adapt (controller, pi), else -1 */
    int max_step_vr;     /* a continuous plant's max_step, else -1 */
    const hs_plant_info *plant;
    /* run time */
    double t_start, time, clock_t0, Ts;
    long long next_k;
    int warned;
    void *blk, *scratch;  /* model block and its copy for roll-back */
    size_t blk_size;
    int adapt_set;        /* adapt flag last given to the controller, -1 unknown */
    int in_vr[2][HS_MAX_CHANNELS];  /* controller/pi: r, y; plant: u; passthrough: inputs */
    char msg[HS_MSG];
    /* the fmi2FMUstates this instance made and has not freed, with their sizes: a state
     * handed back is looked up here by its pointer value before a byte of it is read */
    struct hs_state_entry *states;
    size_t nstates, capstates;
} Instance;

/* ---------------------------------------------------------- generic helpers */

/* Log a message of status s (always for >= fmi2Discard, else with logging on and the
 * category enabled); printf-style. */
void hs_log(Instance *S, fmi2Status s, const char *fmt, ...)
#ifdef __GNUC__
    __attribute__((format(printf, 3, 4)))
#endif
    ;
/* v as the shortest text that reads back as v; buf returned. */
const char *hs_repr(char *buf, size_t len, double v);
/* msg = pre + msg, truncated to len. */
void hs_prefix(char *msg, size_t len, const char *pre);
/* Free the model block and its scratch copy. */
void hs_free_blocks(Instance *S);
/* Ts in [1e-9, 1e9] s: 0, or 1 with the message. */
int hs_check_Ts(double Ts, char *msg, size_t len);

/* ---------------------------------------------------------- the model */

/* Model parameters built from a set of values (the controller's configuration). */
typedef struct { hs_config cfg; } hs_model_params;

/* Give every variable of S->d its role by position (hs_vr_layout.h), and set ts_vr,
 * adapt_vr, max_step_vr, in_vr and plant.  0, or 1 with a one-line message naming the
 * first variable that differs from the layout. */
int hs_model_bind(Instance *S, char *msg, size_t len);

/* May a parameter variable hold a non-finite value (an unbounded setting)? */
int hs_model_param(const Instance *S, int vr);

/* Size of the model block for values r/iv (of the instance or of an FMU state); 0 with a
 * message when they are invalid.  p receives what hs_model_init/validate need. */
size_t hs_model_size(const Instance *S, const double *r, const long long *iv, hs_model_params *p,
                     char *msg, size_t len);

/* Initialise blk (size bytes) from values r.  0, or 1 with a message. */
int hs_model_init(const Instance *S, void *blk, size_t size, const double *r, const hs_model_params *p,
                  char *msg, size_t len);

/* Is blk (size bytes, e.g. from an FMU state) a consistent block for p?  0, or 1 with a message. */
int hs_model_validate(const Instance *S, const void *blk, size_t size, const hs_model_params *p,
                      char *msg, size_t len);

/* Outputs from the model block into S->r / S->iv (after init, a step or a state).  The
 * pass-through copies only in doStep (in_step): its outputs are held values. */
void hs_model_outputs(Instance *S, int in_step);

/* When a model acts in a doStep over [t, t + h). */
enum {
    HS_CLOCK_LEFT,        /* at the sample instants t0 + k Ts in [t, t + h) (controller, pi) */
    HS_CLOCK_RIGHT,       /* at the instants in (t, t + h] (discrete plants, reference) */
    HS_CLOCK_CONTINUOUS,  /* integrates over h in sub-steps of at most hs_model_max_step */
    HS_CLOCK_NONE         /* at every doStep (pass-through) */
};
int hs_model_clock(const Instance *S);

/* The largest integration sub-step of a continuous model (its max_step), else Ts. */
double hs_model_max_step(const Instance *S);

/* Execute `count` instants (HS_CLOCK_LEFT/RIGHT), or integrate over h; nothing changes
 * unless fmi2OK.  fmi2Discard: a refused input or a plant leaving its domain (logged);
 * fmi2Error: an internal failure of the model (logged; the instance enters ERROR). */
fmi2Status hs_model_step(Instance *S, double t, double h, long long count);

#endif /* HS_MODEL_H */
