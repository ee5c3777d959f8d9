/*
 * hs_loop.h -- the closed loop of a controller and a registry plant in one compiled
 * loop, sample by sample as the co-simulation master (scenarios/cosim/master.py) runs the
 * native controller FMU and the native plant FMU (fmi2_cosim.c), for the in-process
 * backend "native" of the scenarios (controller_fmu/native/loop.py drives it).
 *
 * Not part of any FMU: this file is compiled only into the host library
 * (hyperstable_host), which the Python process loads with ctypes.
 *
 * One sample k, at t = t0 + k Ts (the master's communication step h = Ts):
 *   controller: r(k) and y(t) set, one hs_controller_step / hs_pi_step (the FMU
 *               executes the one sample instant of [t, t + h)), its outputs read;
 *   row k:      t, r[1..n], y[1..n], then the outputs named by the caller's codes
 *               (the recorded columns of the master: the controller's Real inputs
 *               as set, its outputs after the step, Booleans as 0.0 / 1.0);
 *   plant:      u set -- Gauss-Seidel: the u just computed; Jacobi: the u the
 *               controller output at the start of the step, u(t - 1) (one sample of
 *               extra delay) -- and one transition (discrete plants: the one instant
 *               of (t, t + h]; continuous plants: integration over h, RK4 sub-steps
 *               of at most max_step inside hs_plant_step); y(t + h) read.
 * A step the FMU would refuse stops the loop: the controller's (row k not written)
 * or the plant's (row k written), with the FMU's fmi2Status and log message.
 *
 * Memory: ONE block given by the caller (hs_loop_size bytes, 8-byte aligned): a
 * header, then the controller's block and the plant's block.  No global state, no
 * heap, libm only.
 */
#ifndef HS_LOOP_H
#define HS_LOOP_H

#include <stddef.h>

#include "hs_controller.h"
#include "hs_plants.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The entry points are the host library's interface, called through ctypes: exported
 * whatever the default visibility of the build (-fvisibility=hidden). */
#if defined(_WIN32)
#define HS_LOOP_API __declspec(dllexport)
#elif defined(__GNUC__)
#define HS_LOOP_API __attribute__((visibility("default")))
#else
#define HS_LOOP_API
#endif

/* the controller of the loop */
#define HS_LOOP_HYPERSTABLE 0
#define HS_LOOP_PI 1
/* the master's order */
#define HS_LOOP_GAUSS_SEIDEL 0
#define HS_LOOP_JACOBI 1
/* who stopped the loop (hs_loop_stop) */
#define HS_LOOP_NONE 0
#define HS_LOOP_BY_CONTROLLER 1
#define HS_LOOP_BY_PLANT 2
/* most output columns a row may have */
#define HS_LOOP_MAX_OUTPUTS (16 * HS_MAX_CHANNELS)
#define HS_LOOP_MSG 1024

/* What a loop runs. */
typedef struct {
    int controller;                 /* HS_LOOP_HYPERSTABLE or HS_LOOP_PI */
    int master;                     /* HS_LOOP_GAUSS_SEIDEL or HS_LOOP_JACOBI */
    int n;                          /* channels: r, y, u of the controller */
    double Ts;                      /* the sample period = the communication step */
    double t0;                      /* start time */
    hs_config config;               /* HS_LOOP_HYPERSTABLE: its settings (config.n == n) */
    double pi_kp[HS_MAX_CHANNELS], pi_ki[HS_MAX_CHANNELS];      /* HS_LOOP_PI: gains and limits */
    double pi_u_min[HS_MAX_CHANNELS], pi_u_max[HS_MAX_CHANNELS];
    const char *plant;              /* registry name of the plant (hs_plant_find) */
    int n_params;                   /* its parameters, in the order of the registry (param_names) */
    double params[HS_PLANT_MAX_PARAMS];
    int n_outputs;                  /* the recorded outputs after t, r, y: */
    int out_code[HS_LOOP_MAX_OUTPUTS];     /* hs_controller_value codes (PI: HS_U or HS_E) */
    int out_channel[HS_LOOP_MAX_OUTPUTS];  /* 0-based channels */
} hs_loop_setup;

/* Bytes of the loop block for setup s; 0 with a one-line message when s is refused
 * (unknown plant, a plant whose inputs or outputs are not n, wrong parameter count,
 * controller settings refused, bad codes, Ts not finite and > 0). */
HS_LOOP_API size_t hs_loop_size(const hs_loop_setup *s, char *msg, size_t len);

/* Lay out the loop in mem (size bytes, 8-byte aligned) and initialise the controller
 * and the plant as the FMUs do at fmi2ExitInitializationMode.  0 ok; 1 with the
 * message of the refused setting (the FMU's "invalid parameter: ..."). */
HS_LOOP_API int hs_loop_init(void *mem, size_t size, const hs_loop_setup *s, char *msg, size_t len);

/* Columns of one row: 1 + 2 n + n_outputs. */
HS_LOOP_API int hs_loop_width(const void *mem);

/* Run up to `count` samples from the loop's next sample on; r holds count rows of n
 * references (row-major), rows receives count rows of hs_loop_width values.  Returns
 * the rows written; fewer than count when a step was refused (hs_loop_stop tells
 * which, and the loop runs no more). */
HS_LOOP_API long long hs_loop_run(void *mem, const double *r, long long count, double *rows);

/* Why the loop stopped: HS_LOOP_NONE, HS_LOOP_BY_CONTROLLER or HS_LOOP_BY_PLANT; *status
 * the fmi2Status the FMU returns (2 discard, 3 error), *t the communication point, msg the
 * FMU's log message ("doStep at t = ...: ..."). */
HS_LOOP_API int hs_loop_stop(const void *mem, int *status, double *t, char *msg, size_t len);

/* The plant's output now (n values): y(t0 + k Ts) after k samples. */
HS_LOOP_API void hs_loop_plant_output(const void *mem, double *y);

/* Samples run so far. */
HS_LOOP_API long long hs_loop_samples(const void *mem);

#ifdef __cplusplus
}
#endif

#endif /* HS_LOOP_H */
