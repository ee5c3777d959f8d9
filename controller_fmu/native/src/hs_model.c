/*
 * hs_model.c -- what each kind of native FMU does (hs_model.h): the controller
 * (hs_controller.h) and the plants, PI, reference and pass-through (hs_plants.h).
 *
 * The values come from the instance's arrays by the roles hs_vr_map.c assigned; the
 * model block is one contiguous relocatable block.  A step that fails changes
 * nothing: a block stepped more than once (or whose adapt flag changes) is copied to
 * the scratch block first and copied back on failure.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hs_model.h"

/* Values of input group g (0: r or u or the pass-through's inputs, 1: y). */
static void gather(const Instance *S, int g, int count, double *out) {
    int i;
    for (i = 0; i < count; i++) out[i] = S->r[S->in_vr[g][i]];
}

/* The plant's parameter vector (role HS_R_PLANT_PARAM), or PI gain `gain` per channel. */
static void params_of(const Instance *S, const double *r, int role, int gain, double *out) {
    int i;
    for (i = 0; i < S->d.nvars; i++) {
        const hs_var_role *ro = &S->roles[i];
        if (ro->role == role && role == HS_R_PLANT_PARAM) out[ro->index] = r[i];
        else if (ro->role == role && ro->index == gain) out[S->d.vars[i].channel] = r[i];
    }
}

/* One setting from an Integer/Boolean value into the configuration at `base`. */
static int put_int_setting(const hs_config_field *f, char *base, int ch, long long x, char *msg, size_t len) {
    switch (f->kind) {
    case HS_FIELD_INT:
        if (f->per_channel) ((int *)(base + f->offset))[ch] = (int)x;
        else *(int *)(base + f->offset) = (int)x;
        return 0;
    case HS_FIELD_OUTPUT:
        if (x < 0 || x > 2) {
            snprintf(msg, len, "invalid parameter: output = %lld is out of range; allowed: 0 (bipolar), 1 (sigmoid), 2 (linear)",
                     x);
            return 1;
        }
        *(int *)(base + f->offset) = (int)x;
        return 0;
    case HS_FIELD_SEED:
        if (x < 0) {
            snprintf(msg, len, "invalid parameter: seed = %lld is out of range; allowed: [0, 9.22337e+18]", x);
            return 1;
        }
        *(unsigned long long *)(base + f->offset) = (unsigned long long)x;
        return 0;
    default:   /* HS_FIELD_BOOL */
        *(int *)(base + f->offset) = (int)x;
        return 0;
    }
}

/* The controller configuration from values r/iv (of this instance or of a state). */
static int build_config(const Instance *S, const double *r, const long long *iv, hs_config *cfg,
                        char *msg, size_t len) {
    int i;
    memset(cfg, 0, sizeof *cfg);
    cfg->n = S->d.n;
    for (i = 0; i < S->d.nvars; i++) {
        const hs_config_field *f;
        char *base = (char *)cfg;
        int ch = S->d.vars[i].channel;
        if (S->roles[i].role != HS_R_SETTING) continue;
        f = &hs_config_fields[S->roles[i].index];
        if (f->kind != HS_FIELD_REAL) {
            if (put_int_setting(f, base, ch, iv[i], msg, len)) return 1;
        } else if (f->per_channel) {
            ((double *)(base + f->offset))[ch] = r[i];
        } else {
            *(double *)(base + f->offset) = r[i];
        }
    }
    if (hs_config_check(cfg, msg, len) != 0) {
        hs_prefix(msg, len, "invalid parameter: ");
        return 1;
    }
    return 0;
}

size_t hs_model_size(const Instance *S, const double *r, const long long *iv, hs_model_params *p,
                     char *msg, size_t len) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER:
        if (build_config(S, r, iv, &p->cfg, msg, len)) return 0;
        return hs_controller_size(&p->cfg);
    case HS_KIND_PLANT: return hs_plant_size(S->plant);
    case HS_KIND_PI: return hs_pi_size(S->d.n);
    case HS_KIND_REFERENCE: return hs_ref_size(S->d.n, S->d.rows);
    default: return hs_pass_size(S->d.n_source);
    }
}

