/* The controller's step (hs_controller_step of hs_controller.h): one sample of
 * docs/algorithm.md on the block, as the sequence of its steps -- the start-up (D3),
 * the set-point (5, D19), the estimates and the training (1-3), the prediction (4),
 * then per channel the error (5), the gain and its guards (6, D22, D17), the adaptive
 * gains (7, D23), the integral (7b, D21) and the limited control law (8, D13, D18, D17,
 * D24); the network of steps 3 and 4 is hs_network.c.
 *
 * Every expression is written in the order of controller_fmu/core/controller.py
 * and halfnet.py, so that the results agree with the Python core to rounding
 * (numpy's BLAS may order the sums of its dot products differently).  Python's
 * min/max are pmin/pmax here (the same comparisons, the same result for -0.0).
 * Every function of this file is static and called from one place, and the laws of
 * hs_laws.h are static inline: the compiler makes the sample one function again, with
 * no call per channel; the training and the prediction of the network (hs_network.c)
 * are the calls it makes, once per sample, as the forward pass was before the split.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_laws.h"
#include "hs_locale.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* Step 5. Tracking error (eq. 7) e = r - y; with d > 1 the control acts on
 * ec = r(t) - y(t+d-1), y(t+d-1) predicted by the model from the inputs already
 * applied (a Smith-predictor reading): y <- a y + b u(t+j-d) + f0hat(t+j).  The histories
 * are D deep: fh[D - d + j] = f0hat(t+j). */
static double step5_error(const hs_block *B, int i, double r, double y, double a, double b)
{
    int d = B->d, n = B->n, j;
    const double *uh = CARR(B, A_UH), *fh = CARR(B, A_FH) + (size_t)(B->D - d) * n;
    double yp = y;
    if (d == 1) return r - y;
    for (j = 1; j < d; j++)
        yp = a * yp + b * uh[(size_t)(d - 1 - j) * n + i] + fh[(size_t)j * n + i];
    return r - yp;
}

/* in_range (core/state.py): the first channel outside [-lim, lim] or not finite. */
static int check_input(const double *v, int n, const char *name, double lim, char *msg, size_t len)
{
    int i;
    char val[40], text[200], lb[32];
    for (i = 0; i < n; i++) {
        if (!(-lim <= v[i] && v[i] <= lim)) {
            hs_py_repr(v[i], val, sizeof val);
            hs_fmt_number(lb, sizeof lb, "%g", lim);
            snprintf(text, sizeof text, "%s[%d] = %s is not allowed; allowed: finite values in [-%s, %s] (input_max)",
                     name, i + 1, val, lb, lb);
            return hs_fail(msg, len, text);
        }
    }
    return 0;
}

/* The start-up (t = 0, D3): the plant at rest before the first sample, y(-1) = .. = y(0),
 * u(-1) = u(-2) = .. = 0, r(-1) = r(0); so are the earlier network inputs. */
static void step_start(hs_block *B, const double *r, const double *y)
{
    int n = B->n, d = B->D, L = B->L, j;     /* the histories' depth */
    size_t row = (size_t)n * sizeof(double);
    double *Ia = ARR(B, A_IA), *Ih = ARR(B, A_IH), *rh = ARR(B, A_RH);
    for (j = 0; j < B->cfg.y_lags; j++) memcpy(Ia + (size_t)j * n, y, row);
    memcpy(ARR(B, A_Y1), y, row);
    for (j = 0; j < d; j++) memcpy(rh + (size_t)j * n, r, row);
    for (j = 0; j < d - 1; j++) memcpy(Ih + (size_t)j * (L + 1), Ia, (size_t)(L + 1) * sizeof(double));
    memcpy(ARR(B, A_RX1), r, row);
    memcpy(ARR(B, A_RX2), r, row);
}

/* Step 5 (first part). The set-point the control aims at: r extrapolated by d samples
 * (D19, step5_reference) when ref_predict, else r itself. */
static const double *step5_set_point(hs_block *B, const double *r)
{
    const hs_config *c = &B->cfg;
    int n = B->n, i;
    size_t row = (size_t)n * sizeof(double);
    double *rx1 = ARR(B, A_RX1), *rx2 = ARR(B, A_RX2), *rhat = ARR(B, A_RHAT);
    double *rnum = ARR(B, A_RNUM), *rden = ARR(B, A_RDEN);
    if (!c->ref_predict) return r;
    for (i = 0; i < n; i++)
        rhat[i] = step5_reference(r[i], rx1[i], rx2[i], &rnum[i], &rden[i], c->ref_forgetting, B->d);
    memcpy(rx2, rx1, row);
    memcpy(rx1, r, row);
    return rhat;
}

