/* Portable tanh (see hs_math.h).
 *
 * Method: tanh(x) = -expm1(-2|x|) / (expm1(-2|x|) + 2) for |x| < 1 and
 * 1 - 2 / (expm1(2|x|) + 2) for 1 <= |x| < 22 (1 beyond, to double precision), with the
 * sign of x.  expm1 reduces its argument to r = x - k ln2 (ln2 split into a high part with
 * trailing zeros and a low part, so that k ln2_hi is exact), |r| <= ln2 / 2, evaluates
 * expm1(r) with the classic rational correction R(r^2) of degree 5 (the minimax
 * coefficients Q1..Q5 of Sun's fdlibm, whose error analysis bounds the result within one
 * ulp), and rebuilds 2^k (1 + expm1(r)) - 1 with the rounding compensation c.
 */
#include "hs_math.h"

#include <stdint.h>
#include <string.h>

static uint32_t high_word(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    return (uint32_t)(b >> 32);
}

/* 2^k for -1022 <= k <= 1023, exactly */
static double pow2(int k)
{
    uint64_t b = (uint64_t)(k + 1023) << 52;
    double d;
    memcpy(&d, &b, sizeof d);
    return d;
}

/* expm1(x) for finite |x| <= 44 (all tanh needs) */
static double expm1_small(double x)
{
    static const double ln2_hi = 6.93147180369123816490e-01, ln2_lo = 1.90821492927058770002e-10,
                        inv_ln2 = 1.44269504088896338700e+00,
                        Q1 = -3.33333333333331316428e-02, Q2 = 1.58730158725481460165e-03,
                        Q3 = -7.93650757867487942473e-05, Q4 = 4.00821782732936239552e-06,
                        Q5 = -2.01099218183624371326e-07;
    double hi, lo, c = 0.0, t, e, hxs, hfx, r1;
    int k;
    uint32_t hx = high_word(x) & 0x7fffffffu;
    int neg = x < 0.0;
    if (hx > 0x3fd62e42u) {                        /* |x| > ln2 / 2: reduce */
        if (hx < 0x3ff0a2b2u) {                    /* |x| < 3 ln2 / 2: k = +-1 */
            k = neg ? -1 : 1;
            hi = neg ? x + ln2_hi : x - ln2_hi;
            lo = neg ? -ln2_lo : ln2_lo;
        } else {
            k = (int)(inv_ln2 * x + (neg ? -0.5 : 0.5));
            t = k;
            hi = x - t * ln2_hi;                   /* exact: ln2_hi has trailing zeros */
            lo = t * ln2_lo;
        }
        x = hi - lo;
        c = (hi - x) - lo;                         /* what the subtraction rounded away */
    } else if (hx < 0x3c900000u) {                 /* |x| < 2^-54: expm1(x) = x */
        return x;
    } else {
        k = 0;
    }
    /* expm1(r) = r + r^2/2 + r^3/6 * (3 - (R1 + R1 r/2)) / (6 - r (3 - R1 r/2)),  R1 = 1 + r^2/2 Q(r^2/2) */
    hfx = 0.5 * x;
    hxs = x * hfx;
    r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    t = 3.0 - r1 * hfx;
    e = hxs * ((r1 - t) / (6.0 - x * t));
    if (k == 0) return x - (x * e - hxs);
    e = x * (e - c) - c;
    e -= hxs;
    if (k == -1) return 0.5 * (x - e) - 0.5;
    if (k == 1) return x < -0.25 ? -2.0 * (e - (x + 0.5)) : 1.0 + 2.0 * (x - e);
    if (k <= -2 || k > 56) return (1.0 - (e - x)) * pow2(k) - 1.0;   /* k <= 64 here */
    if (k < 20) return ((1.0 - pow2(-k)) - (e - x)) * pow2(k);
    return ((x - (e + pow2(-k))) + 1.0) * pow2(k);
}

double hs_tanh(double x)
{
    double t, z, ax;
    uint32_t ix = high_word(x) & 0x7fffffffu;
    if (x != x) return x;                          /* NaN */
    ax = x < 0.0 ? -x : x;
    if (ix >= 0x40360000u) {                       /* |x| >= 22: +-1 to double precision */
        z = 1.0;
    } else if (ix < 0x3c800000u) {                 /* |x| < 2^-55: tanh(x) = x */
        return x;
    } else if (ix >= 0x3ff00000u) {                /* 1 <= |x| < 22 */
        t = expm1_small(2.0 * ax);
        z = 1.0 - 2.0 / (t + 2.0);
    } else {                                       /* |x| < 1 */
        t = expm1_small(-2.0 * ax);
        z = -t / (t + 2.0);
    }
    return x < 0.0 ? -z : z;
}
