/*
 * A plain C FMI 3.0 co-simulation host for the native controller FMUs (no Python, no
 * FMI library), for Linux (dlopen) and Windows (LoadLibrary; run under wine here).
 *
 * It drives the controller open loop with the inputs of IN_CSV (one row a sample:
 * r[1..n], y[1..n]) and writes u[1..n] of every sample to OUT_CSV (time first):
 *
 *   step mode (clocked = 0): fmi3InstantiateCoSimulation with eventModeUsed = false,
 *       then per sample fmi3SetFloat64(r, y), fmi3DoStep(t, Ts), fmi3GetFloat64(u);
 *   clocked (clocked = 1): the sequence of the standard's example "Event Mode with
 *       Clocks" (FMI 3.0, section 4.3): eventModeUsed = true; after
 *       fmi3ExitInitializationMode the FMU is in Event Mode; at every tick t0 + k Ts
 *       the host activates the input clock (fmi3SetClock), sets the clocked inputs,
 *       calls fmi3UpdateDiscreteStates until discreteStatesNeedUpdate is false,
 *       records the clocked outputs, then fmi3EnterStepMode, fmi3DoStep to the next
 *       tick and fmi3EnterEventMode.
 *
 *   host_fmi3 LIBRARY RESOURCE_DIR TOKEN N STEPS TS CLOCKED VR_R VR_Y VR_U VR_CLOCK IN_CSV OUT_CSV
 *
 * Exit status: 0 done, 2 usage or input files, 3 loading or instantiation failed,
 * 4 an FMI call failed (its status and the FMU's messages on stderr).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE lib_t;
#define LIB_OPEN(p) LoadLibraryA(p)
#define LIB_SYM(l, n) ((void *)GetProcAddress((l), (n)))
#else
#include <dlfcn.h>
typedef void *lib_t;
#define LIB_OPEN(p) dlopen((p), RTLD_NOW | RTLD_LOCAL)
#define LIB_SYM(l, n) dlsym((l), (n))
#endif

#include "fmi3Functions.h"

#define MAXN 64

#define FMI3_CALLS(X) \
    X(InstantiateCoSimulation) X(EnterInitializationMode) X(ExitInitializationMode) X(SetFloat64) \
    X(GetFloat64) X(DoStep) X(SetClock) X(UpdateDiscreteStates) X(EnterStepMode) X(EnterEventMode) \
    X(Terminate) X(FreeInstance)

#define DECLARE(F) static fmi3##F##TYPE *F;
FMI3_CALLS(DECLARE)

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

#define CALL(f) do { fmi3Status s_ = (f); if (s_ != fmi3OK) { \
    fprintf(stderr, "%s returned %d\n", #f, (int)s_); return 4; } } while (0)

static int load(const char *path) {
    lib_t lib = LIB_OPEN(path);
    if (!lib) { fprintf(stderr, "cannot load %s\n", path); return 3; }
#define LOOKUP(F) F = (fmi3##F##TYPE *)LIB_SYM(lib, "fmi3" #F); \
    if (!F) { fprintf(stderr, "fmi3" #F " missing\n"); return 3; }
    FMI3_CALLS(LOOKUP)
    return 0;
}

static int read_inputs(const char *path, int n, int steps, double *rows) {
    FILE *f = fopen(path, "r");
    int i;
    if (!f) return 2;
    for (i = 0; i < steps * 2 * n; i++)
        if (fscanf(f, " %lf ,", &rows[i]) != 1) { fclose(f); return 2; }
    fclose(f);
    return 0;
}

typedef struct {
    fmi3Instance c;
    int n;
    fmi3ValueReference vr_r, vr_y, vr_u, vr_clock;
    FILE *out;
} run_t;

static int record(run_t *R, double t) {
    double u[MAXN];
    int i;
    CALL(GetFloat64(R->c, &R->vr_u, 1, u, (size_t)R->n));
    fprintf(R->out, "%.17g", t);
    for (i = 0; i < R->n; i++) fprintf(R->out, ",%.17g", u[i]);
    fprintf(R->out, "\n");
    return 0;
}

static int set_inputs(run_t *R, const double *row) {
    CALL(SetFloat64(R->c, &R->vr_r, 1, row, (size_t)R->n));
    CALL(SetFloat64(R->c, &R->vr_y, 1, row + R->n, (size_t)R->n));
    return 0;
}

/* One tick in Event Mode: clock, clocked inputs, discrete-state update (iterated), outputs. */
static int tick(run_t *R, double t, const double *row) {
    fmi3Boolean need = fmi3True, terminate, nominals, values, next_defined;
    fmi3Float64 next;
    int first = 1, rc;
    fmi3Clock active = fmi3ClockActive;
    do {
        if (first) {   /* the input clock ticks at the first super-dense instant of t only */
            CALL(SetClock(R->c, &R->vr_clock, 1, &active));
            if ((rc = set_inputs(R, row)) != 0) return rc;
        }
        first = 0;
        CALL(UpdateDiscreteStates(R->c, &need, &terminate, &nominals, &values, &next_defined, &next));
        if (terminate) return 4;
    } while (need);
    return record(R, t);
}

int main(int argc, char **argv) {
    run_t R;
    int steps, clocked, k, rc;
    double Ts, t = 0.0, *rows;
    fmi3Boolean event, term, early;
    if (argc != 14) { fprintf(stderr, "usage: see the header of host_fmi3.c\n"); return 2; }
    R.n = atoi(argv[4]);
    steps = atoi(argv[5]);
    Ts = atof(argv[6]);
    clocked = atoi(argv[7]);
    R.vr_r = (fmi3ValueReference)atoi(argv[8]);
    R.vr_y = (fmi3ValueReference)atoi(argv[9]);
    R.vr_u = (fmi3ValueReference)atoi(argv[10]);
    R.vr_clock = (fmi3ValueReference)atoi(argv[11]);
    if (R.n < 1 || R.n > MAXN || steps < 1 || !(Ts > 0)) return 2;
    rows = malloc(sizeof(double) * (size_t)steps * 2 * (size_t)R.n);
    if (!rows || read_inputs(argv[12], R.n, steps, rows)) return 2;
    if ((rc = load(argv[1])) != 0) return rc;
    R.out = fopen(argv[13], "w");
    if (!R.out) return 2;
    R.c = InstantiateCoSimulation("host", argv[3], argv[2], fmi3False, fmi3True, clocked ? fmi3True : fmi3False,
                                  fmi3False, NULL, 0, NULL, logger, NULL);
    if (!R.c) return 3;
    CALL(EnterInitializationMode(R.c, fmi3False, 0.0, t, fmi3False, 0.0));
    CALL(ExitInitializationMode(R.c));
    for (k = 0; k < steps; k++) {
        const double *row = rows + (size_t)k * 2 * (size_t)R.n;
        t = k * Ts;
        if (clocked) {
            if (k > 0) CALL(EnterEventMode(R.c));
            if ((rc = tick(&R, t, row)) != 0) return rc;
            CALL(EnterStepMode(R.c));
            CALL(DoStep(R.c, t, Ts, fmi3True, &event, &term, &early, &t));
        } else {
            if ((rc = set_inputs(&R, row)) != 0) return rc;
            CALL(DoStep(R.c, t, Ts, fmi3True, &event, &term, &early, &t));
            if ((rc = record(&R, k * Ts)) != 0) return rc;
        }
    }
    CALL(Terminate(R.c));
    FreeInstance(R.c);
    fclose(R.out);
    free(rows);
    return 0;
}
