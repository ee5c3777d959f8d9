/*
 * host_faults.c -- a plain C FMI 2.0 host for the fault cases that need one:
 * several threads, NULL arguments, call sequences.  No Python in it: a python
 * backend FMU starts Python itself.
 *
 *   host_faults threads  LIB URI GUID NTHREADS   each thread makes its first fmi2Instantiate at once,
 *                                                  then initialises, steps 5 times and frees
 *   host_faults nulls    LIB URI GUID             NULL component / pointers / resource location
 *   host_faults sequence LIB URI GUID             calls out of order, terminate twice, reset, free early
 *
 * Every check that fails prints "FAIL <what>: got <status>" to stdout; the exit status
 * is 0 when every check passed, 1 when one failed, 2 for usage, 3 when the library
 * cannot be loaded.  A crash is a signal (the test sees a negative return code).
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* the FMI functions the cases call, once: declared as p_<name> below and looked up in load() */
#define FMI_FUNCTIONS(F)                                                                                  \
    F(fmi2Instantiate) F(fmi2FreeInstance) F(fmi2SetupExperiment) F(fmi2EnterInitializationMode)          \
    F(fmi2ExitInitializationMode) F(fmi2Terminate) F(fmi2Reset) F(fmi2SetReal) F(fmi2GetReal)               \
    F(fmi2GetInteger) F(fmi2GetBoolean) F(fmi2SetInteger) F(fmi2SetBoolean) F(fmi2DoStep)                   \
    F(fmi2GetFMUstate) F(fmi2SetFMUstate) F(fmi2FreeFMUstate) F(fmi2SerializedFMUstateSize)                \
    F(fmi2SerializeFMUstate) F(fmi2DeSerializeFMUstate) F(fmi2GetStatus) F(fmi2GetRealStatus)              \
    F(fmi2GetBooleanStatus) F(fmi2GetIntegerStatus) F(fmi2GetStringStatus) F(fmi2SetDebugLogging)          \
    F(fmi2GetString) F(fmi2SetString) F(fmi2CancelStep)

#define DECLARE(name) static name##TYPE *p_##name;
FMI_FUNCTIONS(DECLARE)
#undef DECLARE

static const char *g_uri, *g_guid;
static int g_failures = 0;
static pthread_mutex_t g_out = PTHREAD_MUTEX_INITIALIZER;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, message);
    pthread_mutex_lock(&g_out);
    fprintf(stderr, "[%s] %d %s: ", name ? name : "", (int)status, category ? category : "");
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    pthread_mutex_unlock(&g_out);
    va_end(ap);
}

static const fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};

static void expect(int ok, const char *what, int got)
{
    if (ok) return;
    pthread_mutex_lock(&g_out);
    printf("FAIL %s: got %d\n", what, got);
    g_failures++;
    pthread_mutex_unlock(&g_out);
}
#define EXPECT_STATUS(call, want) do { int s_ = (int)(call); expect(s_ == (want), #call, s_); } while (0)

static int load(const char *path)
{
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); return 0; }
#define LOOK_UP(name) if (!(*(void **)&p_##name = dlsym(h, #name))) { fprintf(stderr, "missing " #name "\n"); return 0; }
    FMI_FUNCTIONS(LOOK_UP)
#undef LOOK_UP
    return 1;
}

static fmi2Component instantiate(const char *name)
{
    return p_fmi2Instantiate(name, fmi2CoSimulation, g_guid, g_uri, &CB, fmi2False, fmi2False);
}

/* ---- threads ---------------------------------------------------------------------------- */
static pthread_barrier_t g_barrier;

static void *worker(void *arg)
{
    char name[32];
    snprintf(name, sizeof name, "thread%ld", (long)(size_t)arg);
    pthread_barrier_wait(&g_barrier);
    fmi2Component c = instantiate(name);
    expect(c != NULL, "fmi2Instantiate in a thread", 0);
    if (!c) return NULL;
    EXPECT_STATUS(p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2ExitInitializationMode(c), fmi2OK);
    for (int k = 0; k < 5; k++) EXPECT_STATUS(p_fmi2DoStep(c, (double)k, 1.0, fmi2True), fmi2OK);
    EXPECT_STATUS(p_fmi2Terminate(c), fmi2OK);
    p_fmi2FreeInstance(c);
    return NULL;
}