/* Steps 1-3 (adapting, t > 0): per channel the RLS estimate (1), its projection (2) and
 * the training target (eqs. 28, 45); then the network trained towards the targets (3) on
 * I(t-d), whose prediction was f0hat(t): for d = 1 still in the input buffer. */
static void step123_estimate(hs_block *B, const double *y)
{
    const hs_config *c = &B->cfg;
    int n = B->n, d = B->d, L = B->L, i;
    rls_settings ks;
    double *a_l = ARR(B, A_A), *b_l = ARR(B, A_B), *fd = ARR(B, A_FD);
    double *p11 = ARR(B, A_P11), *p12 = ARR(B, A_P12), *p22 = ARR(B, A_P22), *nuf = ARR(B, A_NU_F);
    const double *y1 = CARR(B, A_Y1), *f0t = CARR(B, A_FH) + (size_t)(B->D - d) * n;   /* f0hat(t) */
    const double *ud = CARR(B, A_UH) + (size_t)(d - 1) * n;      /* u(t-d) */
    double f_lo = c->output == HS_OUTPUT_SIGMOID ? 0.0 : -c->f_max, f_hi = c->f_max;
    ks.lam = c->forgetting; ks.hs = c->hs_pole; ks.p_max = c->p_max; ks.p0 = c->p0;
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
        if (d == 1) hs_net_train(B, fd, ARR(B, A_IA), 1);
        else hs_net_train(B, fd, ARR(B, A_IH) + (size_t)(d - 2) * (L + 1), 0);
    }
}

/* What the channels of one sample share: the block, its settings and the switches
 * derived from them, the inputs and the arrays the channel steps read and write. */
typedef struct {
    const hs_block *B;
    const hs_config *c;
    int n, adapt, first_done, causal, pole_nonneg;
    int backoff, ring, rboost, zboost;   /* D17, D22 and D23's guards on */
    double delta1, pole, keep;
    const double *r, *y, *rr;            /* r(t), y(t) and the set-point aimed at (D19) */
    const double *rp, *rd, *u1, *u2;     /* r_aim(t-1), r_aim(t-d), u(t-1), u(t-2) */
    const double *f0, *Q, *rnum, *rden;  /* f0hat(t+d), phi(t-d) (rows of n), D19's sums */
    double *a, *b, *K[4], *N;            /* estimates, gains, phi(t) (rows of n) */
    double *e, *kp, *u;                  /* the signals of the sample */
    double *G, *SIDE, *LEFT, *RSAT;      /* D17, D24 */
    double *ZI, *ZSAT;                   /* D21 */
    double *RQ, *RC0, *RC1, *RC2, *RE1, *RE2;   /* D22 */
    double *BM, *BZ, *BE, *BG;           /* D23 */
} sample;

