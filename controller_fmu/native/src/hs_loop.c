/*
 * hs_loop.c -- the closed loop of hs_loop.h: the controller (hs_controller.h or the PI
 * of hs_plant_small.c) and a registry plant (hs_plants.c) stepped in one C loop, in
 * the order, with the values and the refusals of the native FMUs under the master.
 */
#include "hs_loop.h"

#include <math.h>
#include <string.h>

/* fmi2Status values of the refusals (fmi2Discard, fmi2Error) */
#define ST_DISCARD 2
#define ST_ERROR 3
#define HS_LOOP_TAG 0x504f4f4c53480001ULL /* "HSLOOP" + layout version 1 */

typedef struct {
    unsigned long long tag;
    hs_loop_setup s;
    const hs_plant_info *plant;
    size_t ctrl_at, ctrl_size, plant_at, size;
    long long k;                   /* the next sample */
    double y[HS_PLANT_MAX_IO];     /* the plant's output y(t) */
    double u_held[HS_MAX_CHANNELS]; /* the controller's output at the start of the step (Jacobi) */
    int stop, status;
    double stop_t;
    char msg[HS_LOOP_MSG];
} hs_loop_block;

static size_t align16(size_t x) { return (x + 15u) & ~(size_t)15u; }

static void *ctrl_block(hs_loop_block *b) { return (char *)b + b->ctrl_at; }
static void *plant_block(hs_loop_block *b) { return (char *)b + b->plant_at; }

static int check_setup(const hs_loop_setup *s, const hs_plant_info **plant, size_t *ctrl_size,
                       char *msg, size_t len) {
    int j;
    char v[40];
    if (s == NULL) {
        hs_put(msg, len, "hs_loop: a NULL setup");
        return 1;
    }
    if (s->n < 1 || s->n > HS_MAX_CHANNELS) {
        hs_put(msg, len, "n = %d is out of range; allowed: 1 .. %d channels", s->n, HS_MAX_CHANNELS);
        return 1;
    }
    if (!(isfinite(s->Ts) && s->Ts > 0)) {
        hs_repr_double(v, sizeof v, s->Ts);
        hs_put(msg, len, "Ts = %s is out of range; allowed: (0, inf) seconds", v);
        return 1;
    }
    if (!isfinite(s->t0)) {
        hs_put(msg, len, "the start time is not finite");
        return 1;
    }
    if (s->master != HS_LOOP_GAUSS_SEIDEL && s->master != HS_LOOP_JACOBI) {
        hs_put(msg, len, "master = %d; allowed: 0 (gauss-seidel), 1 (jacobi)", s->master);
        return 1;
    }
    *plant = hs_plant_find(s->plant);
    if (*plant == NULL) {
        hs_put(msg, len, "plant = '%s' is not a registry plant", s->plant ? s->plant : "(null)");
        return 1;
    }
    if ((*plant)->n_u != s->n || (*plant)->n_y != s->n) {
        hs_put(msg, len, "plant '%s' has %d input(s) and %d output(s); the controller has n = %d channels",
               s->plant, (*plant)->n_u, (*plant)->n_y, s->n);
        return 1;
    }
    if (s->n_params != (*plant)->n_params) {
        hs_put(msg, len, "plant '%s' has %d parameters; given: %d", s->plant, (*plant)->n_params, s->n_params);
        return 1;
    }
    if (s->n_outputs < 0 || s->n_outputs > HS_LOOP_MAX_OUTPUTS) {
        hs_put(msg, len, "n_outputs = %d is out of range; allowed: 0 .. %d", s->n_outputs, HS_LOOP_MAX_OUTPUTS);
        return 1;
    }
    for (j = 0; j < s->n_outputs; j++) {
        int hi = s->controller == HS_LOOP_PI ? HS_E : HS_SIGNAL_COUNT - 1;
        if (s->out_code[j] < 0 || s->out_code[j] > hi || s->out_channel[j] < 0 || s->out_channel[j] >= s->n) {
            hs_put(msg, len, "output column %d: code %d, channel %d; allowed: codes 0 .. %d, channels 0 .. %d",
                   j, s->out_code[j], s->out_channel[j], hi, s->n - 1);
            return 1;
        }
    }
    if (s->controller == HS_LOOP_HYPERSTABLE) {
        if (s->config.n != s->n) {
            hs_put(msg, len, "config.n = %d; the loop has n = %d channels", s->config.n, s->n);
            return 1;
        }
        *ctrl_size = hs_controller_size(&s->config);
        if (*ctrl_size == 0) {
            hs_config_check(&s->config, msg, len);
            return 1;
        }
    } else if (s->controller == HS_LOOP_PI) {
        *ctrl_size = hs_pi_size(s->n);
    } else {
        hs_put(msg, len, "controller = %d; allowed: 0 (hyperstable), 1 (pi)", s->controller);
        return 1;
    }
    return 0;
}

