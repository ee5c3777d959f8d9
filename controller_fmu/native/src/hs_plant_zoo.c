/*
 * hs_plant_zoo.c -- the plant zoo of issue 14 (plants.ZOO) in C99 (see hs_plant_zoo.h).
 *
 * Each model is written with the operations of its Python module in the same order,
 * so that the two agree to rounding (tests/test_native_zoo.py asks for 1e-12 over
 * long runs with random inputs).  The equations are those of the module docstrings;
 * below, y(t) is the newest output, u(t) the input being applied:
 *
 *   resonant       plants/resonant.py       y(t+1) = a1 y(t) + a2 y(t-1) + b0 u(t) + b1 u(t-1)
 *   real_poles     plants/real_poles.py     y(t+1) = (p1 + p2) y(t) - p1 p2 y(t-1) + b0 u(t) + b1 u(t-1)
 *   lead_zero      plants/lead_zero.py      y(t+1) = a y(t) + b0 u(t) + b1 u(t-1)
 *   input_coupled  plants/input_coupled.py  y(t+1) = diag(a) y(t) + B u(t)
 *   tanh_actuator  plants/tanh_actuator.py  y(t+1) = a y(t) + k tanh(u(t) / s)
 *   nonmonotone    plants/nonmonotone.py    y(t+1) = a y(t) + c1 u(t) + c2 sin u(t)
 *   unstable1      plants/unstable1.py      y(t+1) = a y(t) + c sin y(t) + b u(t)
 *   unstable2      plants/unstable2.py      y(t+1) = (p1 + p2) y(t) - p1 p2 y(t-1) + b u(t)
 *   drifting_gain  plants/drifting_gain.py  a, b vary with the sample count k
 *   noisy          plants/noisy.py          y = x + sigma w, w by Box-Muller from PCG64
 *   heater         plants/heater.py         exact solution of tau dT/dt = -(T - T_amb) + K sat(u)
 *   weak_actuator  plants/weak_actuator.py  y(t+1) = a y(t) + b u(t)
 *
 * and, from HS_PLANT_ZOO2_FIRST on, the plants of issue 21 (hs_plant_zoo2.c).
 *
 * The libm functions (sin, cos, tanh, exp, log, sqrt) are those Python's math module
 * calls, so on one platform both sides round alike.
 */
#include "hs_plant_zoo.h"

#include <math.h>
#include <string.h>

#include "hs_plant_table.h"
#include "hs_plant_zoo2.h"
#include "hs_rng.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: the same roundings as Python */
#endif

#define PI 3.141592653589793 /* math.pi, the double nearest pi */

/* ------------------------------------------------------------ noisy */

/* The noisy plant's extra state: x(t) and numpy's PCG64 (plants/noisy.py). */
typedef struct {
    double x;
    hs_pcg64 g;
} noisy_state;

/* compile-time check: the state fits the block's extra words */
typedef char noisy_state_fits[sizeof(noisy_state) <= HS_ZOO_WORDS * sizeof(uint64_t) ? 1 : -1];

#define NO(name) HS_P_noisy_##name

/* plants.noisy.box_muller: w = sqrt(-2 ln(1 - r1)) cos(2 pi r2), standard normal */
static double box_muller(double r1, double r2) { return sqrt(-2.0 * log(1.0 - r1)) * cos(2.0 * PI * r2); }

/* ------------------------------------------------------------ init */

int hs_zoo_init(int plant, const double *p, double *y0, double *y1, uint64_t *extra, char *msg, size_t len) {
    if (plant >= HS_PLANT_ZOO2_FIRST) return hs_zoo2_init(plant, p, extra, msg, len);
    if (plant == HS_PLANT_NOISY) {
        /* np.random.default_rng(int(seed)), x = 0; the seed must be whole */
        noisy_state s;
        if (p[NO(seed)] != floor(p[NO(seed)])) {
            char v[40];
            hs_repr_double(v, sizeof v, p[NO(seed)]);
            hs_put(msg, len, "NoisyParams.seed = %s is not a whole number; allowed: 0, 1, 2, ...", v);
            return HS_FAIL;
        }
        memset(&s, 0, sizeof s);
        s.x = 0.0;
        hs_pcg64_seed(&s.g, (unsigned long long)p[NO(seed)]);   /* 0 <= seed <= 1e15 */
        memcpy(extra, &s, sizeof s);
    } else if (plant == HS_PLANT_HEATER) {
        /* it starts at the ambient temperature: y(t) = y(t-1) = T_amb */
        y0[0] = y1[0] = p[2];
    }
    return HS_OK;
}

/* ------------------------------------------------------------ step */

