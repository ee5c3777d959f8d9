/* The controller's settings (hs_controller.h): the presets ControllerConfig.default and
 * ControllerConfig.paper, THE table of the settings with their allowed ranges, and the
 * check of a set of settings with ControllerConfig's messages (config.py).
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_block.h"
#include "hs_locale.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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
void hs_py_repr(double x, char *out, size_t len)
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

int hs_fail(char *msg, size_t len, const char *text)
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
                hs_py_repr(v, val, sizeof val);
                snprintf(text, sizeof text, "%s[%d] = %s is out of range; allowed: %s", f->name, i + 1, val, rng);
            }
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    switch (f->kind) {
    case HS_FIELD_INT: {
        int v = *(const int *)base;
        if (!in_field_range(f, (double)v)) {
            snprintf(text, sizeof text, "%s = %d is out of range; allowed: %s", f->name, v, rng);
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_REAL: {
        double v = *(const double *)base;
        if (!in_field_range(f, v)) {
            hs_py_repr(v, val, sizeof val);
            snprintf(text, sizeof text, "%s = %s is out of range; allowed: %s", f->name, val, rng);
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_BOOL: {
        int v = *(const int *)base;
        if (v != 0 && v != 1) {
            snprintf(text, sizeof text, "%s = %d: allowed: true or false", f->name, v);
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_OUTPUT: {
        int v = *(const int *)base;
        if (v < 0 || v > 2) {
            snprintf(text, sizeof text, "output = %d: allowed: bipolar, sigmoid, linear (0, 1, 2)", v);
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    case HS_FIELD_SEED: {
        unsigned long long v = *(const unsigned long long *)base;
        if (v > 9223372036854775807ull) {
            snprintf(text, sizeof text, "seed = %llu is out of range; allowed: %s", v, rng);
            return hs_fail(msg, len, text);
        }
        return 0;
    }
    }
    return 0;
}

/* Two settings that must be ordered: "b_min = 0.5 must be below b_max = 0.1". */
static int check_order(const char *lo_name, double lo, const char *hi_name, double hi, const char *rel,
                       char *msg, size_t len)
{
    char text[240], v1[40], v2[40];
    hs_py_repr(lo, v1, sizeof v1); hs_py_repr(hi, v2, sizeof v2);
    snprintf(text, sizeof text, "%s = %s %s %s = %s", lo_name, v1, rel, hi_name, v2);
    return hs_fail(msg, len, text);
}

/* The relations of channel i: sign_b, u_min < u_max, a0 and b0 inside the projection range. */
static int check_channel(const hs_config *c, int i, char *msg, size_t len)
{
    char text[240], v1[40], v2[40], v3[40];
    double sb, lo, hi;
    if (c->sign_b[i] != -1 && c->sign_b[i] != 1) {
        snprintf(text, sizeof text, "sign_b[%d] = %d; allowed: -1 or 1", i + 1, c->sign_b[i]);
        return hs_fail(msg, len, text);
    }
    if (c->u_min[i] >= c->u_max[i]) {
        hs_py_repr(c->u_min[i], v1, sizeof v1); hs_py_repr(c->u_max[i], v2, sizeof v2);
        snprintf(text, sizeof text, "u_min[%d] = %s must be below u_max[%d] = %s", i + 1, v1, i + 1, v2);
        return hs_fail(msg, len, text);
    }
    if (fabs(c->a0[i]) > c->a_max) {
        hs_py_repr(c->a0[i], v1, sizeof v1);
        hs_fmt_number(v2, sizeof v2, "%g", -c->a_max);
        hs_fmt_number(v3, sizeof v3, "%g", c->a_max);
        snprintf(text, sizeof text, "a0[%d] = %s is outside the projection range; allowed: [%s, %s] (a_max)",
                 i + 1, v1, v2, v3);
        return hs_fail(msg, len, text);
    }
    sb = c->sign_b[i] * c->b0[i];
    if (!(c->b_min <= sb && sb <= c->b_max)) {
        lo = c->sign_b[i] * c->b_min;
        hi = c->sign_b[i] * c->b_max;
        if (hi < lo) { double t = lo; lo = hi; hi = t; }
        hs_py_repr(c->b0[i], v1, sizeof v1);
        hs_fmt_number(v2, sizeof v2, "%g", lo);
        hs_fmt_number(v3, sizeof v3, "%g", hi);
        snprintf(text, sizeof text, "b0[%d] = %s is outside the projection range; allowed: [%s, %s] "
                 "(b_min, b_max, sign_b)", i + 1, v1, v2, v3);
        return hs_fail(msg, len, text);
    }
    return 0;
}

int hs_config_check(const hs_config *c, char *msg, size_t len)
{
    char text[240], v1[40];
    int i, k;
    if (msg && len) msg[0] = '\0';
    if (!c) return hs_fail(msg, len, "the settings are missing (NULL)");
    if (check_field(c, &FIELD_N, msg, len)) return 1;
    for (k = 0; k < hs_config_field_count; k++)
        if (check_field(c, &hs_config_fields[k], msg, len)) return 1;
    /* the relations (ControllerConfig._check_relations), in its order */
    if (c->b_min >= c->b_max) return check_order("b_min", c->b_min, "b_max", c->b_max, "must be below", msg, len);
    if (c->rho > 0 && c->eta == 0) {
        hs_py_repr(c->rho, v1, sizeof v1);
        snprintf(text, sizeof text, "rho = %s needs eta > 0: the thresholds learn with the weights "
                 "(set both to 0 to freeze the network)", v1);
        return hs_fail(msg, len, text);
    }
    if (c->k3_min > c->k3_max)
        return check_order("k3_min", c->k3_min, "k3_max", c->k3_max, "must not exceed", msg, len);
    if (c->kp_min > c->kp_max)
        return check_order("kp_min", c->kp_min, "kp_max", c->kp_max, "must not exceed", msg, len);
    for (i = 0; i < c->n; i++)
        if (check_channel(c, i, msg, len)) return 1;
    if (c->p0 > c->p_max) return check_order("p0", c->p0, "p_max", c->p_max, "must not exceed", msg, len);
    return 0;
}

/* A copy with the unused channels and the padding zero, so that equal settings
 * are equal bytes (a block's settings are compared with memcmp). */
void hs_config_copy(hs_config *dst, const hs_config *src)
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
