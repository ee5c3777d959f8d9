/*
 * hs_plants.c -- the plant models of plants/<name>.py in C99 (see hs_plants.h).
 *
 * Each model is written with the operations of its Python module in the same
 * order, so that the two agree to rounding (the tests ask for 1e-12 over long runs
 * with random inputs).  The equations are those of the module docstrings:
 *
 *   paper            plants/paper.py           the paper's section-5 2x2 plant
 *   narendra         plants/narendra.py        Narendra & Parthasarathy (1990), ex. 2
 *   quadruple_tank   plants/quadruple_tank.py  Johansson (2000), RK4 in the model
 *   switching        plants/switching.py       2x2 linear, coefficients switch at k
 *   coupled3         plants/coupled3.py        3x3 analogue of the paper's plant
 *
 * and, after them in the registry, the plant zoo of issue 14 (hs_plant_zoo.c, behind
 * hs_plant_zoo.h: its initial states and transitions; this file keeps the block, the
 * checks and the commit for them too).  The registry itself -- names, shapes,
 * parameter names, ranges and defaults -- is hs_plant_table.h, generated from
 * plants/plants.toml (the Python plants' declaration) by controller_fmu/native/build.py.
 *
 * Every instance is one hs_plant_block: numbers only, so memcpy saves and restores
 * it.  A transition is computed into locals and committed only when it succeeded.
 */
#include "hs_plants.h"
#include "hs_locale.h"
#include "hs_plant_zoo.h"
#define HS_PLANT_TABLE_DEFINE
#include "hs_plant_table.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: the same roundings as Python */
#endif

#define TAG_PLANT 0x48535031u /* "HSP1" */
#define PLANT_VERSION 2u /* 2: the zoo's extra words */

/* The state of plants.base.Plant: k, y(t), y(t-1) (y_len = 2), u(t-1) (u_len = 1),
 * a zoo plant's extra state and the quadruple tank's levels h. */
typedef struct {
    uint32_t tag, version, size;
    int32_t plant;                              /* index into hs_plant_table */
    int64_t k;                                  /* transitions done (Plant.k) */
    double Ts;
    double p[HS_PLANT_MAX_PARAMS];              /* parameters, dataclass order */
    double yh[2][HS_PLANT_MAX_IO];              /* y(t), y(t-1) */
    double uh[1][HS_PLANT_MAX_IO];              /* u(t-1) */
    uint64_t zoo[HS_ZOO_WORDS];                 /* a zoo plant's extra state (hs_plant_zoo.c) */
    double h[4];                                /* quadruple tank levels (cm) */
} hs_plant_block;

/* ------------------------------------------------------------ formatting */

void hs_put(char *msg, size_t len, const char *fmt, ...) {
    va_list ap;
    if (msg == NULL || len == 0) return;
    va_start(ap, fmt);
    vsnprintf(msg, len, fmt, ap);
    va_end(ap);
}

int hs_check_inputs(const char *name, const double *x, int n, char *msg, size_t len) {
    char v[40];
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(x[i])) {
            hs_repr_double(v, sizeof v, x[i]);
            hs_put(msg, len, "%s[%d] = %s is not finite; allowed: finite values", name, i + 1, v);
            return HS_BAD_INPUT;
        } else if (fabs(x[i]) > HS_INPUT_MAX) {
            /* the bound and words of plants.base.Plant.input_max */
            hs_repr_double(v, sizeof v, x[i]);
            hs_put(msg, len, "%s[%d] = %s is out of range; allowed: |%s| <= 1e+06", name, i + 1, v, name);
            return HS_BAD_INPUT;
        }
    return HS_OK;
}

/* Digits and decimal exponent of v with `sig` significant digits (sig = 0: the
 * shortest that reads back as v).  digits gets the digits without the point. */
