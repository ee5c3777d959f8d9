/* The controller block (hs_controller.h, hs_block.h): its layout for a set of settings,
 * the initial state (reset, the seeded or given initial network), the accessors (the
 * signals, the network in the paper's form, the state arrays by the core's keys) and
 * the validation of a block taken from elsewhere.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_laws.h"
#include "hs_rng.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static size_t align64(size_t x) { return (x + 63u) & ~(size_t)63u; }

/* The header of a block for settings c (which must be allowed): sizes, offsets, total size. */
static void layout(hs_block *h, const hs_config *c)
{
    /* d in the state's counts (settings.toml) is the depth of the histories, D */
    int n = c->n, m = c->hidden, d = c->input_delay > c->delay_max ? c->input_delay : c->delay_max;
    int L = n * (c->y_lags + c->u_lags);
    uint64_t cnt[A_COUNT];
    size_t pos;
    int k;
    memset(h, 0, sizeof *h);
    h->magic = HS_MAGIC;
    h->version = HS_VERSION;
    hs_config_copy(&h->cfg, c);
    h->n = n; h->m = m; h->L = L; h->d = c->input_delay; h->D = d;
    h->urows = d > 2 ? d : 2;
    h->learn = c->train_passes > 0 && (c->eta > 0 || c->rho > 0);
    h->cb = c->eta > 0 ? sqrt(c->rho / c->eta) : 0.0;
    /* the state arrays (settings.toml), their counts in n, m, L and d */
#define STATE_COUNT(ENUM, key, count, init) cnt[A_##ENUM] = (uint64_t)(count);
    HS_STATE_ARRAYS(STATE_COUNT)
#undef STATE_COUNT
    cnt[A_W1H0] = cnt[A_W1H];
    cnt[A_W2H0] = cnt[A_W2H];
    cnt[A_H] = cnt[A_TANH] = cnt[A_ACC] = cnt[A_EDJ] = (uint64_t)m;
    cnt[A_OA] = (uint64_t)m + 1;
    cnt[A_ZN] = cnt[A_EDK] = cnt[A_FD] = cnt[A_F0] = (uint64_t)n;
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

/* Element i of array k at its reset value v, where the array is one value per channel
 * (count n); settings.toml gives the other arrays no reset value (v = 0, which they hold). */
static void reset_value(hs_block *B, int k, int i, double v)
{
    if (B->len[k] == (uint64_t)B->n) ARR(B, k)[i] = v;
}

void hs_controller_reset(void *mem)
{
    hs_block *B = (hs_block *)mem;
    const hs_config *c;
    int n, m, L, i, j;
    double cb;
    if (!B) return;
    c = &B->cfg;
    n = B->n; m = B->m; L = B->L; cb = B->cb;
    /* everything after the initial weights zero, then the initial values: the per-channel
       arrays' of settings.toml, the network's weights and threshold inputs, kp */
    memset((char *)B + B->off[A_W2H0 + 1], 0, (size_t)(B->size - B->off[A_W2H0 + 1]));
    for (i = 0; i < n; i++) {
#define STATE_INIT(ENUM, key, count, init) reset_value(B, A_##ENUM, i, init);
        HS_STATE_ARRAYS(STATE_INIT)
#undef STATE_INIT
    }
    memcpy(ARR(B, A_W1H), CARR(B, A_W1H0), (size_t)B->len[A_W1H] * sizeof(double));
    memcpy(ARR(B, A_W2H), CARR(B, A_W2H0), (size_t)B->len[A_W2H] * sizeof(double));
    ARR(B, A_IA)[L] = cb;
    for (j = 0; j < B->D - 1; j++) ARR(B, A_IH)[j * (L + 1) + L] = cb;
    ARR(B, A_OA)[m] = cb;
    /* the proportional gain of the initial estimates (step 6) */
    for (i = 0; i < n; i++) ARR(B, A_KP)[i] = spr_gain_of(c, i, c->a0[i], c->b0[i]);
    B->d = c->input_delay;
    if (c->delay_max) hs_supervise_reset(B);
    B->t = 0;
    B->adapt = 1;
    B->cache = 0;
}

static int init_common(void *mem, size_t size, const hs_config *c, char *msg, size_t len, hs_block *h)
{
    char text[160];
    if (msg && len) msg[0] = '\0';
    if (hs_config_check(c, msg, len)) return 1;
    if (!mem) return hs_fail(msg, len, "the controller memory is missing (NULL)");
    if (((uintptr_t)mem) % 8u != 0) return hs_fail(msg, len, "the controller memory is not 8-byte aligned");
    layout(h, c);
    if (size < h->size) {
        snprintf(text, sizeof text, "the controller memory has %lu bytes; allowed: at least %lu (hs_controller_size)",
                 (unsigned long)size, (unsigned long)h->size);
        return hs_fail(msg, len, text);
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
    if (!W1 || !W2) return hs_fail(msg, len, "the initial weights W1 and W2 are missing (NULL)");
    B = (hs_block *)mem;
    m = B->m; L = B->L; n = B->n; cb = B->cb;
    W1h = ARR(B, A_W1H0);
    W2h = ARR(B, A_W2H0);
    /* every check before anything is written: a refusal leaves the block as it was */
    if (!all_finite(W1, m * L)) return hs_fail(msg, len, "W1 holds non-finite values");
    if (!all_finite(W2, n * m)) return hs_fail(msg, len, "W2 holds non-finite values");
    if (!thresholds_ok(b1, m, cb))
        return hs_fail(msg, len, "b1 holds non-finite values, or non-zero ones with eta = 0");
    if (!thresholds_ok(b2, n, cb))
        return hs_fail(msg, len, "b2 holds non-finite values, or non-zero ones with eta = 0");
    to_half_weights(W1h, W1, b1, m, L, cb);
    to_half_weights(W2h, W2, b2, n, m, cb);
    B->seeded = 0;
    hs_controller_reset(mem);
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
    case HS_F0_HAT: return CARR(B, A_FH)[(size_t)(B->D - 1) * B->n + i];   /* f0hat(t+d) */
    case HS_KP: return CARR(B, A_KP)[i];
    case HS_K1: return CARR(B, A_K1)[i];
    case HS_K2: return CARR(B, A_K2)[i];
    case HS_K3: return CARR(B, A_K3)[i];
    case HS_K4: return CARR(B, A_K4)[i];
    case HS_MODE: return B->cfg.delay_max ? CARR(B, A_MODE)[i] : 0.0;   /* D25: 0 with it off */
    case HS_DELAY: return B->cfg.delay_max ? CARR(B, A_DL)[0] : (double)B->d;   /* the delay in use */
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

/* The core's state keys (HyperstableController.get_state) and their arrays (settings.toml). */
#define STATE_KEY(ENUM, key, count, init) {key, A_##ENUM},
static const struct { const char *key; int arr; } STATE_KEYS[] = {
    HS_STATE_ARRAYS(STATE_KEY)
};
#undef STATE_KEY

/* The state key of array k (NULL for an array that is no key of the state). */
static const char *array_key(int k)
{
    size_t j;
    for (j = 0; j < sizeof STATE_KEYS / sizeof STATE_KEYS[0]; j++)
        if (STATE_KEYS[j].arr == k) return STATE_KEYS[j].key;
    return NULL;
}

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


/* The header of a block (a copy in h, of size bytes) against the one of settings
 * `expected` (want): version, size, settings, sizes and offsets, t, the padding, flags. */
static int validate_header(const hs_block *h, const hs_block *want, const unsigned char *bytes, size_t size,
                           char *msg, size_t len)
{
    char text[200];
    uint64_t q, end = want->off[A_COUNT - 1] + want->len[A_COUNT - 1] * sizeof(double);
    if (h->magic != HS_MAGIC) return hs_fail(msg, len, "the controller state is not one (wrong magic number)");
    if (h->version != HS_VERSION) {
        snprintf(text, sizeof text, "the controller state has version %u; allowed: %u", h->version, HS_VERSION);
        return hs_fail(msg, len, text);
    }
    if (h->size != want->size || size != want->size) {
        snprintf(text, sizeof text, "the controller state has %lu bytes (header says %lu); allowed: %lu",
                 (unsigned long)size, (unsigned long)h->size, (unsigned long)want->size);
        return hs_fail(msg, len, text);
    }
    if (memcmp(&h->cfg, &want->cfg, sizeof h->cfg) != 0)
        return hs_fail(msg, len, "the controller state was taken from a controller with other settings (config differs)");
    if (h->n != want->n || h->m != want->m || h->L != want->L || h->D != want->D || h->urows != want->urows
        || h->learn != want->learn || memcmp(&h->cb, &want->cb, sizeof h->cb) != 0
        || memcmp(h->off, want->off, sizeof h->off) != 0 || memcmp(h->len, want->len, sizeof h->len) != 0)
        return hs_fail(msg, len, "the controller state's sizes or offsets do not match its settings");
    /* the delay in use: input_delay, or with the supervisor (D25) one of 1 .. D */
    if (want->cfg.delay_max ? !(1 <= h->d && h->d <= want->D) : h->d != want->d) {
        snprintf(text, sizeof text, "the controller state has the delay in use d = %d; allowed: %s%d", (int)h->d,
                 want->cfg.delay_max ? "1 .. " : "", want->cfg.delay_max ? (int)want->D : (int)want->d);
        return hs_fail(msg, len, text);
    }
    if (h->t < 0) return hs_fail(msg, len, "the controller state has t < 0");
    /* the gaps (after the header, after the last array) hold zeros */
    for (q = sizeof(hs_block); q < want->off[0]; q++)
        if (bytes[q]) return hs_fail(msg, len, "the controller state has non-zero padding");
    for (q = end; q < want->size; q++)
        if (bytes[q]) return hs_fail(msg, len, "the controller state has non-zero padding");
    if ((h->adapt != 0 && h->adapt != 1) || (h->cache != 0 && h->cache != 1) || (h->seeded != 0 && h->seeded != 1))
        return hs_fail(msg, len, "the controller state has a flag (adapt, cache, seeded) other than 0 or 1");
    return 0;
}

/* The arrays of an aligned block B whose header passed: every double finite, the
 * threshold inputs c, and the initial weights those of the seed where it says so. */
static int validate_arrays(const hs_block *B, const hs_config *expected, char *msg, size_t len)
{
    char text[200];
    hs_pcg64 g;
    int k, j;
    for (k = 0; k < A_COUNT; k++) {
        const double *v = CARR(B, k);
        uint64_t q;
        for (q = 0; q < B->len[k]; q++)
            if (!isfinite(v[q])) {
                if (array_key(k))
                    snprintf(text, sizeof text, "the controller state holds a non-finite value: %s[%lu] = %g "
                             "(allowed: finite numbers)", array_key(k), (unsigned long)q, v[q]);
                else
                    snprintf(text, sizeof text, "the controller state holds non-finite values (array %d, entry %lu)",
                             k, (unsigned long)q);
                return hs_fail(msg, len, text);
            }
    }
    /* the threshold inputs hold c */
    if (CARR(B, A_IA)[B->L] != B->cb || CARR(B, A_OA)[B->m] != B->cb)
        return hs_fail(msg, len, "the controller state's threshold inputs differ from sqrt(rho / eta)");
    for (j = 0; j < B->D - 1; j++)
        if (CARR(B, A_IH)[(size_t)j * (B->L + 1) + B->L] != B->cb)
            return hs_fail(msg, len, "the controller state's threshold inputs differ from sqrt(rho / eta)");
    if (hs_supervise_check(B, B->d, msg, len)) return 1;
    if (B->seeded) {
        /* the initial weights are those of the seed */
        double s = expected->weight_init, s1 = sqrt((double)(B->L > 1 ? B->L : 1)), s2 = sqrt((double)B->m);
        hs_pcg64_seed(&g, expected->seed);
        /* W1 then W2, in the generator's order (network.init_params) */
        if (!seeded_half_weights(CARR(B, A_W1H0), &g, B->m, B->L, s, s1)
            || !seeded_half_weights(CARR(B, A_W2H0), &g, B->n, B->m, s, s2))
            return hs_fail(msg, len, "the controller state's initial weights are not those of its seed");
    }
    return 0;
}

int hs_controller_validate_block(const void *blk, size_t size, const hs_config *expected, char *msg, size_t len)
{
    hs_block want, h;
    char text[200];
    if (msg && len) msg[0] = '\0';
    if (!blk) return hs_fail(msg, len, "the controller state is missing (NULL)");
    if (hs_config_check(expected, msg, len)) return 1;
    if (size < sizeof(hs_block)) {
        snprintf(text, sizeof text, "the controller state has %lu bytes, too few for its header (%lu)",
                 (unsigned long)size, (unsigned long)sizeof(hs_block));
        return hs_fail(msg, len, text);
    }
    memcpy(&h, blk, sizeof h);   /* the header, whatever the alignment of blk */
    layout(&want, expected);
    if (validate_header(&h, &want, (const unsigned char *)blk, size, msg, len)) return 1;
    if (((uintptr_t)blk) % 8u != 0) return hs_fail(msg, len, "the controller state is not 8-byte aligned");
    return validate_arrays((const hs_block *)blk, expected, msg, len);
}
