/*
 * hs_plant_small.c -- the small models of the native backend (see hs_plants.h):
 *
 *   PI baseline      controller_fmu/core/pi.py (DiscretePI) and PIRuntime's checks
 *   reference table  ReferenceRuntime of controller_fmu/fmu/adapters.py
 *   pass-through     PassThroughRuntime of controller_fmu/fmu/adapters.py
 *
 * Each instance is one block: a small header of integers followed by doubles (or
 * ints), no pointers, so memcpy saves and restores it.
 */
#include "hs_plants.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: the same roundings as numpy */
#endif

#define TAG_PI 0x48535049u   /* "HSPI" */
#define TAG_REF 0x48535246u  /* "HSRF" */
#define TAG_PASS 0x48535054u /* "HSPT" */
#define SMALL_VERSION 1u


/* ================================================================== PI */

typedef struct {
    uint32_t tag, version, size;
    int32_t n;
    /* followed by 7 n doubles: kp, ki, u_min, u_max, integral, e, u */
} pi_head;

enum { PI_KP, PI_KI, PI_UMIN, PI_UMAX, PI_INT, PI_E, PI_U, PI_ROWS };

#define PI_MAX_N 1000000

size_t hs_pi_size(int n) {
    if (n < 1 || n > PI_MAX_N) return 0;
    return sizeof(pi_head) + (size_t)PI_ROWS * (size_t)n * sizeof(double);
}

static double *pi_row(void *mem, int row) {
    pi_head *hd = (pi_head *)mem;
    return (double *)((char *)mem + sizeof(pi_head)) + (size_t)row * (size_t)hd->n;
}

static const double *pi_crow(const void *mem, int row) {
    const pi_head *hd = (const pi_head *)mem;
    return (const double *)((const char *)mem + sizeof(pi_head)) + (size_t)row * (size_t)hd->n;
}

/* The parameter checks of PIRuntime.exit_initialization_mode. */
static int pi_check(int n, const double *const rows[4], char *msg, size_t len) {
    static const char *const names[4] = {"kp", "ki", "u_min", "u_max"};
    char v[40], w[40];
    int r, i;
    for (r = 0; r < 4; ++r)
        for (i = 0; i < n; ++i)
            if (!isfinite(rows[r][i])) {
                hs_repr_double(v, sizeof v, rows[r][i]);
                hs_put(msg, len, "%s[%d] = %s is out of range; allowed: finite values", names[r], i + 1, v);
                return HS_FAIL;
            }
    for (i = 0; i < n; ++i)
        if (rows[2][i] >= rows[3][i]) {
            hs_repr_double(v, sizeof v, rows[2][i]);
            hs_repr_double(w, sizeof w, rows[3][i]);
            hs_put(msg, len, "u_min[%d] = %s must be below u_max[%d]", i + 1, v, i + 1);
            return HS_FAIL;
        }
    return HS_OK;
}

int hs_pi_init(void *mem, size_t size, int n, const double *kp, const double *ki,
               const double *u_min, const double *u_max, char *msg, size_t len) {
    const double *rows[4];
    pi_head hd;
    size_t need = hs_pi_size(n);
    int r;
    if (need == 0) {
        hs_put(msg, len, "n = %d is out of range; allowed: 1 .. %d channels", n, PI_MAX_N);
        return HS_FAIL;
    }
    if (mem == NULL || kp == NULL || ki == NULL || u_min == NULL || u_max == NULL || size < need) {
        hs_put(msg, len, "hs_pi_init: a NULL argument or a block of %lu bytes; needed: %lu",
            (unsigned long)size, (unsigned long)need);
        return HS_FAIL;
    }
    rows[0] = kp; rows[1] = ki; rows[2] = u_min; rows[3] = u_max;
    if (pi_check(n, rows, msg, len) != HS_OK) return HS_FAIL;
    hd.tag = TAG_PI;
    hd.version = SMALL_VERSION;
    hd.size = (uint32_t)need;
    hd.n = n;
    memcpy(mem, &hd, sizeof hd);
    for (r = 0; r < 4; ++r) memcpy(pi_row(mem, r), rows[r], (size_t)n * sizeof(double));
    for (r = PI_INT; r < PI_ROWS; ++r) memset(pi_row(mem, r), 0, (size_t)n * sizeof(double));
    return HS_OK;
}