static int run_threads(int n)
{
    pthread_t t[64];
    if (n < 1 || n > 64) return 2;
    pthread_barrier_init(&g_barrier, NULL, (unsigned)n);
    for (int i = 0; i < n; i++) pthread_create(&t[i], NULL, worker, (void *)(size_t)i);
    for (int i = 0; i < n; i++) pthread_join(t[i], NULL);
    return g_failures ? 1 : 0;
}

/* ---- NULL arguments ----------------------------------------------------------------------- */
static int run_nulls(void)
{
    fmi2ValueReference vr[1] = {0};
    fmi2Real r[1];
    fmi2Integer i[1];
    fmi2Boolean b[1];
    fmi2Status st;
    fmi2FMUstate s = NULL;
    size_t size = 0;
    /* a NULL or empty resource location, NULL callbacks, a NULL GUID: no instance */
    expect(p_fmi2Instantiate("nores", fmi2CoSimulation, g_guid, NULL, &CB, 0, 0) == NULL,
           "fmi2Instantiate with a NULL fmuResourceLocation returns NULL", 0);
    expect(p_fmi2Instantiate("emptyres", fmi2CoSimulation, g_guid, "", &CB, 0, 0) == NULL,
           "fmi2Instantiate with an empty fmuResourceLocation returns NULL", 0);
    expect(p_fmi2Instantiate("nocb", fmi2CoSimulation, g_guid, g_uri, NULL, 0, 0) == NULL,
           "fmi2Instantiate with NULL callbacks returns NULL", 0);
    expect(p_fmi2Instantiate("noguid", fmi2CoSimulation, NULL, g_uri, &CB, 0, 0) == NULL,
           "fmi2Instantiate with a NULL GUID returns NULL", 0);
    expect(p_fmi2Instantiate("me", fmi2ModelExchange, g_guid, g_uri, &CB, 0, 0) == NULL,
           "fmi2Instantiate as model exchange returns NULL", 0);
    /* a NULL component: fmi2Error, never a crash */
    EXPECT_STATUS(p_fmi2SetupExperiment(NULL, 0, 0.0, 0.0, 0, 0.0), fmi2Error);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2ExitInitializationMode(NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2DoStep(NULL, 0.0, 1.0, fmi2True), fmi2Error);
    EXPECT_STATUS(p_fmi2GetReal(NULL, vr, 1, r), fmi2Error);
    EXPECT_STATUS(p_fmi2SetReal(NULL, vr, 1, r), fmi2Error);
    EXPECT_STATUS(p_fmi2GetInteger(NULL, vr, 1, i), fmi2Error);
    EXPECT_STATUS(p_fmi2GetBoolean(NULL, vr, 1, b), fmi2Error);
    EXPECT_STATUS(p_fmi2Terminate(NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2Reset(NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2GetFMUstate(NULL, &s), fmi2Error);
    EXPECT_STATUS(p_fmi2SetFMUstate(NULL, s), fmi2Error);
    EXPECT_STATUS(p_fmi2GetRealStatus(NULL, fmi2LastSuccessfulTime, r), fmi2Error);
    EXPECT_STATUS(p_fmi2GetBooleanStatus(NULL, fmi2Terminated, b), fmi2Error);
    EXPECT_STATUS(p_fmi2SetDebugLogging(NULL, fmi2True, 0, NULL), fmi2Error);
    p_fmi2FreeInstance(NULL);
    /* a valid instance and NULL pointers */
    fmi2Component c = instantiate("nulls");
    expect(c != NULL, "fmi2Instantiate", 0);
    if (!c) return 1;
    EXPECT_STATUS(p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2ExitInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2GetReal(c, NULL, 1, r), fmi2Error);
    EXPECT_STATUS(p_fmi2GetReal(c, vr, 1, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2SetReal(c, NULL, 1, r), fmi2Error);
    EXPECT_STATUS(p_fmi2SetReal(c, vr, 1, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2GetInteger(c, NULL, 1, i), fmi2Error);
    EXPECT_STATUS(p_fmi2SetBoolean(c, vr, 1, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2GetReal(c, NULL, 0, NULL), fmi2OK);          /* nothing asked: nothing read */
    EXPECT_STATUS(p_fmi2GetFMUstate(c, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2SetFMUstate(c, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2SerializedFMUstateSize(c, NULL, &size), fmi2Error);
    EXPECT_STATUS(p_fmi2DeSerializeFMUstate(c, NULL, 10, &s), fmi2Error);
    EXPECT_STATUS(p_fmi2GetRealStatus(c, fmi2LastSuccessfulTime, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2GetBooleanStatus(c, fmi2Terminated, NULL), fmi2Error);
    st = p_fmi2GetFMUstate(c, &s);
    expect(st == fmi2OK && s != NULL, "fmi2GetFMUstate", st);
    EXPECT_STATUS(p_fmi2SerializedFMUstateSize(c, s, NULL), fmi2Error);
    EXPECT_STATUS(p_fmi2SerializeFMUstate(c, s, NULL, 100), fmi2Error);
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, &s), fmi2OK);
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, NULL), fmi2OK);            /* nothing to free */
    /* still usable after all that */
    EXPECT_STATUS(p_fmi2DoStep(c, 0.0, 1.0, fmi2True), fmi2OK);
    EXPECT_STATUS(p_fmi2Terminate(c), fmi2OK);
    p_fmi2FreeInstance(c);
    return g_failures ? 1 : 0;
}

/* ---- call sequences ------------------------------------------------------------------------- */
static int run_sequence(void)
{
    fmi2Real t = -1.0;
    fmi2Boolean b = 7;
    /* instantiate and free at once; twice */
    for (int k = 0; k < 2; k++) {
        fmi2Component c = instantiate("brief");
        expect(c != NULL, "fmi2Instantiate then free", 0);
        if (c) p_fmi2FreeInstance(c);
    }
    fmi2Component c = instantiate("seq");
    expect(c != NULL, "fmi2Instantiate", 0);
    if (!c) return 1;
    EXPECT_STATUS(p_fmi2DoStep(c, 0.0, 1.0, fmi2True), fmi2Error);               /* before initialisation */
    EXPECT_STATUS(p_fmi2ExitInitializationMode(c), fmi2Error);                  /* not in initialisation mode */
    EXPECT_STATUS(p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(c), fmi2Error);                 /* twice */
    EXPECT_STATUS(p_fmi2DoStep(c, 0.0, 1.0, fmi2True), fmi2Error);               /* in initialisation mode */
    EXPECT_STATUS(p_fmi2ExitInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2DoStep(c, 0.0, 1.0, fmi2True), fmi2OK);
    EXPECT_STATUS(p_fmi2DoStep(c, 0.5, 1.0, fmi2True), fmi2Error);               /* not the end of the last step */
    EXPECT_STATUS(p_fmi2DoStep(c, 1.0, 0.0, fmi2True), fmi2Error);               /* h = 0 */
    EXPECT_STATUS(p_fmi2DoStep(c, 1.0, 1e300, fmi2True), fmi2Error);             /* bounded work */
    EXPECT_STATUS(p_fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &t), fmi2OK);
    expect(t == 1.0, "fmi2LastSuccessfulTime == 1 after the refused steps", (int)t);
    EXPECT_STATUS(p_fmi2GetBooleanStatus(c, fmi2Terminated, &b), fmi2OK);
    expect(b == fmi2False, "fmi2Terminated is false", b);
    EXPECT_STATUS(p_fmi2Terminate(c), fmi2OK);
    EXPECT_STATUS(p_fmi2Terminate(c), fmi2Error);                               /* twice */
    EXPECT_STATUS(p_fmi2DoStep(c, 1.0, 1.0, fmi2True), fmi2Error);               /* after terminate */
    EXPECT_STATUS(p_fmi2Reset(c), fmi2OK);
    EXPECT_STATUS(p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
    EXPECT_STATUS(p_fmi2EnterInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2ExitInitializationMode(c), fmi2OK);
    EXPECT_STATUS(p_fmi2DoStep(c, 0.0, 1.0, fmi2True), fmi2OK);                  /* usable again after reset */
    p_fmi2FreeInstance(c);                                                     /* free without terminate */
    return g_failures ? 1 : 0;
}

int main(int argc, char **argv)
{
    if (argc < 5) { fprintf(stderr, "usage: host_faults MODE LIB URI GUID [N]\n"); return 2; }
    if (!load(argv[2])) return 3;
    g_uri = argv[3];
    g_guid = argv[4];
    if (!strcmp(argv[1], "threads")) return run_threads(argc > 5 ? atoi(argv[5]) : 8);
    if (!strcmp(argv[1], "nulls")) return run_nulls();
    if (!strcmp(argv[1], "sequence")) return run_sequence();
    return 2;
}