static int decompose(double v, int sig, char *digits, size_t dlen) {
    char buf[40];
    int p = sig > 0 ? sig : 1, exp10 = 0;
    for (;; ++p) {
        hs_fmt_prec(buf, sizeof buf, "%.*e", p - 1, fabs(v));   /* C notation in any locale */
        if (sig > 0 || p >= 17 || hs_strtod(buf, NULL) == fabs(v)) break;
    }
    {
        char *e = strchr(buf, 'e');
        size_t n = 0;
        const char *c;
        exp10 = (int)strtol(e + 1, NULL, 10);
        for (c = buf; c < e && n + 1 < dlen; ++c)
            if (*c >= '0' && *c <= '9') digits[n++] = *c;
        digits[n] = '\0';
    }
    return exp10;
}

/* Python's repr (python = 1: fixed for -4 <= x < 16, ".0" kept) or format(v, "g")
 * (python = 0: 6 digits, fixed for -4 <= x < 6, trailing zeros dropped). */
static void format_double(char *buf, size_t len, double v, int repr) {
    char d[32], out[64];
    int x, nd, i;
    size_t o = 0;
    if (len == 0) return;
    if (isnan(v)) { snprintf(buf, len, "nan"); return; }
    if (isinf(v)) { snprintf(buf, len, v < 0 ? "-inf" : "inf"); return; }
    x = decompose(v, repr ? 0 : 6, d, sizeof d);
    nd = (int)strlen(d);
    while (nd > 1 && d[nd - 1] == '0') d[--nd] = '\0';
    if (v == 0.0) x = 0;
    if (signbit(v)) out[o++] = '-';
    if (x >= -4 && x < (repr ? 16 : 6)) {
        if (x < 0) {
            out[o++] = '0'; out[o++] = '.';
            for (i = 0; i < -x - 1; ++i) out[o++] = '0';
            for (i = 0; i < nd; ++i) out[o++] = d[i];
        } else {
            for (i = 0; i <= x; ++i) out[o++] = i < nd ? d[i] : '0';
            if (nd > x + 1) {
                out[o++] = '.';
                for (i = x + 1; i < nd; ++i) out[o++] = d[i];
            } else if (repr) {
                out[o++] = '.'; out[o++] = '0';
            }
        }
        out[o] = '\0';
    } else {
        out[o++] = d[0];
        if (nd > 1) {
            out[o++] = '.';
            for (i = 1; i < nd; ++i) out[o++] = d[i];
        }
        out[o] = '\0';
        snprintf(out + o, sizeof out - o, "e%c%02d", x < 0 ? '-' : '+', abs(x));
    }
    snprintf(buf, len, "%s", out);
}

void hs_repr_double(char *buf, size_t len, double v) { format_double(buf, len, v, 1); }

static void fmt_g(char *buf, size_t len, double v) { format_double(buf, len, v, 0); }

/* "[a, b, c]" of n values, each as repr. */
static void repr_list(char *buf, size_t len, const double *v, int n) {
    size_t o = 0;
    int i;
    if (len < 3) { if (len) buf[0] = '\0'; return; }
    buf[o++] = '[';
    for (i = 0; i < n && o + 1 < len; ++i) {
        char one[40];
        hs_repr_double(one, sizeof one, v[i]);
        o += (size_t)snprintf(buf + o, len - o, "%s%s", i ? ", " : "", one);
        if (o >= len) o = len - 1;
    }
    if (o + 1 < len) buf[o++] = ']';
    buf[o] = '\0';
}

/* ------------------------------------------------------------- registry */

#define QT(name) HS_P_quadruple_tank_##name

/* the registry: hs_plant_table.h (plants.CORE, then plants.ZOO) */
int hs_plant_count(void) { return HS_PLANT_COUNT; }

const hs_plant_info *hs_plant_at(int i) { return i >= 0 && i < HS_PLANT_COUNT ? &hs_plant_table[i] : NULL; }

const hs_plant_info *hs_plant_find(const char *name) {
    int i;
    if (name == NULL) return NULL;
    for (i = 0; i < hs_plant_count(); ++i)
        if (strcmp(hs_plant_at(i)->name, name) == 0) return hs_plant_at(i);
    return NULL;
}

static int plant_index(const hs_plant_info *info) {
    int i;
    for (i = 0; i < hs_plant_count(); ++i)
        if (info == hs_plant_at(i)) return i;
    return -1;
}

