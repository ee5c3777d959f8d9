/* The supervisor (docs/algorithm.md D25) of the C step: the end of a sample when
 * delay_max > 0.  The same operations in the same order as controller_fmu/core/_supervisor.py
 * (and the reference's supervise.py): per channel the conservative law (modes 1 and 2),
 * then, adapting and after the first sample, the bank of models
 * y(t) = a y(t-1) + b u(t-k) + c (k = 1 .. D) one sample on, its selection, the flip share
 * and the transitions (the flip countdowns move on every sample).  The constants are
 * settings.toml's [[constant]] (HS_<NAME>).
 *
 * The bank's arrays hold HS_BANK_SIZE models per channel, rows of n: sth[3(k-1) + j]
 * (a, b, c of delay k), sP[6(k-1) + j] (P11 P12 P13 P22 P23 P33), sJ[k-1] (the filtered
 * squared a-priori error); the first D = max(input_delay, delay_max) are used.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_block.h"
#include "hs_laws.h"

#include <stdio.h>

/* element i of row j of an array of rows of n */
#define AT(B, j, i) ((size_t)(j) * (size_t)(B)->n + (size_t)(i))

static int is_failed(double mask, int k) { return (int)(((unsigned)mask >> (k - 1)) & 1u); }
static double with_failed(double mask, int k) { return (double)((unsigned)mask | 1u << (k - 1)); }

void hs_supervise_reset(hs_block *B)
{
    int n = B->n, i, k;
    double *th = ARR(B, A_STH), *P = ARR(B, A_SP), *J = ARR(B, A_SJ);
    for (i = 0; i < n; i++) {
        ARR(B, A_DL)[i] = (double)B->cfg.input_delay;
        ARR(B, A_SEL)[i] = (double)B->cfg.input_delay;
        for (k = 0; k < HS_BANK_SIZE; k++) {
            th[AT(B, 3 * k + 1, i)] = 1.0;
            P[AT(B, 6 * k, i)] = HS_BANK_P0;
            P[AT(B, 6 * k + 3, i)] = HS_BANK_P0;
            P[AT(B, 6 * k + 5, i)] = HS_BANK_P0;
            J[AT(B, k, i)] = 1.0;
        }
    }
}

/* One sample of channel i's bank (models k = 1 .. K): the a-priori error on
 * x = [y(t-1), u(t-k), 1], one RLS correction with P kept symmetric (the mean of
 * P - g Px' and its transpose), the trace cap, the filtered error. */
static void bank_update(hs_block *B, int i, double y, double y1, int K)
{
    const double lam = HS_BANK_FORGETTING, f = HS_BANK_FILTER;
    const double *uh = CARR(B, A_UH);
    double *th = ARR(B, A_STH), *P = ARR(B, A_SP), *J = ARR(B, A_SJ);
    int k;
    for (k = 0; k < K; k++) {
        double x0 = y1, x1 = uh[AT(B, k, i)];
        double *t0 = &th[AT(B, 3 * k, i)], *t1 = &th[AT(B, 3 * k + 1, i)], *t2 = &th[AT(B, 3 * k + 2, i)];
        double *p[6], p11, p12, p13, p22, p23, p33, err, q0, q1, q2, den, g0, g1, g2;
        double n11, n12, n13, n22, n23, n33, tr;
        int j;
        for (j = 0; j < 6; j++) p[j] = &P[AT(B, 6 * k + j, i)];
        p11 = *p[0]; p12 = *p[1]; p13 = *p[2]; p22 = *p[3]; p23 = *p[4]; p33 = *p[5];
        err = y - (*t0 * x0 + *t1 * x1 + *t2);
        /* Px = P x (x2 = 1), g = Px / (lam + x' P x) */
        q0 = p11 * x0 + p12 * x1 + p13;
        q1 = p12 * x0 + p22 * x1 + p23;
        q2 = p13 * x0 + p23 * x1 + p33;
        den = lam + (x0 * q0 + x1 * q1 + q2);
        g0 = q0 / den; g1 = q1 / den; g2 = q2 / den;
        *t0 = *t0 + g0 * err; *t1 = *t1 + g1 * err; *t2 = *t2 + g2 * err;
        n11 = (p11 - g0 * q0) / lam; n22 = (p22 - g1 * q1) / lam; n33 = (p33 - g2 * q2) / lam;
        n12 = 0.5 * ((p12 - g0 * q1) / lam + (p12 - g1 * q0) / lam);
        n13 = 0.5 * ((p13 - g0 * q2) / lam + (p13 - g2 * q0) / lam);
        n23 = 0.5 * ((p23 - g1 * q2) / lam + (p23 - g2 * q1) / lam);
        tr = n11 + n22 + n33;
        if (tr > HS_BANK_P_MAX) {
            double s = HS_BANK_P_MAX / tr;
            n11 = n11 * s; n12 = n12 * s; n13 = n13 * s; n22 = n22 * s; n23 = n23 * s; n33 = n33 * s;
        }
        *p[0] = n11; *p[1] = n12; *p[2] = n13; *p[3] = n22; *p[4] = n23; *p[5] = n33;
        J[AT(B, k, i)] = f * J[AT(B, k, i)] + (1.0 - f) * err * err;
    }
}

