/*
 * hyperstable_probe.c -- run one FMU the way a non-Python host does, for
 * `hyperstable validate`: dlopen the binary (RTLD_LOCAL), fmi2Instantiate with the
 * resource URI, set up, initialise, one fmi2DoStep of h, terminate, free.  Run in an
 * empty environment (env -i), it shows what the FMU needs that a plain C host does
 * not give it.  Messages of the FMU go to stdout, one a line.
 *
 *   hyperstable_probe LIB URI GUID H
 *
 * Exit status: 0 every call succeeded, 2 usage, 3 the library cannot be loaded or
 * lacks an FMI function, 4 fmi2Instantiate returned NULL, 5 a call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env; (void)name; (void)category;
    va_list ap;
    va_start(ap, message);
    printf("status %d: ", (int)status);
    vprintf(message, ap);
    printf("\n");
    va_end(ap);
}

int main(int argc, char **argv)
{
    if (argc != 5) { fprintf(stderr, "usage: hyperstable_probe LIB URI GUID H\n"); return 2; }
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("cannot load the binary: %s\n", dlerror()); return 3; }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_ = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    fmi2TerminateTYPE *term = (fmi2TerminateTYPE *)dlsym(h, "fmi2Terminate");
    fmi2FreeInstanceTYPE *freei = (fmi2FreeInstanceTYPE *)dlsym(h, "fmi2FreeInstance");
    if (!inst || !setup || !enter || !exit_ || !step || !term || !freei) {
        printf("the binary lacks an FMI 2.0 co-simulation function\n");
        return 3;
    }
    static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = inst("probe", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2False);
    if (!c) { printf("fmi2Instantiate returned NULL\n"); return 4; }
    double dt = atof(argv[4]);
    int rc = 0;
    if (setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) { printf("fmi2SetupExperiment failed\n"); rc = 5; }
    else if (enter(c) > fmi2Warning) { printf("fmi2EnterInitializationMode failed\n"); rc = 5; }
    else if (exit_(c) > fmi2Warning) { printf("fmi2ExitInitializationMode failed\n"); rc = 5; }
    else if (step(c, 0.0, dt, fmi2True) > fmi2Warning) { printf("fmi2DoStep failed\n"); rc = 5; }
    else if (term(c) > fmi2Warning) { printf("fmi2Terminate failed\n"); rc = 5; }
    freei(c);
    return rc;
}