size_t hs_plant_size(const hs_plant_info *info) {
    (void)info;
    return sizeof(hs_plant_block);
}

long long hs_plant_samples(const void *mem) { return (long long)((const hs_plant_block *)mem)->k; }

/* plants.base.check_params: finite, and in [low, high] (inclusive). */
static int check_params(const hs_plant_info *info, const double *p, char *msg, size_t len) {
    int i;
    for (i = 0; i < info->n_params; ++i) {
        char v[40], lo[40], hi[40];
        hs_repr_double(v, sizeof v, p[i]);
        if (!isfinite(p[i])) {
            hs_put(msg, len, "%s.%s = %s: must be a finite number", info->params_class,
                info->param_names[i], v);
            return HS_FAIL;
        }
        if (p[i] < info->param_low[i] || p[i] > info->param_high[i]) {
            fmt_g(lo, sizeof lo, info->param_low[i]);
            fmt_g(hi, sizeof hi, info->param_high[i]);
            hs_put(msg, len, "%s.%s = %s is out of range; allowed: [%s, %s]", info->params_class,
                info->param_names[i], v, lo, hi);
            return HS_FAIL;
        }
    }
    return HS_OK;
}

/* ----------------------------------------------------- quadruple tank */

/* QuadrupleTank.equilibrium: steady levels for constant pump voltages v. */
static void qt_equilibrium(const double *p, const double *v, double *h) {
    double q3 = (1 - p[QT(gamma2)]) * p[QT(k2)] * v[1];
    double q4 = (1 - p[QT(gamma1)]) * p[QT(k1)] * v[0];
    double s3 = q3 / p[QT(a3)], s4 = q4 / p[QT(a4)];
    double s1 = (p[QT(gamma1)] * p[QT(k1)] * v[0] + q3) / p[QT(a1)];
    double s2 = (p[QT(gamma2)] * p[QT(k2)] * v[1] + q4) / p[QT(a2)];
    h[0] = s1 * s1 / (2 * p[QT(g)]);
    h[1] = s2 * s2 / (2 * p[QT(g)]);
    h[2] = s3 * s3 / (2 * p[QT(g)]);
    h[3] = s4 * s4 / (2 * p[QT(g)]);
}

/* dh/dt of Johansson (2000), eq. 1, with the levels taken at or above zero. */
static void qt_f(const double *p, const double *h, const double *v, double *dh) {
    double g2 = 2 * p[QT(g)], s[4];
    int i;
    for (i = 0; i < 4; ++i) s[i] = sqrt(g2 * (h[i] > 0.0 ? h[i] : 0.0));
    dh[0] = (-p[QT(a1)] * s[0] + p[QT(a3)] * s[2] + p[QT(gamma1)] * p[QT(k1)] * v[0]) / p[QT(A1)];
    dh[1] = (-p[QT(a2)] * s[1] + p[QT(a4)] * s[3] + p[QT(gamma2)] * p[QT(k2)] * v[1]) / p[QT(A2)];
    dh[2] = (-p[QT(a3)] * s[2] + (1 - p[QT(gamma2)]) * p[QT(k2)] * v[1]) / p[QT(A3)];
    dh[3] = (-p[QT(a4)] * s[3] + (1 - p[QT(gamma1)]) * p[QT(k1)] * v[0]) / p[QT(A4)];
}

/* Classical RK4 over dt in ceil(dt / max_step) equal sub-steps, the input held, the
 * levels kept >= 0 after each sub-step. */
