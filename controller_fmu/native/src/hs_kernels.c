/* One kernel per law of the sample, on one channel, for the tests against the pure
 * Python functions (hs_controller.h): each unpacks its arrays into the law of
 * hs_laws.h the step applies, and packs the result back.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_laws.h"

#include <string.h>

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