/* The bank's selection of channel i with hysteresis: the delay of least J (the smallest of
 * equals) replaces the selected one after BANK_LEAD_SAMPLES consecutive samples with its J
 * below BANK_LEAD times the selected one's; held counts the samples the selection stood. */
static void bank_select(hs_block *B, int i, int K)
{
    const double *J = CARR(B, A_SJ);
    double *sel = &ARR(B, A_SEL)[i], *lead = &ARR(B, A_LEAD)[i], *held = &ARR(B, A_HELD)[i];
    int best = 1, k;
    double jb = J[i];
    for (k = 1; k < K; k++)
        if (J[AT(B, k, i)] < jb) {
            best = k + 1;
            jb = J[AT(B, k, i)];
        }
    if (best != (int)*sel && jb < HS_BANK_LEAD * J[AT(B, (int)*sel - 1, i)]) {
        *lead += 1.0;
        if (*lead >= HS_BANK_LEAD_SAMPLES) {
            *sel = (double)best; *lead = 0.0; *held = 0.0;
            return;
        }
        *held += 1.0;
        return;
    }
    *lead = 0.0;
    *held += 1.0;
}

/* The conservative law's gain from the bank's model of delay k: ki = 1 / (g (T + 2 k)),
 * g = sign_b b / (1 - a) the static gain, T = 1 / (1 - a) (a capped at A_CAP), within
 * [KI_MIN, KI_MAX]; KI_MIN where g <= 0. */
static double conservative_gain(double a, double b, double k, double sign_b)
{
    double g;
    a = pmin(a, HS_A_CAP);
    g = sign_b * b / (1.0 - a);
    if (!(g > 0.0)) return HS_KI_MIN;
    return pmin(pmax(1.0 / (g * (1.0 / (1.0 - a) + 2.0 * k)), HS_KI_MIN), HS_KI_MAX);
}

/* Whether delay k stands out in channel i's filtered errors (the reference's stands_out): the
 * neighbours' J at least 1 / DELAY_NEAR times J_k, every other model's 1 / DELAY_FAR times. */
static int stands_out(const hs_block *B, int i, int k, int K)
{
    const double *J = CARR(B, A_SJ);
    double jk = J[AT(B, k - 1, i)];
    int j;
    for (j = 1; j <= K; j++)
        if (j != k && !(jk <= (j - k == 1 || k - j == 1 ? HS_DELAY_NEAR : HS_DELAY_FAR) * J[AT(B, j - 1, i)]))
            return 0;
    return 1;
}

/* Delay k in use for every channel; channel i's a_hat, b_hat from the bank's model of k
 * (projected), P = p0 I, its evidence restarted. */