static void qt_advance(const hs_plant_block *b, const double *u, double dt, double *h, double *y) {
    const double *p = b->p;
    double v[2], k1[4], k2[4], k3[4], k4[4], t[4], hs, c;
    long long steps, s;
    int i;
    for (i = 0; i < 2; ++i) v[i] = u[i] < 0.0 ? 0.0 : (u[i] > p[QT(v_max)] ? p[QT(v_max)] : u[i]);
    c = ceil(dt / p[QT(max_step)] - 1e-9);
    steps = c > 1.0 ? (long long)c : 1;
    hs = dt / (double)steps;
    memcpy(h, b->h, sizeof b->h);
    for (s = 0; s < steps; ++s) {
        qt_f(p, h, v, k1);
        for (i = 0; i < 4; ++i) t[i] = h[i] + 0.5 * hs * k1[i];
        qt_f(p, t, v, k2);
        for (i = 0; i < 4; ++i) t[i] = h[i] + 0.5 * hs * k2[i];
        qt_f(p, t, v, k3);
        for (i = 0; i < 4; ++i) t[i] = h[i] + hs * k3[i];
        qt_f(p, t, v, k4);
        for (i = 0; i < 4; ++i) {
            double hn = h[i] + hs / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
            h[i] = hn > 0.0 ? hn : (hn == hn ? 0.0 : hn);   /* np.maximum keeps NaN */
        }
    }
    y[0] = p[QT(kc)] * h[0];
    y[1] = p[QT(kc)] * h[1];
}

/* ------------------------------------------------------------ init */

int hs_plant_init(void *mem, size_t size, const hs_plant_info *info, const double *params,
                  double Ts, char *msg, size_t len) {
    hs_plant_block b;
    int idx = plant_index(info), i;
    char v[40];
    if (idx < 0 || mem == NULL || params == NULL) {
        hs_put(msg, len, "hs_plant_init: %s is NULL or not a registered plant",
            mem == NULL ? "mem" : (params == NULL ? "params" : "info"));
        return HS_FAIL;
    }
    if (size < sizeof b) {
        hs_put(msg, len, "hs_plant_init: block of %lu bytes; needed: %lu", (unsigned long)size,
            (unsigned long)sizeof b);
        return HS_FAIL;
    }
    if (!(isfinite(Ts) && Ts > 0)) {
        hs_repr_double(v, sizeof v, Ts);
        hs_put(msg, len, "Ts = %s is out of range; allowed: (0, inf) seconds", v);
        return HS_FAIL;
    }
    if (check_params(info, params, msg, len) != HS_OK) return HS_FAIL;
    memset(&b, 0, sizeof b);
    b.tag = TAG_PLANT;
    b.version = PLANT_VERSION;
    b.size = (uint32_t)sizeof b;
    b.plant = idx;
    b.k = 0;
    b.Ts = Ts;
    for (i = 0; i < info->n_params; ++i) b.p[i] = params[i];
    if (idx == HS_PLANT_QUADRUPLE_TANK) {
        /* starts at the operating point of v = (3, 3) V, y = kc [h1, h2] in both rows */
        const double v0[2] = {3.0, 3.0};
        qt_equilibrium(b.p, v0, b.h);
        for (i = 0; i < 2; ++i) b.yh[0][i] = b.yh[1][i] = b.p[QT(kc)] * b.h[i];
    }
    if (idx >= HS_PLANT_ZOO_FIRST && hs_zoo_init(idx, b.p, b.yh[0], b.yh[1], b.zoo, msg, len) != HS_OK)
        return HS_FAIL;
    memcpy(mem, &b, sizeof b);
    return HS_OK;
}

void hs_plant_output(const void *mem, double *y) {
    const hs_plant_block *b = (const hs_plant_block *)mem;
    int i;
    for (i = 0; i < hs_plant_at(b->plant)->n_y; ++i) y[i] = b->yh[0][i];
}

/* ------------------------------------------------------------ step */

