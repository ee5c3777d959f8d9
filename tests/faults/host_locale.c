/*
 * host_locale.c -- a C host that sets a locale first, as GUI tools on German or French
 * desktops do (setlocale(LC_ALL, "")), then runs a native controller FMU and a plant FMU
 * in a closed loop (Gauss-Seidel: controller on y(t), plant on u(t)), and refuses one
 * parameter to see how the FMU prints a number in a message.
 *
 *   host_locale LOCALE CLIB CURI CGUID PLIB PURI PGUID VRS
 *
 * LOCALE is handed to setlocale(LC_ALL, .) ("" = from the environment); VRS is the
 * comma-separated value references r1,r2,y1,y2,u1,u2 (controller), u1,u2,y1,y2 (plant),
 * forgetting (controller).  The host itself reads and writes no floating-point text: the
 * reference is computed from integers, the values are printed as the hex of their bits.
 *
 * Output lines: "locale NAME", "point TEXT" (printf("%.1f", 1.5) in the host: "1,5"
 * shows that the locale took effect), "step K U1 U2 Y1 Y2", "log STATUS MESSAGE" for the
 * messages of status >= fmi2Warning, "FAIL ..." for a failed call.  Exit 0 when every call
 * returned what was expected.
 */
#include <locale.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
#define OPEN(path) ((void *)LoadLibraryA(path))
#define SYM(h, name) ((void *)GetProcAddress((HMODULE)(h), name))
#else
#include <dlfcn.h>
#define OPEN(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYM(h, name) dlsym(h, name)
#endif

#include "fmi2Functions.h"

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
} api;

static int g_fail = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env; (void)name; (void)category;
    if (status >= fmi2Warning) printf("log %d %s\n", (int)status, message);   /* the FMU doubled each '%' */
}

static const fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};

static int load(const char *path, api *a)
{
    void *h = OPEN(path);
    if (!h) { printf("FAIL cannot load %s\n", path); return 0; }
    a->instantiate = (fmi2InstantiateTYPE *)SYM(h, "fmi2Instantiate");
    a->free_instance = (fmi2FreeInstanceTYPE *)SYM(h, "fmi2FreeInstance");
    a->setup = (fmi2SetupExperimentTYPE *)SYM(h, "fmi2SetupExperiment");
    a->enter = (fmi2EnterInitializationModeTYPE *)SYM(h, "fmi2EnterInitializationMode");
    a->exit_init = (fmi2ExitInitializationModeTYPE *)SYM(h, "fmi2ExitInitializationMode");
    a->set_real = (fmi2SetRealTYPE *)SYM(h, "fmi2SetReal");
    a->get_real = (fmi2GetRealTYPE *)SYM(h, "fmi2GetReal");
    a->do_step = (fmi2DoStepTYPE *)SYM(h, "fmi2DoStep");
    a->terminate = (fmi2TerminateTYPE *)SYM(h, "fmi2Terminate");
    return a->instantiate && a->free_instance && a->setup && a->enter && a->exit_init && a->set_real
           && a->get_real && a->do_step && a->terminate;
}

static void check(int ok, const char *what)
{
    if (!ok) { printf("FAIL %s\n", what); g_fail = 1; }
}

static fmi2Component start(const api *a, const char *name, const char *uri, const char *guid)
{
    fmi2Component c = a->instantiate(name, fmi2CoSimulation, guid, uri, &CB, fmi2False, fmi2True);
    check(c != NULL, "fmi2Instantiate");
    if (!c) return NULL;
    check(a->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK, "fmi2SetupExperiment");
    check(a->enter(c) == fmi2OK, "fmi2EnterInitializationMode");
    return c;
}

static unsigned long long bits(double x)
{
    uint64_t b;
    memcpy(&b, &x, 8);
    return (unsigned long long)b;
}

int main(int argc, char **argv)
{
    api ca, pa;
    fmi2ValueReference v[11];
    fmi2Component c, p, bad;
    const char *got;
    char point[16], *s;
    int i, k;
    if (argc != 9) { fprintf(stderr, "usage: host_locale LOCALE CLIB CURI CGUID PLIB PURI PGUID VRS\n"); return 2; }
    got = setlocale(LC_ALL, argv[1]);
    printf("locale %s\n", got ? got : "(refused)");
    snprintf(point, sizeof point, "%.1f", 1.5);
    printf("point %s\n", point);
    for (i = 0, s = argv[8]; i < 11; i++) { v[i] = (fmi2ValueReference)strtoul(s, &s, 10); if (*s) s++; }
    if (!load(argv[2], &ca) || !load(argv[5], &pa)) return 3;
    c = start(&ca, "controller", argv[3], argv[4]);
    p = start(&pa, "plant", argv[6], argv[7]);
    if (!c || !p) return 1;
    check(ca.exit_init(c) == fmi2OK, "controller fmi2ExitInitializationMode");
    check(pa.exit_init(p) == fmi2OK, "plant fmi2ExitInitializationMode");
    for (k = 0; k < 200 && !g_fail; k++) {
        /* square waves from integers: r1 in {0.5, 0.8}, r2 in {0.4, 0.2} */
        fmi2Real r[2] = {(k / 50) % 2 ? 0.8 : 0.5, (k / 30) % 2 ? 0.2 : 0.4}, y[2], u[2];
        check(pa.get_real(p, &v[8], 2, y) == fmi2OK, "plant fmi2GetReal y");
        check(ca.set_real(c, &v[0], 2, r) == fmi2OK, "controller fmi2SetReal r");
        check(ca.set_real(c, &v[2], 2, y) == fmi2OK, "controller fmi2SetReal y");
        check(ca.do_step(c, (double)k, 1.0, fmi2True) == fmi2OK, "controller fmi2DoStep");
        check(ca.get_real(c, &v[4], 2, u) == fmi2OK, "controller fmi2GetReal u");
        check(pa.set_real(p, &v[6], 2, u) == fmi2OK, "plant fmi2SetReal u");
        check(pa.do_step(p, (double)k, 1.0, fmi2True) == fmi2OK, "plant fmi2DoStep");
        printf("step %d %016llx %016llx %016llx %016llx\n", k, bits(u[0]), bits(u[1]), bits(y[0]), bits(y[1]));
    }
    ca.terminate(c); ca.free_instance(c);
    pa.terminate(p); pa.free_instance(p);
    /* a parameter out of range: the FMU's message prints the number and the range */
    bad = start(&ca, "bad", argv[3], argv[4]);
    if (bad) {
        fmi2Real forgetting = 0.25;      /* allowed: [0.5, 1] */
        check(ca.set_real(bad, &v[10], 1, &forgetting) == fmi2OK, "fmi2SetReal forgetting");
        check(ca.exit_init(bad) == fmi2Error, "fmi2ExitInitializationMode refuses forgetting = 0.25");
        ca.free_instance(bad);
    }
    return g_fail;
}