static void switch_delay(hs_block *B, int i, int k)
{
    const hs_config *c = &B->cfg;
    const double *th = CARR(B, A_STH);
    int pos = c->sign_b[i] > 0, j;
    double b_lo = pos ? c->b_min : -c->b_max, b_hi = pos ? c->b_max : -c->b_min;
    /* the delay the loop leaves failed for every channel (one delay for all: a channel that
       wants another cannot take the loop back, which would switch to and fro for ever) */
    for (j = 0; j < B->n; j++) ARR(B, A_FAILED)[j] = with_failed(ARR(B, A_FAILED)[j], B->d);
    B->d = k;
    for (j = 0; j < B->n; j++) ARR(B, A_DL)[j] = (double)k;
    ARR(B, A_A)[i] = pmin(pmax(th[AT(B, 3 * k - 3, i)], -c->a_max), c->a_max);
    ARR(B, A_B)[i] = pmin(pmax(th[AT(B, 3 * k - 2, i)], b_lo), b_hi);
    ARR(B, A_P11)[i] = c->p0; ARR(B, A_P12)[i] = 0.0; ARR(B, A_P22)[i] = c->p0;
    ARR(B, A_SINCE)[i] = 0.0; ARR(B, A_FLIP)[i] = 0.0;
}

/* The transitions of channel i: full adaptation to another delay (the bank settled on one
 * not yet failed whose J is DELAY_RATIO times below the delay in use) or to the
 * conservative law (the flip share at FLIP_ON); the conservative law back to full
 * adaptation on the bank's delay after DWELL samples when that delay is clean (not one of the
 * bank's two longest, or one that stands out), or for good when that delay failed or, not
 * clean, the loop is too still for the bank to learn more (else it waits). */
static void transition(hs_block *B, int i, int K)
{
    const double *J = CARR(B, A_SJ);
    double *mode = &ARR(B, A_MODE)[i], *failed = &ARR(B, A_FAILED)[i], *since = &ARR(B, A_SINCE)[i];
    double *flip = &ARR(B, A_FLIP)[i], held = CARR(B, A_HELD)[i];
    int d = B->d, k = (int)CARR(B, A_SEL)[i];
    if (*mode == HS_SUP_FULL) {
        if (k != d && k < K - 1 && !is_failed(*failed, k) && held >= HS_SETTLE
            && J[AT(B, k - 1, i)] < HS_DELAY_RATIO * J[AT(B, d - 1, i)]
            && CARR(B, A_EX)[i] >= HS_EXCITE && stands_out(B, i, k, K)) {
            switch_delay(B, i, k);
        } else if (*since >= HS_FLIP_MIN && *flip >= HS_FLIP_ON) {
            *failed = with_failed(*failed, d);
            *mode = (double)HS_SUP_CONSERVATIVE; *since = 0.0; *flip = 0.0;
            ARR(B, A_U)[i] = 0.5 * (B->cfg.u_min[i] + B->cfg.u_max[i]);
        }
    } else if (*mode == HS_SUP_CONSERVATIVE && *since >= HS_DWELL && held >= HS_SETTLE) {
        /* clean: not one of the bank's two longest delays (its guard), or one that stands out */
        int clean = k < K - 1 || stands_out(B, i, k, K);
        if (is_failed(*failed, k) || (!clean && CARR(B, A_EX)[i] < HS_EXCITE)) {
            *mode = (double)HS_SUP_OUTSIDE;   /* a delay that failed; the edge with a loop too still */
            *since = 0.0;
        } else if (clean) {       /* else wait */
            switch_delay(B, i, k);
            *mode = (double)HS_SUP_FULL;
            ARR(B, A_K1)[i] = 0.0; ARR(B, A_K2)[i] = 0.0; ARR(B, A_K3)[i] = 0.0; ARR(B, A_K4)[i] = 0.0;
            ARR(B, A_Z)[i] = 0.0;
            ARR(B, A_G)[i] = 1.0; ARR(B, A_RQ)[i] = 1.0; ARR(B, A_BM)[i] = 1.0; ARR(B, A_BZ)[i] = 1.0;
        }
    }
}

/* The countdowns of the limits u last reached (the reference's flip_recent): FLIP_WINDOW where
 * u is at that limit (within AT_LIMIT of the range), else one less down to 0; the set-point r
 * kept where u is at a limit. */
