/* The hyperstable controller step in C99: see hs_controller.h.
 *
 * Every expression is written in the order of controller_fmu/core/controller.py
 * and halfnet.py, so that the results agree with the Python core to rounding
 * (numpy's BLAS may order the sums of its dot products differently).  Python's
 * min/max are pmin/pmax here (the same comparisons, the same result for -0.0).
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_controller.h"
#include "hs_locale.h"
#include "hs_math.h"
#include "hs_rng.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define HS_MAGIC 0x31435348u /* "HSC1" */
#define HS_VERSION 5u   /* 2: the settings and state of D17-D19; 3: the integral of D21; 4: D22; 5: D23, D24 */

/* The arrays of the block: first the initial half weights (kept by reset), then per channel (n): */
enum {
    A_W1H0, A_W2H0,
    A_A, A_B, A_P11, A_P12, A_P22, A_NUF, A_K1, A_K2, A_K3, A_K4, A_Y1, A_E, A_KP, A_U,
    A_G, A_SIDE, A_LEFT,   /* the limit-cycle guard (D17): kp scale, side and window of the last saturation */
    A_RX1, A_RX2, A_RNUM, A_RDEN,   /* the reference prediction (D19): r(t-1), r(t-2) as given, its sums */
    A_ZI, A_ZSAT,   /* the integral (D21) and the saturation (+1/-1/0) of the last sample */
    A_RQ, A_RC0, A_RC1, A_RC2, A_RE1, A_RE2,   /* the ringing guard (D22): scale, sums, e_c(t-1), e_c(t-2) */
    A_BM, A_BZ, A_BE,   /* the adaptive rates (D23) of the gains and the integral, the mean causal error */
    A_RSAT,   /* the set-point at the last saturation (D24) */
    /* histories: uh[j] = u(t-1-j) (urows x n), rh[j] = r(t-1-j) (d x n),
       fh[j] = f0hat(t+j) (d x n), qh[4j + i] = phi_i(t-1-j) (4d x n) */
    A_UH, A_RH, A_FH, A_QH,
    /* bg[j] = the running mean of the gradient phi_j(t-d) eps (D23) (4 x n) */
    A_BG,
    /* network: half weights W1h (m x L+1), W2h (n x m+1), input Ia = [I(t), c] (L+1),
       earlier inputs Ih[j] = I(t-2-j) (d-1 x L+1) */
    A_W1H, A_W2H, A_IA, A_IH,
    /* work buffers of one step (h, tanh(h), [O, c], z: the last forward pass) */
    A_H, A_TANH, A_OA, A_Z, A_ACC, A_EDK, A_EDJ, A_FD, A_F0, A_IPREV, A_NPHI, A_RHAT,
    A_COUNT
};

typedef struct {
    uint32_t magic, version;
    uint64_t size;       /* bytes of the whole block */
    hs_config cfg;       /* the settings, unused channels and padding zero */
    int32_t n, m, L, d;  /* channels, hidden units, network inputs, input delay */
    int32_t urows;       /* rows of uh: max(2, d) */
    int32_t learn;       /* train_passes > 0 and (eta > 0 or rho > 0) */
    int32_t seeded;      /* initial weights drawn from cfg.seed */
    int32_t adapt;       /* the adapt switch */
    int32_t cache;       /* the work buffers hold the forward pass on Ia (input_delay 1) */
    int32_t pad_;
    int64_t t;           /* samples executed */
    double cb;           /* c = sqrt(rho / eta), the threshold input */
    uint64_t off[A_COUNT];
    uint64_t len[A_COUNT];
} hs_block;

#define ARR(B, k) ((double *)((char *)(B) + (B)->off[k]))
#define CARR(B, k) ((const double *)((const char *)(B) + (B)->off[k]))

static double pmin(double a, double b) { return b < a ? b : a; } /* Python min(a, b) */
static double pmax(double a, double b) { return b > a ? b : a; } /* Python max(a, b) */
static int is_off(double v) { return isinf(v) && v > 0; }   /* pole_max, k_scale: inf is off */

/* ====================================================================== settings */

static void fill_common(hs_config *c, int n)
{
    int i;
    memset(c, 0, sizeof *c);
    c->n = n;
    c->y_lags = 2; c->u_lags = 2; c->input_delay = 1; c->hidden = 16;
    c->eta = 0.15; c->rho = 0.05; c->train_passes = 2; c->weight_init = 0.5;
    c->output = HS_OUTPUT_BIPOLAR; c->f_max = 1.0; c->forgetting = 0.99; c->p0 = 100.0;
    c->p_max = 1e4; c->hs_pole = 0.0;
    c->a_max = 1.5; c->b_min = 0.05; c->b_max = 10.0;
    c->delta = 1.0; c->pole_max = 0.5; c->kp_min = 0.0; c->kp_max = 10.0;
    c->leakage = 0.0; c->dead_zone = 0.0; c->normalize = 1; c->sign_projection = 1;
    c->k3_min = -0.25; c->k3_max = 0.5; c->k_scale = 1.5; c->k_max = 100.0;
    c->causal_adaptation = 1; c->anti_windup = 1; c->windup_partial = 1;
    c->backoff = 0.5; c->backoff_window = 40; c->backoff_recovery = 0.0002;
    c->ref_predict = 1; c->ref_forgetting = 0.98;
    c->integral = 0.15; c->integral_leak = 0.02;
    c->ring_backoff = 0.8; c->ring_recovery = 0.002;
    c->rate_boost = 8.0; c->integral_boost = 2.0;
    c->reversal_excuse = 0.5;
    c->input_max = 1e6; c->seed = 0;
    for (i = 0; i < HS_MAX_CHANNELS; i++) {
        c->a0[i] = 0.0; c->b0[i] = 1.0; c->sign_b[i] = 1;
        c->lam1[i] = 0.415; c->lam2[i] = 0.0055; c->lam3[i] = 0.005; c->lam4[i] = 1.0;
        c->u_min[i] = -5.0; c->u_max[i] = 5.0;
    }
}

void hs_config_default(hs_config *c, int n)
{
    if (c) fill_common(c, n);
}

void hs_config_paper(hs_config *c, int n)
{
    int i;
    if (!c) return;
    fill_common(c, n);
    for (i = 0; i < HS_MAX_CHANNELS; i++) {
        c->lam1[i] = 0.0083; c->lam2[i] = 0.00011; c->lam3[i] = 0.0001; c->lam4[i] = 0.0006666;
        c->u_min[i] = -1e3; c->u_max[i] = 1e3;
    }
    c->hidden = 9; c->eta = 0.0025; c->rho = 0.0025; c->train_passes = 2;
    c->output = HS_OUTPUT_BIPOLAR; c->f_max = 1.0; c->forgetting = 0.97; c->delta = 1.0;
    c->kp_min = -1e6; c->kp_max = 1e6; c->leakage = 0.0; c->dead_zone = 0.0; c->k_max = 1e6;
    c->anti_windup = 0; c->normalize = 0; c->sign_projection = 0; c->k3_min = -INFINITY;
    c->k3_max = INFINITY; c->pole_max = INFINITY; c->k_scale = INFINITY; c->causal_adaptation = 0;
    c->windup_partial = 0; c->backoff = 1.0; c->ref_predict = 0; c->integral = 0.0;
    c->ring_backoff = 1.0; c->rate_boost = 1.0; c->integral_boost = 1.0;
}

/* Python's repr(float): the shortest digits that round-trip, fixed notation for
 * exponents in [-4, 16), else d.ddde+XX. */
static void py_repr(double x, char *out, size_t len)
{
    char tmp[48], dig[24];
    int p, nd = 0, ex = 0, neg = 0, k, pos = 0;
    const char *s;
    char *buf = out;
    if (len == 0) return;
    if (x != x) { snprintf(out, len, "nan"); return; }
    if (isinf(x)) { snprintf(out, len, x > 0 ? "inf" : "-inf"); return; }
    for (p = 1; p <= 17; p++) {
        hs_fmt_prec(tmp, sizeof tmp, "%.*e", p - 1, x);   /* C notation in any locale */
        if (hs_strtod(tmp, NULL) == x) break;
    }
    s = tmp;
    if (*s == '-') { neg = 1; s++; }
    for (; *s && *s != 'e' && *s != 'E'; s++)   /* digits; skip the decimal point */
        if (*s >= '0' && *s <= '9' && nd < 20) dig[nd++] = *s;
    if (*s) ex = atoi(s + 1);
    while (nd > 1 && dig[nd - 1] == '0') nd--;
    dig[nd] = '\0';
    tmp[0] = '\0';
    {
        char res[64];
        if (neg) res[pos++] = '-';
        if (ex >= -4 && ex < 16) {
            if (ex >= 0) {
                for (k = 0; k <= ex; k++) res[pos++] = k < nd ? dig[k] : '0';
                res[pos++] = '.';
                if (nd > ex + 1) for (k = ex + 1; k < nd; k++) res[pos++] = dig[k];
                else res[pos++] = '0';
            } else {
                res[pos++] = '0'; res[pos++] = '.';
                for (k = 0; k < -ex - 1; k++) res[pos++] = '0';
                for (k = 0; k < nd; k++) res[pos++] = dig[k];
            }
            res[pos] = '\0';
        } else {
            res[pos++] = dig[0];
            if (nd > 1) { res[pos++] = '.'; for (k = 1; k < nd; k++) res[pos++] = dig[k]; }
            res[pos] = '\0';
            snprintf(res + pos, sizeof res - (size_t)pos, "e%c%02d", ex < 0 ? '-' : '+', ex < 0 ? -ex : ex);
        }
        snprintf(buf, len, "%s", res);
    }
}

