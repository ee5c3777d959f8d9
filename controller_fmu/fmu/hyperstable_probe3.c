/*
 * hyperstable_probe3.c -- run one FMI 3.0 co-simulation FMU the way a non-Python host
 * does, for `hyperstable validate`: dlopen the binary (RTLD_LOCAL),
 * fmi3InstantiateCoSimulation with the resource path, initialise, one sample, terminate,
 * free.  Unclocked (CLOCK_VR = 0): one fmi3DoStep of H.  Clocked (CLOCK_VR > 0, the
 * FMU's input clock): eventModeUsed = true; in the Event Mode after initialisation
 * fmi3SetClock and fmi3UpdateDiscreteStates (the tick at the start time), then
 * fmi3EnterStepMode and one fmi3DoStep of H.  Messages of the FMU go to stdout, one a line.
 *
 *   hyperstable_probe3 LIB RESOURCE_DIR TOKEN H CLOCK_VR
 *
 * Exit status: 0 every call succeeded, 2 usage, 3 the library cannot be loaded or
 * lacks an FMI function, 4 fmi3InstantiateCoSimulation returned NULL, 5 a call failed.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi3Functions.h"

#define CALLS(X) X(InstantiateCoSimulation) X(EnterInitializationMode) X(ExitInitializationMode) X(SetClock) \
    X(UpdateDiscreteStates) X(EnterStepMode) X(DoStep) X(Terminate) X(FreeInstance)
#define DECLARE(F) static fmi3##F##TYPE *F;
CALLS(DECLARE)

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env; (void)category;
    printf("status %d: %s\n", (int)status, message);
}

static int run(fmi3Instance c, double h, fmi3ValueReference clock) {
    fmi3Boolean b1, b2, b3, b4;
    fmi3Float64 t;
    fmi3Clock on = fmi3ClockActive;
    if (EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning) return printf("fmi3EnterInitializationMode failed\n"), 5;
    if (ExitInitializationMode(c) > fmi3Warning) return printf("fmi3ExitInitializationMode failed\n"), 5;
    if (clock) {
        if (SetClock(c, &clock, 1, &on) > fmi3Warning) return printf("fmi3SetClock failed\n"), 5;
        if (UpdateDiscreteStates(c, &b1, &b2, &b3, &b4, &b1, &t) > fmi3Warning) return printf("fmi3UpdateDiscreteStates failed\n"), 5;
        if (EnterStepMode(c) > fmi3Warning) return printf("fmi3EnterStepMode failed\n"), 5;
    }
    if (DoStep(c, 0.0, h, fmi3True, &b1, &b2, &b3, &t) > fmi3Warning) return printf("fmi3DoStep failed\n"), 5;
    if (Terminate(c) > fmi3Warning) return printf("fmi3Terminate failed\n"), 5;
    return 0;
}

int main(int argc, char **argv) {
    void *lib;
    fmi3Instance c;
    fmi3ValueReference clock;
    int rc;
    if (argc != 6) { fprintf(stderr, "usage: hyperstable_probe3 LIB RESOURCE_DIR TOKEN H CLOCK_VR\n"); return 2; }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("cannot load the binary: %s\n", dlerror()); return 3; }
#define LOOKUP(F) F = (fmi3##F##TYPE *)dlsym(lib, "fmi3" #F); \
    if (!F) { printf("the binary lacks fmi3" #F "\n"); return 3; }
    CALLS(LOOKUP)
    clock = (fmi3ValueReference)strtoul(argv[5], NULL, 10);
    c = InstantiateCoSimulation("probe", argv[3], argv[2], fmi3False, fmi3False, clock ? fmi3True : fmi3False,
                                fmi3False, NULL, 0, NULL, logger, NULL);
    if (!c) { printf("fmi3InstantiateCoSimulation returned NULL\n"); return 4; }
    rc = run(c, atof(argv[4]), clock);
    FreeInstance(c);
    return rc;
}