static void recent(double *flo, double *fhi, double *rlo, double *rhi, double u, double r, double lo, double hi)
{
    double band = HS_AT_LIMIT * (hi - lo);
    if (u <= lo + band) {
        *flo = (double)HS_FLIP_WINDOW; *rlo = r;
    } else {
        *flo = pmax(*flo - 1.0, 0.0);
    }
    if (u >= hi - band) {
        *fhi = (double)HS_FLIP_WINDOW; *rhi = r;
    } else {
        *fhi = pmax(*fhi - 1.0, 0.0);
    }
}

/* A flip (the reference's flipped): both countdowns above 0, and the set-point did not make the
 * reversal: it made it when it steps (D19's smoothness c below STEP_LIKE) and has moved towards
 * the side reached last, since u was at the other limit, by more than excuse |e| (D24's test;
 * excuse = inf: inf * 0 is NaN, never excused). */
static int flips(double flo, double fhi, double rlo, double rhi, double r, double e, double excuse, double c)
{
    double moved = fhi > flo ? r - rlo : -(r - rhi);
    return flo > 0.0 && fhi > 0.0 && !(c < HS_STEP_LIKE && moved > excuse * fabs(e));
}

void hs_supervise(hs_block *B, const double *r, const double *y)
{
    const hs_config *c = &B->cfg;
    const double *uh = CARR(B, A_UH), *y1 = CARR(B, A_Y1), *th = CARR(B, A_STH);
    double *u = ARR(B, A_U), *mode = ARR(B, A_MODE);
    int n = B->n, K = B->D, active = B->adapt && B->t > 0, i;
    for (i = 0; i < n; i++) {
        double sb = (double)c->sign_b[i], lo = c->u_min[i], hi = c->u_max[i], ui, du;
        double *flo = &ARR(B, A_FLO)[i], *fhi = &ARR(B, A_FHI)[i];
        double *rlo = &ARR(B, A_RLO)[i], *rhi = &ARR(B, A_RHI)[i];
        int hit;
        if (mode[i] > HS_SUP_FULL) {
            int k = (int)ARR(B, A_SEL)[i];
            double ki = conservative_gain(th[AT(B, 3 * k - 3, i)], th[AT(B, 3 * k - 2, i)], (double)k, sb);
            u[i] = pmin(pmax(uh[i] + ki * sb * (r[i] - y[i]), lo), hi);
        }
        ui = u[i];
        recent(flo, fhi, rlo, rhi, ui, r[i], lo, hi);
        if (!active) continue;
        du = (ui - uh[i]) / (hi - lo);
        ARR(B, A_EX)[i] = HS_BANK_FILTER * ARR(B, A_EX)[i] + (1.0 - HS_BANK_FILTER) * du * du;
        if (ARR(B, A_EX)[i] >= HS_EXCITE) bank_update(B, i, y[i], y1[i], K);   /* learns while excited */
        bank_select(B, i, K);
        hit = flips(*flo, *fhi, *rlo, *rhi, r[i], r[i] - y[i], c->reversal_excuse,
                    c->ref_predict ? smoothness(CARR(B, A_RNUM)[i], CARR(B, A_RDEN)[i]) : 1.0);
        ARR(B, A_SINCE)[i] += 1.0;
        if (mode[i] == HS_SUP_FULL)
            ARR(B, A_FLIP)[i] = HS_FLIP_POLE * ARR(B, A_FLIP)[i] + (1.0 - HS_FLIP_POLE) * (hit ? 1.0 : 0.0);
        transition(B, i, K);
    }
}

/* a whole number in [lo, hi] (the range first: the cast is defined only in range) */
static int whole_in(double v, double lo, double hi) { return lo <= v && v <= hi && v == (double)(long long)v; }

