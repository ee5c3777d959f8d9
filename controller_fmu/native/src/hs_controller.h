/* The hyperstable neural-network adaptive decoupling controller in C99.
 *
 * One call of hs_controller_step() is one sample of docs/algorithm.md, in its order
 * and with the numbers of controller_fmu/core/controller.py (HyperstableController):
 *   1. RLS estimate of a, b          (eqs. 39-44)
 *   2. projection of a_hat, b_hat
 *   3. network training              (eqs. 33-38, target eqs. 28, 45)
 *   4. network prediction            (eq. 26, network eqs. 29-32)
 *   5. tracking error                (eq. 7; the reference extrapolated, D19)
 *   6. SPR proportional gain         (eqs. 16-17; scaled by the limit-cycle guard, D17,
 *                                     and the ringing guard, D22)
 *   7. adaptive gains                (eqs. 18-22; at the adaptive rate of D23)
 *   7b. leaky integral of the causal error (D21; its gain at the adaptive rate of D23)
 *   8. limited control law           (eqs. 8-10, plus the integral; anti-windup D13,
 *                                     D18; the limit-cycle guard D17, with D24)
 * with the core's start-up (t = 0, D3), causal adaptation (D1), input_delay (D2)
 * and the other design decisions of docs/algorithm.md (D1-D24).
 *
 * Memory: the controller is ONE contiguous, relocatable block given by the
 * caller (hs_controller_size() bytes, 8-byte aligned): a header (a copy of the
 * settings, sizes, scalars and the byte offsets of the arrays, no pointers)
 * followed by the arrays.  It can be saved, restored and serialised with
 * memcpy; hs_controller_validate_block() checks a block from elsewhere before
 * it is used.  No global state, no heap, libm only.
 */
#ifndef HS_CONTROLLER_H
#define HS_CONTROLLER_H

#include <stddef.h>

#include "hs_settings.h"   /* generated from settings.toml (controller_fmu/native/tables.py) */