int hs_model_init(const Instance *S, void *blk, size_t size, const double *r, const hs_model_params *p,
                  char *msg, size_t len) {
    double params[HS_PLANT_MAX_PARAMS], g[4][HS_MAX_CHANNELS];
    int k;
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER:
        if (hs_controller_init(blk, size, &p->cfg, msg, len) == 0) return 0;
        hs_prefix(msg, len, "invalid parameter: ");
        return 1;
    case HS_KIND_PLANT:
        params_of(S, r, HS_R_PLANT_PARAM, 0, params);
        if (hs_plant_init(blk, size, S->plant, params, r[S->ts_vr], msg, len) == HS_OK) return 0;
        hs_prefix(msg, len, "invalid parameter: ");
        return 1;
    case HS_KIND_PI:
        for (k = 0; k < 4; k++) params_of(S, r, HS_R_PI_GAIN, k, g[k]);
        return hs_pi_init(blk, size, S->d.n, g[0], g[1], g[2], g[3], msg, len) != HS_OK;
    case HS_KIND_REFERENCE:
        return hs_ref_init(blk, size, S->d.n, S->d.rows, S->d.table, msg, len) != HS_OK;
    default:
        return hs_pass_init(blk, size, S->d.n, S->d.n_source, S->d.source, msg, len) != HS_OK;
    }
}

int hs_model_validate(const Instance *S, const void *blk, size_t size, const hs_model_params *p,
                      char *msg, size_t len) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER: return hs_controller_validate_block(blk, size, &p->cfg, msg, len) != 0;
    case HS_KIND_PLANT: return hs_plant_validate_block(blk, size, S->plant, msg, len) != HS_OK;
    case HS_KIND_PI: return hs_pi_validate_block(blk, size, S->d.n, msg, len) != HS_OK;
    case HS_KIND_REFERENCE:
        if (hs_ref_validate_block(blk, size, msg, len) != HS_OK) return 1;
        if (hs_ref_channels(blk) != S->d.n || hs_ref_rows(blk) != S->d.rows) {
            snprintf(msg, len, "the reference block does not hold this FMU's table");
            return 1;
        }
        return 0;
    default: return hs_pass_validate_block(blk, size, msg, len) != HS_OK;
    }
}

/* The controller's signals (u and the diagnostics) of every output variable. */
static void controller_outputs(Instance *S) {
    int i;
    for (i = 0; i < S->d.nvars; i++) {
        const hs_var_role *ro = &S->roles[i];
        int ch = S->d.vars[i].channel;
        double v;
        if (ro->role != HS_R_SIGNAL) continue;
        v = hs_controller_value(S->blk, ro->index, ch);
        /* the signals' FMI types (settings.toml): spr_ok Boolean, mode and delay Integer */
        if (S->d.vars[i].type == HS_T_BOOLEAN) S->iv[i] = v != 0.0;
        else if (S->d.vars[i].type == HS_T_INTEGER) S->iv[i] = (long long)v;
        else S->r[i] = v;
    }
}

void hs_model_outputs(Instance *S, int in_step) {
    int i, kind = S->d.kind;
    /* a: y of a plant, u of a PI, r of a reference, the pass-through's outputs; b: e of a PI */
    double a[HS_PLANT_MAX_IO > HS_MAX_CHANNELS ? HS_PLANT_MAX_IO : HS_MAX_CHANNELS], b[HS_MAX_CHANNELS],
        in[HS_MAX_CHANNELS];
    int role_a = kind == HS_KIND_PLANT ? HS_R_OUT_Y : kind == HS_KIND_PI ? HS_R_PI_U
                 : kind == HS_KIND_REFERENCE ? HS_R_REF_R : HS_R_PASS_OUT;
    if (!S->blk || (kind == HS_KIND_PASSTHROUGH && !in_step)) return;
    if (kind == HS_KIND_CONTROLLER) { controller_outputs(S); return; }
    if (kind == HS_KIND_PLANT) hs_plant_output(S->blk, a);
    else if (kind == HS_KIND_PI) hs_pi_output(S->blk, a, b);
    else if (kind == HS_KIND_REFERENCE) hs_ref_output(S->blk, S->next_k, a);
    else {
        gather(S, 0, S->d.n, in);
        hs_pass_output(S->blk, in, a);
    }
    for (i = 0; i < S->d.nvars; i++) {
        if (S->roles[i].role == role_a) S->r[i] = a[S->roles[i].index];
        else if (S->roles[i].role == HS_R_PI_E) S->r[i] = b[S->roles[i].index];
    }
}

