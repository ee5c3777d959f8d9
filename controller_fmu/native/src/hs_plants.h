/*
 * hs_plants.h -- the plant models and the small FMU models (PI baseline, reference
 * table, pass-through) of the native backend, in C99.
 *
 * Each model equals its Python counterpart (plants/<name>.py, controller_fmu/core/pi.py,
 * controller_fmu/fmu/adapters.py) operation for operation.  Every instance is ONE
 * contiguous, relocatable block of memory (no pointers inside, only numbers), so an
 * FMU state is saved and restored with memcpy and checked with the *_validate_block
 * functions before it is used.  No global state, no heap use.
 *
 * Return codes of the functions that can fail (a one-line message is written into
 * msg[len] then, never more than len bytes, always terminated):
 *   HS_OK (0)        success;
 *   HS_FAIL (1)      the model left its domain (plants.base.PlantError: a vanishing
 *                    denominator, an output that became non-finite) or a bad
 *                    parameter/state block: fmi2Error;
 *   HS_BAD_INPUT (2) an input is not finite: fmi2Discard.
 * On any failure the block is left exactly as it was.
 */
#ifndef HS_PLANTS_H
#define HS_PLANTS_H

/* accepted range of plant (and PI) inputs, |u| <= HS_INPUT_MAX: plants.base.Plant.input_max */
#define HS_INPUT_MAX 1e6

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HS_OK 0
#define HS_FAIL 1
#define HS_BAD_INPUT 2

/* Largest sizes over the registered plants (used by the callers' fixed arrays). */
#define HS_PLANT_MAX_IO 3
#define HS_PLANT_MAX_PARAMS 16

/* ------------------------------------------------------------------ plants */

/* A registered plant.  The first eight fields are the interface H2 codes against;
 * param_low/param_high are the inclusive ranges of the Python dataclass metadata
 * (-INFINITY / INFINITY where the metadata gives none). */
typedef struct {
    const char *name;                 /* registry name: "paper", "narendra", ... */
    int n_u, n_y, discrete;           /* discrete: 1 sampled (dt ignored), 0 continuous */
    int n_params;
    const char *const *param_names;   /* in the order of the dataclass fields */
    const double *param_low, *param_high;
    const double *param_default;      /* the dataclass defaults */
    const char *class_name;           /* "PaperPlant" (for PlantError messages) */
    const char *params_class;         /* "PaperPlantParams" (for parameter messages) */
} hs_plant_info;

/* Number of registered plants and the i-th of them (NULL when out of range). */
int hs_plant_count(void);
const hs_plant_info *hs_plant_at(int i);

/* The plant registered as name, NULL if unknown. */
const hs_plant_info *hs_plant_find(const char *name);

/* Bytes of one plant block (the same for every plant). */
size_t hs_plant_size(const hs_plant_info *info);

/* Initialise a block of `size` bytes: validates Ts (finite, > 0) and every parameter
 * (finite and in its range; the message is that of plants.base.check_params, e.g.
 * "QuadrupleTankParams.gamma1 = 1.5 is out of range; allowed: [0, 1]"), then sets
 * the initial state (at rest; the quadruple tank at its v = (3, 3) V equilibrium).
 * params: n_params values in the order of param_names. */
int hs_plant_init(void *mem, size_t size, const hs_plant_info *info, const double *params,
                  double Ts, char *msg, size_t len);

/* The current output y(t) (n_y values). */
void hs_plant_output(const void *mem, double *y);

/* One sample transition (discrete plants; dt ignored) or the integration over dt
 * seconds with RK4 sub-steps of at most max_step (continuous plants; dt > 0). */
int hs_plant_step(void *mem, const double *u, double dt, char *msg, size_t len);

/* Sample counter k (transitions done since init) of a block. */
long long hs_plant_samples(const void *mem);

/* Check that blk (of `size` bytes, e.g. a deserialised FMU state) is a consistent
 * block of plant `info`: tag, version, size, plant, finite values, parameters in
 * range.  HS_OK or HS_FAIL with a message. */
int hs_plant_validate_block(const void *blk, size_t size, const hs_plant_info *info,
                            char *msg, size_t len);

/* --------------------------------------------------- PI baseline (core/pi.py) */

/* u(t) = kp e(t) + ki sum_{j<=t} e(j), limited to [u_min, u_max], with conditional
 * integration; n channels. */
size_t hs_pi_size(int n);

/* Validates kp, ki, u_min, u_max finite ("kp[2] = nan is out of range; allowed:
 * finite values") and u_min < u_max ("u_min[1] = 2.0 must be below u_max[1]"). */
int hs_pi_init(void *mem, size_t size, int n, const double *kp, const double *ki,
               const double *u_min, const double *u_max, char *msg, size_t len);

/* One sample: u from r, y.  HS_BAD_INPUT ("r[1] = nan is not finite; allowed: finite
 * values") leaves the block untouched. */
int hs_pi_step(void *mem, const double *r, const double *y, double *u, char *msg, size_t len);

/* Last u and e (zeros before the first sample); either pointer may be NULL. */
void hs_pi_output(const void *mem, double *u, double *e);
int hs_pi_channels(const void *mem);
int hs_pi_validate_block(const void *blk, size_t size, int n, char *msg, size_t len);

/* ------------------------------------------- reference table (ReferenceRuntime) */

/* rows samples of n channels, row-major; r(k) from t0 + k Ts on, held after the last. */
size_t hs_ref_size(int n, long long rows);
int hs_ref_init(void *mem, size_t size, int n, long long rows, const double *table,
                char *msg, size_t len);
/* The output after the clock reached next_k (instants done: 0 .. next_k - 1):
 * row min(max(next_k - 1, 0), rows - 1). */
void hs_ref_output(const void *mem, long long next_k, double *r);
int hs_ref_channels(const void *mem);
long long hs_ref_rows(const void *mem);
int hs_ref_validate_block(const void *blk, size_t size, char *msg, size_t len);

/* ----------------------------------------- pass-through (PassThroughRuntime) */

/* Output j copies input source[j] (0-based, < n_in). */
size_t hs_pass_size(int n_out);
int hs_pass_init(void *mem, size_t size, int n_in, int n_out, const int *source,
                 char *msg, size_t len);
void hs_pass_output(const void *mem, const double *in, double *out);
int hs_pass_validate_block(const void *blk, size_t size, char *msg, size_t len);

/* ------------------------------------------------------------ formatting */

/* v as Python's repr(float) writes it ("0.1", "1e-09", "3.0", "nan", "inf", "-inf"). */
void hs_repr_double(char *buf, size_t len, double v);

/* HS_OK when x[0 .. n-1] (the input called name) are finite and within |x| <= HS_INPUT_MAX,
 * else HS_BAD_INPUT with "name[i] = v is not finite ..." or "... is out of range ...". */
int hs_check_inputs(const char *name, const double *x, int n, char *msg, size_t len);

/* The message of a failure: vsnprintf(msg, len, fmt, ...), nothing when msg is NULL or len 0. */
#if defined(__GNUC__)
void hs_put(char *msg, size_t len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
#else
void hs_put(char *msg, size_t len, const char *fmt, ...);
#endif

#ifdef __cplusplus
}
#endif

#endif /* HS_PLANTS_H */