int hs_supervise_check(const hs_block *B, int d, char *msg, size_t len)
{
    char text[200];
    int n = B->n, i;
    double top = (double)((1u << B->D) - 1u);
    for (i = 0; i < n; i++) {
        const char *bad = NULL;
        if (!B->cfg.delay_max) {
            if (CARR(B, A_MODE)[i] != HS_SUP_FULL) bad = "mode (0 with delay_max = 0)";
        } else if (!whole_in(CARR(B, A_MODE)[i], HS_SUP_FULL, HS_SUP_OUTSIDE)) bad = "mode (0, 1 or 2)";
        else if (CARR(B, A_DL)[i] != (double)d) bad = "dl (the delay in use d of its header)";
        else if (!whole_in(CARR(B, A_SEL)[i], 1.0, (double)B->D)) bad = "sel (1 .. max(input_delay, delay_max))";
        else if (!whole_in(CARR(B, A_FAILED)[i], 0.0, top)) bad = "failed (a mask of the delays 1 .. D)";
        else if (!(CARR(B, A_SINCE)[i] >= 0.0 && CARR(B, A_LEAD)[i] >= 0.0 && CARR(B, A_HELD)[i] >= 0.0))
            bad = "since, lead, held (counts >= 0)";
        else if (!(whole_in(CARR(B, A_FLO)[i], 0.0, HS_FLIP_WINDOW)
                   && whole_in(CARR(B, A_FHI)[i], 0.0, HS_FLIP_WINDOW)))
            bad = "flo, fhi (whole countdowns in 0 .. FLIP_WINDOW)";
        else if (!(isfinite(CARR(B, A_RLO)[i]) && isfinite(CARR(B, A_RHI)[i])))
            bad = "rlo, rhi (finite set-points)";
        if (bad) {
            snprintf(text, sizeof text, "the controller state's supervisor (D25) is not one: channel %d, %s", i + 1,
                     bad);
            return hs_fail(msg, len, text);
        }
    }
    return 0;
}

int hs_controller_supervisor(const void *mem, int channel, int *mode, int *delay, double *since, int *sel,
                             int *sel_failed)
{
    const hs_block *B = (const hs_block *)mem;
    if (!B || channel < 0 || channel >= B->n) return 1;
    if (mode) *mode = B->cfg.delay_max ? (int)CARR(B, A_MODE)[channel] : HS_SUP_FULL;
    if (delay) *delay = B->cfg.delay_max ? (int)CARR(B, A_DL)[0] : B->d;
    if (since) *since = CARR(B, A_SINCE)[channel];
    if (sel) *sel = (int)CARR(B, A_SEL)[channel];
    if (sel_failed)
        *sel_failed = B->cfg.delay_max ? is_failed(CARR(B, A_FAILED)[channel], (int)CARR(B, A_SEL)[channel]) : 0;
    return 0;
}

const char *hs_controller_supervisor_message(char *msg, size_t len, int channel, long long sample, int mode0,
                                             int delay0, int mode1, int delay1, int settled, int settled_failed)
{
    char what[240];
    if (!msg || !len) return msg;
    if (mode0 == HS_SUP_FULL && mode1 == HS_SUP_CONSERVATIVE)
        snprintf(what, sizeof what, "evidence: u flips between u_min and u_max (a limit cycle) with delay %d; "
                 "action: the conservative integral law (mode 1), u to the middle of its range", delay0);
    else if (mode0 == HS_SUP_CONSERVATIVE && mode1 == HS_SUP_FULL)
        snprintf(what, sizeof what, "evidence: the delay bank settled on delay %d, not yet tried; action: full "
                 "adaptation again (mode 0) with delay %d", delay1, delay1);
    else if (mode1 == HS_SUP_OUTSIDE && settled_failed)
        snprintf(what, sizeof what, "evidence: the delay bank settled on delay %d, which failed before; action: "
                 "the conservative law for good (mode 2): the plant is outside the controller's assumptions",
                 settled);
    else if (mode1 == HS_SUP_OUTSIDE)
        snprintf(what, sizeof what, "evidence: the delay bank settled on delay %d, one of its two longest, and the "
                 "loop is too still for it to learn more; action: the conservative law for good (mode 2): the plant "
                 "is outside the controller's assumptions", settled);
    else
        snprintf(what, sizeof what, "evidence: the delay bank's model of delay %d predicts y far better than that "
                 "of delay %d; action: delay %d in use (a_hat, b_hat from its model)", delay1, delay0, delay1);
    snprintf(msg, len, "supervisor (D25), channel %d, sample %lld: %s", channel + 1, sample, what);
    return msg;
}