int hs_plant_step(void *mem, const double *u, double dt, char *msg, size_t len) {
    hs_plant_block *b = (hs_plant_block *)mem;
    const hs_plant_info *info;
    const double *p;
    double y[HS_PLANT_MAX_IO], h[4];
    uint64_t zoo[HS_ZOO_WORDS];
    char s1[40], s2[40], lst[160];
    int i;
    if (b == NULL || u == NULL || b->tag != TAG_PLANT || b->plant < 0 || b->plant >= hs_plant_count()) {
        hs_put(msg, len, "hs_plant_step: not an initialised plant block");
        return HS_FAIL;
    }
    info = hs_plant_at(b->plant);
    p = b->p;
    if (hs_check_inputs("u", u, info->n_u, msg, len) != HS_OK) return HS_BAD_INPUT;
    switch (b->plant) {
    case HS_PLANT_PAPER: {
        /* D(t) = 1 + y1(t-1) y2(t-1) + y1(t-2) y2(t-2) */
        double y1a = b->yh[0][0], y2a = b->yh[0][1], y1b = b->yh[1][0], y2b = b->yh[1][1];
        double D = 1.0 + y1a * y2a + y1b * y2b;
        if (fabs(D) < p[6]) {
            hs_repr_double(s1, sizeof s1, D);
            fmt_g(s2, sizeof s2, p[6]);
            repr_list(lst, sizeof lst, b->yh[0], 2);
            {
                char l2[80];
                repr_list(l2, sizeof l2, b->yh[1], 2);
                hs_put(msg, len, "PaperPlant: denominator D = %s within %s of zero at sample %lld; "
                    "y(t-1) = %s, y(t-2) = %s", s1, s2, (long long)b->k + 1, lst, l2);
            }
            return HS_FAIL;
        }
        /* y1(t) = c11 y1(t-1)^2 / D + c12 y2(t-2) + b1 u1(t-1), y2 likewise */
        y[0] = p[0] * y1a * y1a / D + p[1] * y2b + p[2] * u[0];
        y[1] = p[3] * y2a * y2a / D + p[4] * y1b + p[5] * u[1];
        break;
    }
    case HS_PLANT_NARENDRA: {
        /* y(t) = y(t-1) y(t-2) (y(t-1) + c) / (1 + y(t-1)^2 + y(t-2)^2) + b u(t-1) */
        double ya = b->yh[0][0], yb = b->yh[1][0];
        y[0] = ya * yb * (ya + p[1]) / (1.0 + ya * ya + yb * yb) + p[0] * u[0];
        break;
    }
    case HS_PLANT_QUADRUPLE_TANK:
        if (!(isfinite(dt) && dt > 0)) {
            hs_repr_double(s1, sizeof s1, dt);
            hs_put(msg, len, "dt = %s is out of range; allowed: (0, inf) seconds", s1);
            return HS_FAIL;
        }
        qt_advance(b, u, dt, h, y);
        break;
    case HS_PLANT_SWITCHING: {
        /* coefficients *_0 before sample switch_at, *_1 from then on */
        const double *g = (double)(b->k + 1) >= p[0] ? p + 7 : p + 1;   /* a1 a2 b1 b2 c12 c21 */
        double y1 = b->yh[0][0], y2 = b->yh[0][1];
        y[0] = g[0] * y1 + g[4] * y2 + g[2] * u[0];
        y[1] = g[1] * y2 + g[5] * y1 + g[3] * u[1];
        break;
    }
    case HS_PLANT_COUPLED3: {
        /* D(t) = 1 + y1 y2 + y2 y3 + y3 y1, all at t-1 */
        double y1 = b->yh[0][0], y2 = b->yh[0][1], y3 = b->yh[0][2];
        double z1 = b->yh[1][0], z2 = b->yh[1][1], z3 = b->yh[1][2];
        double D = 1.0 + y1 * y2 + y2 * y3 + y3 * y1;
        if (fabs(D) < p[12]) {
            hs_repr_double(s1, sizeof s1, D);
            fmt_g(s2, sizeof s2, p[12]);
            repr_list(lst, sizeof lst, b->yh[0], 3);
            hs_put(msg, len, "Coupled3Plant: denominator D = %s within %s of zero at sample %lld; "
                "y(t-1) = %s", s1, s2, (long long)b->k + 1, lst);
            return HS_FAIL;
        }
        y[0] = p[0] * y1 * y1 / D + p[3] * z2 + p[4] * z3 + p[9] * u[0];
        y[1] = p[1] * y2 * y2 / D + p[5] * z3 + p[6] * z1 + p[10] * u[1];
        y[2] = p[2] * y3 * y3 / D + p[7] * z1 + p[8] * z2 + p[11] * u[2];
        break;
    }
    default:   /* a zoo plant: its transition in hs_plant_zoo.c, on a copy of its extra state */
        memcpy(zoo, b->zoo, sizeof zoo);
        if (hs_zoo_step(b->plant, p, (long long)b->k, b->yh[0], b->yh[1], b->uh[0], u, dt, y, zoo,
                        msg, len) != HS_OK)
            return HS_FAIL;
        break;
    }
    for (i = 0; i < info->n_y; ++i)
        if (!isfinite(y[i])) {
            repr_list(lst, sizeof lst, y, info->n_y);
            hs_put(msg, len, "%s: output became non-finite at sample %lld: y = %s", info->class_name,
                (long long)b->k + 1, lst);
            return HS_FAIL;
        }
    /* commit: shift the histories, y(t) and u(t-1) become the newest entries */
    for (i = 0; i < info->n_y; ++i) {
        b->yh[1][i] = b->yh[0][i];
        b->yh[0][i] = y[i];
    }
    for (i = 0; i < info->n_u; ++i) b->uh[0][i] = u[i];
    if (b->plant == HS_PLANT_QUADRUPLE_TANK) memcpy(b->h, h, sizeof h);
    if (b->plant >= HS_PLANT_ZOO_FIRST) memcpy(b->zoo, zoo, sizeof zoo);
    b->k += 1;
    return HS_OK;
}

