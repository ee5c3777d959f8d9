/*
 * fmi3_cosim.h -- the FMI 3.0 co-simulation layer of the native hyperstable FMUs:
 * what its four files (fmi3_cosim.c, fmi3_step.c, fmi3_state.c, fmi3_other.c) share.
 *
 * The layer is an adapter over the FMI 2.0 layer of the same library
 * (fmi2_cosim.c, fmi2_state.c, fmi2_other.c over the models of hs_model.h): an
 * FMI 3.0 instance holds one FMI 2.0 instance and calls the fmi2* functions for
 * everything the two versions share -- the description file,
 * the models, the sample clock, the status rules, the FMU state -- so the FMI 3.0
 * FMU computes exactly what the FMI 2.0 one does.  What this layer adds:
 *
 * - Arrays.  The description file (hs_fmu_desc.h) lists scalars ("r[1]", "r[2]",
 *   ...).  Consecutive scalars with the same key and channels 0, 1, ... form one
 *   FMI 3.0 array variable ("r" with <Dimension start="n"/>); a scalar without a
 *   channel stays a scalar.  FMI 3.0 value references: 0 is the independent
 *   variable time, group g (in table order) is g + 1, the clock (clocked FMUs) the
 *   last.  controller_fmu/native/export.py writes modelDescription.xml by the same
 *   rule.  An array's values are passed in channel order; nValues is checked.
 * - Modes.  Instantiated, initialisation, step, event (clocked FMUs only) and
 *   terminated; a call outside its mode returns fmi3Error and changes nothing.
 * - The clock (resources/hyperstable_fmi3.txt says "clock periodic").  A time-based
 *   periodic input clock of constant interval Ts: in Event Mode at a tick t0 + k Ts
 *   the importer activates it (fmi3SetClock), sets the clocked inputs and calls
 *   fmi3UpdateDiscreteStates, which executes that sample (the FMI 2.0 layer's
 *   doStep over [t, t + Ts), one instant); fmi3DoStep then only advances time, up
 *   to the next tick at most.
 * - Messages.  FMI 3.0's logger takes the message as it is (no format, no instance
 *   name): the FMI 2.0 layer's doubled '%' are undone, and a message that names the
 *   fmi2 function names the fmi3 function called instead.
 */
#ifndef FMI3_COSIM_H
#define FMI3_COSIM_H

#include <stddef.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#include "hs_fmu_desc.h"

#define H3_MSG 1024
#define H3_FMI3_FILE "hyperstable_fmi3.txt"

enum { M3_INSTANTIATED = 1 << 0, M3_INIT = 1 << 1, M3_STEP = 1 << 2, M3_EVENT = 1 << 3, M3_TERMINATED = 1 << 4 };
#define M3_ANY (M3_INSTANTIATED | M3_INIT | M3_STEP | M3_EVENT | M3_TERMINATED)

/* One FMI 3.0 variable: scalars first .. first + count - 1 of the description. */
typedef struct {
    int first, count;
    int type, causality;            /* HS_T_*, HS_C_* */
    char name[HS_DESC_MAX_NAME];    /* the key: "r", "Ts", ... */
} h3_var;

typedef struct {
    fmi2Component c2;               /* the FMI 2.0 instance doing the work */
    fmi2CallbackFunctions cb2;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int mode;
    int clocked, clock_active;      /* clocked FMU; its input clock ticks now */
    int ts_scalar;                  /* description index of Ts */
    double clock_interval;          /* the clock's constant interval (Ts at export) */
    double t;                       /* clocked FMUs: the current time */
    double t_start;
    int nvars;                      /* FMI 3.0 variables, time and clock included */
    h3_var *vars;                   /* [0] time, [nvars - 1] the clock if clocked */
    const char *fn;                 /* the fmi3 function running (for messages) */
} h3_instance;

/* Log through the importer's logger (always: the FMI 2.0 layer filters what reaches it). */
void h3_log(h3_instance *S, fmi3Status status, const char *fmt, ...);

/* The call-sequence check: 1 when the instance is in one of `modes`, else 0 with a message. */
int h3_allowed(h3_instance *S, int modes, const char *fn);

/* The FMI 2.0 layer's time: the end of its last completed step (its next sample instant). */
double h3_inner_time(h3_instance *S);

/* The value of the independent variable time. */
double h3_current_time(h3_instance *S);

#define H3_BEGIN(F, MODES) \
    h3_instance *S = (h3_instance *)instance; \
    if (!S) return fmi3Error; \
    S->fn = F; \
    if (!h3_allowed(S, MODES, F)) return fmi3Error

#define H3_NOT_NULL(F, p) \
    do { if (!(p)) { h3_log(S, fmi3Error, "%s: argument %s must not be NULL", F, #p); return fmi3Error; } } while (0)

#endif /* FMI3_COSIM_H */