size_t hs_loop_size(const hs_loop_setup *s, char *msg, size_t len) {
    const hs_plant_info *plant;
    size_t ctrl_size;
    if (check_setup(s, &plant, &ctrl_size, msg, len)) return 0;
    return align16(sizeof(hs_loop_block)) + align16(ctrl_size) + align16(hs_plant_size(plant));
}

/* The controller's output `code` of channel ch, as the FMU's fmi2GetReal / fmi2GetBoolean reads it. */
static double ctrl_value(hs_loop_block *b, int code, int ch) {
    if (b->s.controller == HS_LOOP_PI) {
        double u[HS_MAX_CHANNELS], e[HS_MAX_CHANNELS];
        hs_pi_output(ctrl_block(b), u, e);
        return code == HS_U ? u[ch] : e[ch];
    }
    return hs_controller_value(ctrl_block(b), code, ch);
}

static void read_u(hs_loop_block *b, double *u) {
    int i;
    if (b->s.controller == HS_LOOP_PI) {
        hs_pi_output(ctrl_block(b), u, NULL);
        return;
    }
    for (i = 0; i < b->s.n; i++) u[i] = hs_controller_value(ctrl_block(b), HS_U, i);
}

int hs_loop_init(void *mem, size_t size, const hs_loop_setup *s, char *msg, size_t len) {
    hs_loop_block *b = (hs_loop_block *)mem;
    const hs_plant_info *plant;
    size_t ctrl_size, need;
    int rc;
    if (check_setup(s, &plant, &ctrl_size, msg, len)) return 1;
    need = hs_loop_size(s, msg, len);
    if (mem == NULL || ((size_t)mem % 8u) != 0 || size < need) {
        hs_put(msg, len, "hs_loop_init: a NULL or misaligned block or one of %lu bytes; needed: %lu",
               (unsigned long)size, (unsigned long)need);
        return 1;
    }
    memset(b, 0, sizeof *b);
    b->tag = HS_LOOP_TAG;
    b->s = *s;
    b->s.plant = NULL;          /* the name is the caller's; the block keeps the registry entry */
    b->plant = plant;
    b->ctrl_at = align16(sizeof(hs_loop_block));
    b->ctrl_size = ctrl_size;
    b->plant_at = b->ctrl_at + align16(ctrl_size);
    b->size = need;
    if (s->controller == HS_LOOP_PI)
        rc = hs_pi_init(ctrl_block(b), ctrl_size, s->n, s->pi_kp, s->pi_ki, s->pi_u_min, s->pi_u_max, msg, len);
    else
        rc = hs_controller_init(ctrl_block(b), ctrl_size, &s->config, msg, len);
    if (rc == 0) {
        if (s->controller == HS_LOOP_HYPERSTABLE)    /* the FMU's adapt input starts true */
            hs_controller_set_adapt(ctrl_block(b), 1);
        rc = hs_plant_init(plant_block(b), hs_plant_size(plant), plant, s->params, s->Ts, msg, len);
    }
    if (rc != 0) {
        char text[HS_LOOP_MSG];
        hs_put(text, sizeof text, "invalid parameter: %s", msg ? msg : "");
        hs_put(msg, len, "%s", text);
        b->tag = 0;
        return 1;
    }
    /* the outputs after fmi2ExitInitializationMode: y(t0) of the plant, u of the controller */
    hs_plant_output(plant_block(b), b->y);
    read_u(b, b->u_held);
    return 0;
}

int hs_loop_width(const void *mem) {
    const hs_loop_block *b = (const hs_loop_block *)mem;
    return 1 + 2 * b->s.n + b->s.n_outputs;
}

long long hs_loop_samples(const void *mem) { return ((const hs_loop_block *)mem)->k; }

void hs_loop_plant_output(const void *mem, double *y) {
    const hs_loop_block *b = (const hs_loop_block *)mem;
    memcpy(y, b->y, (size_t)b->s.n * sizeof(double));
}

/* The loop stops as the FMU refuses a step at t: its status and log message, "doStep at t = T: " + what. */
static void stop(hs_loop_block *b, int who, int status, double t, const char *what) {
    char tb[40];
    hs_repr_double(tb, sizeof tb, t);
    b->stop = who;
    b->status = status;
    b->stop_t = t;
    hs_put(b->msg, sizeof b->msg, "doStep at t = %s: %s", tb, what);
}

