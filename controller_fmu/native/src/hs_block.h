/* The controller block of hs_controller.h from inside: its arrays, its header and the
 * helpers the controller's files share (private to hs_config.c, hs_block.c, hs_network.c,
 * hs_step.c and hs_kernels.c; no caller of the library includes it).
 *
 * The block is ONE contiguous, relocatable piece of memory: the header hs_block (a copy
 * of the settings, sizes, scalars and the byte offsets of the arrays, no pointers),
 * then the arrays of the enum below, in that order (the first at a 64-byte boundary).
 */
#ifndef HS_BLOCK_H
#define HS_BLOCK_H

#include "hs_controller.h"

#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define HS_MAGIC 0x31435348u /* "HSC1" */
/* The block's version: THE state version of settings.toml (the Python state's too), raised
 * with every change of the state arrays or the settings. */
#define HS_VERSION HS_CONTROLLER_STATE_VERSION

/* The arrays of the block: first the initial half weights (kept by reset), then the arrays
 * of the state, A_<ENUM> of settings.toml in its order (HS_STATE_ARRAYS: the per-channel
 * ones, the histories uh[j] = u(t-1-j), rh[j] = r(t-1-j), fh[j] = f0hat(t+j),
 * qh[4j + i] = phi_i(t-1-j), bg, the network's half weights W1h, W2h, its input
 * Ia = [I(t), c] and the earlier inputs Ih[j] = I(t-2-j)), then the work buffers of one
 * step (h, tanh(h), [O, c], the output sums zn: the last forward pass), which are the C
 * step's own. */
#define HS_STATE_ENUM(ENUM, key, count, init) A_##ENUM,
enum {
    A_W1H0, A_W2H0,
    HS_STATE_ARRAYS(HS_STATE_ENUM)
    A_H, A_TANH, A_OA, A_ZN, A_ACC, A_EDK, A_EDJ, A_FD, A_F0, A_IPREV, A_NPHI, A_RHAT,
    A_COUNT
};

typedef struct {
    uint32_t magic, version;
    uint64_t size;       /* bytes of the whole block */
    hs_config cfg;       /* the settings, unused channels and padding zero */
    int32_t n, m, L;     /* channels, hidden units, network inputs */
    int32_t d;           /* the delay in use: input_delay, or the supervisor's (D25, dl) */
    int32_t D;           /* the depth of the histories: max(input_delay, delay_max) */
    int32_t urows;       /* rows of uh: max(2, D) */
    int32_t learn;       /* train_passes > 0 and (eta > 0 or rho > 0) */
    int32_t seeded;      /* initial weights drawn from cfg.seed */
    int32_t adapt;       /* the adapt switch */
    int32_t cache;       /* the work buffers hold the forward pass on Ia (input_delay 1) */
    int64_t t;           /* samples executed */
    double cb;           /* c = sqrt(rho / eta), the threshold input */
    uint64_t off[A_COUNT];
    uint64_t len[A_COUNT];
} hs_block;

#define ARR(B, k) ((double *)((char *)(B) + (B)->off[k]))
#define CARR(B, k) ((const double *)((const char *)(B) + (B)->off[k]))

/* Python's min(a, b) and max(a, b): the same comparisons, the same result for -0.0. */
static inline double pmin(double a, double b) { return b < a ? b : a; }
static inline double pmax(double a, double b) { return b > a ? b : a; }
/* pole_max, k_scale, reversal_excuse: +inf is off */
static inline int is_off(double v) { return isinf(v) && v > 0; }

/* ---------------------------------------------------------------- hs_config.c */

/* Copy text (NUL-terminated, truncated to len) into msg when there is one; returns 1. */
int hs_fail(char *msg, size_t len, const char *text);

/* Python's repr(float) into out (len bytes): the shortest digits that round-trip. */
void hs_py_repr(double x, char *out, size_t len);

/* A copy with the unused channels and the padding zero, so that equal settings are
 * equal bytes (a block's settings are compared with memcmp). */
void hs_config_copy(hs_config *dst, const hs_config *src);

/* ------------------------------------------------------------ hs_supervise.c */

/* D25, the end of a sample (after step 8, before the histories move), delay_max > 0: per
 * channel the conservative law (modes 1 and 2: u replaced), then, adapting and after the
 * first sample, the delay bank, its selection, the flip share and the transitions (which
 * may switch the delay in use, B->d).  r is the reference given, y the output. */
void hs_supervise(hs_block *B, const double *r, const double *y);

/* D25's reset (delay_max > 0): the delay in use and the bank's selection input_delay, every
 * model of the bank a = 0, b = 1, c = 0, P = BANK_P0 I, J = 1. */
void hs_supervise_reset(hs_block *B);

/* D25's arrays of a block taken from elsewhere: whole numbers in range (mode, the delay in
 * use equal to d in every channel, the selection, the failed delays; with delay_max = 0 only
 * mode 0); 0 when they are. */
int hs_supervise_check(const hs_block *B, int d, char *msg, size_t len);

/* -------------------------------------------------------------- hs_network.c */

/* Step 3. train_passes back-propagation steps (eqs. 33-38) towards target (n values) on
 * the input Ia (L + 1 values); reuse: Ia is the input of the last prediction, whose
 * forward values the work buffers may still hold (input_delay 1). */
void hs_net_train(hs_block *B, const double *target, const double *Ia, int reuse);

/* Step 4. The network input I(t) from y(t) and the history of u, and the prediction
 * f0hat(t+d) on it into f0 (n values). */
void hs_net_predict(hs_block *B, const double *y, double *f0);

#endif