int hs_model_clock(const Instance *S) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER: case HS_KIND_PI: return HS_CLOCK_LEFT;
    case HS_KIND_PLANT: return S->plant->discrete ? HS_CLOCK_RIGHT : HS_CLOCK_CONTINUOUS;
    case HS_KIND_REFERENCE: return HS_CLOCK_RIGHT;
    default: return HS_CLOCK_NONE;
    }
}

double hs_model_max_step(const Instance *S) {
    return S->max_step_vr >= 0 ? S->r[S->max_step_vr] : S->Ts;
}

/* 1 + the index of the first non-finite of x[0..n), 0 when all are finite. */
static int first_non_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return i + 1;
    return 0;
}

/* A controller step that failed (code rc of hs_controller_step, or u[bad] not finite): undo it
 * (the block, the adapt flag) and say why. */
static fmi2Status controller_failed(Instance *S, double t, int rc, int bad, const double *u, int copied,
                                    int old_adapt) {
    char tb[40], ub[40];
    if (copied) memcpy(S->blk, S->scratch, S->blk_size);
    S->adapt_set = old_adapt;
    if (bad) {
        /* no setting in its range gives this: a guard, never an OK with a NaN output */
        hs_log(S, fmi2Error, "doStep at t = %s: the controller's output u[%d] = %s is not finite; the instance "
               "is in the error state (fmi2SetFMUstate or fmi2Reset)", hs_repr(tb, sizeof tb, t), bad,
               hs_repr(ub, sizeof ub, u[bad - 1]));
        return fmi2Error;
    }
    if (rc != 1) {
        hs_log(S, fmi2Error, "doStep at t = %s: the controller failed (code %d): %s", hs_repr(tb, sizeof tb, t), rc,
               S->msg);
        return fmi2Error;
    }
    hs_log(S, fmi2Discard, "doStep at t = %s: input %s; step discarded, state unchanged", hs_repr(tb, sizeof tb, t),
           S->msg);
    return fmi2Discard;
}

/* The supervisor's changes (D25) of the samples of one doStep, logged once the step succeeded
 * (a refused step is undone, its changes with it): channel, sample, mode and delay before/after. */
#define HS_NOTES 16
typedef struct {
    int count, more;
    struct { int ch, mode0, delay0, mode1, delay1, settled, settled_failed; long long sample; } at[HS_NOTES];
} sup_notes;

/* Before a sample (after = 0) keep every channel's mode, delay and count since its last change;
 * after it (after = 1) note each channel whose count restarted: it changed in this sample. */
static void sup_watch(Instance *S, int after, int *mode, int *delay, double *since, sup_notes *notes) {
    int i, m = 0, d = 0, k = 0, kf = 0;
    double s = 0.0;
    for (i = 0; i < S->d.n; i++) {
        if (hs_controller_supervisor(S->blk, i, &m, &d, &s, &k, &kf)) return;
        if (after && s == 0.0 && since[i] != 0.0) {
            if (notes->count < HS_NOTES) {
                notes->at[notes->count].ch = i;
                notes->at[notes->count].sample = hs_controller_samples(S->blk) - 1;
                notes->at[notes->count].mode0 = mode[i];
                notes->at[notes->count].delay0 = delay[i];
                notes->at[notes->count].mode1 = m;
                notes->at[notes->count].delay1 = d;
                notes->at[notes->count].settled = k;
                notes->at[notes->count].settled_failed = kf;
                notes->count++;
            } else {
                notes->more++;
            }
        }
        mode[i] = m; delay[i] = d; since[i] = s;
    }
}

static void sup_log(Instance *S, const sup_notes *notes) {
    char text[400];
    int j;
    for (j = 0; j < notes->count; j++)
        hs_log(S, fmi2Warning, "%s", hs_controller_supervisor_message(text, sizeof text, notes->at[j].ch,
               notes->at[j].sample, notes->at[j].mode0, notes->at[j].delay0, notes->at[j].mode1,
               notes->at[j].delay1, notes->at[j].settled, notes->at[j].settled_failed));
    if (notes->more) hs_log(S, fmi2Warning, "supervisor (D25): %d more changes in this step", notes->more);
}

