/*
 * hs_plant_zoo2.c -- the zoo plants of issue 21 in C99 (see hs_plant_zoo2.h): the classes
 * outside the controller's assumptions.
 *
 * As in hs_plant_zoo.c, each model repeats the operations of its Python module in the
 * same order, so that the two agree to rounding (tests/test_native_zoo.py asks for
 * 1e-12).  y(t) is the newest output, u(t) the input being applied, k the transitions
 * done so far:
 *
 *   dead_time         plants/dead_time.py         y(t+1) = a y(t) + b u(t+1-d), d = 1 .. 8
 *   inverse_response  plants/inverse_response.py  y = x2 - x1, two opposing first-order paths
 *   three_lags        plants/three_lags.py        K / (1 + s tau)^3 under a zero-order hold, exact
 *   zones3            plants/zones3.py            y(t+1) = diag(a) y(t) + B u(t), B ill-conditioned
 *   integrating       plants/integrating.py       y(t+1) = y(t) + b (u(t) - q)
 *   load_step         plants/load_step.py         y(t+1) = a y(t) + b (u(t) - L(k)), L switched
 *   gain_jumps        plants/gain_jumps.py        y(t+1) = a y(t) + b(k) u(t), b switched
 *
 * Extra words (doubles): dead_time u(t-2) .. u(t-7); inverse_response x1, x2;
 * three_lags x1, x2, x3.
 */
#include "hs_plant_zoo2.h"

#include <math.h>
#include <string.h>

#include "hs_plant_zoo.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: the same roundings as Python */
#endif

#define DT(name) HS_P_dead_time_##name
#define IR(name) HS_P_inverse_response_##name
#define TL(name) HS_P_three_lags_##name
#define LS(name) HS_P_load_step_##name
#define GJ(name) HS_P_gain_jumps_##name
#define DT_WORDS 6   /* u(t-2) .. u(t-7): a dead time of up to 8 samples */

/* compile-time check: the dead time's input history fits the block's extra words */
typedef char dead_time_fits[DT_WORDS <= HS_ZOO_WORDS ? 1 : -1];

/* plants.base.odd_period: floor(k / period) is odd */
static int odd_period(long long k, double period) { return fmod(floor((double)k / period), 2.0) == 1.0; }

/* the extra words as doubles and back (the block keeps them as 64-bit words) */
static void get_words(const uint64_t *extra, double *x, int n) { memcpy(x, extra, (size_t)n * sizeof *x); }
static void put_words(uint64_t *extra, const double *x, int n) { memcpy(extra, x, (size_t)n * sizeof *x); }

/* Extra doubles a plant of this file keeps (all finite in a valid block). */
static int extra_doubles(int plant) {
    switch (plant) {
    case HS_PLANT_DEAD_TIME: return DT_WORDS;
    case HS_PLANT_INVERSE_RESPONSE: return 2;
    case HS_PLANT_THREE_LAGS: return 3;
    default: return 0;
    }
}

int hs_zoo2_init(int plant, const double *p, uint64_t *extra, char *msg, size_t len) {
    (void)extra;   /* zero on entry: every plant starts at rest */
    if (plant == HS_PLANT_DEAD_TIME && p[DT(delay)] != floor(p[DT(delay)])) {
        /* plants.base.check_whole */
        char v[40];
        hs_repr_double(v, sizeof v, p[DT(delay)]);
        hs_put(msg, len, "DeadTimeParams.delay = %s is not a whole number; allowed: 1, 2, ..., 8", v);
        return HS_FAIL;
    }
    return HS_OK;
}

int hs_zoo2_step(int plant, const double *p, long long k, const double *yt, const double *ut1, const double *u,
                 double *y, uint64_t *extra, char *msg, size_t len) {
    double x[HS_ZOO_WORDS];
    int n = extra_doubles(plant), j;
    get_words(extra, x, n);
    switch (plant) {
    case HS_PLANT_DEAD_TIME: {
        /* u(t+1-d): u(t) for d = 1, u(t-1) for d = 2, else the history u(t-2) .. u(t-7) */
        int d = (int)p[DT(delay)];
        double ud = d == 1 ? u[0] : (d == 2 ? ut1[0] : x[d - 3]);
        y[0] = p[DT(a)] * yt[0] + p[DT(b)] * ud;
        for (j = DT_WORDS - 1; j > 0; --j) x[j] = x[j - 1];
        x[0] = ut1[0];
        break;
    }
    case HS_PLANT_INVERSE_RESPONSE:
        /* x1 fast and opposing, x2 slow: y = x2 - x1 */
        x[0] = p[IR(p1)] * x[0] + p[IR(k1)] * u[0];
        x[1] = p[IR(p2)] * x[1] + p[IR(k2)] * u[0];
        y[0] = x[1] - x[0];
        break;
    case HS_PLANT_THREE_LAGS: {
        /* x(t+1) = v + g (I + c N + c^2 N^2 / 2)(x(t) - v), v = K u(t), c = 1 / tau, g = exp(-c) */
        double c = 1.0 / p[TL(tau)], g = exp(-c), v = p[TL(K)] * u[0];
        double d1 = x[0] - v, d2 = x[1] - v, d3 = x[2] - v;
        x[0] = v + g * d1;
        x[1] = v + g * (d2 + c * d1);
        x[2] = v + g * (d3 + c * d2 + c * c / 2.0 * d1);
        y[0] = x[2];
        break;
    }
    case HS_PLANT_ZONES3:
        /* a1 a2 a3, then B row by row */
        for (j = 0; j < 3; ++j)
            y[j] = p[j] * yt[j] + p[3 + 3 * j] * u[0] + p[4 + 3 * j] * u[1] + p[5 + 3 * j] * u[2];
        break;
    case HS_PLANT_INTEGRATING:
        y[0] = yt[0] + p[0] * (u[0] - p[1]);
        break;
    case HS_PLANT_LOAD_STEP: {
        double load = odd_period(k, p[LS(period)]) ? p[LS(load)] : 0.0;   /* L(t-1), t - 1 = k */
        y[0] = p[LS(a)] * yt[0] + p[LS(b)] * (u[0] - load);
        break;
    }
    case HS_PLANT_GAIN_JUMPS: {
        double b = odd_period(k, p[GJ(period)]) ? p[GJ(b_lo)] : p[GJ(b_hi)];   /* b(t-1), t - 1 = k */
        y[0] = p[GJ(a)] * yt[0] + b * u[0];
        break;
    }
    default:
        hs_put(msg, len, "hs_zoo2_step: zoo plant %d is unknown", plant);
        return HS_FAIL;
    }
    put_words(extra, x, n);   /* a copy: hs_plants.c commits it only with a finite y */
    return HS_OK;
}

int hs_zoo2_validate(int plant, const double *p, const uint64_t *extra, char *msg, size_t len) {
    double x[HS_ZOO_WORDS];
    int n = extra_doubles(plant), j;
    if (plant == HS_PLANT_DEAD_TIME && p[DT(delay)] != floor(p[DT(delay)])) {
        hs_put(msg, len, "plant state: the dead-time plant's delay is not a whole number");
        return HS_FAIL;
    }
    get_words(extra, x, n);
    for (j = 0; j < n; ++j)
        if (!isfinite(x[j])) {
            hs_put(msg, len, "plant state: the %s plant's state holds a non-finite value", hs_plant_at(plant)->name);
            return HS_FAIL;
        }
    return HS_OK;
}