int hs_zoo_step(int plant, const double *p, long long k, const double *yt, const double *yt1, const double *ut1,
                const double *u, double dt, double *y, uint64_t *extra, char *msg, size_t len) {
    if (plant >= HS_PLANT_ZOO2_FIRST) return hs_zoo2_step(plant, p, k, yt, ut1, u, y, extra, msg, len);
    switch (plant) {
    case HS_PLANT_RESONANT: {
        /* poles rho e^{+-j w}: a1 = 2 rho cos w, a2 = -rho^2 */
        double a1 = 2.0 * p[0] * cos(p[1]), a2 = -p[0] * p[0];
        y[0] = a1 * yt[0] + a2 * yt1[0] + p[2] * u[0] + p[3] * ut1[0];
        break;
    }
    case HS_PLANT_REAL_POLES:
        /* (1 - p1 q^-1)(1 - p2 q^-1) y = (b0 + b1 q^-1) u q^-1 */
        y[0] = (p[0] + p[1]) * yt[0] - p[0] * p[1] * yt1[0] + p[2] * u[0] + p[3] * ut1[0];
        break;
    case HS_PLANT_LEAD_ZERO:
        y[0] = p[0] * yt[0] + p[1] * u[0] + p[2] * ut1[0];
        break;
    case HS_PLANT_INPUT_COUPLED:
        /* a1 a2 b11 b12 b21 b22: each input drives both outputs in the same sample */
        y[0] = p[0] * yt[0] + p[2] * u[0] + p[3] * u[1];
        y[1] = p[1] * yt[1] + p[4] * u[0] + p[5] * u[1];
        break;
    case HS_PLANT_TANH_ACTUATOR:
        /* Hammerstein: the static actuator k tanh(u / s) before the first-order lag */
        y[0] = p[0] * yt[0] + p[1] * tanh(u[0] / p[2]);
        break;
    case HS_PLANT_NONMONOTONE:
        /* actuator g(u) = c1 u + c2 sin u, slope c1 + c2 cos u changes sign */
        y[0] = p[0] * yt[0] + p[1] * u[0] + p[2] * sin(u[0]);
        break;
    case HS_PLANT_UNSTABLE1:
        y[0] = p[0] * yt[0] + p[1] * sin(yt[0]) + p[2] * u[0];
        break;
    case HS_PLANT_UNSTABLE2:
        y[0] = (p[0] + p[1]) * yt[0] - p[0] * p[1] * yt1[0] + p[2] * u[0];
        break;
    case HS_PLANT_DRIFTING_GAIN: {
        /* a(t) = a0 + a1 sin(2 pi t / T), b(t) = b0 + b1 cos(2 pi t / T) at t - 1 = k */
        double w = 2.0 * PI * (double)k / p[4];
        double a = p[0] + p[1] * sin(w), b = p[2] + p[3] * cos(w);
        y[0] = a * yt[0] + b * u[0];
        break;
    }
    case HS_PLANT_NOISY: {
        /* x(t) = a x(t-1) + b u(t-1), y(t) = x(t) + sigma w(t); w from two random() draws */
        noisy_state s;
        double r1, r2;
        memcpy(&s, extra, sizeof s);
        s.x = p[NO(a)] * s.x + p[NO(b)] * u[0];
        r1 = hs_pcg64_double(&s.g);
        r2 = hs_pcg64_double(&s.g);
        y[0] = s.x + p[NO(sigma)] * box_muller(r1, r2);
        memcpy(extra, &s, sizeof s);   /* a copy: hs_plants.c commits it only with a finite y */
        break;
    }
    case HS_PLANT_HEATER: {
        /* T(t + dt) = T_inf + (T(t) - T_inf) exp(-dt / tau), T_inf = T_amb + K sat(u) */
        double v = 0.0 > u[0] ? 0.0 : u[0], T_inf;   /* min(max(u, 0), u_max) as Python's */
        if (!(isfinite(dt) && dt > 0)) {
            char s[40];
            hs_repr_double(s, sizeof s, dt);
            hs_put(msg, len, "dt = %s is out of range; allowed: (0, inf) seconds", s);
            return HS_FAIL;
        }
        v = p[3] < v ? p[3] : v;
        T_inf = p[2] + p[1] * v;
        y[0] = T_inf + (yt[0] - T_inf) * exp(-dt / p[0]);
        break;
    }
    case HS_PLANT_WEAK_ACTUATOR:
        y[0] = p[0] * yt[0] + p[1] * u[0];
        break;
    default:
        hs_put(msg, len, "hs_zoo_step: zoo plant %d is unknown", plant);
        return HS_FAIL;
    }
    return HS_OK;
}

/* ------------------------------------------------------------ validation */

int hs_zoo_validate(int plant, const double *p, const uint64_t *extra, char *msg, size_t len) {
    if (plant < HS_PLANT_ZOO_FIRST || plant >= HS_PLANT_COUNT) {
        hs_put(msg, len, "plant state: zoo plant %d is unknown", plant);
        return HS_FAIL;
    }
    if (plant >= HS_PLANT_ZOO2_FIRST) return hs_zoo2_validate(plant, p, extra, msg, len);
    if (plant == HS_PLANT_NOISY) {
        noisy_state s;
        memcpy(&s, extra, sizeof s);
        if (p[NO(seed)] != floor(p[NO(seed)])) {
            hs_put(msg, len, "plant state: the noisy plant's seed is not a whole number");
            return HS_FAIL;
        }
        if (!isfinite(s.x)) {
            hs_put(msg, len, "plant state: the noisy plant's x is not finite");
            return HS_FAIL;
        }
        if ((s.g.inc_lo & 1u) == 0) {   /* PCG64's increment is odd */
            hs_put(msg, len, "plant state: the noisy plant's generator has an even increment");
            return HS_FAIL;
        }
    }
    return HS_OK;
}