static fmi2Status do_controller(Instance *S, double t, long long count) {
    double r[HS_MAX_CHANNELS], y[HS_MAX_CHANNELS], u[HS_MAX_CHANNELS], since[HS_MAX_CHANNELS];
    int mode[HS_MAX_CHANNELS], delay[HS_MAX_CHANNELS];
    long long k;
    int adapt = S->adapt_vr >= 0 ? S->iv[S->adapt_vr] != 0 : -1, copied = 0, old_adapt = S->adapt_set;
    int watch = hs_controller_config(S->blk)->delay_max > 0;
    sup_notes notes;
    if (count == 0) return fmi2OK;
    notes.count = notes.more = 0;
    gather(S, 0, S->d.n, r);
    gather(S, 1, S->d.n, y);
    if (count > 1 || (adapt >= 0 && adapt != S->adapt_set)) {
        memcpy(S->scratch, S->blk, S->blk_size);
        copied = 1;
    }
    if (adapt >= 0 && adapt != S->adapt_set) {
        hs_controller_set_adapt(S->blk, adapt);
        S->adapt_set = adapt;
    }
    if (watch) sup_watch(S, 0, mode, delay, since, &notes);
    for (k = 0; k < count; k++) {
        int rc = hs_controller_step(S->blk, r, y, u, S->msg, HS_MSG);
        int bad = rc == 0 ? first_non_finite(u, S->d.n) : 0;
        if (rc != 0 || bad != 0) return controller_failed(S, t, rc, bad, u, copied, old_adapt);
        if (watch) sup_watch(S, 1, mode, delay, since, &notes);
    }
    if (watch) sup_log(S, &notes);
    return fmi2OK;
}

static fmi2Status do_pi(Instance *S, double t, long long count) {
    double r[HS_MAX_CHANNELS], y[HS_MAX_CHANNELS], u[HS_MAX_CHANNELS];
    char tb[40];
    long long k;
    if (count == 0) return fmi2OK;
    gather(S, 0, S->d.n, r);
    gather(S, 1, S->d.n, y);
    if (count > 1) memcpy(S->scratch, S->blk, S->blk_size);
    for (k = 0; k < count; k++) {
        if (hs_pi_step(S->blk, r, y, u, S->msg, HS_MSG) != HS_OK) {
            if (count > 1) memcpy(S->blk, S->scratch, S->blk_size);
            hs_log(S, fmi2Discard, "doStep at t = %s: input %s; step discarded, state unchanged",
                   hs_repr(tb, sizeof tb, t), S->msg);
            return fmi2Discard;
        }
    }
    return fmi2OK;
}

static fmi2Status do_plant(Instance *S, double t, double h, long long count) {
    double u[HS_PLANT_MAX_IO];
    char tb[40], ub[40];
    int i, rc = HS_OK;
    long long k;
    gather(S, 0, S->plant->n_u, u);
    for (i = 0; i < S->plant->n_u; i++)
        if (!isfinite(u[i])) {
            hs_log(S, fmi2Discard, "doStep at t = %s: input u[%d] = %s is not finite; allowed: finite values; "
                   "step discarded, state unchanged", hs_repr(tb, sizeof tb, t), i + 1, hs_repr(ub, sizeof ub, u[i]));
            return fmi2Discard;
        }
    if (S->plant->discrete) {
        if (count > 1) memcpy(S->scratch, S->blk, S->blk_size);
        for (k = 0; k < count && rc == HS_OK; k++) rc = hs_plant_step(S->blk, u, S->Ts, S->msg, HS_MSG);
        if (rc != HS_OK && count > 1) memcpy(S->blk, S->scratch, S->blk_size);
    } else {
        rc = hs_plant_step(S->blk, u, h, S->msg, HS_MSG);
    }
    if (rc == HS_OK) return fmi2OK;
    if (rc == HS_FAIL || rc == HS_BAD_INPUT) {
        hs_log(S, fmi2Discard, "doStep at t = %s: %s", hs_repr(tb, sizeof tb, t), S->msg);
        return fmi2Discard;
    }
    hs_log(S, fmi2Error, "doStep at t = %s: the plant failed (code %d): %s", hs_repr(tb, sizeof tb, t), rc, S->msg);
    return fmi2Error;
}

fmi2Status hs_model_step(Instance *S, double t, double h, long long count) {
    switch (S->d.kind) {
    case HS_KIND_CONTROLLER: return do_controller(S, t, count);
    case HS_KIND_PI: return do_pi(S, t, count);
    case HS_KIND_PLANT: return do_plant(S, t, h, count);
    default: return fmi2OK;   /* reference: the output follows next_k; pass-through: copied after the step */
    }
}