#define FS(name, kind, lo, hi, lo_open, hi_open) {#name, kind, 0, offsetof(hs_config, name), lo, hi, lo_open, hi_open, 0, 0.0}
#define FS_CH(name, kind, lo, hi) {#name, kind, 1, offsetof(hs_config, name), lo, hi, 0, 0, 0, 0.0}
#define FS_INF_OFF(name, lo) {#name, HS_FIELD_REAL, 0, offsetof(hs_config, name), lo, INFINITY, 1, 0, 1, INFINITY}
#define FS_OFF(name, lo, hi, lo_open, hi_open, off) \
    {#name, HS_FIELD_REAL, 0, offsetof(hs_config, name), lo, hi, lo_open, hi_open, 1, off}
#define FS_FLAG(name) {#name, HS_FIELD_BOOL, 0, offsetof(hs_config, name), 0, 1, 0, 0, 0, 0.0}

/* n, checked first (it is not a parameter: the export fixes it). */
static const hs_config_field FIELD_N = FS(n, HS_FIELD_INT, 1, 64, 0, 0);

/* ControllerConfig's fields but n with their ranges (config.py), in field order: the one
 * table of the settings, for hs_config_check, config_copy and the FMI layer (fmi2_cosim.c). */
const hs_config_field hs_config_fields[] = {
    FS(y_lags, HS_FIELD_INT, 1, 8, 0, 0),
    FS(u_lags, HS_FIELD_INT, 0, 8, 0, 0),
    FS(input_delay, HS_FIELD_INT, 1, 8, 0, 0),
    FS(hidden, HS_FIELD_INT, 1, 256, 0, 0),
    FS_OFF(eta, 1e-12, 10, 0, 0, 0.0),          /* below 1e-12 sqrt(rho / eta) heads for overflow (docs/algorithm.md, the network) */
    FS(rho, HS_FIELD_REAL, 0, 10, 0, 0),
    FS(train_passes, HS_FIELD_INT, 0, 100, 0, 0),
    FS(weight_init, HS_FIELD_REAL, 0, 10, 0, 0),
    FS(output, HS_FIELD_OUTPUT, 0, 2, 0, 0),
    FS(f_max, HS_FIELD_REAL, 0, 1e6, 1, 0),
    FS(forgetting, HS_FIELD_REAL, 0.5, 1.0, 0, 0),
    FS(p0, HS_FIELD_REAL, 0, 1e12, 1, 0),
    FS(p_max, HS_FIELD_REAL, 0, 1e15, 1, 0),
    FS(hs_pole, HS_FIELD_REAL, 0, 1, 0, 1),
    FS_CH(a0, HS_FIELD_REAL, -1e3, 1e3),
    FS_CH(b0, HS_FIELD_REAL, -1e6, 1e6),
    FS(a_max, HS_FIELD_REAL, 0, 1e3, 1, 0),
    FS(b_min, HS_FIELD_REAL, 0, 1e6, 1, 0),
    FS(b_max, HS_FIELD_REAL, 0, 1e6, 1, 0),
    FS_CH(sign_b, HS_FIELD_INT, -1, 1),
    FS(delta, HS_FIELD_REAL, 0, 100, 1, 0),
    FS_INF_OFF(pole_max, 0),
    FS(kp_min, HS_FIELD_REAL, -1e9, 1e9, 0, 0),
    FS(kp_max, HS_FIELD_REAL, -1e9, 1e9, 0, 0),
    FS_CH(lam1, HS_FIELD_REAL, 0, 1e3),
    FS_CH(lam2, HS_FIELD_REAL, 0, 1e3),
    FS_CH(lam3, HS_FIELD_REAL, 0, 1e3),
    FS_CH(lam4, HS_FIELD_REAL, 0, 1e3),
    FS(leakage, HS_FIELD_REAL, 0, 1, 0, 1),
    FS(dead_zone, HS_FIELD_REAL, 0, 1e6, 0, 0),
    FS_FLAG(normalize),
    FS_FLAG(sign_projection),
    FS_OFF(k3_min, -0.5, 1, 1, 1, -INFINITY),   /* the stable range of the u-recursion (D10) */
    FS_OFF(k3_max, -0.5, 1, 1, 1, INFINITY),
    FS_INF_OFF(k_scale, 0),
    FS(k_max, HS_FIELD_REAL, 0, 1e9, 1, 0),
    FS_CH(u_min, HS_FIELD_REAL, -1e9, 1e9),
    FS_CH(u_max, HS_FIELD_REAL, -1e9, 1e9),
    FS_FLAG(causal_adaptation),
    FS_FLAG(anti_windup),
    FS(input_max, HS_FIELD_REAL, 0, 1e12, 1, 0),
    FS(seed, HS_FIELD_SEED, 0, 9223372036854775807.0, 0, 0),
    FS_FLAG(windup_partial),
    FS(backoff, HS_FIELD_REAL, 0, 1, 1, 0),
    FS(backoff_window, HS_FIELD_INT, 1, 100000, 0, 0),
    FS(backoff_recovery, HS_FIELD_REAL, 0, 1, 0, 1),
    FS_FLAG(ref_predict),
    FS(ref_forgetting, HS_FIELD_REAL, 0.5, 1.0, 0, 0),
    FS(integral, HS_FIELD_REAL, 0, 1, 0, 0),
    FS(integral_leak, HS_FIELD_REAL, 0, 1, 0, 1),
    FS(ring_backoff, HS_FIELD_REAL, 0, 1, 1, 0),
    FS(ring_recovery, HS_FIELD_REAL, 0, 1, 0, 1),
    FS(rate_boost, HS_FIELD_REAL, 1, 1000, 0, 0),
    FS(integral_boost, HS_FIELD_REAL, 1, 1000, 0, 0),
    FS_INF_OFF(reversal_excuse, 0),
};
const int hs_config_field_count = (int)(sizeof hs_config_fields / sizeof hs_config_fields[0]);

/* config.py's _range_text: "[0.5, 1]", "(0, 1e+06]", "(0, inf] (inf: off)", "(-0.5, 1) (-inf: off)";
 * the numbers in C notation whatever the host's locale */
static void range_text(const hs_config_field *f, char *out, size_t len)
{
    char lo[32], hi[32], off[32];
    int unbounded = isinf(f->hi) && f->hi > 0;
    hs_fmt_number(lo, sizeof lo, "%g", f->lo);
    hs_fmt_number(hi, sizeof hi, "%g", f->hi);
    hs_fmt_number(off, sizeof off, "%g", f->off);
    snprintf(out, len, "%c%s, %s%c%s%s%s", f->lo_open ? '(' : '[', lo, hi,
             unbounded ? (f->has_off && f->off == f->hi ? ']' : ')') : (f->hi_open ? ')' : ']'),
             f->has_off ? " (" : "", f->has_off ? off : "", f->has_off ? ": off)" : "");
}

static int in_field_range(const hs_config_field *f, double v)
{
    int ok;
    if (f->has_off && v == f->off) return 1;
    ok = isfinite(v);
    if (ok) ok = f->lo_open ? v > f->lo : v >= f->lo;
    if (ok && !isinf(f->hi)) ok = f->hi_open ? v < f->hi : v <= f->hi;
    return ok;
}

static int fail(char *msg, size_t len, const char *text)
{
    if (msg && len) snprintf(msg, len, "%s", text);
    return 1;
}

/* One field's check (ControllerConfig._coerce), the first bad channel named. */
static int check_field(const hs_config *c, const hs_config_field *f, char *msg, size_t len)
{
    char rng[112], val[40], text[240];
    const char *base = (const char *)c + f->offset;
    int i;
    range_text(f, rng, sizeof rng);
    if (f->per_channel) {
        for (i = 0; i < c->n; i++) {
            if (f->kind == HS_FIELD_INT) {
                int v = ((const int *)base)[i];
                if (in_field_range(f, (double)v)) continue;
                snprintf(text, sizeof text, "%s[%d] = %d is out of range; allowed: %s", f->name, i + 1, v, rng);
            } else {
                double v = ((const double *)base)[i];
                if (in_field_range(f, v)) continue;
                py_repr(v, val, sizeof val);
                snprintf(text, sizeof text, "%s[%d] = %s is out of range; allowed: %s", f->name, i + 1, val, rng);
            }
            return fail(msg, len, text);
        }
        return 0;
    }
    switch (f->kind) {
    case HS_FIELD_INT: {
        int v = *(const int *)base;
        if (!in_field_range(f, (double)v)) {
            snprintf(text, sizeof text, "%s = %d is out of range; allowed: %s", f->name, v, rng);
            return fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_REAL: {
        double v = *(const double *)base;
        if (!in_field_range(f, v)) {
            py_repr(v, val, sizeof val);
            snprintf(text, sizeof text, "%s = %s is out of range; allowed: %s", f->name, val, rng);
            return fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_BOOL: {
        int v = *(const int *)base;
        if (v != 0 && v != 1) {
            snprintf(text, sizeof text, "%s = %d: allowed: true or false", f->name, v);
            return fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_OUTPUT: {
        int v = *(const int *)base;
        if (v < 0 || v > 2) {
            snprintf(text, sizeof text, "output = %d: allowed: bipolar, sigmoid, linear (0, 1, 2)", v);
            return fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_SEED: {
        unsigned long long v = *(const unsigned long long *)base;
        if (v > 9223372036854775807ull) {
            snprintf(text, sizeof text, "seed = %llu is out of range; allowed: %s", v, rng);
            return fail(msg, len, text);
        }
        return 0;
    }
    }
    return 0;
}

int hs_config_check(const hs_config *c, char *msg, size_t len)
{
    char text[240], v1[40], v2[40], v3[40];
    int i, k;
    if (msg && len) msg[0] = '\0';
    if (!c) return fail(msg, len, "the settings are missing (NULL)");
    if (check_field(c, &FIELD_N, msg, len)) return 1;
    for (k = 0; k < hs_config_field_count; k++)
        if (check_field(c, &hs_config_fields[k], msg, len)) return 1;
    /* the relations (ControllerConfig._check_relations), in its order */
    if (c->b_min >= c->b_max) {
        py_repr(c->b_min, v1, sizeof v1); py_repr(c->b_max, v2, sizeof v2);
        snprintf(text, sizeof text, "b_min = %s must be below b_max = %s", v1, v2);
        return fail(msg, len, text);
    }
    if (c->rho > 0 && c->eta == 0) {
        py_repr(c->rho, v1, sizeof v1);
        snprintf(text, sizeof text, "rho = %s needs eta > 0: the thresholds learn with the weights "
                 "(set both to 0 to freeze the network)", v1);
        return fail(msg, len, text);
    }
    if (c->k3_min > c->k3_max) {
        py_repr(c->k3_min, v1, sizeof v1); py_repr(c->k3_max, v2, sizeof v2);
        snprintf(text, sizeof text, "k3_min = %s must not exceed k3_max = %s", v1, v2);
        return fail(msg, len, text);
    }
    if (c->kp_min > c->kp_max) {
        py_repr(c->kp_min, v1, sizeof v1); py_repr(c->kp_max, v2, sizeof v2);
        snprintf(text, sizeof text, "kp_min = %s must not exceed kp_max = %s", v1, v2);
        return fail(msg, len, text);
    }
    for (i = 0; i < c->n; i++) {
        double sb, lo, hi;
        if (c->sign_b[i] != -1 && c->sign_b[i] != 1) {
            snprintf(text, sizeof text, "sign_b[%d] = %d; allowed: -1 or 1", i + 1, c->sign_b[i]);
            return fail(msg, len, text);
        }
        if (c->u_min[i] >= c->u_max[i]) {
            py_repr(c->u_min[i], v1, sizeof v1); py_repr(c->u_max[i], v2, sizeof v2);
            snprintf(text, sizeof text, "u_min[%d] = %s must be below u_max[%d] = %s", i + 1, v1, i + 1, v2);
            return fail(msg, len, text);
        }
        if (fabs(c->a0[i]) > c->a_max) {
            py_repr(c->a0[i], v1, sizeof v1);
            hs_fmt_number(v2, sizeof v2, "%g", -c->a_max);
            hs_fmt_number(v3, sizeof v3, "%g", c->a_max);
            snprintf(text, sizeof text, "a0[%d] = %s is outside the projection range; allowed: [%s, %s] (a_max)",
                     i + 1, v1, v2, v3);
            return fail(msg, len, text);
        }
        sb = c->sign_b[i] * c->b0[i];
        if (!(c->b_min <= sb && sb <= c->b_max)) {
            lo = c->sign_b[i] * c->b_min;
            hi = c->sign_b[i] * c->b_max;
            if (hi < lo) { double t = lo; lo = hi; hi = t; }
            py_repr(c->b0[i], v1, sizeof v1);
            hs_fmt_number(v2, sizeof v2, "%g", lo);
            hs_fmt_number(v3, sizeof v3, "%g", hi);
            snprintf(text, sizeof text, "b0[%d] = %s is outside the projection range; allowed: [%s, %s] "
                     "(b_min, b_max, sign_b)", i + 1, v1, v2, v3);
            return fail(msg, len, text);
        }
    }
    if (c->p0 > c->p_max) {
        py_repr(c->p0, v1, sizeof v1); py_repr(c->p_max, v2, sizeof v2);
        snprintf(text, sizeof text, "p0 = %s must not exceed p_max = %s", v1, v2);
        return fail(msg, len, text);
    }
    return 0;
}

/* A copy with the unused channels and the padding zero, so that equal settings
 * are equal bytes (a block's settings are compared with memcmp). */
static void config_copy(hs_config *dst, const hs_config *src)
{
    int n = src->n < 0 ? 0 : (src->n > HS_MAX_CHANNELS ? HS_MAX_CHANNELS : src->n), k;
    memset(dst, 0, sizeof *dst);
    dst->n = src->n;
    for (k = 0; k < hs_config_field_count; k++) {
        const hs_config_field *f = &hs_config_fields[k];
        size_t item = f->kind == HS_FIELD_REAL ? sizeof(double)
                    : (f->kind == HS_FIELD_SEED ? sizeof(unsigned long long) : sizeof(int));
        memcpy((char *)dst + f->offset, (const char *)src + f->offset, f->per_channel ? (size_t)n * item : item);
    }
}

/* ======================================================================= layout */

static size_t align64(size_t x) { return (x + 63u) & ~(size_t)63u; }

/* The header of a block for settings c (which must be allowed): sizes, offsets, total size. */
static void layout(hs_block *h, const hs_config *c)
{
    int n = c->n, m = c->hidden, d = c->input_delay;
    int L = n * (c->y_lags + c->u_lags);
    uint64_t cnt[A_COUNT];
    size_t pos;
    int k;
    memset(h, 0, sizeof *h);
    h->magic = HS_MAGIC;
    h->version = HS_VERSION;
    config_copy(&h->cfg, c);
    h->n = n; h->m = m; h->L = L; h->d = d;
    h->urows = d > 2 ? d : 2;
    h->learn = c->train_passes > 0 && (c->eta > 0 || c->rho > 0);
    h->cb = c->eta > 0 ? sqrt(c->rho / c->eta) : 0.0;
    for (k = A_A; k <= A_RSAT; k++) cnt[k] = (uint64_t)n;
    cnt[A_UH] = (uint64_t)h->urows * n;
    cnt[A_RH] = (uint64_t)d * n;
    cnt[A_FH] = (uint64_t)d * n;
    cnt[A_QH] = 4u * (uint64_t)d * n;
    cnt[A_BG] = 4u * (uint64_t)n;
    cnt[A_W1H] = cnt[A_W1H0] = (uint64_t)m * (L + 1);
    cnt[A_W2H] = cnt[A_W2H0] = (uint64_t)n * (m + 1);
    cnt[A_IA] = (uint64_t)L + 1;
    cnt[A_IH] = (uint64_t)(d - 1) * (L + 1);
    cnt[A_H] = cnt[A_TANH] = cnt[A_ACC] = cnt[A_EDJ] = (uint64_t)m;
    cnt[A_OA] = (uint64_t)m + 1;
    cnt[A_Z] = cnt[A_EDK] = cnt[A_FD] = cnt[A_F0] = (uint64_t)n;
    cnt[A_IPREV] = (uint64_t)L + 1;
    cnt[A_NPHI] = 4u * (uint64_t)n;
    cnt[A_RHAT] = (uint64_t)n;
    pos = align64(sizeof(hs_block));
    for (k = 0; k < A_COUNT; k++) {
        h->off[k] = pos;
        h->len[k] = cnt[k];
        pos += (size_t)cnt[k] * sizeof(double);
    }
    h->size = align64(pos);
}

size_t hs_controller_size(const hs_config *c)
{
    hs_block h;
    if (!c || hs_config_check(c, NULL, 0)) return 0;
    layout(&h, c);
    return (size_t)h.size;
}

/* The initial network from the seed (network.init_params): W1 = uniform(-s, s, (m, L)) / sqrt(L),
 * then W2 = uniform(-s, s, (n, m)) / sqrt(m), thresholds 0; stored as half weights
 * W1h = [W1, b1 / c] / 2, W2h = [W2, b2 / c] / 2 (halfnet.py). */
static void seeded_weights(const hs_block *B, double *W1h, double *W2h)
{
    const hs_config *c = &B->cfg;
    int m = B->m, L = B->L, n = B->n, j, p;
    double s = c->weight_init, s1 = sqrt((double)(L > 1 ? L : 1)), s2 = sqrt((double)m);
    hs_pcg64 g;
    hs_pcg64_seed(&g, c->seed);
    for (j = 0; j < m; j++) {
        for (p = 0; p < L; p++) W1h[j * (L + 1) + p] = 0.5 * (hs_pcg64_uniform(&g, -s, s) / s1);
        W1h[j * (L + 1) + L] = 0.0;
    }
    for (j = 0; j < n; j++) {
        for (p = 0; p < m; p++) W2h[j * (m + 1) + p] = 0.5 * (hs_pcg64_uniform(&g, -s, s) / s2);
        W2h[j * (m + 1) + m] = 0.0;
    }
}

static double spr_gain_of(const hs_config *c, int i, double a, double b);

void hs_controller_reset(void *mem)
{
    hs_block *B = (hs_block *)mem;
    const hs_config *c;
    int n, m, L, i, j;
    double cb;
    if (!B) return;
    c = &B->cfg;
    n = B->n; m = B->m; L = B->L; cb = B->cb;
    /* everything but the initial weights zero, then the initial values */
    memset((char *)B + B->off[A_A], 0, (size_t)(B->size - B->off[A_A]));
    memcpy(ARR(B, A_W1H), CARR(B, A_W1H0), (size_t)B->len[A_W1H] * sizeof(double));
    memcpy(ARR(B, A_W2H), CARR(B, A_W2H0), (size_t)B->len[A_W2H] * sizeof(double));
    ARR(B, A_IA)[L] = cb;
    for (j = 0; j < B->d - 1; j++) ARR(B, A_IH)[j * (L + 1) + L] = cb;
    ARR(B, A_OA)[m] = cb;
    for (i = 0; i < n; i++) {
        ARR(B, A_A)[i] = c->a0[i];
        ARR(B, A_B)[i] = c->b0[i];
        ARR(B, A_P11)[i] = c->p0;
        ARR(B, A_P22)[i] = c->p0;
        ARR(B, A_G)[i] = 1.0;
        ARR(B, A_RQ)[i] = 1.0;
        ARR(B, A_BM)[i] = 1.0;
        ARR(B, A_BZ)[i] = 1.0;
        /* the proportional gain of the initial estimates (step 6) */
        ARR(B, A_KP)[i] = spr_gain_of(c, i, c->a0[i], c->b0[i]);
    }
    B->t = 0;
    B->adapt = 1;
    B->cache = 0;
}

static int init_common(void *mem, size_t size, const hs_config *c, char *msg, size_t len, hs_block *h)
{
    char text[160];
    if (msg && len) msg[0] = '\0';
    if (hs_config_check(c, msg, len)) return 1;
    if (!mem) return fail(msg, len, "the controller memory is missing (NULL)");
    if (((uintptr_t)mem) % 8u != 0) return fail(msg, len, "the controller memory is not 8-byte aligned");
    layout(h, c);
    if (size < h->size) {
        snprintf(text, sizeof text, "the controller memory has %lu bytes; allowed: at least %lu (hs_controller_size)",
                 (unsigned long)size, (unsigned long)h->size);
        return fail(msg, len, text);
    }
    memset(mem, 0, (size_t)h->size);
    memcpy(mem, h, sizeof *h);
    return 0;
}

int hs_controller_init(void *mem, size_t size, const hs_config *c, char *msg, size_t len)
{
    hs_block h, *B;
    if (init_common(mem, size, c, msg, len, &h)) return 1;
    B = (hs_block *)mem;
    B->seeded = 1;
    seeded_weights(B, ARR(B, A_W1H0), ARR(B, A_W2H0));
    hs_controller_reset(mem);
    return 0;
}
/* Half weights with the thresholds folded in: Wh = [W, b / cb] / 2, rows x (cols + 1)
 * (b NULL: zero thresholds; cb = sqrt(rho / eta), 0 when eta = 0). */
static void to_half_weights(double *Wh, const double *W, const double *b, int rows, int cols, double cb)
{
    int j, p;
    for (j = 0; j < rows; j++) {
        double bj = b ? b[j] : 0.0;
        for (p = 0; p < cols; p++) Wh[j * (cols + 1) + p] = 0.5 * W[j * cols + p];
        Wh[j * (cols + 1) + cols] = cb > 0 ? 0.5 * bj / cb : 0.0;
    }
}

static int all_finite(const double *x, int count)
{
    int j;
    for (j = 0; j < count; j++)
        if (!isfinite(x[j])) return 0;
    return 1;
}

/* thresholds finite, and zero where they cannot be folded in (eta = 0 gives cb = 0) */
static int thresholds_ok(const double *b, int count, double cb)
{
    int j;
    for (j = 0; b && j < count; j++)
        if (!isfinite(b[j]) || (b[j] != 0.0 && cb == 0.0)) return 0;
    return 1;
}


int hs_controller_init_weights(void *mem, size_t size, const hs_config *c, const double *W1,
                               const double *b1, const double *W2, const double *b2,
                               char *msg, size_t len)
{
    hs_block h, *B;
    int m, L, n;
    double cb, *W1h, *W2h;
    if (init_common(mem, size, c, msg, len, &h)) return 1;
    if (!W1 || !W2) return fail(msg, len, "the initial weights W1 and W2 are missing (NULL)");
    B = (hs_block *)mem;
    m = B->m; L = B->L; n = B->n; cb = B->cb;
    W1h = ARR(B, A_W1H0);
    W2h = ARR(B, A_W2H0);
    /* every check before anything is written: a refusal leaves the block as it was */
    if (!all_finite(W1, m * L)) return fail(msg, len, "W1 holds non-finite values");
    if (!all_finite(W2, n * m)) return fail(msg, len, "W2 holds non-finite values");
    if (!thresholds_ok(b1, m, cb))
        return fail(msg, len, "b1 holds non-finite values, or non-zero ones with eta = 0");
    if (!thresholds_ok(b2, n, cb))
        return fail(msg, len, "b2 holds non-finite values, or non-zero ones with eta = 0");
    to_half_weights(W1h, W1, b1, m, L, cb);
    to_half_weights(W2h, W2, b2, n, m, cb);
    B->seeded = 0;
    hs_controller_reset(mem);
    return 0;
}

/* ================================================================ the kernels */

/* One channel's estimator: estimates and the distinct entries of its covariance. */
typedef struct { double a, b, p11, p12, p22, nu_f; } rls_channel;
typedef struct { double lam, hs, p_max, p0; } rls_settings;

/* Step 1. RLS (eqs. 39-44) on x = [y(t-1), u(t-d)]:
 *   Px = P x, k = Px / (lam + x'Px), nu = Hs[y - x'theta - f0hat(t)], theta += k nu,
 *   P = (P - k x'P) / lam (eq. 43 with beta1 = lam, beta2 = 1),
 * then the bounded covariance: the trace capped at p_max, P reset to p0 I where
 * rounding made it indefinite. */
static void step1_rls(rls_channel *s, double x1, double x2, double y, double f0, const rls_settings *k)
{
    double p11 = s->p11, p12 = s->p12, p22 = s->p22, a = s->a, b = s->b;
    double lam = k->lam;
    double px1 = p11 * x1 + p12 * x2, px2 = p12 * x1 + p22 * x2;
    double den = (px1 * x1 + px2 * x2) + lam;
    double nu = y - a * x1 - b * x2 - f0, g, tr;
    if (k->hs != 0.0)   /* Hs(z) = (1 - c) / (1 - c z^-1)   -- eq. 44's filter (D15) */
        nu = k->hs * s->nu_f + (1.0 - k->hs) * nu;
    s->nu_f = nu;       /* the error used, the filter's state */
    g = nu / den;
    a += px1 * g;
    b += px2 * g;
    p11 = (p11 - px1 * px1 / den) / lam;
    p12 = (p12 - px2 * px1 / den) / lam;
    p22 = (p22 - px2 * px2 / den) / lam;
    tr = p11 + p22;
    if (tr > k->p_max) {
        double sc = k->p_max / tr;
        p11 = p11 * sc; p12 = p12 * sc; p22 = p22 * sc;
    }
    if (!(p11 > 0.0 && p11 * p22 - p12 * p12 > 0.0)) {
        p11 = k->p0; p12 = 0.0; p22 = k->p0;
    }
    s->a = a; s->b = b; s->p11 = p11; s->p12 = p12; s->p22 = p22;
}

/* Step 2. Projection: |a_hat| <= a_max, b_min <= sign_b b_hat <= b_max (as bounds of b_hat). */
static void step2_project(rls_channel *s, double a_max, double b_lo, double b_hi)
{
    s->a = pmin(pmax(s->a, -a_max), a_max);
    s->b = pmin(pmax(s->b, b_lo), b_hi);
}

/* Output layer (eq. 31): z = W2h [O, c], W2h n x (m + 1) row-major, Oa = [O, c] (m + 1 values). */
static void output_layer(const double *W2h, const double *Oa, int m, int n, double *z)
{
    int j, p;
    for (j = 0; j < n; j++) {
        const double *w = W2h + (size_t)j * (m + 1);
        double s = 0.0;
        for (p = 0; p <= m; p++) s += w[p] * Oa[p];
        z[j] = s;
    }
}

/* Network forward pass (eqs. 29-32) on Ia = [I, c] with the half weights:
 *   O = sigma(W1 I + b1) = (1 + tanh(W1h Ia)) / 2,  z = W2h [O, c]  (tanh: hs_tanh, portable),
 *   f = f_max tanh(z) (bipolar), f_max (1 + tanh z) / 2 (sigmoid), 2 z (linear).
 * Leaves h, tanh(h), [O, c] and z in the work buffers; f into f (n values). */
static void net_forward(hs_block *B, const double *Ia, double *f)
{
    int m = B->m, n = B->n, L1 = B->L + 1, j, p;
    const double *W1h = CARR(B, A_W1H), *W2h = CARR(B, A_W2H);
    double *h = ARR(B, A_H), *t = ARR(B, A_TANH), *Oa = ARR(B, A_OA), *z = ARR(B, A_Z);
    double f_max = B->cfg.f_max;
    for (j = 0; j < m; j++) {
        const double *w = W1h + (size_t)j * L1;
        double s = 0.0;
        for (p = 0; p < L1; p++) s += w[p] * Ia[p];
        h[j] = s;
        t[j] = hs_tanh(s);
        Oa[j] = t[j] * 0.5 + 0.5;
    }
    output_layer(W2h, Oa, m, n, z);
    for (j = 0; f && j < n; j++) {
        if (B->cfg.output == HS_OUTPUT_BIPOLAR) f[j] = f_max * hs_tanh(z[j]);
        else if (B->cfg.output == HS_OUTPUT_SIGMOID) f[j] = f_max * (0.5 + 0.5 * hs_tanh(z[j]));
        else f[j] = 2.0 * z[j];
    }
}

/* Step 3. train_passes back-propagation steps (eqs. 33-38) towards target on Ia.
 * Every pass sees the same input, so the input-to-hidden updates add up: they are
 * accumulated in acc and applied once, pass s getting its pre-activation as
 * h0 + acc |Ia|^2.  With input_delay 1 the first pass reuses the last prediction's
 * forward values (same input, same weights). */
static void step3_train(hs_block *B, const double *target, const double *Ia, int reuse)
{
    const hs_config *c = &B->cfg;
    int m = B->m, n = B->n, L1 = B->L + 1, s, j, k;
    double *W1h = ARR(B, A_W1H), *W2h = ARR(B, A_W2H);
    double *h0 = ARR(B, A_H), *t = ARR(B, A_TANH), *Oa = ARR(B, A_OA), *z = ARR(B, A_Z);
    double *acc = ARR(B, A_ACC), *edk = ARR(B, A_EDK);
    double eta_half = 0.5 * c->eta, f_max = c->f_max, gk = eta_half * 0.5 * f_max, ss = 0.0;
    if (!(reuse && B->cache)) net_forward(B, Ia, NULL);
    for (s = 0; s < c->train_passes; s++) {
        if (s) {
            /* forward (eqs. 29-32) with W1h + acc Ia': h = h0 + acc |Ia|^2 */
            if (s == 1) {
                ss = 0.0;
                for (j = 0; j < L1; j++) ss += Ia[j] * Ia[j];
            }
            for (j = 0; j < m; j++) {
                t[j] = hs_tanh(h0[j] + acc[j] * ss);
                Oa[j] = t[j] * 0.5 + 0.5;
            }
            output_layer(W2h, Oa, m, n, z);
        }
        /* delta_k = f'(net) (f_kd - f)   -- eq. 37; edk = (eta / 2) delta_k */
        for (k = 0; k < n; k++) {
            if (c->output == HS_OUTPUT_BIPOLAR) {
                /* f = f_max tau, tau = tanh(z): f' = (f_max / 2) (1 - tau^2) */
                double ta = hs_tanh(z[k]);
                edk[k] = (1.0 - ta * ta) * (target[k] - f_max * ta) * gk;
            } else if (c->output == HS_OUTPUT_SIGMOID) {
                double f = f_max * (0.5 + 0.5 * hs_tanh(z[k]));
                edk[k] = f * (1.0 - f / f_max) * (target[k] - f);
                edk[k] *= eta_half;
            } else {
                edk[k] = target[k] - 2.0 * z[k];
                edk[k] *= eta_half;
            }
        }
        /* delta_j = O (1 - O) sum_k delta_k W_kj = (1 - t^2) / 2 (delta_k . W2h)   -- eq. 38,
           taken before W2h changes; then W_kj += eta delta_k O_j, beta_k += rho delta_k
           (half weights: eta / 2)   -- eqs. 34, 36 */
        for (j = 0; j < m; j++) {
            double sum = 0.0, edj;
            for (k = 0; k < n; k++) sum += edk[k] * W2h[(size_t)k * (m + 1) + j];
            edj = (1.0 - t[j] * t[j]) * sum;
            edj *= 0.5;
            acc[j] = s ? acc[j] + edj : edj;
        }
        for (k = 0; k < n; k++) {
            double *w = W2h + (size_t)k * (m + 1);
            for (j = 0; j <= m; j++) w[j] += edk[k] * Oa[j];
        }
    }
    /* W_jp += eta delta_j I_p, beta_j += rho delta_j  (half weights: eta / 2)   -- eqs. 33, 35 */
    for (j = 0; j < m; j++) {
        double *w = W1h + (size_t)j * L1;
        for (k = 0; k < L1; k++) w[k] += acc[j] * Ia[k];
    }
    B->cache = 0;
}

/* Step 4. The network input I(t) = [y(t) .. y(t-y_lags+1), u(t-1) .. u(t-u_lags)]
 * (eq. 26), shifted in place, and the prediction f0hat(t+d) on it, clipped to
 * [-f_max, f_max] for the linear unit. */
static void step4_predict(hs_block *B, const double *y, double *f0)
{
    const hs_config *c = &B->cfg;
    int n = B->n, yl = c->y_lags, ul = c->u_lags, j;
    double *Ia = ARR(B, A_IA);
    const double *u1 = CARR(B, A_UH);   /* uh[0] = u(t-1) */
    size_t row = (size_t)n * sizeof(double);
    if (yl > 1) memmove(Ia + n, Ia, (size_t)(yl - 1) * row);
    memcpy(Ia, y, row);
    if (ul) {
        if (ul > 1) memmove(Ia + (size_t)(yl + 1) * n, Ia + (size_t)yl * n, (size_t)(ul - 1) * row);
        memcpy(Ia + (size_t)yl * n, u1, row);
    }
    net_forward(B, Ia, f0);
    B->cache = 1;
    if (c->output == HS_OUTPUT_LINEAR)
        for (j = 0; j < n; j++) f0[j] = pmin(pmax(f0[j], -c->f_max), c->f_max);
}

/* D19's factor c = num / den in [0, 1] (0 while den = 0): near 1 on a smooth reference, 0 on steps. */
static double smoothness(double num, double den)
{
    return den > 0.0 ? pmin(pmax(num / den, 0.0), 1.0) : 0.0;
}

/* Step 5 (first part). The set-point the control aims at (D19): the reference's
 * increments dr(t) = r(t) - r(t-1) fitted by dr(t) = c dr(t-1) with forgetting lam
 * (scalar RLS: num = lam num + dr dr(t-1), den = lam den + dr(t-1)^2, c = num / den
 * in [0, 1], 0 while den = 0), r_hat = r + d c dr: steps give c = 0, smooth
 * references c near 1, a linear extrapolation over the d samples of delay. */
static double step5_reference(double r, double r1, double r2, double *num, double *den, double lam, int d)
{
    double dr = r - r1, dr1 = r1 - r2;
    *num = lam * *num + dr * dr1;
    *den = lam * *den + dr1 * dr1;
    return r + (double)d * smoothness(*num, *den) * dr;
}

/* Step 5. Tracking error (eq. 7) e = r - y; with d > 1 the control acts on
 * ec = r(t) - y(t+d-1), y(t+d-1) predicted by the model from the inputs already
 * applied (a Smith-predictor reading): y <- a y + b u(t+j-d) + f0hat(t+j). */
static double step5_error(const hs_block *B, int i, double r, double y, double a, double b)
{
    int d = B->d, n = B->n, j;
    const double *uh = CARR(B, A_UH), *fh = CARR(B, A_FH);
    double yp = y;
    if (d == 1) return r - y;
    for (j = 1; j < d; j++)
        yp = a * yp + b * uh[(size_t)(d - 1 - j) * n + i] + fh[(size_t)j * n + i];
    return r - yp;
}

/* Step 6. Proportional gain from the SPR condition 1 + b kp > |a| (eqs. 16-17):
 * kp = (|a_hat| + delta - 1) / b_hat, kept stabilising, |a_hat - b_hat kp| <= pole
 * (pole = 0: off; applied where a_hat < 0 or where |delta - 1| > pole), then
 * bounded to [kp_lo, kp_hi]. */
static double step6_spr_gain(double a, double b, double delta1, double pole, int pole_nonneg,
                             double kp_lo, double kp_hi)
{
    double kp = (fabs(a) + delta1) / b;
    if (pole != 0.0 && (a < 0.0 || pole_nonneg)) {
        double k1 = (a - pole) / b, k2 = (a + pole) / b;
        kp = k1 <= k2 ? pmin(pmax(kp, k1), k2) : pmin(pmax(kp, k2), k1);
    }
    return pmin(pmax(kp, kp_lo), kp_hi);
}

/* Step 6 under the limit-cycle guard (D17): kp = kp_s + g (kp - kp_s), bounded again
 * to [kp_lo, kp_hi]; kp_s = (a_hat - 1) / b_hat for a_hat > 1, (a_hat + 1) / b_hat for
 * a_hat < -1, else 0: the gain of least magnitude that keeps the model's pole
 * a_hat - b_hat kp inside the unit circle, so backing off never leaves the model unstable. */
static double step6_guarded_gain(double kp, double a, double b, double g, double kp_lo, double kp_hi)
{
    double ks = 0.0;
    if (a > 1.0) ks = (a - 1.0) / b;
    else if (a < -1.0) ks = (a + 1.0) / b;
    return pmin(pmax(ks + g * (kp - ks), kp_lo), kp_hi);
}

/* Step 6 for channel i of settings c. */
static double spr_gain_of(const hs_config *c, int i, double a, double b)
{
    int pos = c->sign_b[i] > 0;
    double pole = is_off(c->pole_max) ? 0.0 : c->pole_max;
    int pole_nonneg = pole != 0.0 && fabs(c->delta - 1.0) > pole;
    return step6_spr_gain(a, b, c->delta - 1.0, pole, pole_nonneg,
                          pos ? c->kp_min : -c->kp_max, pos ? c->kp_max : -c->kp_min);
}

/* The settings of one channel's adaptive law. */
typedef struct {
    double sign, lam[4], lo[4], hi[4], leakage, dead_zone, kscale, b;
    int normalize;
} gain_settings;

/* Step 7. Adaptive gains (eqs. 18-22): k_j = (1 - leakage) k_j + l lam_j q_j ea
 * (l = sign b, eq. 22), no step while |ea| <= dead_zone, the step divided by
 * m^2 = 1 + q'q when normalised, every gain kept in [lo_j, hi_j] (k_max, the k3
 * range, the signs of k1 and k4: D9, D10, D12), and |k1|, |k4| <= k_scale / |b_hat|
 * (D11); the step times rate (D23).  k: k(t-1) on entry, after leakage on exit (what
 * anti-windup falls back to, D13); kn: the new gains. */
static void step7_gains(double *k, const double *q, double ea, const gain_settings *g, double rate, double *kn)
{
    double k1 = k[0], k2 = k[1], k3 = k[2], k4 = k[3], gain;
    if (g->leakage != 0.0) {
        /* sigma-modification: k = (1 - sigma) k before the step */
        double sl = 1.0 - g->leakage;
        k1 = sl * k1; k2 = sl * k2; k3 = sl * k3; k4 = sl * k4;
        k[0] = k1; k[1] = k2; k[2] = k3; k[3] = k4;
    }
    gain = fabs(ea) > g->dead_zone ? g->sign * ea : 0.0;
    if (g->normalize) gain /= 1.0 + (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    gain *= rate;   /* D23's factor (1 when off) */
    kn[0] = pmin(pmax(k1 + g->lam[0] * q[0] * gain, g->lo[0]), g->hi[0]);
    kn[1] = pmin(pmax(k2 + g->lam[1] * q[1] * gain, g->lo[1]), g->hi[1]);
    kn[2] = pmin(pmax(k3 + g->lam[2] * q[2] * gain, g->lo[2]), g->hi[2]);
    kn[3] = pmin(pmax(k4 + g->lam[3] * q[3] * gain, g->lo[3]), g->hi[3]);
    if (g->kscale != 0.0 && (fabs(kn[0] * g->b) > g->kscale || fabs(kn[3] * g->b) > g->kscale)) {
        /* |k1|, |k4| <= k_scale / |b_hat|, around 1/b and -1/b */
        double bound = g->kscale / fabs(g->b);
        kn[0] = pmin(pmax(kn[0], -bound), bound);
        kn[3] = pmin(pmax(kn[3], -bound), bound);
    }
}

/* Step 8. Control law (eqs. 8-10): u = kp ec + k1 r + k2 r(t-1) + k3 du(t-1) + k4 f0hat,
 * plus the integral z of D21 only when it is nonzero (with the integral off, or still
 * at 0, u is the paper's sum to the bit). */
static double step8_control(double kp, double ec, const double *k, const double *p, double z)
{
    double u = kp * ec + (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + k[3] * p[3]);
    if (z != 0.0) u += z;
    return u;
}

/* Step 7b. The leaky integral of the causal error (D21): dz = gain g ec / b (ec =
 * r_aim(t-d) - y(t), g the guard's scale of D17), none where anti-windup is on and the
 * last sample saturated on the side dz pushes to (sat dz > 0); returns
 * min(max(keep z + dz, u_lo), u_hi), keep = 1 - integral_leak. */
static double step7b_integral(double z, double ec, double b, double g, double sat, double gain, double keep,
                              double u_lo, double u_hi, int aw)
{
    double dz = gain * g * ec / b;
    if (aw && sat * dz > 0.0) dz = 0.0;
    return pmin(pmax(keep * z + dz, u_lo), u_hi);
}

/* Step 8 with anti-windup (D13, D18): with the new gains kn inside the limits u
 * is applied; else the adaptive step is undone (conditional integration), or
 * with `partial`, where u with the gains k before the step is inside the limits,
 * the fraction s = (u_lim - u_k) / (u_new - u_k) of the step kept, which takes u
 * exactly to the limit it crossed.  kn becomes the gains kept; *u, *uc the
 * unlimited and limited control; returns sat: +1 (-1) if u with the new gains
 * lay above (below) the limits, else 0. */
static int step8_limit(double kp, double ec, const double *k, double *kn, const double *p,
                       double u_lo, double u_hi, int partial, double z, double *u, double *uc)
{
    double uu = step8_control(kp, ec, kn, p, z), ul = pmin(pmax(uu, u_lo), u_hi), u0, uc0;
    int sat, j;
    if (ul == uu) {
        *u = uu; *uc = ul;
        return 0;
    }
    sat = uu > ul ? 1 : -1;
    u0 = step8_control(kp, ec, k, p, z);
    uc0 = pmin(pmax(u0, u_lo), u_hi);
    if (partial && u0 == uc0) {
        /* keep the part of the step that takes u to the limit */
        double s = (ul - u0) / (uu - u0);
        for (j = 0; j < 4; j++) kn[j] = k[j] + s * (kn[j] - k[j]);
        u0 = step8_control(kp, ec, kn, p, z);
        uc0 = pmin(pmax(u0, u_lo), u_hi);
    } else {
        for (j = 0; j < 4; j++) kn[j] = k[j];
    }
    *u = u0; *uc = uc0;
    return sat;
}

/* The limit-cycle guard (D17) at the end of step 8: a saturation on the side
 * opposite to the last one within the window (a reversal: the signature of a
 * limit cycle at the output limits) multiplies the kp scale g by `factor`, unless the
 * set-point r moved towards the new side by more than excuse |e| since the last
 * saturation, r_sat (D24: the reference asked for both limits; excuse = +inf: never, as
 * inf * 0 is NaN); each sample without saturation moves g towards 1 by recovery (1 - g)
 * and shortens the window. */
static void backoff_update(double *g, double *side, double *left, double *r_sat, int sat, double r, double e,
                           double factor, double window, double recovery, double excuse)
{
    if (sat) {
        if ((double)sat == -*side && !((double)sat * (r - *r_sat) > excuse * fabs(e))) *g *= factor;
        *side = (double)sat;
        *left = window;
        *r_sat = r;
        return;
    }
    *g += recovery * (1.0 - *g);
    if (*left > 0.0) {
        *left -= 1.0;
        if (*left <= 0.0) *side = 0.0;
    }
}

/* The ringing guard (D22) at the start of step 6: with f = RING_FORGETTING the sums
 * c1 = f c1 + ec e1, c2 = f c2 + ec e2, c0 = f c0 + (ec^2 + e1^2) / 2 of the causal error
 * ec and its two previous values e1, e2; where they show an error alternating from sample
 * to sample (c0 > 0, c1 < -RING_LAG1 c0, c2 > RING_LAG2 c0: a closed-loop pole near -1)
 * the kp scale q = max(RING_MIN, factor q), else q += recovery (1 - q); then e2 = e1,
 * e1 = ec.  s = [c0, c1, c2, e1, e2, q]. */
#define RING_FORGETTING 0.9
#define RING_LAG1 0.1
#define RING_LAG2 0.5
#define RING_MIN 0.1
static void ring_update(double *s, double ec, double factor, double recovery)
{
    double f = RING_FORGETTING, c0 = s[0], c1 = s[1], c2 = s[2], e1 = s[3], e2 = s[4], q = s[5];
    c1 = f * c1 + ec * e1;
    c2 = f * c2 + ec * e2;
    c0 = f * c0 + 0.5 * (ec * ec + e1 * e1);
    if (c0 > 0.0 && c1 < -RING_LAG1 * c0 && c2 > RING_LAG2 * c0)
        q = pmax(RING_MIN, factor * q);
    else
        q += recovery * (1.0 - q);
    s[0] = c0; s[1] = c1; s[2] = c2; s[3] = ec; s[4] = e1; s[5] = q;
}

/* The adaptive rates (D23): a multiplier m in [1, m_max] rises by BOOST_UP each sample the
 * gradient agrees with its running mean (agree > 0), falls to max(1, BOOST_DOWN m) when it
 * disagrees; the mean forgets by BOOST_FORGETTING. */
#define BOOST_UP 0.05
#define BOOST_DOWN 0.8
#define BOOST_FORGETTING 0.8
static double boost(double agree, double m, double m_max)
{
    if (agree > 0.0) return pmin(m_max, m + BOOST_UP);
    if (agree < 0.0) return pmax(1.0, BOOST_DOWN * m);
    return m;
}

/* D23 for the gains: s = [mean1..mean4] and *m, the gradient q_j ea. */
static void rate_update(double *s, double *m, const double *q, double ea, double m_max)
{
    double g1 = q[0] * ea, g2 = q[1] * ea, g3 = q[2] * ea, g4 = q[3] * ea;
    double f = BOOST_FORGETTING, h = 1.0 - BOOST_FORGETTING;
    *m = boost(g1 * s[0] + g2 * s[1] + g3 * s[2] + g4 * s[3], *m, m_max);
    s[0] = f * s[0] + h * g1; s[1] = f * s[1] + h * g2; s[2] = f * s[2] + h * g3; s[3] = f * s[3] + h * g4;
}

/* D23 for the integral: the causal error ec against its mean. */
static void integral_rate_update(double *mean, double *m, double ec, double m_max)
{
    *m = boost(ec * *mean, *m, m_max);
    *mean = BOOST_FORGETTING * *mean + (1.0 - BOOST_FORGETTING) * ec;
}

/* The settings of channel i's adaptive law (the core's _k_lo/_k_hi). */
static void gains_of(const hs_config *c, int i, double b, gain_settings *g)
{
    double km = c->k_max;
    int pos = c->sign_b[i] > 0, j;
    g->sign = (double)c->sign_b[i];
    g->lam[0] = c->lam1[i]; g->lam[1] = c->lam2[i]; g->lam[2] = c->lam3[i]; g->lam[3] = c->lam4[i];
    for (j = 0; j < 4; j++) { g->lo[j] = -km; g->hi[j] = km; }
    g->lo[2] = pmax(-km, c->k3_min);
    g->hi[2] = pmin(km, c->k3_max);
    if (c->sign_projection) {
        g->lo[0] = pos ? 0.0 : -km; g->hi[0] = pos ? km : 0.0;
        g->lo[3] = pos ? -km : 0.0; g->hi[3] = pos ? 0.0 : km;
    }
    g->leakage = c->leakage;
    g->dead_zone = c->dead_zone;
    g->normalize = c->normalize;
    g->kscale = is_off(c->k_scale) ? 0.0 : c->k_scale;
    g->b = b;
}

/* ==================================================================== the step */

/* in_range (core/state.py): the first channel outside [-lim, lim] or not finite. */
static int check_input(const double *v, int n, const char *name, double lim, char *msg, size_t len)
{
    int i;
    char val[40], text[200];
    for (i = 0; i < n; i++) {
        if (!(-lim <= v[i] && v[i] <= lim)) {
            py_repr(v[i], val, sizeof val);
            char lb[32];
            hs_fmt_number(lb, sizeof lb, "%g", lim);
            snprintf(text, sizeof text, "%s[%d] = %s is not allowed; allowed: finite values in [-%s, %s] (input_max)",
                     name, i + 1, val, lb, lb);
            return fail(msg, len, text);
        }
    }
    return 0;
}

int hs_controller_step(void *mem, const double *r, const double *y, double *u, char *msg, size_t len)
{
    hs_block *B = (hs_block *)mem;
    const hs_config *c;
    int n, d, L, i, j, adapt;
    size_t row;
    double *a_l, *b_l, *uh, *rh, *fh, *qh, *y1, *u_l, *e_l, *kp_l, *f0, *Ia, *Ih, *K[4], *Q, *N;
    const double *ud, *u1, *u2, *rp, *rd, *rr;
    double delta1, pole;
    int pole_nonneg, causal, first_done, backoff;
    double *G, *SIDE, *LEFT, *ZI, *ZSAT, keep;
    double *RQ, *RC0, *RC1, *RC2, *RE1, *RE2;
    double *BM, *BZ, *BE, *BG, *RSAT, *rnum, *rden;
    int ring, rboost, zboost;

    if (msg && len) msg[0] = '\0';
    if (!B || !r || !y) return fail(msg, len, "hs_controller_step: mem, r and y must not be NULL") + 1;
    c = &B->cfg;
    n = B->n; d = B->d; L = B->L;
    if (check_input(r, n, "r", c->input_max, msg, len)) return 1;
    if (check_input(y, n, "y", c->input_max, msg, len)) return 1;

    row = (size_t)n * sizeof(double);
    a_l = ARR(B, A_A); b_l = ARR(B, A_B); y1 = ARR(B, A_Y1); u_l = ARR(B, A_U);
    e_l = ARR(B, A_E); kp_l = ARR(B, A_KP); f0 = ARR(B, A_F0);
    uh = ARR(B, A_UH); rh = ARR(B, A_RH); fh = ARR(B, A_FH); qh = ARR(B, A_QH);
    Ia = ARR(B, A_IA); Ih = ARR(B, A_IH);
    K[0] = ARR(B, A_K1); K[1] = ARR(B, A_K2); K[2] = ARR(B, A_K3); K[3] = ARR(B, A_K4);

    if (B->t == 0) {
        /* start-up: the plant at rest before the first sample, y(-1) = .. = y(0),
           u(-1) = u(-2) = .. = 0, r(-1) = r(0); so are the earlier network inputs */
        for (j = 0; j < c->y_lags; j++) memcpy(Ia + (size_t)j * n, y, row);
        memcpy(y1, y, row);
        for (j = 0; j < d; j++) memcpy(rh + (size_t)j * n, r, row);
        for (j = 0; j < d - 1; j++) memcpy(Ih + (size_t)j * (L + 1), Ia, (size_t)(L + 1) * sizeof(double));
        memcpy(ARR(B, A_RX1), r, row);
        memcpy(ARR(B, A_RX2), r, row);
    }
    rr = r;
    rnum = ARR(B, A_RNUM); rden = ARR(B, A_RDEN);
    if (c->ref_predict) {
        /* 5 (first part). the set-point the control aims at: r extrapolated by d samples (D19) */
        double *rx1 = ARR(B, A_RX1), *rx2 = ARR(B, A_RX2);
        double *rhat = ARR(B, A_RHAT);
        for (i = 0; i < n; i++)
            rhat[i] = step5_reference(r[i], rx1[i], rx2[i], &rnum[i], &rden[i], c->ref_forgetting, d);
        memcpy(rx2, rx1, row);
        memcpy(rx1, r, row);
        rr = rhat;
    }
    adapt = B->adapt;
    u1 = uh;                          /* u(t-1) */
    u2 = uh + n;                      /* u(t-2) */
    ud = uh + (size_t)(d - 1) * n;    /* u(t-d) */
    if (d > 1) memcpy(ARR(B, A_IPREV), Ia, (size_t)(L + 1) * sizeof(double));   /* I(t-1) */

    if (adapt && B->t > 0) {
        rls_settings ks;
        double *fd = ARR(B, A_FD), *p11 = ARR(B, A_P11), *p12 = ARR(B, A_P12), *p22 = ARR(B, A_P22);
        double *nuf = ARR(B, A_NUF), f_lo, f_hi;
        const double *f0t = fh;       /* fh[0] = f0hat(t) */
        ks.lam = c->forgetting; ks.hs = c->hs_pole; ks.p_max = c->p_max; ks.p0 = c->p0;
        f_lo = c->output == HS_OUTPUT_SIGMOID ? 0.0 : -c->f_max;
        f_hi = c->f_max;
        for (i = 0; i < n; i++) {
            rls_channel s;
            int pos = c->sign_b[i] > 0;
            double x1 = y1[i], x2 = ud[i];
            s.a = a_l[i]; s.b = b_l[i]; s.p11 = p11[i]; s.p12 = p12[i]; s.p22 = p22[i]; s.nu_f = nuf[i];
            /* 1. RLS (eqs. 39-44) */
            step1_rls(&s, x1, x2, y[i], f0t[i], &ks);
            /* 2. projection */
            step2_project(&s, c->a_max, pos ? c->b_min : -c->b_max, pos ? c->b_max : -c->b_min);
            a_l[i] = s.a; b_l[i] = s.b; p11[i] = s.p11; p12[i] = s.p12; p22[i] = s.p22; nuf[i] = s.nu_f;
            /* 3. training target (eqs. 28, 45): fd = y - a_hat y(t-1) - b_hat u(t-d) */
            fd[i] = pmin(pmax(y[i] - s.a * x1 - s.b * x2, f_lo), f_hi);
        }
        if (B->learn) {
            /* on I(t-d), whose prediction was f0hat(t): for d = 1 still in the input buffer */
            if (d == 1) step3_train(B, fd, Ia, 1);
            else step3_train(B, fd, Ih + (size_t)(d - 2) * (L + 1), 0);
        }
    }

    /* 4. predict the modelling error of sample t+d (eq. 26) on I(t) */
    step4_predict(B, y, f0);

    /* 5.-8. per channel: error, SPR gain, adaptive gains, limited control law */
    delta1 = c->delta - 1.0;
    pole = is_off(c->pole_max) ? 0.0 : c->pole_max;
    pole_nonneg = pole != 0.0 && fabs(c->delta - 1.0) > pole;
    causal = c->causal_adaptation;
    first_done = B->t > 0;
    backoff = c->backoff < 1.0;   /* the limit-cycle guard, off for backoff = 1 */
    G = ARR(B, A_G); SIDE = ARR(B, A_SIDE); LEFT = ARR(B, A_LEFT);
    ZI = ARR(B, A_ZI); ZSAT = ARR(B, A_ZSAT);
    RQ = ARR(B, A_RQ); RC0 = ARR(B, A_RC0); RC1 = ARR(B, A_RC1); RC2 = ARR(B, A_RC2);
    RE1 = ARR(B, A_RE1); RE2 = ARR(B, A_RE2);
    ring = c->ring_backoff < 1.0;   /* the ringing guard, off for ring_backoff = 1 */
    /* the adaptive rates (D23), off for rate_boost = 1 (integral_boost = 1) */
    rboost = c->rate_boost > 1.0;
    zboost = c->integral_boost > 1.0;
    BM = ARR(B, A_BM); BZ = ARR(B, A_BZ); BE = ARR(B, A_BE); BG = ARR(B, A_BG); RSAT = ARR(B, A_RSAT);
    keep = 1.0 - c->integral_leak;
    rp = rh;                               /* r(t-1) */
    rd = rh + (size_t)(d - 1) * n;         /* r(t-d) */
    Q = qh + (size_t)(4 * d - 4) * n;      /* phi(t-d), rows of n */
    /* phi(t): for d = 1 written over phi(t-1), channel by channel after it is read */
    N = d == 1 ? Q : ARR(B, A_NPHI);
    for (i = 0; i < n; i++) {
        double ri = rr[i], yi = y[i], a = a_l[i], b = b_l[i], e, ec, kp, kp_lo, kp_hi, uu, uc, zi = 0.0;
        /* D19's c, for D23 (only where a rate uses it) */
        double cs = c->ref_predict && (rboost || zboost) ? smoothness(rnum[i], rden[i]) : 0.0;
        double p[4], k[4], kn[4];
        int pos = c->sign_b[i] > 0, sat;
        /* 5. tracking error (eq. 7) of the reference given; the control acts on that of r_hat */
        e = r[i] - yi;
        ec = step5_error(B, i, ri, yi, a, b);
        /* 6. proportional gain (eqs. 16-17), bounded */
        kp_lo = pos ? c->kp_min : -c->kp_max;
        kp_hi = pos ? c->kp_max : -c->kp_min;
        kp = step6_spr_gain(a, b, delta1, pole, pole_nonneg, kp_lo, kp_hi);
        /* scaled towards the least stabilising gain by the limit-cycle guard's g (D17) and
           the ringing guard's q (D22), which watches the causal error r_aim(t-d) - y(t) */
        if (ring) {
            if (adapt && first_done) {
                double s[6];
                s[0] = RC0[i]; s[1] = RC1[i]; s[2] = RC2[i]; s[3] = RE1[i]; s[4] = RE2[i]; s[5] = RQ[i];
                ring_update(s, rd[i] - yi, c->ring_backoff, c->ring_recovery);
                RC0[i] = s[0]; RC1[i] = s[1]; RC2[i] = s[2]; RE1[i] = s[3]; RE2[i] = s[4]; RQ[i] = s[5];
            }
            kp = step6_guarded_gain(kp, a, b, backoff ? G[i] * RQ[i] : RQ[i], kp_lo, kp_hi);
        } else if (backoff) {
            kp = step6_guarded_gain(kp, a, b, G[i], kp_lo, kp_hi);
        }
        /* 7. adaptive gains (eqs. 18-22), phi = [r, r(t-1), du(t-1), f0hat] */
        p[0] = ri; p[1] = rp[i]; p[2] = u1[i] - u2[i]; p[3] = f0[i];
        for (j = 0; j < 4; j++) k[j] = K[j][i];
        if (adapt) {
            gain_settings g;
            double q[4], ea, rate = 1.0;
            gains_of(c, i, b, &g);
            if (causal) {
                /* phi(t-d) with eps(t) = r(t-d) - y(t): the gains of t-d set u(t-d), seen in y(t) */
                for (j = 0; j < 4; j++) q[j] = Q[(size_t)j * n + i];
                ea = first_done ? rd[i] - yi : 0.0;
            } else {
                for (j = 0; j < 4; j++) q[j] = p[j];
                ea = ri - yi;
            }
            if (rboost) {
                /* D23: the rate of the gains follows the agreement of the gradient with its mean */
                double s[4];
                for (j = 0; j < 4; j++) s[j] = BG[(size_t)j * n + i];
                rate_update(s, &BM[i], q, ea, c->rate_boost);
                for (j = 0; j < 4; j++) BG[(size_t)j * n + i] = s[j];
                rate = 1.0 + cs * (BM[i] - 1.0);
            }
            step7_gains(k, q, ea, &g, rate, kn);
        } else {
            for (j = 0; j < 4; j++) kn[j] = k[j];
        }
        /* 7b. the leaky integral of the causal error r_aim(t-d) - y(t) (D21; none at t = 0),
           frozen while the last sample saturated on the side it pushes to */
        if (c->integral != 0.0) {
            zi = ZI[i];
            if (first_done) {
                double gz = c->integral;
                if (zboost) {
                    /* D23 for the integral: its gain follows the agreement of the causal error with its mean */
                    integral_rate_update(&BE[i], &BZ[i], rd[i] - yi, c->integral_boost);
                    gz = c->integral * (1.0 + cs * (BZ[i] - 1.0));
                }
                zi = ZI[i] = step7b_integral(zi, rd[i] - yi, b, G[i], ZSAT[i], gz, keep, c->u_min[i],
                                             c->u_max[i], c->anti_windup);
            }
        }
        /* 8. control law (eqs. 8-10) plus z, limited to [u_min, u_max] */
        if (c->anti_windup && adapt) {
            /* anti-windup: undo the adaptive step beyond the limit (D13, D18; the leakage kept) */
            sat = step8_limit(kp, ec, k, kn, p, c->u_min[i], c->u_max[i], c->windup_partial, zi, &uu, &uc);
        } else {
            uu = step8_control(kp, ec, kn, p, zi);
            uc = pmin(pmax(uu, c->u_min[i]), c->u_max[i]);
            sat = uc == uu ? 0 : (uu > uc ? 1 : -1);
        }
        if (backoff && adapt)
            /* the limit-cycle guard (D17): back off kp at each reversal of the saturation (D24:
               not at one the set-point made) */
            backoff_update(&G[i], &SIDE[i], &LEFT[i], &RSAT[i], sat, r[i], e, c->backoff,
                           (double)c->backoff_window, c->backoff_recovery, c->reversal_excuse);
        ZSAT[i] = (double)sat;
        for (j = 0; j < 4; j++) {
            K[j][i] = kn[j];
            N[(size_t)j * n + i] = p[j];
        }
        e_l[i] = e; kp_l[i] = kp; u_l[i] = uc;
    }

    /* advance the histories */
    memmove(uh + n, uh, (size_t)(B->urows - 1) * row);
    memcpy(uh, u_l, row);
    if (d > 1) memmove(rh + n, rh, (size_t)(d - 1) * row);
    memcpy(rh, rr, row);
    if (d > 1) memmove(fh, fh + n, (size_t)(d - 1) * row);
    memcpy(fh + (size_t)(d - 1) * n, f0, row);
    memcpy(y1, y, row);
    if (d > 1) {
        memmove(qh + (size_t)4 * n, qh, (size_t)(4 * d - 4) * row);
        memcpy(qh, N, 4 * row);
        if (d > 2) memmove(Ih + (L + 1), Ih, (size_t)(d - 2) * (L + 1) * sizeof(double));
        memcpy(Ih, ARR(B, A_IPREV), (size_t)(L + 1) * sizeof(double));
    }
    B->t += 1;
    if (u) memcpy(u, u_l, row);
    return 0;
}

/* ================================================================== accessors */

void hs_controller_set_adapt(void *mem, int adapt)
{
    if (mem) ((hs_block *)mem)->adapt = adapt ? 1 : 0;
}

int hs_controller_get_adapt(const void *mem)
{
    return mem ? ((const hs_block *)mem)->adapt : 0;
}

double hs_controller_value(const void *mem, int which, int channel)
{
    const hs_block *B = (const hs_block *)mem;
    int i = channel;
    if (!B || i < 0 || i >= B->n) return NAN;
    switch (which) {
    case HS_U: return CARR(B, A_U)[i];
    case HS_E: return CARR(B, A_E)[i];
    case HS_A_HAT: return CARR(B, A_A)[i];
    case HS_B_HAT: return CARR(B, A_B)[i];
    case HS_F0_HAT: return CARR(B, A_FH)[(size_t)(B->d - 1) * B->n + i];
    case HS_KP: return CARR(B, A_KP)[i];
    case HS_K1: return CARR(B, A_K1)[i];
    case HS_K2: return CARR(B, A_K2)[i];
    case HS_K3: return CARR(B, A_K3)[i];
    case HS_K4: return CARR(B, A_K4)[i];
    case HS_SPR_OK:
        /* eq. 17 with the gain in use: 1 + b_hat kp > |a_hat| */
        return 1.0 + CARR(B, A_B)[i] * CARR(B, A_KP)[i] > fabs(CARR(B, A_A)[i]) ? 1.0 : 0.0;
    default: return NAN;
    }
}

long long hs_controller_samples(const void *mem)
{
    return mem ? (long long)((const hs_block *)mem)->t : 0;
}

const hs_config *hs_controller_config(const void *mem)
{
    return mem ? &((const hs_block *)mem)->cfg : NULL;
}

void hs_controller_network(const void *mem, double *W1, double *b1, double *W2, double *b2)
{
    const hs_block *B = (const hs_block *)mem;
    const double *W1h, *W2h;
    int m, L, n, j, p;
    double cb;
    if (!B) return;
    m = B->m; L = B->L; n = B->n; cb = B->cb;
    W1h = CARR(B, A_W1H); W2h = CARR(B, A_W2H);
    for (j = 0; j < m; j++) {
        if (W1) for (p = 0; p < L; p++) W1[j * L + p] = 2.0 * W1h[j * (L + 1) + p];
        if (b1) b1[j] = 2.0 * cb * W1h[j * (L + 1) + L];
    }
    for (j = 0; j < n; j++) {
        if (W2) for (p = 0; p < m; p++) W2[j * m + p] = 2.0 * W2h[j * (m + 1) + p];
        if (b2) b2[j] = 2.0 * cb * W2h[j * (m + 1) + m];
    }
}

/* The core's state keys (HyperstableController.get_state) and their arrays. */
static const struct { const char *key; int arr; } STATE_KEYS[] = {
    {"a", A_A}, {"b", A_B}, {"p11", A_P11}, {"p12", A_P12}, {"p22", A_P22}, {"nu_f", A_NUF},
    {"k1", A_K1}, {"k2", A_K2}, {"k3", A_K3}, {"k4", A_K4}, {"y1", A_Y1}, {"e", A_E}, {"kp", A_KP},
    {"u", A_U}, {"g", A_G}, {"side", A_SIDE}, {"left", A_LEFT}, {"rx1", A_RX1}, {"rx2", A_RX2},
    {"rnum", A_RNUM}, {"rden", A_RDEN}, {"z", A_ZI}, {"zsat", A_ZSAT},
    {"rq", A_RQ}, {"rc0", A_RC0}, {"rc1", A_RC1}, {"rc2", A_RC2}, {"re1", A_RE1}, {"re2", A_RE2},
    {"bm", A_BM}, {"bz", A_BZ}, {"be", A_BE}, {"rsat", A_RSAT},
    {"uh", A_UH}, {"rh", A_RH}, {"fh", A_FH}, {"qh", A_QH}, {"bg", A_BG}, {"W1h", A_W1H}, {"W2h", A_W2H},
    {"Ia", A_IA}, {"Ih", A_IH},
};

double *hs_controller_state_array(void *mem, const char *key, size_t *count)
{
    hs_block *B = (hs_block *)mem;
    size_t k;
    if (count) *count = 0;
    if (!B || !key) return NULL;
    for (k = 0; k < sizeof STATE_KEYS / sizeof STATE_KEYS[0]; k++)
        if (strcmp(STATE_KEYS[k].key, key) == 0) {
            if (count) *count = (size_t)B->len[STATE_KEYS[k].arr];
            B->cache = 0;   /* the caller may write: the forward values are recomputed */
            return ARR(B, STATE_KEYS[k].arr);
        }
    return NULL;
}

void hs_controller_set_samples(void *mem, long long t)
{
    if (mem && t >= 0) ((hs_block *)mem)->t = t;
}
/* Whether Wh0 (rows x (cols + 1), half weights) holds the seeded draws of init_params:
 * uniform(-s, s) / scale, halved, zero thresholds; draws from g in row order. */
static int seeded_half_weights(const double *Wh0, hs_pcg64 *g, int rows, int cols, double s, double scale)
{
    int j, p;
    for (j = 0; j < rows; j++) {
        for (p = 0; p < cols; p++)
            if (Wh0[j * (cols + 1) + p] != 0.5 * (hs_pcg64_uniform(g, -s, s) / scale)) return 0;
        if (Wh0[j * (cols + 1) + cols] != 0.0) return 0;
    }
    return 1;
}


int hs_controller_validate_block(const void *blk, size_t size, const hs_config *expected, char *msg, size_t len)
{
    hs_block want, h;
    hs_pcg64 g;
    char text[200];
    const double *W1h0, *W2h0;
    int k, j;
    if (msg && len) msg[0] = '\0';
    if (!blk) return fail(msg, len, "the controller state is missing (NULL)");
    if (hs_config_check(expected, msg, len)) return 1;
    if (size < sizeof(hs_block)) {
        snprintf(text, sizeof text, "the controller state has %lu bytes, too few for its header (%lu)",
                 (unsigned long)size, (unsigned long)sizeof(hs_block));
        return fail(msg, len, text);
    }
    memcpy(&h, blk, sizeof h);   /* the header, whatever the alignment of blk */
    if (h.magic != HS_MAGIC) return fail(msg, len, "the controller state is not one (wrong magic number)");
    if (h.version != HS_VERSION) {
        snprintf(text, sizeof text, "the controller state has version %u; allowed: %u", h.version, HS_VERSION);
        return fail(msg, len, text);
    }
    layout(&want, expected);
    if (h.size != want.size || size != want.size) {
        snprintf(text, sizeof text, "the controller state has %lu bytes (header says %lu); allowed: %lu",
                 (unsigned long)size, (unsigned long)h.size, (unsigned long)want.size);
        return fail(msg, len, text);
    }
    if (memcmp(&h.cfg, &want.cfg, sizeof h.cfg) != 0)
        return fail(msg, len, "the controller state was taken from a controller with other settings (config differs)");
    if (h.n != want.n || h.m != want.m || h.L != want.L || h.d != want.d || h.urows != want.urows
        || h.learn != want.learn || memcmp(&h.cb, &want.cb, sizeof h.cb) != 0
        || memcmp(h.off, want.off, sizeof h.off) != 0 || memcmp(h.len, want.len, sizeof h.len) != 0
        || h.pad_ != 0)
        return fail(msg, len, "the controller state's sizes or offsets do not match its settings");
    if (h.t < 0) return fail(msg, len, "the controller state has t < 0");
    {
        /* the gaps (after the header, after the last array) hold zeros */
        const unsigned char *bytes = (const unsigned char *)blk;
        uint64_t q, end = want.off[A_COUNT - 1] + want.len[A_COUNT - 1] * sizeof(double);
        for (q = sizeof(hs_block); q < want.off[0]; q++)
            if (bytes[q]) return fail(msg, len, "the controller state has non-zero padding");
        for (q = end; q < want.size; q++)
            if (bytes[q]) return fail(msg, len, "the controller state has non-zero padding");
    }
    if ((h.adapt != 0 && h.adapt != 1) || (h.cache != 0 && h.cache != 1) || (h.seeded != 0 && h.seeded != 1))
        return fail(msg, len, "the controller state has a flag (adapt, cache, seeded) other than 0 or 1");
    if (((uintptr_t)blk) % 8u == 0) {
        const hs_block *B = (const hs_block *)blk;
        for (k = 0; k < A_COUNT; k++) {
            const double *v = CARR(B, k);
            uint64_t q;
            for (q = 0; q < h.len[k]; q++)
                if (!isfinite(v[q])) {
                    snprintf(text, sizeof text, "the controller state holds non-finite values (array %d, entry %lu)",
                             k, (unsigned long)q);
                    return fail(msg, len, text);
                }
        }
        /* the threshold inputs hold c */
        if (CARR(B, A_IA)[h.L] != h.cb || CARR(B, A_OA)[h.m] != h.cb)
            return fail(msg, len, "the controller state's threshold inputs differ from sqrt(rho / eta)");
        for (j = 0; j < h.d - 1; j++)
            if (CARR(B, A_IH)[(size_t)j * (h.L + 1) + h.L] != h.cb)
                return fail(msg, len, "the controller state's threshold inputs differ from sqrt(rho / eta)");
        if (h.seeded) {
            /* the initial weights are those of the seed */
            double s = expected->weight_init, s1 = sqrt((double)(h.L > 1 ? h.L : 1)), s2 = sqrt((double)h.m);
            W1h0 = CARR(B, A_W1H0);
            W2h0 = CARR(B, A_W2H0);
            hs_pcg64_seed(&g, expected->seed);
            /* W1 then W2, in the generator's order (network.init_params) */
            if (!seeded_half_weights(W1h0, &g, h.m, h.L, s, s1) || !seeded_half_weights(W2h0, &g, h.n, h.m, s, s2))
                return fail(msg, len, "the controller state's initial weights are not those of its seed");
        }
    } else {
        return fail(msg, len, "the controller state is not 8-byte aligned");
    }
    return 0;
}

/* ============================================================ kernels for tests */

void hs_kernel_rls(double *s, const double *x, double y, double f0, const double *set)
{
    rls_channel ch;
    rls_settings k;
    ch.a = s[0]; ch.b = s[1]; ch.p11 = s[2]; ch.p12 = s[3]; ch.p22 = s[4]; ch.nu_f = s[5];
    k.lam = set[0]; k.hs = set[1]; k.p_max = set[2]; k.p0 = set[3];
    step1_rls(&ch, x[0], x[1], y, f0, &k);
    s[0] = ch.a; s[1] = ch.b; s[2] = ch.p11; s[3] = ch.p12; s[4] = ch.p22; s[5] = ch.nu_f;
}

void hs_kernel_project(double *theta, double a_max, double b_lo, double b_hi)
{
    rls_channel ch;
    memset(&ch, 0, sizeof ch);
    ch.a = theta[0]; ch.b = theta[1];
    step2_project(&ch, a_max, b_lo, b_hi);
    theta[0] = ch.a; theta[1] = ch.b;
}

double hs_kernel_spr_gain(double a, double b, double delta, double pole_max, double kp_lo, double kp_hi)
{
    double pole = is_off(pole_max) ? 0.0 : pole_max;
    return step6_spr_gain(a, b, delta - 1.0, pole, pole != 0.0 && fabs(delta - 1.0) > pole, kp_lo, kp_hi);
}

double hs_kernel_guarded_gain(double kp, double a, double b, double g, double kp_lo, double kp_hi)
{
    return step6_guarded_gain(kp, a, b, g, kp_lo, kp_hi);
}

void hs_kernel_adapt_gains(double *k, double *kn, const double *q, double ea, const double *set)
{
    hs_kernel_adapt_gains_rate(k, kn, q, ea, set, 1.0);
}

void hs_kernel_adapt_gains_rate(double *k, double *kn, const double *q, double ea, const double *set, double rate)
{
    gain_settings g;
    int j;
    g.sign = set[0];
    for (j = 0; j < 4; j++) { g.lam[j] = set[1 + j]; g.lo[j] = set[5 + j]; g.hi[j] = set[9 + j]; }
    g.leakage = set[13]; g.dead_zone = set[14]; g.normalize = set[15] != 0.0;
    g.kscale = is_off(set[16]) ? 0.0 : set[16];
    g.b = set[17];
    step7_gains(k, q, ea, &g, rate, kn);
}

void hs_kernel_rate(double *s, const double *q, double ea, double m_max)
{
    rate_update(s, &s[4], q, ea, m_max);
}

void hs_kernel_integral_rate(double *s, double ec, double m_max)
{
    integral_rate_update(&s[0], &s[1], ec, m_max);
}

double hs_kernel_control_law(double kp, double ec, const double *k, const double *phi, double u_lo, double u_hi,
                             double z)
{
    return pmin(pmax(step8_control(kp, ec, k, phi, z), u_lo), u_hi);
}

void hs_kernel_ring(double *s, double ec, double factor, double recovery)
{
    ring_update(s, ec, factor, recovery);
}

double hs_kernel_integral(double z, double ec, double b, double g, double sat, const double *set)
{
    return step7b_integral(z, ec, b, g, sat, set[0], set[1], set[2], set[3], set[4] != 0.0);
}

void hs_kernel_limit_step(double *k, const double *kn, const double *phi, const double *set, double *out)
{
    double knew[4], u, uc;
    int j, sat;
    for (j = 0; j < 4; j++) knew[j] = kn[j];
    sat = step8_limit(set[0], set[1], k, knew, phi, set[2], set[3], set[4] != 0.0, set[5], &u, &uc);
    for (j = 0; j < 4; j++) k[j] = knew[j];
    out[0] = u; out[1] = uc; out[2] = (double)sat;
}

void hs_kernel_backoff(double *s, int sat, double r, double e, const double *set)
{
    backoff_update(&s[0], &s[1], &s[2], &s[3], sat, r, e, set[0], set[1], set[2], set[3]);
}

double hs_kernel_reference(double *s, const double *rr, double lam, int d)
{
    return step5_reference(rr[0], rr[1], rr[2], &s[0], &s[1], lam, d);
}
