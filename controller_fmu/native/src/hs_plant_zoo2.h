/*
 * hs_plant_zoo2.h -- the zoo plants of issue 21 (plants.ZOO from dead_time on), in C99.
 *
 * Internal to the library, behind hs_plant_zoo.h: hs_plant_zoo.c hands every zoo
 * plant from HS_PLANT_ZOO2_FIRST on to these functions, which have its contract
 * (the initial state, one transition on a copy of the extra words, the check of the
 * extra words of a deserialised block).  No global state, no heap use.
 */
#ifndef HS_PLANT_ZOO2_H
#define HS_PLANT_ZOO2_H

#include <stddef.h>
#include <stdint.h>

#include "hs_plant_table.h"

#ifdef __cplusplus
extern "C" {
#endif

/* the first plant of this file in the registry (plants.toml's order) */
#define HS_PLANT_ZOO2_FIRST HS_PLANT_DEAD_TIME

int hs_zoo2_init(int plant, const double *p, uint64_t *extra, char *msg, size_t len);
int hs_zoo2_step(int plant, const double *p, long long k, const double *yt, const double *ut1, const double *u,
                 double *y, uint64_t *extra, char *msg, size_t len);
int hs_zoo2_validate(int plant, const double *p, const uint64_t *extra, char *msg, size_t len);

#ifdef __cplusplus
}
#endif

#endif /* HS_PLANT_ZOO2_H */