static void sample_of(hs_block *B, const double *r, const double *y, const double *rr, sample *s)
{
    const hs_config *c = &B->cfg;
    int n = B->n, d = B->d;
    const double *uh = CARR(B, A_UH), *rh = CARR(B, A_RH);
    s->B = B; s->c = c; s->n = n;
    s->adapt = B->adapt;
    s->first_done = B->t > 0;
    s->causal = c->causal_adaptation;
    s->delta1 = c->delta - 1.0;
    s->pole = is_off(c->pole_max) ? 0.0 : c->pole_max;
    s->pole_nonneg = s->pole != 0.0 && fabs(c->delta - 1.0) > s->pole;
    s->backoff = c->backoff < 1.0;          /* the limit-cycle guard, off for backoff = 1 */
    s->ring = c->ring_backoff < 1.0;        /* the ringing guard, off for ring_backoff = 1 */
    s->rboost = c->rate_boost > 1.0;        /* the adaptive rates (D23), off for rate_boost = 1 */
    s->zboost = c->integral_boost > 1.0;    /* (integral_boost = 1) */
    s->keep = 1.0 - c->integral_leak;
    s->r = r; s->y = y; s->rr = rr;
    s->rp = rh;                             /* r(t-1) */
    s->rd = rh + (size_t)(d - 1) * n;       /* r(t-d) */
    s->u1 = uh;                             /* u(t-1) */
    s->u2 = uh + n;                         /* u(t-2) */
    s->f0 = CARR(B, A_F0);
    s->Q = CARR(B, A_QH) + (size_t)(4 * d - 4) * n;    /* phi(t-d) */
    /* phi(t): for a depth of 1 written over phi(t-1), channel by channel after it is read */
    s->N = B->D == 1 ? ARR(B, A_QH) : ARR(B, A_NPHI);
    s->rnum = CARR(B, A_RNUM); s->rden = CARR(B, A_RDEN);
    s->a = ARR(B, A_A); s->b = ARR(B, A_B);
    s->K[0] = ARR(B, A_K1); s->K[1] = ARR(B, A_K2); s->K[2] = ARR(B, A_K3); s->K[3] = ARR(B, A_K4);
    s->e = ARR(B, A_E); s->kp = ARR(B, A_KP); s->u = ARR(B, A_U);
    s->G = ARR(B, A_G); s->SIDE = ARR(B, A_SIDE); s->LEFT = ARR(B, A_LEFT); s->RSAT = ARR(B, A_RSAT);
    s->ZI = ARR(B, A_Z); s->ZSAT = ARR(B, A_ZSAT);
    s->RQ = ARR(B, A_RQ); s->RC0 = ARR(B, A_RC0); s->RC1 = ARR(B, A_RC1); s->RC2 = ARR(B, A_RC2);
    s->RE1 = ARR(B, A_RE1); s->RE2 = ARR(B, A_RE2);
    s->BM = ARR(B, A_BM); s->BZ = ARR(B, A_BZ); s->BE = ARR(B, A_BE); s->BG = ARR(B, A_BG);
}

/* The ringing guard (D22) of channel i on its causal error ec = r_aim(t-d) - y(t). */
static void channel_ring(const sample *s, int i, double ec)
{
    double st[6];
    st[0] = s->RC0[i]; st[1] = s->RC1[i]; st[2] = s->RC2[i]; st[3] = s->RE1[i]; st[4] = s->RE2[i]; st[5] = s->RQ[i];
    ring_update(st, ec, s->c->ring_backoff, s->c->ring_recovery);
    s->RC0[i] = st[0]; s->RC1[i] = st[1]; s->RC2[i] = st[2]; s->RE1[i] = st[3]; s->RE2[i] = st[4]; s->RQ[i] = st[5];
}

/* Step 6. The proportional gain (eqs. 16-17), bounded, then scaled towards the least
 * stabilising gain by the limit-cycle guard's g (D17) and the ringing guard's q (D22),
 * which watches the causal error r_aim(t-d) - y(t). */
static double channel_gain(const sample *s, int i, double a, double b, double yi)
{
    const hs_config *c = s->c;
    int pos = c->sign_b[i] > 0;
    double kp_lo = pos ? c->kp_min : -c->kp_max, kp_hi = pos ? c->kp_max : -c->kp_min;
    double kp = step6_spr_gain(a, b, s->delta1, s->pole, s->pole_nonneg, kp_lo, kp_hi);
    if (s->ring) {
        if (s->adapt && s->first_done) channel_ring(s, i, s->rd[i] - yi);
        kp = step6_guarded_gain(kp, a, b, s->backoff ? s->G[i] * s->RQ[i] : s->RQ[i], kp_lo, kp_hi);
    } else if (s->backoff) {
        kp = step6_guarded_gain(kp, a, b, s->G[i], kp_lo, kp_hi);
    }
    return kp;
}

/* D23 for the gains of channel i: the rate follows the agreement of the gradient q ea with
 * its mean; returns the factor of step 7, 1 + c (m - 1) with D19's smoothness c = cs. */
static double channel_gains_rate(const sample *s, int i, const double *q, double ea, double cs)
{
    double mean[4];
    int n = s->n, j;
    for (j = 0; j < 4; j++) mean[j] = s->BG[(size_t)j * n + i];
    rate_update(mean, &s->BM[i], q, ea, s->c->rate_boost);
    for (j = 0; j < 4; j++) s->BG[(size_t)j * n + i] = mean[j];
    return 1.0 + cs * (s->BM[i] - 1.0);
}

/* Step 7. The adaptive gains (eqs. 18-22) of channel i on the regressor phi = p: k holds
 * k(t-1) on entry (after leakage on exit), kn the new gains; kn = k when not adapting.
 * Causal adaptation (D1) steps the gains of t-d on phi(t-d) with eps(t) = r(t-d) - y(t):
 * they set u(t-d), seen in y(t). */