#ifdef __cplusplus
extern "C" {
#endif

#define HS_MAX_CHANNELS 64

/* Network output kinds (ControllerConfig.output). */
#define HS_OUTPUT_BIPOLAR 0
#define HS_OUTPUT_SIGMOID 1
#define HS_OUTPUT_LINEAR 2

/* Every ControllerConfig field, in dataclass field order: n, then the settings of
 * settings.toml (HS_SETTINGS of the generated hs_settings.h) in its order.  Per-channel
 * fields hold HS_MAX_CHANNELS values (entries beyond n are ignored).  pole_max, k_scale
 * and reversal_excuse are off when +inf (INFINITY), as in config.py. */
#define HS_CONFIG_MEMBER_0(ctype, name) ctype name;
#define HS_CONFIG_MEMBER_1(ctype, name) ctype name[HS_MAX_CHANNELS];
#define HS_CONFIG_MEMBER(name, ctype, kind, per_channel, dflt, paper, lo, hi, lo_open, hi_open, has_off, off) \
    HS_CONFIG_MEMBER_##per_channel(ctype, name)
typedef struct {
    int n;
    HS_SETTINGS(HS_CONFIG_MEMBER)
} hs_config;

/* The kinds of a setting, by the type of its FMU parameter: Integer (int; per channel
 * int[HS_MAX_CHANNELS]), Real (double; per channel double[HS_MAX_CHANNELS]), Boolean
 * (int 0/1), the output kind (Integer, int: HS_OUTPUT_*) and the seed (Integer,
 * unsigned long long). */
enum { HS_FIELD_INT = 0, HS_FIELD_REAL, HS_FIELD_BOOL, HS_FIELD_OUTPUT, HS_FIELD_SEED };

/* One setting of hs_config: its ControllerConfig name, kind (HS_FIELD_*), whether it
 * holds one value per channel, its offset in hs_config and its allowed range
 * [lo, hi] (ends open where flagged; hi = +inf: no upper bound), plus, where has_off,
 * the one value `off` outside it that switches what the setting stands for off (+inf for
 * a bound, -inf for k3_min, 0 for eta); Booleans and the output kind have their own
 * checks).  The range is the one in which docs/algorithm.md calls the setting sound. */
typedef struct {
    const char *name;
    int kind;
    int per_channel;
    size_t offset;
    double lo, hi;
    int lo_open, hi_open, has_off;
    double off;
} hs_config_field;

/* Every ControllerConfig field but n, in field order: THE table of the settings, used by
 * hs_config_check (its messages) and by the FMI layer (parameter name -> hs_config). */
extern const hs_config_field hs_config_fields[];
extern const int hs_config_field_count;

/* Signals for hs_controller_value() (the core's value(name, i)): HS_U, HS_E, ..., HS_SPR_OK,
 * in the order of settings.toml (HS_SIGNALS). */
#define HS_SIGNAL_ENUM(ENUM, key, type) HS_##ENUM,
enum { HS_SIGNALS(HS_SIGNAL_ENUM) HS_SIGNALS_END_ };

/* ControllerConfig.default(n): the tuned default preset, every channel filled. */
void hs_config_default(hs_config *c, int n);

/* ControllerConfig.paper(n): the paper's section-5 numbers plus the minimum of safeguards. */
void hs_config_paper(hs_config *c, int n);

/* 0 if every setting is allowed; else 1 and a one-line message (NUL-terminated,
 * truncated to len) naming the first bad setting in field order (per-channel as
 * "lam1[2]", 1-based), its value and the allowed range: ControllerConfig's text. */
int hs_config_check(const hs_config *c, char *msg, size_t len);

/* Bytes of the whole controller block for these settings; 0 if they are not allowed. */
size_t hs_controller_size(const hs_config *c);

/* Lay out and reset a controller in mem (size bytes, 8-byte aligned), the
 * initial network weights drawn from c->seed as numpy.random.default_rng(seed)
 * draws them.  0 ok; 1 with a message for bad settings, a NULL or misaligned
 * mem or too small a size. */
int hs_controller_init(void *mem, size_t size, const hs_config *c, char *msg, size_t len);

/* As hs_controller_init, with the initial network given by the caller:
 * W1 (hidden x L, row-major, L = n (y_lags + u_lags)), W2 (n x hidden), and the
 * thresholds b1 (hidden), b2 (n), each NULL for zeros.  reset returns to them. */
int hs_controller_init_weights(void *mem, size_t size, const hs_config *c, const double *W1,
                               const double *b1, const double *W2, const double *b2,
                               char *msg, size_t len);

/* Back to the initial state (initial weights, estimates, gains; t = 0, adapt on). */
void hs_controller_reset(void *mem);

/* One sample: r(t), y(t) (n values each) -> u(t) (n values; u may be NULL, then
 * read hs_controller_value).  0 ok; 1 bad input (NaN, inf, |x| > input_max):
 * message "r[2] = nan is not allowed; allowed: finite values in [-1e+06, 1e+06]
 * (input_max)", and NOTHING is changed; 2 for a NULL mem, r or y. */
int hs_controller_step(void *mem, const double *r, const double *y, double *u, char *msg, size_t len);

/* The adapt switch: 0 freezes the RLS, the training and the gains (the
 * histories still advance); anything else switches adaptation on. */
void hs_controller_set_adapt(void *mem, int adapt);
int hs_controller_get_adapt(const void *mem);

/* One signal of channel `channel` (0-based) after the last sample; HS_SPR_OK is
 * 1.0 or 0.0, HS_MODE and HS_DELAY whole numbers (the supervisor's, D25).  NaN for an
 * unknown signal or channel. */
double hs_controller_value(const void *mem, int which, int channel);

/* Samples executed (t). */
long long hs_controller_samples(const void *mem);

/* The supervisor (D25) of channel `channel` after the last sample: its mode, the delay in use,
 * the samples since the channel's last change of either (0 right after one; the count only
 * runs while adapting), the delay its bank selects and whether that delay failed before (each
 * pointer may be NULL).  0 done; 1 for a NULL block or a bad channel. */
int hs_controller_supervisor(const void *mem, int channel, int *mode, int *delay, double *since, int *sel,
                             int *sel_failed);

/* The one-line message (into msg, len bytes; msg returned) of a change of channel `channel`
 * (0-based) at sample `sample` from mode0 and delay0 to mode1 and delay1 (the delay in use),
 * settled the delay the channel's bank selects, settled_failed whether it failed before: the
 * evidence and the action, as controller_fmu/core/reference/supervise.py's change_message
 * writes it. */
const char *hs_controller_supervisor_message(char *msg, size_t len, int channel, long long sample, int mode0,
                                             int delay0, int mode1, int delay1, int settled, int settled_failed);

/* The settings stored in the block. */
const hs_config *hs_controller_config(const void *mem);

/* The network in the paper's form (eqs. 29-32): W1 (hidden x L), b1 (hidden),
 * W2 (n x hidden), b2 (n); any pointer may be NULL.  As network_params(). */
void hs_controller_network(const void *mem, double *W1, double *b1, double *W2, double *b2);

/* The array of the block that holds the core's state key `key` (the names of
 * HyperstableController.get_state(): "a", "p11", "uh", "W1h", "Ih", ...), row-major,
 * its length in *count; NULL for an unknown key.  For loading a Python state
 * into the block (tests, conversions); nothing checks what is written. */
double *hs_controller_state_array(void *mem, const char *key, size_t *count);

/* Set the sample counter t (>= 0), with hs_controller_state_array. */
void hs_controller_set_samples(void *mem, long long t);

/* 0 if blk (size bytes, taken from elsewhere) is a controller block for the
 * settings `expected`: magic, version, size, settings, offsets, every double
 * finite, t >= 0, flags 0/1, the initial weights those of the seed.  Else 1 and
 * a message.  Reads blk only. */
int hs_controller_validate_block(const void *blk, size_t size, const hs_config *expected,
                                 char *msg, size_t len);

/* ------------------------------------------------------------------------
 * One kernel per step of the algorithm, on one channel, for tests against the
 * pure Python functions (the step uses the same code, inlined).
 * ------------------------------------------------------------------------ */

/* 1. RLS (eqs. 39-44) with the bounded covariance.  s = [a, b, p11, p12, p22, nu_f],
 * x = [y(t-1), u(t-d)], set = [forgetting, hs_pole, p_max, p0]. */
void hs_kernel_rls(double *s, const double *x, double y, double f0, const double *set);

/* 2. Projection: theta = [a, b] into |a| <= a_max, b_lo <= b <= b_hi. */
void hs_kernel_project(double *theta, double a_max, double b_lo, double b_hi);

/* 6. kp = (|a| + delta - 1) / b (eqs. 16-17), |a - b kp| <= pole_max (inf: off),
 * then clipped to [kp_lo, kp_hi] (the bounds of kp, in the direction of sign b). */
double hs_kernel_spr_gain(double a, double b, double delta, double pole_max, double kp_lo, double kp_hi);

/* 6. under the limit-cycle guard (D17): kp_s + g (kp - kp_s), clipped to [kp_lo, kp_hi];
 * kp_s = (a - 1) / b for a > 1, (a + 1) / b for a < -1, else 0. */
double hs_kernel_guarded_gain(double kp, double a, double b, double g, double kp_lo, double kp_hi);

/* 7. Adaptive gains (eqs. 18-22) on regressor q (4) and error ea: k (4) in,
 * after leakage out; kn (4) the new gains.  set = [sign_b, lam1..lam4, lo1..lo4,
 * hi1..hi4, leakage, dead_zone, normalize, k_scale (inf: off), b_hat] (18 values). */
void hs_kernel_adapt_gains(double *k, double *kn, const double *q, double ea, const double *set);

/* 8. u = kp ec + k'phi (eqs. 8-10) (+ z, the integral of D21, when z != 0), limited to
 * [u_lo, u_hi]. */
double hs_kernel_control_law(double kp, double ec, const double *k, const double *phi, double u_lo, double u_hi,
                             double z);

/* 8. with anti-windup (D13, D18): k (4) the gains before the adaptive step (after
 * leakage) in, the gains kept out; kn (4) after the step; set = [kp, ec, u_lo, u_hi,
 * windup_partial, z]; out = [u, uc, sat] (sat +1/-1: u with kn above/below the limits). */
void hs_kernel_limit_step(double *k, const double *kn, const double *phi, const double *set, double *out);

/* 7b. The leaky integral of the causal error (D21): returns the new z from z, ec =
 * r_aim(t-d) - y(t), b_hat, the guard's scale g and the last sample's saturation sat;
 * set = [integral, 1 - integral_leak, u_lo, u_hi, anti_windup]. */
double hs_kernel_integral(double z, double ec, double b, double g, double sat, const double *set);

/* 6. The ringing guard (D22): s = [c0, c1, c2, e1, e2, q] in/out after a sample with causal
 * error ec; factor = ring_backoff, recovery = ring_recovery. */
void hs_kernel_ring(double *s, double ec, double factor, double recovery);

/* 5. The reference prediction (D19): s = [num, den] in/out, rr = [r(t), r(t-1), r(t-2)]
 * (as given); returns the set-point r_hat = r + d c (r - r(t-1)), c = num / den in [0, 1]. */
double hs_kernel_reference(double *s, const double *rr, double lam, int d);

/* The limit-cycle guard (D17, with D24): s = [g, side, left, r_sat] in/out after a sample
 * with saturation sat (+1, -1, 0), set-point r and error e = r - y; set = [D17's factor,
 * window and recovery, D24's excuse] (the settings of those decisions, in settings.toml's order). */
void hs_kernel_backoff(double *s, int sat, double r, double e, const double *set);

/* 7. The adaptive rate of the gains (D23): s = [mean1..mean4, m] in/out after a sample with
 * regressor q (4) and error ea; m_max = D23's bound of m for the gains.  7b: the same for the
 * integral, s = [mean, m] and the causal error ec; m_max = D23's bound for the integral. */
void hs_kernel_rate(double *s, const double *q, double ea, double m_max);
void hs_kernel_integral_rate(double *s, double ec, double m_max);

/* 7. hs_kernel_adapt_gains with the step times rate (D23's factor, after the dead zone and
 * the normalisation). */
void hs_kernel_adapt_gains_rate(double *k, double *kn, const double *q, double ea, const double *set, double rate);

#ifdef __cplusplus
}
#endif

#endif
