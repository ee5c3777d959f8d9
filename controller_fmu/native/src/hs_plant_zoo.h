/*
 * hs_plant_zoo.h -- the plant zoo of issue 14 (plants.ZOO) behind hs_plants.c, in C99.
 *
 * Internal to the library.  hs_plants.c keeps the one plant block, the registry
 * (hs_plant_table.h, generated from plants/plants.toml: the zoo's plants are the
 * entries from HS_PLANT_ZOO_FIRST on), the checks of Ts and of the parameter ranges,
 * the input check, the non-finite output check and the commit of a transition; this
 * file gives, for each zoo plant (named by its registry index, HS_PLANT_<NAME>), its
 * initial state and its transition.  A zoo plant's state beyond the histories of
 * plants.base.Plant (y(t), y(t-1), u(t-1)) lives in HS_ZOO_WORDS 64-bit words of the
 * block, numbers only.  No global state, no heap use.
 */
#ifndef HS_PLANT_ZOO_H
#define HS_PLANT_ZOO_H

#include <stddef.h>
#include <stdint.h>

#include "hs_plants.h"

#ifdef __cplusplus
extern "C" {
#endif

/* 64-bit words of extra state a zoo plant may keep in the block */
#define HS_ZOO_WORDS 8

/* The initial state of zoo plant `plant` (a registry index) with parameters p (already in their ranges):
 * y(t) into y0 and y(t-1) into y1 (n_y values each, zero on entry), the extra words
 * (zero on entry).  HS_FAIL with a message for a parameter the ranges cannot
 * express (the noisy plant's seed must be a whole number). */
int hs_zoo_init(int plant, const double *p, double *y0, double *y1, uint64_t *extra, char *msg, size_t len);

/* One transition of zoo plant `plant`: the new output y(t+1) into y from y(t) (yt), y(t-1)
 * (yt1), u(t-1) (ut1), the input u(t) (finite), the step dt in seconds (continuous
 * plants; discrete ones ignore it) and k, the transitions done so far.  extra is
 * updated in place: the caller passes a copy and commits it with y.  HS_FAIL with a
 * message for a bad dt. */
int hs_zoo_step(int plant, const double *p, long long k, const double *yt, const double *yt1, const double *ut1,
                const double *u, double dt, double *y, uint64_t *extra, char *msg, size_t len);

/* Check the extra words of a block of zoo plant `plant` (a deserialised FMU state). */
int hs_zoo_validate(int plant, const double *p, const uint64_t *extra, char *msg, size_t len);

#ifdef __cplusplus
}
#endif

#endif /* HS_PLANT_ZOO_H */