static void channel_adapt(const sample *s, int i, const double *p, double yi, double b, double cs,
                          double *k, double *kn)
{
    gain_settings g;
    double q[4], ea, rate = 1.0;
    int n = s->n, j;
    if (!s->adapt) {
        for (j = 0; j < 4; j++) kn[j] = k[j];
        return;
    }
    gains_of(s->c, i, b, &g);
    if (s->causal) {
        for (j = 0; j < 4; j++) q[j] = s->Q[(size_t)j * n + i];
        ea = s->first_done ? s->rd[i] - yi : 0.0;
    } else {
        for (j = 0; j < 4; j++) q[j] = p[j];
        ea = s->rr[i] - yi;
    }
    if (s->rboost) rate = channel_gains_rate(s, i, q, ea, cs);
    step7_gains(k, q, ea, &g, rate, kn);
}

/* Step 7b. The leaky integral of the causal error r_aim(t-d) - y(t) of channel i (D21;
 * none at t = 0), frozen while the last sample saturated on the side it pushes to; its
 * gain at the rate of D23 (the agreement of the causal error with its mean).  Returns z
 * (0 with the integral off). */
static double channel_integral(const sample *s, int i, double yi, double b, double cs)
{
    const hs_config *c = s->c;
    double zi, gz = c->integral;
    if (c->integral == 0.0) return 0.0;
    zi = s->ZI[i];
    if (!s->first_done) return zi;
    if (s->zboost) {
        integral_rate_update(&s->BE[i], &s->BZ[i], s->rd[i] - yi, c->integral_boost);
        gz = c->integral * (1.0 + cs * (s->BZ[i] - 1.0));
    }
    zi = s->ZI[i] = step7b_integral(zi, s->rd[i] - yi, b, s->G[i], s->ZSAT[i], gz, s->keep, c->u_min[i],
                                    c->u_max[i], c->anti_windup);
    return zi;
}

/* Step 8. The control law (eqs. 8-10) plus z, limited to [u_min, u_max] into *uc; with
 * anti-windup the adaptive step beyond the limit undone (D13, D18; the leakage kept), kn
 * then the gains kept.  Returns the saturation: +1 (-1) above (below) the limits, else 0. */
static int channel_control(const sample *s, int i, double kp, double ec, const double *k, double *kn,
                           const double *p, double zi, double *uc)
{
    const hs_config *c = s->c;
    double uu;
    if (c->anti_windup && s->adapt)
        return step8_limit(kp, ec, k, kn, p, c->u_min[i], c->u_max[i], c->windup_partial, zi, &uu, uc);
    uu = step8_control(kp, ec, kn, p, zi);
    *uc = pmin(pmax(uu, c->u_min[i]), c->u_max[i]);
    return *uc == uu ? 0 : (uu > *uc ? 1 : -1);
}

/* The limit-cycle guard (D17) of channel i after step 8: back off kp at each reversal of
 * the saturation sat (D24: not at one the set-point made; e = r - y). */
static void channel_backoff(const sample *s, int i, int sat, double e)
{
    const hs_config *c = s->c;
    if (!(s->backoff && s->adapt)) return;
    backoff_update(&s->G[i], &s->SIDE[i], &s->LEFT[i], &s->RSAT[i], sat, s->r[i], e, c->backoff,
                   (double)c->backoff_window, c->backoff_recovery, c->reversal_excuse);
}

/* Steps 5-8 of channel i: error, gain, adaptive gains, integral, limited control law. */
static void step_channel(const sample *s, int i)
{
    double ri = s->rr[i], yi = s->y[i], a = s->a[i], b = s->b[i], e, ec, kp, zi, uc;
    /* D19's c, for D23 (only where a rate uses it) */
    double cs = s->c->ref_predict && (s->rboost || s->zboost) ? smoothness(s->rnum[i], s->rden[i]) : 0.0;
    double p[4], k[4], kn[4];
    int n = s->n, sat, j;
    /* 5. tracking error (eq. 7) of the reference given; the control acts on that of r_hat */
    e = s->r[i] - yi;
    ec = step5_error(s->B, i, ri, yi, a, b);
    /* 6. proportional gain with its guards (D22, D17) */
    kp = channel_gain(s, i, a, b, yi);
    /* 7. adaptive gains (eqs. 18-22), phi = [r, r(t-1), du(t-1), f0hat] */
    p[0] = ri; p[1] = s->rp[i]; p[2] = s->u1[i] - s->u2[i]; p[3] = s->f0[i];
    for (j = 0; j < 4; j++) k[j] = s->K[j][i];
    channel_adapt(s, i, p, yi, b, cs, k, kn);
    /* 7b. the integral (D21) */
    zi = channel_integral(s, i, yi, b, cs);
    /* 8. control law, limited, with anti-windup; then the limit-cycle guard (D17, D24) */
    sat = channel_control(s, i, kp, ec, k, kn, p, zi, &uc);
    channel_backoff(s, i, sat, e);
    s->ZSAT[i] = (double)sat;
    for (j = 0; j < 4; j++) {
        s->K[j][i] = kn[j];
        s->N[(size_t)j * n + i] = p[j];
    }
    s->e[i] = e; s->kp[i] = kp; s->u[i] = uc;
}

