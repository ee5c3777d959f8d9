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
 * The libm functions (sin, cos, tanh, exp, log, sqrt) are those Python's math module
 * calls, so on one platform both sides round alike.
 */
#include "hs_plant_zoo.h"

#include <math.h>
#include <string.h>

#include "hs_rng.h"

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: the same roundings as Python */
#endif

#define INF HUGE_VAL
#define PI 3.141592653589793 /* math.pi, the double nearest pi */
#define N_OF(a) ((int)(sizeof(a) / sizeof((a)[0])))


/* ------------------------------------------------------------- registry */

/* Parameters in the order of the dataclass fields; ranges from the field metadata. */
static const char *const RES_NAMES[] = {"rho", "w", "b0", "b1"};
static const double RES_LOW[] = {0.0, 0.0, -INF, -INF};
static const double RES_HIGH[] = {0.999, PI, INF, INF};
static const double RES_DEF[] = {0.9, 0.3, 0.1, 0.05};

static const char *const RP_NAMES[] = {"p1", "p2", "b0", "b1"};
static const double RP_LOW[] = {-0.999, -0.999, -INF, -INF};
static const double RP_HIGH[] = {0.999, 0.999, INF, INF};
static const double RP_DEF[] = {0.9, 0.6, 0.05, 0.03};

static const char *const LZ_NAMES[] = {"a", "b0", "b1"};
static const double LZ_DEF[] = {0.8, 0.6, -0.4};

static const char *const IC_NAMES[] = {"a1", "a2", "b11", "b12", "b21", "b22"};
static const double IC_DEF[] = {0.7, 0.5, 0.5, 0.25, 0.2, 0.6};

static const char *const TA_NAMES[] = {"a", "k", "s"};
static const double TA_LOW[] = {-INF, -INF, 1e-9};
static const double TA_DEF[] = {0.6, 1.0, 2.0};

static const char *const NM_NAMES[] = {"a", "c1", "c2"};
static const double NM_DEF[] = {0.5, 0.5, 0.6};

static const char *const U1_NAMES[] = {"a", "c", "b"};
static const double U1_DEF[] = {1.15, 0.1, 0.5};

static const char *const U2_NAMES[] = {"p1", "p2", "b"};
static const double U2_DEF[] = {1.05, 0.5, 0.4};

static const char *const DG_NAMES[] = {"a0", "a1", "b0", "b1", "T"};
static const double DG_LOW[] = {-INF, -INF, -INF, -INF, 1.0};
static const double DG_DEF[] = {0.6, 0.25, 0.6, 0.4, 1000.0};

static const char *const NO_NAMES[] = {"a", "b", "sigma", "seed"};
static const double NO_LOW[] = {-INF, -INF, 0.0, 0.0};
static const double NO_HIGH[] = {INF, INF, INF, 1e15};
static const double NO_DEF[] = {0.7, 0.5, 0.05, 0.0};

static const char *const HT_NAMES[] = {"tau", "K", "T_amb", "u_max"};
static const double HT_LOW[] = {1e-6, 0.0, -INF, 0.0};
static const double HT_DEF[] = {12.0, 0.8, 20.0, 100.0};

static const char *const WA_NAMES[] = {"a", "b"};
static const double WA_DEF[] = {0.6, 0.08};

enum { Z_RESONANT, Z_REAL_POLES, Z_LEAD_ZERO, Z_INPUT_COUPLED, Z_TANH, Z_NONMONOTONE, Z_UNSTABLE1,
       Z_UNSTABLE2, Z_DRIFTING, Z_NOISY, Z_HEATER, Z_WEAK, Z_COUNT };

/* a table entry; the class is "<stem>Plant", its parameters "<stem>Params"; LO and HI are the
 * bounds: P##_LOW and P##_HIGH, or hs_unbounded_low/high where the parameters have none */
