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

/* One preset value v of a setting into c: a scalar, or every channel of a per-channel one. */
#define PRESET_0(c, name, v) (c)->name = (v);
#define PRESET_1(c, name, v) for (i = 0; i < HS_MAX_CHANNELS; i++) (c)->name[i] = (v);
#define PRESET(name, ctype, kind, per_channel, dflt, paper_value, lo, hi, lo_open, hi_open, has_off, off) \
    PRESET_##per_channel(c, name, paper ? (paper_value) : (dflt))

/* settings.toml's default (paper = 0) or paper (1) preset for n channels, every channel filled. */
static void preset(hs_config *c, int n, int paper)
{
    int i;
    memset(c, 0, sizeof *c);
    c->n = n;
    HS_SETTINGS(PRESET)
}

void hs_config_default(hs_config *c, int n)
{
    if (c) preset(c, n, 0);
}

void hs_config_paper(hs_config *c, int n)
{
    if (c) preset(c, n, 1);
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

/* n, checked first (it is not a parameter: the export fixes it). */
static const hs_config_field FIELD_N = {"n", HS_FIELD_INT, 0, offsetof(hs_config, n), 1, HS_MAX_CHANNELS, 0, 0, 0, 0.0};

/* One row of the table from settings.toml (HS_SETTINGS). */
#define FIELD_ROW(name, ctype, kind, per_channel, dflt, paper, lo, hi, lo_open, hi_open, has_off, off) \
    {#name, kind, per_channel, offsetof(hs_config, name), lo, hi, lo_open, hi_open, has_off, off},

/* ControllerConfig's fields but n with their ranges, in field order: the one table of the
 * settings, for hs_config_check, hs_config_copy and the FMI layer (fmi2_cosim.c). */
const hs_config_field hs_config_fields[] = {
    HS_SETTINGS(FIELD_ROW)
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
