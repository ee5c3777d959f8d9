/* Benchmark of the native controller step (not part of any FMU).
 *
 * hs_bench_step_us(n, samples) runs the default preset for n channels in closed
 * loop with the first-order plant y(t+1) = 0.6 y(t) + 0.8 u(t) + 0.1 u_other(t)
 * (each channel coupled to the next) on a square-wave reference, and returns
 * the microseconds per sample, timed with a monotonic clock (clock_gettime or
 * QueryPerformanceCounter) around blocks of a tenth of the samples: the fastest
 * block counts (as timeit's minimum: on a shared machine the others include
 * time the thread was descheduled).  The plant's few multiplications are part
 * of it; reading the clock per step would cost more.  The block lives
 * on the stack: no heap.  Returns a negative number if the settings are refused
 * or the block does not fit (n too large).  hs_bench_step_us_delay_max(n, samples,
 * delay_max) is the same with the supervisor's delay_max set (D25; 0 off): the cost of
 * the supervisor, side by side.
 */
#if !defined(_WIN32) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 199309L
#endif

#include "hs_controller.h"

#include <string.h>

#ifdef _WIN32
#include <windows.h>
static double now_s(void)
{
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}
#else
#include <time.h>
static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
#endif

#define HS_BENCH_BYTES (256u * 1024u)

static double bench(int n, long samples, int delay_max);

double hs_bench_step_us(int n, long samples) { return bench(n, samples, -1); }

double hs_bench_step_us_delay_max(int n, long samples, int delay_max)
{
    return delay_max < 0 ? -1.0 : bench(n, samples, delay_max);
}

static double bench(int n, long samples, int delay_max)
{
    double mem[HS_BENCH_BYTES / sizeof(double)];
    double r[HS_MAX_CHANNELS], y[HS_MAX_CHANNELS], u[HS_MAX_CHANNELS], yn[HS_MAX_CHANNELS];
    double best = -1.0, t0, per;
    hs_config c;
    size_t size;
    long k, block = samples >= 10 ? samples / 10 : 1, in_block = 0;
    int i;
    if (n < 1 || n > HS_MAX_CHANNELS || samples < 1) return -1.0;
    hs_config_default(&c, n);
    if (delay_max >= 0) c.delay_max = delay_max;
    size = hs_controller_size(&c);
    if (size == 0 || size > sizeof mem) return -1.0;
    if (hs_controller_init(mem, sizeof mem, &c, NULL, 0)) return -1.0;
    memset(y, 0, sizeof y);
    t0 = now_s();
    for (k = 0; k < samples; k++) {
        for (i = 0; i < n; i++)
            r[i] = ((k / (100 + 50 * (i % 2))) % 2) ? 0.5 - 0.1 * (i % 3) : 1.0 - 0.2 * (i % 3);
        if (hs_controller_step(mem, r, y, u, NULL, 0)) return -1.0;
        for (i = 0; i < n; i++) yn[i] = 0.6 * y[i] + 0.8 * u[i] + 0.1 * u[(i + 1) % n];
        memcpy(y, yn, (size_t)n * sizeof(double));
        if (++in_block == block || k == samples - 1) {
            per = (now_s() - t0) / (double)in_block;
            if (best < 0.0 || per < best) best = per;
            in_block = 0;
            t0 = now_s();
        }
    }
    return 1e6 * best;
}