/* The histories advance by one sample: u, the set-point aimed at, f0hat, y(t-1), and
 * with a depth D > 1 phi (N, phi(t)) and the network inputs (Ih gets I(t-1)). */
static void advance_histories(hs_block *B, const double *rr, const double *y, const double *N)
{
    int n = B->n, d = B->D, L = B->L;        /* the histories' depth */
    size_t row = (size_t)n * sizeof(double);
    double *uh = ARR(B, A_UH), *rh = ARR(B, A_RH), *fh = ARR(B, A_FH), *qh = ARR(B, A_QH), *Ih = ARR(B, A_IH);
    memmove(uh + n, uh, (size_t)(B->urows - 1) * row);
    memcpy(uh, CARR(B, A_U), row);
    if (d > 1) memmove(rh + n, rh, (size_t)(d - 1) * row);
    memcpy(rh, rr, row);
    if (d > 1) memmove(fh, fh + n, (size_t)(d - 1) * row);
    memcpy(fh + (size_t)(d - 1) * n, CARR(B, A_F0), row);
    memcpy(ARR(B, A_Y1), y, row);
    if (d > 1) {
        memmove(qh + (size_t)4 * n, qh, (size_t)(4 * d - 4) * row);
        memcpy(qh, N, 4 * row);
        if (d > 2) memmove(Ih + (L + 1), Ih, (size_t)(d - 2) * (L + 1) * sizeof(double));
        memcpy(Ih, CARR(B, A_IPREV), (size_t)(L + 1) * sizeof(double));
    }
}

/* ======================================================================= the sample */

int hs_controller_step(void *mem, const double *r, const double *y, double *u, char *msg, size_t len)
{
    hs_block *B = (hs_block *)mem;
    const double *rr;
    sample s;
    int i;
    if (msg && len) msg[0] = '\0';
    if (!B || !r || !y) return hs_fail(msg, len, "hs_controller_step: mem, r and y must not be NULL") + 1;
    if (check_input(r, B->n, "r", B->cfg.input_max, msg, len)) return 1;
    if (check_input(y, B->n, "y", B->cfg.input_max, msg, len)) return 1;
    if (B->cfg.delay_max) {
        /* D25: the delay in use is the state's dl (which a caller may have written through
           hs_controller_state_array); a supervisor state that is not one is refused */
        double dl = CARR(B, A_DL)[0];
        int d = dl >= 1.0 && dl <= (double)B->D ? (int)dl : B->d;
        if (hs_supervise_check(B, d, msg, len)) return 1;     /* refused: the block as it was */
        B->d = d;
    }
    if (B->t == 0) step_start(B, r, y);
    /* 5 (first part). the set-point the control aims at (D19) */
    rr = step5_set_point(B, r);
    /* 1.-3. estimates, projection, training; none while frozen or at t = 0 */
    if (B->adapt && B->t > 0) step123_estimate(B, y);
    /* 4. predict the modelling error of sample t+d (eq. 26) on I(t) */
    hs_net_predict(B, y, ARR(B, A_F0));
    /* 5.-8. per channel: error, SPR gain, adaptive gains, limited control law */
    sample_of(B, r, y, rr, &s);
    for (i = 0; i < B->n; i++) step_channel(&s, i);
    /* D25: the supervisor (the u applied, the delay bank, the modes) */
    if (B->cfg.delay_max) hs_supervise(B, r, y);
    advance_histories(B, rr, y, s.N);
    B->t += 1;
    if (u) memcpy(u, CARR(B, A_U), (size_t)B->n * sizeof(double));
    return 0;
}
