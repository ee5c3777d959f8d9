/*
 * fmi2_cosim.h -- what the two files of the generic FMI 2.0 layer (fmi2_cosim.c, the
 * functions; fmi2_state.c, the FMU state) share beyond the model interface
 * hs_model.h: the masks of the states a function may be called in and the checks
 * every function begins with.
 */
#ifndef FMI2_COSIM_H
#define FMI2_COSIM_H

#include "hs_model.h"

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | ST_ERROR)
#define ST_RUN (ST_STEP_COMPLETE | ST_STEP_FAILED)

#define MASK_SetDebugLogging ST_ANY
#define MASK_SetupExperiment ST_INSTANTIATED
#define MASK_EnterInitializationMode ST_INSTANTIATED
#define MASK_ExitInitializationMode ST_INIT
#define MASK_Terminate ST_RUN
#define MASK_Reset ST_ANY
#define MASK_Get (ST_INIT | ST_RUN | ST_TERMINATED | ST_ERROR)
#define MASK_Set (ST_INSTANTIATED | ST_INIT | ST_RUN)
#define MASK_GetFMUstate (ST_INSTANTIATED | ST_INIT | ST_RUN | ST_TERMINATED)
#define MASK_SetFMUstate ST_ANY
#define MASK_FreeFMUstate ST_ANY
#define MASK_Serialize ST_ANY
#define MASK_DoStep ST_RUN
#define MASK_GetStatus (ST_RUN | ST_TERMINATED)

/* 1 when S is in one of the states of mask, else 0 with the call-sequence error logged. */
int hs_allowed(Instance *S, int mask, const char *fn);

/* Free the FMU states the importer left (at fmi2FreeInstance). */
void hs_free_states(Instance *S);

#define BEGIN(F, MASK) \
    Instance *S = (Instance *)c; \
    if (!S) return fmi2Error; \
    if (!hs_allowed(S, MASK, F)) return fmi2Error

#define NOT_NULL(F, p) \
    do { if (!(p)) { hs_log(S, fmi2Error, "%s: argument %s must not be NULL", F, #p); return fmi2Error; } } while (0)

#endif /* FMI2_COSIM_H */
