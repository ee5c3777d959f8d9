/* The laws of one channel in one sample of docs/algorithm.md, as pure functions on
 * scalars and short arrays: the RLS and its projection (steps 1-2), the reference
 * prediction (D19), the SPR gain and its guards (step 6, D17, D22), the adaptive gains
 * and their rates (step 7, D23), the integral (step 7b, D21), the limited control law
 * (step 8, D13, D18) and the limit-cycle guard (D17, D24).
 *
 * Private to the controller: hs_step.c applies them to the block, hs_kernels.c offers
 * them to the tests one by one, hs_block.c takes the start-up gain of step 6.  They are
 * static inline so that each stays inside the step that calls it (no call per channel),
 * and every expression is written in the order of controller_fmu/core (see hs_step.c).
 */
#ifndef HS_LAWS_H
#define HS_LAWS_H

#include "hs_block.h"

#include <math.h>

/* One channel's estimator: estimates and the distinct entries of its covariance. */
typedef struct { double a, b, p11, p12, p22, nu_f; } rls_channel;
typedef struct { double lam, hs, p_max, p0; } rls_settings;

/* Step 1. RLS (eqs. 39-44) on x = [y(t-1), u(t-d)]:
 *   Px = P x, k = Px / (lam + x'Px), nu = Hs[y - x'theta - f0hat(t)], theta += k nu,
 *   P = (P - k x'P) / lam (eq. 43 with beta1 = lam, beta2 = 1),
 * then the bounded covariance: the trace capped at p_max, P reset to p0 I where
 * rounding made it indefinite. */
static inline void step1_rls(rls_channel *s, double x1, double x2, double y, double f0, const rls_settings *k)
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
static inline void step2_project(rls_channel *s, double a_max, double b_lo, double b_hi)
{
    s->a = pmin(pmax(s->a, -a_max), a_max);
    s->b = pmin(pmax(s->b, b_lo), b_hi);
}


/* D19's factor c = num / den in [0, 1] (0 while den = 0): near 1 on a smooth reference, 0 on steps. */
static inline double smoothness(double num, double den)
{
    return den > 0.0 ? pmin(pmax(num / den, 0.0), 1.0) : 0.0;
}

/* Step 5 (first part). The set-point the control aims at (D19): the reference's
 * increments dr(t) = r(t) - r(t-1) fitted by dr(t) = c dr(t-1) with forgetting lam
 * (scalar RLS: num = lam num + dr dr(t-1), den = lam den + dr(t-1)^2, c = num / den
 * in [0, 1], 0 while den = 0), r_hat = r + d c dr: steps give c = 0, smooth
 * references c near 1, a linear extrapolation over the d samples of delay. */
static inline double step5_reference(double r, double r1, double r2, double *num, double *den, double lam, int d)
{
    double dr = r - r1, dr1 = r1 - r2;
    *num = lam * *num + dr * dr1;
    *den = lam * *den + dr1 * dr1;
    return r + (double)d * smoothness(*num, *den) * dr;
}

/* Step 6. Proportional gain from the SPR condition 1 + b kp > |a| (eqs. 16-17):
 * kp = (|a_hat| + delta - 1) / b_hat, kept stabilising, |a_hat - b_hat kp| <= pole
 * (pole = 0: off; applied where a_hat < 0 or where |delta - 1| > pole), then
 * bounded to [kp_lo, kp_hi]. */
static inline double step6_spr_gain(double a, double b, double delta1, double pole, int pole_nonneg,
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
static inline double step6_guarded_gain(double kp, double a, double b, double g, double kp_lo, double kp_hi)
{
    double ks = 0.0;
    if (a > 1.0) ks = (a - 1.0) / b;
    else if (a < -1.0) ks = (a + 1.0) / b;
    return pmin(pmax(ks + g * (kp - ks), kp_lo), kp_hi);
}

/* Step 6 for channel i of settings c. */
static inline double spr_gain_of(const hs_config *c, int i, double a, double b)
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
static inline void step7_gains(double *k, const double *q, double ea, const gain_settings *g, double rate,
                               double *kn)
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
static inline double step8_control(double kp, double ec, const double *k, const double *p, double z)
{
    double u = kp * ec + (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + k[3] * p[3]);
    if (z != 0.0) u += z;
    return u;
}

/* Step 7b. The leaky integral of the causal error (D21): dz = gain g ec / b (ec =
 * r_aim(t-d) - y(t), g the guard's scale of D17), none where anti-windup is on and the
 * last sample saturated on the side dz pushes to (sat dz > 0); returns
 * min(max(keep z + dz, u_lo), u_hi), keep = 1 - integral_leak. */
static inline double step7b_integral(double z, double ec, double b, double g, double sat, double gain, double keep,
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
static inline int step8_limit(double kp, double ec, const double *k, double *kn, const double *p,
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

/* D24: a saturation on side sat the set-point made -- r moved towards that side by more
 * than excuse |e| since the last saturation, r_sat (the reference asked for both limits).
 * excuse = +inf: never, as the comparison with inf * 0 = NaN is false. */
static inline int reversal_excused(int sat, double r, double r_sat, double e, double excuse)
{
    return (double)sat * (r - r_sat) > excuse * fabs(e);
}

/* The limit-cycle guard (D17) at the end of step 8: a saturation on the side
 * opposite to the last one within the window (a reversal: the signature of a
 * limit cycle at the output limits) multiplies the kp scale g by `factor`, unless D24
 * excuses it (reversal_excused); each sample without saturation moves g towards 1 by
 * recovery (1 - g) and shortens the window. */
static inline void backoff_update(double *g, double *side, double *left, double *r_sat, int sat, double r,
                                  double e, double factor, double window, double recovery, double excuse)
{
    if (sat) {
        if ((double)sat == -*side && !reversal_excused(sat, r, *r_sat, e, excuse)) *g *= factor;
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
static inline void ring_update(double *s, double ec, double factor, double recovery)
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
static inline double boost(double agree, double m, double m_max)
{
    if (agree > 0.0) return pmin(m_max, m + BOOST_UP);
    if (agree < 0.0) return pmax(1.0, BOOST_DOWN * m);
    return m;
}

/* D23 for the gains: s = [mean1..mean4] and *m, the gradient q_j ea. */
static inline void rate_update(double *s, double *m, const double *q, double ea, double m_max)
{
    double g1 = q[0] * ea, g2 = q[1] * ea, g3 = q[2] * ea, g4 = q[3] * ea;
    double f = BOOST_FORGETTING, h = 1.0 - BOOST_FORGETTING;
    *m = boost(g1 * s[0] + g2 * s[1] + g3 * s[2] + g4 * s[3], *m, m_max);
    s[0] = f * s[0] + h * g1; s[1] = f * s[1] + h * g2; s[2] = f * s[2] + h * g3; s[3] = f * s[3] + h * g4;
}

/* D23 for the integral: the causal error ec against its mean. */
static inline void integral_rate_update(double *mean, double *m, double ec, double m_max)
{
    *m = boost(ec * *mean, *m, m_max);
    *mean = BOOST_FORGETTING * *mean + (1.0 - BOOST_FORGETTING) * ec;
}

/* The settings of channel i's adaptive law (the core's _k_lo/_k_hi). */
static inline void gains_of(const hs_config *c, int i, double b, gain_settings *g)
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

#endif