int hs_pi_step(void *mem, const double *r, const double *y, double *u, char *msg, size_t len) {
    pi_head *hd = (pi_head *)mem;
    const double *kp, *ki, *lo, *hi;
    double *integral, *e, *uo;
    int i, n;
    if (hd == NULL || r == NULL || y == NULL || hd->tag != TAG_PI) {
        hs_put(msg, len, "hs_pi_step: not an initialised PI block or a NULL input");
        return HS_FAIL;
    }
    n = hd->n;
    if (hs_check_inputs("r", r, n, msg, len) != HS_OK || hs_check_inputs("y", y, n, msg, len) != HS_OK)
        return HS_BAD_INPUT;
    kp = pi_row(mem, PI_KP); ki = pi_row(mem, PI_KI);
    lo = pi_row(mem, PI_UMIN); hi = pi_row(mem, PI_UMAX);
    integral = pi_row(mem, PI_INT); e = pi_row(mem, PI_E); uo = pi_row(mem, PI_U);
    for (i = 0; i < n; ++i) {
        /* e = r - y; integrate unless the unlimited output leaves [u_min, u_max]
         * (conditional integration); u = clip(kp e + ki sum e, u_min, u_max) */
        double ei = r[i] - y[i];
        double s = integral[i] + ei;
        double ui = kp[i] * ei + ki[i] * s;
        if (!(ui > hi[i] || ui < lo[i])) integral[i] = s;
        e[i] = ei;
        ui = kp[i] * ei + ki[i] * integral[i];
        ui = ui < lo[i] ? lo[i] : ui;          /* np.clip: max with u_min, then min with u_max */
        ui = ui > hi[i] ? hi[i] : ui;
        uo[i] = ui;
        if (u != NULL) u[i] = ui;
    }
    return HS_OK;
}

void hs_pi_output(const void *mem, double *u, double *e) {
    const pi_head *hd = (const pi_head *)mem;
    if (u != NULL) memcpy(u, pi_crow(mem, PI_U), (size_t)hd->n * sizeof(double));
    if (e != NULL) memcpy(e, pi_crow(mem, PI_E), (size_t)hd->n * sizeof(double));
}

int hs_pi_channels(const void *mem) { return ((const pi_head *)mem)->n; }

int hs_pi_validate_block(const void *blk, size_t size, int n, char *msg, size_t len) {
    pi_head hd;
    const char *data = (const char *)blk + sizeof(pi_head);
    double rows[4], x;
    const double *pr[4];
    size_t need = hs_pi_size(n), k;
    int i, r;
    if (blk == NULL || need == 0 || size != need) {
        hs_put(msg, len, "PI state has %lu bytes; expected: %lu", (unsigned long)size, (unsigned long)need);
        return HS_FAIL;
    }
    memcpy(&hd, blk, sizeof hd);
    if (hd.tag != TAG_PI || hd.size != need || hd.n != n) {
        hs_put(msg, len, "PI state: not a PI state of %d channels of this library", n);
        return HS_FAIL;
    }
    if (hd.version != SMALL_VERSION) {
        hs_put(msg, len, "PI state version %lu; supported: %u", (unsigned long)hd.version, SMALL_VERSION);
        return HS_FAIL;
    }
    for (k = 0; k < (size_t)PI_ROWS * (size_t)n; ++k) {
        memcpy(&x, data + k * sizeof(double), sizeof x);
        if (!isfinite(x)) {
            hs_put(msg, len, "PI state holds a non-finite value");
            return HS_FAIL;
        }
    }
    for (i = 0; i < n; ++i) {
        for (r = 0; r < 4; ++r) {
            memcpy(&rows[r], data + ((size_t)r * (size_t)n + (size_t)i) * sizeof(double), sizeof(double));
            pr[r] = &rows[r];
        }
        if (pi_check(1, pr, msg, len) != HS_OK) return HS_FAIL;
    }
    return HS_OK;
}

/* The header of a saved reference or pass-through block (hd_size bytes, copied into hd):
 * HS_OK, or HS_FAIL with "<what> state has N bytes; too short" when blk is NULL or shorter. */
static int copy_head(void *hd, size_t hd_size, const void *blk, size_t size, const char *what, char *msg,
                     size_t len) {
    if (blk == NULL || size < hd_size) {
        hs_put(msg, len, "%s state has %lu bytes; too short", what, (unsigned long)size);
        return HS_FAIL;
    }
    memcpy(hd, blk, hd_size);
    return HS_OK;
}

/* ======================================================== reference table */

typedef struct {
    uint32_t tag, version;
    int32_t n, pad;
    int64_t rows;
    uint64_t size;
    /* followed by rows * n doubles, row-major */
} ref_head;

size_t hs_ref_size(int n, long long rows) {
    if (n < 1 || rows < 1 || (double)n * (double)rows > 1e9) return 0;
    return sizeof(ref_head) + (size_t)n * (size_t)rows * sizeof(double);
}

int hs_ref_init(void *mem, size_t size, int n, long long rows, const double *table, char *msg,
                size_t len) {
    ref_head hd;
    size_t need = hs_ref_size(n, rows), k;
    char v[40];
    if (need == 0) {
        hs_put(msg, len, "reference table of %lld rows x %d channels; allowed: at least 1 x 1", rows, n);
        return HS_FAIL;
    }
    if (mem == NULL || table == NULL || size < need) {
        hs_put(msg, len, "hs_ref_init: a NULL argument or a block of %lu bytes; needed: %lu",
            (unsigned long)size, (unsigned long)need);
        return HS_FAIL;
    }
    for (k = 0; k < (size_t)n * (size_t)rows; ++k)
        if (!isfinite(table[k])) {
            hs_repr_double(v, sizeof v, table[k]);
            hs_put(msg, len, "reference table row %lu, r[%d] = %s is not finite; allowed: finite values",
                (unsigned long)(k / (size_t)n) + 1, (int)(k % (size_t)n) + 1, v);
            return HS_FAIL;
        }
    memset(&hd, 0, sizeof hd);
    hd.tag = TAG_REF;
    hd.version = SMALL_VERSION;
    hd.n = n;
    hd.rows = rows;
    hd.size = (uint64_t)need;
    memcpy(mem, &hd, sizeof hd);
    memcpy((char *)mem + sizeof hd, table, (size_t)n * (size_t)rows * sizeof(double));
    return HS_OK;
}

