/*
 * A plain C FMI 2.0 co-simulation host for the native FMUs: no Python, no FMI
 * library, for Linux (dlopen) and Windows (LoadLibrary; run under wine here).
 *
 * It loads a controller FMU's binary, runs the FMI 2.0 CS call sequence and closes
 * the loop, in Gauss-Seidel order (the controller on y(t), then the plant on u(t)),
 * either with a plant FMU or with the host's own plant
 *
 *     y_i(t+1) = 0.6 y_i(t) + 0.1 y_{i+1 mod n}(t) + 0.5 u_i(t),   y(0) = 0,
 *
 * and writes one CSV row of u and y per sample.
 *
 *   host_native run CONFIG REF_CSV OUT_CSV
 *       one closed-loop run.
 *   host_native threads CONFIG REF_CSV N_THREADS
 *       N_THREADS threads load the library and call their first fmi2Instantiate at
 *       the same moment (a barrier), then each runs the loop with the host's plant;
 *       all runs must give the same u bit for bit.  Prints one line per thread.
 *
 * CONFIG, whitespace separated:
 *   n steps plant_fmu Ts            plant_fmu: 0 the host's plant, 1 a plant FMU
 *   library resource_uri guid       the controller
 *   [library resource_uri guid]     the plant, when plant_fmu = 1
 *   r[1..n] y[1..n] u[1..n]         value references of the controller
 *   [u[1..n] y[1..n]]               value references of the plant, when plant_fmu = 1
 * REF_CSV: steps rows of n comma-separated reference values.
 * Exit status: 0 done, 2 usage or input files, 3 loading or instantiation failed,
 * 4 an FMI call failed, 5 the threads disagree.
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE lib_t;
#define LIB_OPEN(p) LoadLibraryA(p)
#define LIB_SYM(l, n) ((void *)GetProcAddress((l), (n)))
#define LIB_CLOSE(l) FreeLibrary(l)
#else
#include <dlfcn.h>
#include <pthread.h>
typedef void *lib_t;
#define LIB_OPEN(p) dlopen((p), RTLD_NOW | RTLD_LOCAL)
#define LIB_SYM(l, n) dlsym((l), (n))
#define LIB_CLOSE(l) dlclose(l)
#endif

#include "fmi2Functions.h"

#define MAXN 16

typedef struct {
    lib_t lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInit;
    fmi2ExitInitializationModeTYPE *exitInit;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
} Fmu;

typedef struct {
    int n, steps, plant_fmu;
    double Ts;
    char lib[2][4096], uri[2][4096], guid[2][256];
    fmi2ValueReference cr[MAXN], cy[MAXN], cu[MAXN], pu[MAXN], py[MAXN];
    double *ref;
} Config;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    va_start(ap, message);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "", (int)status, category ? category : "");
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static int load(Fmu *f, const char *path) {
    memset(f, 0, sizeof *f);
    f->lib = LIB_OPEN(path);
    if (!f->lib) {
        fprintf(stderr, "cannot load %s\n", path);
        return 0;
    }
#define SYM(field, name)                                                        \
    if (!(*(void **)&f->field = LIB_SYM(f->lib, name))) {                       \
        fprintf(stderr, "%s does not export %s\n", path, name);                 \
        return 0;                                                               \
    }
    SYM(instantiate, "fmi2Instantiate");
    SYM(freeInstance, "fmi2FreeInstance");
    SYM(setupExperiment, "fmi2SetupExperiment");
    SYM(enterInit, "fmi2EnterInitializationMode");
    SYM(exitInit, "fmi2ExitInitializationMode");
    SYM(terminate, "fmi2Terminate");
    SYM(setReal, "fmi2SetReal");
    SYM(getReal, "fmi2GetReal");
    SYM(doStep, "fmi2DoStep");
#undef SYM
    return 1;
}

static int read_vrs(FILE *f, fmi2ValueReference *vr, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (fscanf(f, "%u", &vr[i]) != 1) return 0;
    return 1;
}

static int read_config(Config *c, const char *path, const char *ref_csv) {
    FILE *f = fopen(path, "r"), *rf;
    int i, k, nf;
    if (!f) { perror(path); return 0; }
    if (fscanf(f, "%d %d %d %lf", &c->n, &c->steps, &c->plant_fmu, &c->Ts) != 4 || c->n < 1 ||
        c->n > MAXN || c->steps < 1 || !(c->Ts > 0)) {
        fprintf(stderr, "%s: bad first line\n", path);
        fclose(f);
        return 0;
    }
    nf = c->plant_fmu ? 2 : 1;
    for (i = 0; i < nf; i++)
        if (fscanf(f, "%4095s %4095s %255s", c->lib[i], c->uri[i], c->guid[i]) != 3) {
            fprintf(stderr, "%s: bad FMU line %d\n", path, i + 1);
            fclose(f);
            return 0;
        }
    if (!read_vrs(f, c->cr, c->n) || !read_vrs(f, c->cy, c->n) || !read_vrs(f, c->cu, c->n) ||
        (c->plant_fmu && (!read_vrs(f, c->pu, c->n) || !read_vrs(f, c->py, c->n)))) {
        fprintf(stderr, "%s: bad value references\n", path);
        fclose(f);
        return 0;
    }
    fclose(f);
    c->ref = (double *)calloc((size_t)c->steps * (size_t)c->n, sizeof(double));
    rf = fopen(ref_csv, "r");
    if (!rf || !c->ref) { perror(ref_csv); return 0; }
    for (k = 0; k < c->steps; k++)
        for (i = 0; i < c->n; i++)
            if (fscanf(rf, " %lf%*[,]", &c->ref[k * c->n + i]) != 1) {
                fprintf(stderr, "%s: bad reference at row %d\n", ref_csv, k + 1);
                fclose(rf);
                return 0;
            }
    fclose(rf);
    return 1;
}

/* The host's own plant: y_i(t+1) = 0.6 y_i(t) + 0.1 y_{i+1 mod n}(t) + 0.5 u_i(t). */
static void host_plant(int n, double *y, const double *u) {
    double yn[MAXN];
    int i;
    for (i = 0; i < n; i++) yn[i] = 0.6 * y[i] + 0.1 * y[(i + 1) % n] + 0.5 * u[i];
    memcpy(y, yn, (size_t)n * sizeof(double));
}

