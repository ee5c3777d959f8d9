/*
 * A plain C FMI 2.0 co-simulation host for the tests: no Python anywhere in it.
 *
 * It loads the controller FMU and the plant FMU as FMI Library does (dlopen with
 * RTLD_LOCAL), runs the FMI 2.0 CS call sequence for both, closes the loop in
 * Gauss-Seidel order (controller on y(t), then the plant on u(t)) with the
 * reference read from a CSV file, and writes one CSV row of u and y per sample.
 *
 *   host CONFIG REF_CSV OUT_CSV
 *
 * CONFIG holds, one per line: for each FMU (controller first, then plant)
 *   library path, resource URI, GUID, instance name,
 * then the value references: r[1..n] y[1..n] u[1..n] of the controller,
 * u[1..n] y[1..n] of the plant, after a first line with n and the steps.
 * Exit status: 0 done, 2 usage, 3 instantiation failed, 4 an FMI call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    void *lib;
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

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list ap;
    va_start(ap, message);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "", (int)status, category ? category : "");
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

static int load(Fmu *f, const char *path)
{
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); return 0; }
#define SYM(field, name) if (!(*(void **)&f->field = dlsym(f->lib, name))) { fprintf(stderr, "missing %s\n", name); return 0; }
    SYM(instantiate, "fmi2Instantiate");
    SYM(freeInstance, "fmi2FreeInstance");
    SYM(setupExperiment, "fmi2SetupExperiment");
    SYM(enterInit, "fmi2EnterInitializationMode");
    SYM(exitInit, "fmi2ExitInitializationMode");
    SYM(terminate, "fmi2Terminate");
    SYM(setReal, "fmi2SetReal");
    SYM(getReal, "fmi2GetReal");
    SYM(doStep, "fmi2DoStep");
    return 1;
}

#define CHECK(call, what) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) { \
    fprintf(stderr, "%s failed with status %d at step %d\n", what, (int)s_, k); rc = 4; goto done; } } while (0)

int main(int argc, char **argv)
{
    if (argc != 4) { fprintf(stderr, "usage: host CONFIG REF_CSV OUT_CSV\n"); return 2; }
    FILE *cfg = fopen(argv[1], "r");
    if (!cfg) { perror(argv[1]); return 2; }
    int n = 0, steps = 0;
    char lib[2][4096], uri[2][4096], guid[2][256], name[2][256];
    if (fscanf(cfg, "%d %d", &n, &steps) != 2 || n < 1 || n > 16) return 2;
    for (int i = 0; i < 2; i++)
        if (fscanf(cfg, "%4095s %4095s %255s %255s", lib[i], uri[i], guid[i], name[i]) != 4) return 2;
    fmi2ValueReference cr[16], cy[16], cu[16], pu[16], py[16];
    for (int i = 0; i < n; i++) if (fscanf(cfg, "%u", &cr[i]) != 1) return 2;
    for (int i = 0; i < n; i++) if (fscanf(cfg, "%u", &cy[i]) != 1) return 2;
    for (int i = 0; i < n; i++) if (fscanf(cfg, "%u", &cu[i]) != 1) return 2;
    for (int i = 0; i < n; i++) if (fscanf(cfg, "%u", &pu[i]) != 1) return 2;
    for (int i = 0; i < n; i++) if (fscanf(cfg, "%u", &py[i]) != 1) return 2;
    fclose(cfg);

    double *ref = calloc((size_t)steps * n, sizeof(double));
    FILE *rf = fopen(argv[2], "r");
    if (!rf || !ref) return 2;
    for (int k = 0; k < steps; k++)
        for (int i = 0; i < n; i++)
            if (fscanf(rf, " %lf%*[,]", &ref[k * n + i]) != 1) { fprintf(stderr, "bad reference csv\n"); return 2; }
    fclose(rf);

    Fmu f[2];
    memset(f, 0, sizeof f);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    int rc = 0, k = -1;
    for (int i = 0; i < 2; i++) {
        if (!load(&f[i], lib[i])) return 3;
        f[i].c = f[i].instantiate(name[i], fmi2CoSimulation, guid[i], uri[i], &cb, fmi2False, fmi2False);
        if (!f[i].c) { fprintf(stderr, "fmi2Instantiate of %s returned NULL\n", name[i]); return 3; }
    }
    for (int i = 0; i < 2; i++) {
        CHECK(f[i].setupExperiment(f[i].c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
        CHECK(f[i].enterInit(f[i].c), "fmi2EnterInitializationMode");
        CHECK(f[i].exitInit(f[i].c), "fmi2ExitInitializationMode");
    }
    FILE *out = fopen(argv[3], "w");
    if (!out) { perror(argv[3]); rc = 2; goto done; }
    fprintf(out, "k");
    for (int i = 0; i < n; i++) fprintf(out, ",u[%d]", i + 1);
    for (int i = 0; i < n; i++) fprintf(out, ",y[%d]", i + 1);
    fprintf(out, "\n");
    double y[16], u[16];
    for (k = 0; k < steps; k++) {
        double t = (double)k;
        CHECK(f[1].getReal(f[1].c, py, n, y), "plant fmi2GetReal");
        CHECK(f[0].setReal(f[0].c, cr, n, &ref[k * n]), "controller fmi2SetReal r");
        CHECK(f[0].setReal(f[0].c, cy, n, y), "controller fmi2SetReal y");
        CHECK(f[0].doStep(f[0].c, t, 1.0, fmi2True), "controller fmi2DoStep");
        CHECK(f[0].getReal(f[0].c, cu, n, u), "controller fmi2GetReal");
        CHECK(f[1].setReal(f[1].c, pu, n, u), "plant fmi2SetReal");
        CHECK(f[1].doStep(f[1].c, t, 1.0, fmi2True), "plant fmi2DoStep");
        fprintf(out, "%d", k);
        for (int i = 0; i < n; i++) fprintf(out, ",%.17g", u[i]);
        for (int i = 0; i < n; i++) fprintf(out, ",%.17g", y[i]);
        fprintf(out, "\n");
    }
    fclose(out);
    for (int i = 0; i < 2; i++) CHECK(f[i].terminate(f[i].c), "fmi2Terminate");
done:
    for (int i = 0; i < 2; i++) {
        if (f[i].c) f[i].freeInstance(f[i].c);
        if (f[i].lib) dlclose(f[i].lib);
    }
    free(ref);
    return rc;
}