/* ------------------------------------------------------------ validation */

int hs_plant_validate_block(const void *blk, size_t size, const hs_plant_info *info, char *msg,
                            size_t len) {
    hs_plant_block b;
    int idx = plant_index(info), i, j;
    if (blk == NULL || idx < 0) {
        hs_put(msg, len, "plant state: %s", blk == NULL ? "no data" : "unknown plant");
        return HS_FAIL;
    }
    if (size != sizeof b) {
        hs_put(msg, len, "plant state has %lu bytes; expected: %lu", (unsigned long)size,
            (unsigned long)sizeof b);
        return HS_FAIL;
    }
    memcpy(&b, blk, sizeof b);   /* blk may be unaligned (a serialised buffer) */
    if (b.tag != TAG_PLANT || b.size != sizeof b) {
        hs_put(msg, len, "plant state: not a plant state of this library");
        return HS_FAIL;
    }
    if (b.version != PLANT_VERSION) {
        hs_put(msg, len, "plant state version %lu; supported: %u", (unsigned long)b.version,
            PLANT_VERSION);
        return HS_FAIL;
    }
    if (b.plant != idx) {
        hs_put(msg, len, "plant state is of plant %s; expected: %s",
            b.plant >= 0 && b.plant < hs_plant_count() ? hs_plant_at(b.plant)->name : "(unknown)", info->name);
        return HS_FAIL;
    }
    if (b.k < 0) {
        hs_put(msg, len, "plant state: sample counter k = %lld is negative", (long long)b.k);
        return HS_FAIL;
    }
    if (!(isfinite(b.Ts) && b.Ts > 0)) {
        hs_put(msg, len, "plant state: Ts is not a positive finite number");
        return HS_FAIL;
    }
    if (check_params(info, b.p, msg, len) != HS_OK) return HS_FAIL;
    for (i = 0; i < 2; ++i)
        for (j = 0; j < HS_PLANT_MAX_IO; ++j)
            if (!isfinite(b.yh[i][j]) || (i == 0 && !isfinite(b.uh[0][j]))) {
                hs_put(msg, len, "plant state: history holds a non-finite value");
                return HS_FAIL;
            }
    for (i = 0; i < 4; ++i)
        if (!(isfinite(b.h[i]) && b.h[i] >= 0.0)) {
            hs_put(msg, len, "plant state: level h[%d] is negative or not finite", i + 1);
            return HS_FAIL;
        }
    if (idx >= HS_PLANT_ZOO_FIRST) return hs_zoo_validate(idx, b.p, b.zoo, msg, len);
    return HS_OK;
}