#define CHECK(call, what)                                                                       \
    do {                                                                                        \
        fmi2Status s_ = (call);                                                                 \
        if (s_ > fmi2Warning) {                                                                 \
            fprintf(stderr, "%s failed with status %d at sample %d\n", what, (int)s_, k);       \
            rc = 4;                                                                             \
            goto done;                                                                          \
        }                                                                                       \
    } while (0)

static int init_fmu(Fmu *f, const char *name, const Config *c, int i, const fmi2CallbackFunctions *cb) {
    f->c = f->instantiate(name, fmi2CoSimulation, c->guid[i], c->uri[i], cb, fmi2False, fmi2False);
    if (!f->c) {
        fprintf(stderr, "fmi2Instantiate of %s returned NULL\n", name);
        return 3;
    }
    if (f->setupExperiment(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        f->enterInit(f->c) > fmi2Warning || f->exitInit(f->c) > fmi2Warning) {
        fprintf(stderr, "initialisation of %s failed\n", name);
        return 4;
    }
    return 0;
}

/* The closed loop after instantiation; u rows into U (steps x n) and y rows into Y. */
static int loop(const Config *c, Fmu *ctrl, Fmu *plant, double *U, double *Y) {
    int n = c->n, k = -1, rc = 0, i;
    double y[MAXN], u[MAXN];
    for (i = 0; i < n; i++) y[i] = 0.0;
    for (k = 0; k < c->steps; k++) {
        double t = k * c->Ts;
        if (plant) CHECK(plant->getReal(plant->c, c->py, (size_t)n, y), "plant fmi2GetReal");
        CHECK(ctrl->setReal(ctrl->c, c->cr, (size_t)n, &c->ref[k * n]), "controller fmi2SetReal r");
        CHECK(ctrl->setReal(ctrl->c, c->cy, (size_t)n, y), "controller fmi2SetReal y");
        CHECK(ctrl->doStep(ctrl->c, t, c->Ts, fmi2True), "controller fmi2DoStep");
        CHECK(ctrl->getReal(ctrl->c, c->cu, (size_t)n, u), "controller fmi2GetReal u");
        memcpy(&U[k * n], u, (size_t)n * sizeof(double));
        memcpy(&Y[k * n], y, (size_t)n * sizeof(double));
        if (plant) {
            CHECK(plant->setReal(plant->c, c->pu, (size_t)n, u), "plant fmi2SetReal");
            CHECK(plant->doStep(plant->c, t, c->Ts, fmi2True), "plant fmi2DoStep");
        } else {
            host_plant(n, y, u);
        }
    }
    CHECK(ctrl->terminate(ctrl->c), "controller fmi2Terminate");
    if (plant) CHECK(plant->terminate(plant->c), "plant fmi2Terminate");
done:
    return rc;
}

static int run(const Config *c, const char *out_csv) {
    Fmu f[2];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int rc = 0, i, k, nf = c->plant_fmu ? 2 : 1;
    const char *names[2] = {"controller", "plant"};
    double *U = (double *)calloc((size_t)c->steps * (size_t)c->n, sizeof(double));
    double *Y = (double *)calloc((size_t)c->steps * (size_t)c->n, sizeof(double));
    FILE *out;
    memset(f, 0, sizeof f);
    if (!U || !Y) return 2;
    for (i = 0; i < nf && rc == 0; i++) {
        if (!load(&f[i], c->lib[i])) { rc = 3; break; }
        rc = init_fmu(&f[i], names[i], c, i, &cb);
    }
    if (rc == 0) rc = loop(c, &f[0], c->plant_fmu ? &f[1] : NULL, U, Y);
    for (i = 0; i < nf; i++) {
        if (f[i].c) f[i].freeInstance(f[i].c);
        if (f[i].lib) LIB_CLOSE(f[i].lib);
    }
    if (rc == 0) {
        out = fopen(out_csv, "w");
        if (!out) { perror(out_csv); rc = 2; }
        else {
            fprintf(out, "k");
            for (i = 0; i < c->n; i++) fprintf(out, ",u[%d]", i + 1);
            for (i = 0; i < c->n; i++) fprintf(out, ",y[%d]", i + 1);
            fprintf(out, "\n");
            for (k = 0; k < c->steps; k++) {
                fprintf(out, "%d", k);
                for (i = 0; i < c->n; i++) fprintf(out, ",%.17g", U[k * c->n + i]);
                for (i = 0; i < c->n; i++) fprintf(out, ",%.17g", Y[k * c->n + i]);
                fprintf(out, "\n");
            }
            fclose(out);
        }
    }
    free(U);
    free(Y);
    return rc;
}

/* ------------------------------------------------------------- threads */

typedef struct {
    const Config *c;
    int index, rc;
    double *U, *Y;
} Job;

static int n_threads, arrived;
#ifdef _WIN32
static volatile LONG win_arrived;
static void barrier(void) {
    InterlockedIncrement(&win_arrived);
    while (win_arrived < n_threads) Sleep(0);
}
#else
static pthread_mutex_t mutex = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cond = PTHREAD_COND_INITIALIZER;
static void barrier(void) {
    pthread_mutex_lock(&mutex);
    if (++arrived == n_threads) pthread_cond_broadcast(&cond);
    while (arrived < n_threads) pthread_cond_wait(&cond, &mutex);
    pthread_mutex_unlock(&mutex);
}
#endif

static void job_run(Job *j) {
    Fmu f;
    char name[64];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int ok = load(&f, j->c->lib[0]);
    sprintf(name, "controller_%d", j->index);
    barrier();   /* every thread calls its first fmi2Instantiate now */
    if (!ok) { j->rc = 3; return; }
    j->rc = init_fmu(&f, name, j->c, 0, &cb);
    if (j->rc == 0) j->rc = loop(j->c, &f, NULL, j->U, j->Y);
    if (f.c) f.freeInstance(f.c);
    LIB_CLOSE(f.lib);
}

#ifdef _WIN32
static DWORD WINAPI thread_main(LPVOID p) { job_run((Job *)p); return 0; }
#else
static void *thread_main(void *p) { job_run((Job *)p); return NULL; }
#endif

static int threads(const Config *c, int nt) {
    Job jobs[64];
    int i, rc = 0;
    size_t cells = (size_t)c->steps * (size_t)c->n;
#ifdef _WIN32
    HANDLE th[64];
#else
    pthread_t th[64];
#endif
    if (nt < 1 || nt > 64) return 2;
    n_threads = nt;
    arrived = 0;
    for (i = 0; i < nt; i++) {
        jobs[i].c = c;
        jobs[i].index = i;
        jobs[i].rc = -1;
        jobs[i].U = (double *)calloc(cells, sizeof(double));
        jobs[i].Y = (double *)calloc(cells, sizeof(double));
        if (!jobs[i].U || !jobs[i].Y) return 2;
    }
    for (i = 0; i < nt; i++) {
#ifdef _WIN32
        th[i] = CreateThread(NULL, 0, thread_main, &jobs[i], 0, NULL);
        if (!th[i]) return 2;
#else
        if (pthread_create(&th[i], NULL, thread_main, &jobs[i]) != 0) return 2;
#endif
    }
    for (i = 0; i < nt; i++) {
#ifdef _WIN32
        WaitForSingleObject(th[i], INFINITE);
        CloseHandle(th[i]);
#else
        pthread_join(th[i], NULL);
#endif
    }
    for (i = 0; i < nt; i++) {
        int same = memcmp(jobs[i].U, jobs[0].U, cells * sizeof(double)) == 0;
        printf("thread %d: rc %d, u(%d) = %.17g, %s\n", i, jobs[i].rc, c->steps,
               jobs[i].U[cells - 1], same ? "same u as thread 0" : "DIFFERENT u");
        if (jobs[i].rc != 0) rc = jobs[i].rc;
        else if (!same && rc == 0) rc = 5;
    }
    for (i = 0; i < nt; i++) {
        free(jobs[i].U);
        free(jobs[i].Y);
    }
    return rc;
}

int main(int argc, char **argv) {
    Config c;
    int rc;
    memset(&c, 0, sizeof c);
    if (argc != 5 || (strcmp(argv[1], "run") != 0 && strcmp(argv[1], "threads") != 0)) {
        fprintf(stderr, "usage: host_native run CONFIG REF_CSV OUT_CSV\n"
                        "       host_native threads CONFIG REF_CSV N_THREADS\n");
        return 2;
    }
    if (!read_config(&c, argv[2], argv[3])) return 2;
    rc = strcmp(argv[1], "run") == 0 ? run(&c, argv[4]) : threads(&c, atoi(argv[4]));
    free(c.ref);
    return rc;
}