/* The controller FMU's doStep: 0, or the loop stopped as the FMU refuses. */
static int controller_step(hs_loop_block *b, const double *r, double t) {
    double u[HS_MAX_CHANNELS];
    char m[HS_LOOP_MSG];
    char what[HS_LOOP_MSG + 64];
    int rc;
    if (b->s.controller == HS_LOOP_PI)
        rc = hs_pi_step(ctrl_block(b), r, b->y, u, m, sizeof m) == HS_OK ? 0 : 1;
    else
        rc = hs_controller_step(ctrl_block(b), r, b->y, u, m, sizeof m);
    if (rc == 0) return 0;
    if (rc == 1) hs_put(what, sizeof what, "input %s; step discarded, state unchanged", m);
    else hs_put(what, sizeof what, "the controller failed (code %d): %s", rc, m);
    stop(b, HS_LOOP_BY_CONTROLLER, rc == 1 ? ST_DISCARD : ST_ERROR, t, what);
    return 1;
}

/* The plant FMU's doStep over [t, t + h) with input u: 0, or the loop stopped. */
static int plant_step(hs_loop_block *b, const double *u, double t) {
    char m[HS_LOOP_MSG], ub[40], what[HS_LOOP_MSG + 64];
    int i, rc;
    for (i = 0; i < b->plant->n_u; i++)
        if (!isfinite(u[i])) {
            hs_repr_double(ub, sizeof ub, u[i]);
            hs_put(what, sizeof what, "input u[%d] = %s is not finite; allowed: finite values; step discarded, "
                     "state unchanged", i + 1, ub);
            stop(b, HS_LOOP_BY_PLANT, ST_DISCARD, t, what);
            return 1;
        }
    /* a discrete plant takes the one instant of (t, t + h] with dt = Ts (ignored), a continuous
     * one integrates over h: the master's h is Ts, so both get Ts */
    rc = hs_plant_step(plant_block(b), u, b->s.Ts, m, sizeof m);
    if (rc == HS_OK) {
        hs_plant_output(plant_block(b), b->y);
        return 0;
    }
    if (rc == HS_FAIL || rc == HS_BAD_INPUT) hs_put(what, sizeof what, "%s", m);
    else hs_put(what, sizeof what, "the plant failed (code %d): %s", rc, m);
    stop(b, HS_LOOP_BY_PLANT, rc == HS_FAIL || rc == HS_BAD_INPUT ? ST_DISCARD : ST_ERROR, t, what);
    return 1;
}

long long hs_loop_run(void *mem, const double *r, long long count, double *rows) {
    hs_loop_block *b = (hs_loop_block *)mem;
    const int n = b ? b->s.n : 0, width = b ? hs_loop_width(b) : 0;
    double u[HS_MAX_CHANNELS];
    long long j;
    int i;
    if (b == NULL || b->tag != HS_LOOP_TAG || r == NULL || rows == NULL || b->stop != HS_LOOP_NONE) return 0;
    for (j = 0; j < count; j++) {
        /* the master's communication point: start time + k h, h = Ts */
        const double t = b->s.t0 + (double)b->k * b->s.Ts;
        const double *rk = r + j * n;
        double *row = rows + j * width;
        if (controller_step(b, rk, t)) return j;
        row[0] = t;
        for (i = 0; i < n; i++) {
            row[1 + i] = rk[i];
            row[1 + n + i] = b->y[i];
        }
        for (i = 0; i < b->s.n_outputs; i++) row[1 + 2 * n + i] = ctrl_value(b, b->s.out_code[i], b->s.out_channel[i]);
        read_u(b, u);
        /* Gauss-Seidel: the plant gets the u just computed; Jacobi: the u held at the step's start */
        if (plant_step(b, b->s.master == HS_LOOP_JACOBI ? b->u_held : u, t)) {
            b->k++;
            return j + 1;
        }
        memcpy(b->u_held, u, (size_t)n * sizeof(double));
        b->k++;
    }
    return count;
}

int hs_loop_stop(const void *mem, int *status, double *t, char *msg, size_t len) {
    const hs_loop_block *b = (const hs_loop_block *)mem;
    if (b == NULL) return HS_LOOP_NONE;
    if (status) *status = b->status;
    if (t) *t = b->stop_t;
    hs_put(msg, len, "%s", b->msg);
    return b->stop;
}