void hs_ref_output(const void *mem, long long next_k, double *r) {
    const ref_head *hd = (const ref_head *)mem;
    long long k = next_k - 1;   /* instants done so far: 0 .. next_k - 1 */
    if (k > hd->rows - 1) k = hd->rows - 1;
    if (k < 0) k = 0;
    memcpy(r, (const double *)((const char *)mem + sizeof *hd) + (size_t)k * (size_t)hd->n,
           (size_t)hd->n * sizeof(double));
}

int hs_ref_channels(const void *mem) { return ((const ref_head *)mem)->n; }

long long hs_ref_rows(const void *mem) { return (long long)((const ref_head *)mem)->rows; }

int hs_ref_validate_block(const void *blk, size_t size, char *msg, size_t len) {
    ref_head hd;
    size_t k;
    double x;
    if (copy_head(&hd, sizeof hd, blk, size, "reference", msg, len) != HS_OK) return HS_FAIL;
    if (hd.tag != TAG_REF || hd.version != SMALL_VERSION || hs_ref_size(hd.n, hd.rows) != size ||
        hd.size != (uint64_t)size) {
        hs_put(msg, len, "reference state: not a reference-table state of this library");
        return HS_FAIL;
    }
    for (k = 0; k < (size_t)hd.n * (size_t)hd.rows; ++k) {
        memcpy(&x, (const char *)blk + sizeof hd + k * sizeof(double), sizeof x);
        if (!isfinite(x)) {
            hs_put(msg, len, "reference state holds a non-finite value");
            return HS_FAIL;
        }
    }
    return HS_OK;
}

/* ============================================================ pass-through */

typedef struct {
    uint32_t tag, version, size;
    int32_t n_in, n_out, pad;
    /* followed by n_out int32 source indices */
} pass_head;

size_t hs_pass_size(int n_out) {
    if (n_out < 0 || n_out > 1000000) return 0;
    return sizeof(pass_head) + (size_t)n_out * sizeof(int32_t);
}

int hs_pass_init(void *mem, size_t size, int n_in, int n_out, const int *source, char *msg,
                 size_t len) {
    pass_head hd;
    size_t need = hs_pass_size(n_out);
    int j;
    if (need == 0 || n_in < 0 || mem == NULL || (n_out > 0 && source == NULL) || size < need) {
        hs_put(msg, len, "hs_pass_init: %d inputs, %d outputs, block of %lu bytes: invalid", n_in, n_out,
            (unsigned long)size);
        return HS_FAIL;
    }
    for (j = 0; j < n_out; ++j)
        if (source[j] < 0 || source[j] >= n_in) {
            hs_put(msg, len, "source[%d] = %d is out of range; allowed: 0 .. %d", j + 1, source[j], n_in - 1);
            return HS_FAIL;
        }
    hd.tag = TAG_PASS;
    hd.version = SMALL_VERSION;
    hd.size = (uint32_t)need;
    hd.n_in = n_in;
    hd.n_out = n_out;
    hd.pad = 0;
    memcpy(mem, &hd, sizeof hd);
    for (j = 0; j < n_out; ++j) {
        int32_t s = (int32_t)source[j];
        memcpy((char *)mem + sizeof hd + (size_t)j * sizeof s, &s, sizeof s);
    }
    return HS_OK;
}

void hs_pass_output(const void *mem, const double *in, double *out) {
    const pass_head *hd = (const pass_head *)mem;
    const int32_t *src = (const int32_t *)((const char *)mem + sizeof *hd);
    int j;
    for (j = 0; j < hd->n_out; ++j) out[j] = in[src[j]];
}

int hs_pass_validate_block(const void *blk, size_t size, char *msg, size_t len) {
    pass_head hd;
    int j;
    if (copy_head(&hd, sizeof hd, blk, size, "pass-through", msg, len) != HS_OK) return HS_FAIL;
    if (hd.tag != TAG_PASS || hd.version != SMALL_VERSION || hd.n_in < 0 ||
        hs_pass_size(hd.n_out) != size || hd.size != size) {
        hs_put(msg, len, "pass-through state: not a pass-through state of this library");
        return HS_FAIL;
    }
    for (j = 0; j < hd.n_out; ++j) {
        int32_t s;
        memcpy(&s, (const char *)blk + sizeof hd + (size_t)j * sizeof s, sizeof s);
        if (s < 0 || s >= hd.n_in) {
            hs_put(msg, len, "pass-through state: source[%d] = %ld is out of range", j + 1, (long)s);
            return HS_FAIL;
        }
    }
    return HS_OK;
}