#define ENTRY(name, nu, ny, disc, P, LO, HI, stem) \
    {name, nu, ny, disc, N_OF(P##_NAMES), P##_NAMES, LO, HI, P##_DEF, stem "Plant", stem "Params"}

/* in the order of plants.ZOO */
static const hs_plant_info ZOO[Z_COUNT] = {
    ENTRY("resonant", 1, 1, 1, RES, RES_LOW, RES_HIGH, "Resonant"),
    ENTRY("real_poles", 1, 1, 1, RP, RP_LOW, RP_HIGH, "RealPoles"),
    ENTRY("lead_zero", 1, 1, 1, LZ, hs_unbounded_low, hs_unbounded_high, "LeadZero"),
    ENTRY("input_coupled", 2, 2, 1, IC, hs_unbounded_low, hs_unbounded_high, "InputCoupled"),
    ENTRY("tanh_actuator", 1, 1, 1, TA, TA_LOW, hs_unbounded_high, "TanhActuator"),
    ENTRY("nonmonotone", 1, 1, 1, NM, hs_unbounded_low, hs_unbounded_high, "NonMonotone"),
    ENTRY("unstable1", 1, 1, 1, U1, hs_unbounded_low, hs_unbounded_high, "Unstable1"),
    ENTRY("unstable2", 1, 1, 1, U2, hs_unbounded_low, hs_unbounded_high, "Unstable2"),
    ENTRY("drifting_gain", 1, 1, 1, DG, DG_LOW, hs_unbounded_high, "DriftingGain"),
    ENTRY("noisy", 1, 1, 1, NO, NO_LOW, NO_HIGH, "Noisy"),
    ENTRY("heater", 1, 1, 0, HT, HT_LOW, hs_unbounded_high, "Heater"),
    ENTRY("weak_actuator", 1, 1, 1, WA, hs_unbounded_low, hs_unbounded_high, "WeakActuator"),
};

int hs_zoo_count(void) { return Z_COUNT; }

const hs_plant_info *hs_zoo_at(int z) { return z >= 0 && z < Z_COUNT ? &ZOO[z] : NULL; }

/* ------------------------------------------------------------ noisy */

/* The noisy plant's extra state: x(t) and numpy's PCG64 (plants/noisy.py). */
typedef struct {
    double x;
    hs_pcg64 g;
} noisy_state;

/* compile-time check: the state fits the block's extra words */
typedef char noisy_state_fits[sizeof(noisy_state) <= HS_ZOO_WORDS * sizeof(uint64_t) ? 1 : -1];

enum { NO_a, NO_b, NO_sigma, NO_seed };

/* plants.noisy.box_muller: w = sqrt(-2 ln(1 - r1)) cos(2 pi r2), standard normal */
static double box_muller(double r1, double r2) { return sqrt(-2.0 * log(1.0 - r1)) * cos(2.0 * PI * r2); }

/* ------------------------------------------------------------ init */

int hs_zoo_init(int z, const double *p, double *y0, double *y1, uint64_t *extra, char *msg, size_t len) {
    if (z == Z_NOISY) {
        /* np.random.default_rng(int(seed)), x = 0; the seed must be whole */
        noisy_state s;
        if (p[NO_seed] != floor(p[NO_seed])) {
            char v[40];
            hs_repr_double(v, sizeof v, p[NO_seed]);
            hs_put(msg, len, "NoisyParams.seed = %s is not a whole number; allowed: 0, 1, 2, ...", v);
            return HS_FAIL;
        }
        memset(&s, 0, sizeof s);
        s.x = 0.0;
        hs_pcg64_seed(&s.g, (unsigned long long)p[NO_seed]);   /* 0 <= seed <= 1e15 */
        memcpy(extra, &s, sizeof s);
    } else if (z == Z_HEATER) {
        /* it starts at the ambient temperature: y(t) = y(t-1) = T_amb */
        y0[0] = y1[0] = p[2];
    }
    return HS_OK;
}

/* ------------------------------------------------------------ step */

int hs_zoo_step(int z, const double *p, long long k, const double *yt, const double *yt1, const double *ut1,
                const double *u, double dt, double *y, uint64_t *extra, char *msg, size_t len) {
    switch (z) {
    case Z_RESONANT: {
        /* poles rho e^{+-j w}: a1 = 2 rho cos w, a2 = -rho^2 */
        double a1 = 2.0 * p[0] * cos(p[1]), a2 = -p[0] * p[0];
        y[0] = a1 * yt[0] + a2 * yt1[0] + p[2] * u[0] + p[3] * ut1[0];
        break;
    }
    case Z_REAL_POLES:
        /* (1 - p1 q^-1)(1 - p2 q^-1) y = (b0 + b1 q^-1) u q^-1 */
        y[0] = (p[0] + p[1]) * yt[0] - p[0] * p[1] * yt1[0] + p[2] * u[0] + p[3] * ut1[0];
        break;
    case Z_LEAD_ZERO:
        y[0] = p[0] * yt[0] + p[1] * u[0] + p[2] * ut1[0];
        break;
    case Z_INPUT_COUPLED:
        /* a1 a2 b11 b12 b21 b22: each input drives both outputs in the same sample */
        y[0] = p[0] * yt[0] + p[2] * u[0] + p[3] * u[1];
        y[1] = p[1] * yt[1] + p[4] * u[0] + p[5] * u[1];
        break;
    case Z_TANH:
        /* Hammerstein: the static actuator k tanh(u / s) before the first-order lag */
        y[0] = p[0] * yt[0] + p[1] * tanh(u[0] / p[2]);
        break;
    case Z_NONMONOTONE:
        /* actuator g(u) = c1 u + c2 sin u, slope c1 + c2 cos u changes sign */
        y[0] = p[0] * yt[0] + p[1] * u[0] + p[2] * sin(u[0]);
        break;
    case Z_UNSTABLE1:
        y[0] = p[0] * yt[0] + p[1] * sin(yt[0]) + p[2] * u[0];
        break;
    case Z_UNSTABLE2:
        y[0] = (p[0] + p[1]) * yt[0] - p[0] * p[1] * yt1[0] + p[2] * u[0];
        break;
    case Z_DRIFTING: {
        /* a(t) = a0 + a1 sin(2 pi t / T), b(t) = b0 + b1 cos(2 pi t / T) at t - 1 = k */
        double w = 2.0 * PI * (double)k / p[4];
        double a = p[0] + p[1] * sin(w), b = p[2] + p[3] * cos(w);
        y[0] = a * yt[0] + b * u[0];
        break;
    }
    case Z_NOISY: {
        /* x(t) = a x(t-1) + b u(t-1), y(t) = x(t) + sigma w(t); w from two random() draws */
        noisy_state s;
        double r1, r2;
        memcpy(&s, extra, sizeof s);
        s.x = p[NO_a] * s.x + p[NO_b] * u[0];
        r1 = hs_pcg64_double(&s.g);
        r2 = hs_pcg64_double(&s.g);
        y[0] = s.x + p[NO_sigma] * box_muller(r1, r2);
        memcpy(extra, &s, sizeof s);   /* a copy: hs_plants.c commits it only with a finite y */
        break;
    }
    case Z_HEATER: {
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
    case Z_WEAK:
        y[0] = p[0] * yt[0] + p[1] * u[0];
        break;
    default:
        hs_put(msg, len, "hs_zoo_step: zoo plant %d is unknown", z);
        return HS_FAIL;
    }
    return HS_OK;
}

/* ------------------------------------------------------------ validation */

int hs_zoo_validate(int z, const double *p, const uint64_t *extra, char *msg, size_t len) {
    if (z < 0 || z >= Z_COUNT) {
        hs_put(msg, len, "plant state: zoo plant %d is unknown", z);
        return HS_FAIL;
    }
    if (z == Z_NOISY) {
        noisy_state s;
        memcpy(&s, extra, sizeof s);
        if (p[NO_seed] != floor(p[NO_seed])) {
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
