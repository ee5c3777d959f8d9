/* The controller's network (docs/algorithm.md, the network; eqs. 26, 29-38), on the
 * half weights of the block (halfnet.py): the forward pass, the training of step 3 and
 * the prediction of step 4.  Every expression is written in the order of
 * controller_fmu/core/halfnet.py (see hs_step.c).
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "hs_block.h"
#include "hs_math.h"

#include <string.h>

/* Output layer (eq. 31): z = W2h [O, c], W2h n x (m + 1) row-major, Oa = [O, c] (m + 1 values). */
static void output_layer(const double *W2h, const double *Oa, int m, int n, double *z)
{
    int j, p;
    for (j = 0; j < n; j++) {
        const double *w = W2h + (size_t)j * (m + 1);
        double s = 0.0;
        for (p = 0; p <= m; p++) s += w[p] * Oa[p];
        z[j] = s;
    }
}

/* Network forward pass (eqs. 29-32) on Ia = [I, c] with the half weights:
 *   O = sigma(W1 I + b1) = (1 + tanh(W1h Ia)) / 2,  z = W2h [O, c]  (tanh: hs_tanh, portable),
 *   f = f_max tanh(z) (bipolar), f_max (1 + tanh z) / 2 (sigmoid), 2 z (linear).
 * Leaves h, tanh(h), [O, c] and z in the work buffers; f into f (n values). */
static void net_forward(hs_block *B, const double *Ia, double *f)
{
    int m = B->m, n = B->n, L1 = B->L + 1, j, p;
    const double *W1h = CARR(B, A_W1H), *W2h = CARR(B, A_W2H);
    double *h = ARR(B, A_H), *t = ARR(B, A_TANH), *Oa = ARR(B, A_OA), *z = ARR(B, A_ZN);
    double f_max = B->cfg.f_max;
    for (j = 0; j < m; j++) {
        const double *w = W1h + (size_t)j * L1;
        double s = 0.0;
        for (p = 0; p < L1; p++) s += w[p] * Ia[p];
        h[j] = s;
        t[j] = hs_tanh(s);
        Oa[j] = t[j] * 0.5 + 0.5;
    }
    output_layer(W2h, Oa, m, n, z);
    for (j = 0; f && j < n; j++) {
        if (B->cfg.output == HS_OUTPUT_BIPOLAR) f[j] = f_max * hs_tanh(z[j]);
        else if (B->cfg.output == HS_OUTPUT_SIGMOID) f[j] = f_max * (0.5 + 0.5 * hs_tanh(z[j]));
        else f[j] = 2.0 * z[j];
    }
}

/* Step 3. train_passes back-propagation steps (eqs. 33-38) towards target on Ia.
 * Every pass sees the same input, so the input-to-hidden updates add up: they are
 * accumulated in acc and applied once, pass s getting its pre-activation as
 * h0 + acc |Ia|^2.  With input_delay 1 the first pass reuses the last prediction's
 * forward values (same input, same weights). */
void hs_net_train(hs_block *B, const double *target, const double *Ia, int reuse)
{
    const hs_config *c = &B->cfg;
    int m = B->m, n = B->n, L1 = B->L + 1, s, j, k;
    double *W1h = ARR(B, A_W1H), *W2h = ARR(B, A_W2H);
    double *h0 = ARR(B, A_H), *t = ARR(B, A_TANH), *Oa = ARR(B, A_OA), *z = ARR(B, A_ZN);
    double *acc = ARR(B, A_ACC), *edk = ARR(B, A_EDK);
    double eta_half = 0.5 * c->eta, f_max = c->f_max, gk = eta_half * 0.5 * f_max, ss = 0.0;
    if (!(reuse && B->cache)) net_forward(B, Ia, NULL);
    for (s = 0; s < c->train_passes; s++) {
        if (s) {
            /* forward (eqs. 29-32) with W1h + acc Ia': h = h0 + acc |Ia|^2 */
            if (s == 1) {
                ss = 0.0;
                for (j = 0; j < L1; j++) ss += Ia[j] * Ia[j];
            }
            for (j = 0; j < m; j++) {
                t[j] = hs_tanh(h0[j] + acc[j] * ss);
                Oa[j] = t[j] * 0.5 + 0.5;
            }
            output_layer(W2h, Oa, m, n, z);
        }
        /* delta_k = f'(net) (f_kd - f)   -- eq. 37; edk = (eta / 2) delta_k */
        for (k = 0; k < n; k++) {
            if (c->output == HS_OUTPUT_BIPOLAR) {
                /* f = f_max tau, tau = tanh(z): f' = (f_max / 2) (1 - tau^2) */
                double ta = hs_tanh(z[k]);
                edk[k] = (1.0 - ta * ta) * (target[k] - f_max * ta) * gk;
            } else if (c->output == HS_OUTPUT_SIGMOID) {
                double f = f_max * (0.5 + 0.5 * hs_tanh(z[k]));
                edk[k] = f * (1.0 - f / f_max) * (target[k] - f);
                edk[k] *= eta_half;
            } else {
                edk[k] = target[k] - 2.0 * z[k];
                edk[k] *= eta_half;
            }
        }
        /* delta_j = O (1 - O) sum_k delta_k W_kj = (1 - t^2) / 2 (delta_k . W2h)   -- eq. 38,
           taken before W2h changes; then W_kj += eta delta_k O_j, beta_k += rho delta_k
           (half weights: eta / 2)   -- eqs. 34, 36 */
        for (j = 0; j < m; j++) {
            double sum = 0.0, edj;
            for (k = 0; k < n; k++) sum += edk[k] * W2h[(size_t)k * (m + 1) + j];
            edj = (1.0 - t[j] * t[j]) * sum;
            edj *= 0.5;
            acc[j] = s ? acc[j] + edj : edj;
        }
        for (k = 0; k < n; k++) {
            double *w = W2h + (size_t)k * (m + 1);
            for (j = 0; j <= m; j++) w[j] += edk[k] * Oa[j];
        }
    }
    /* W_jp += eta delta_j I_p, beta_j += rho delta_j  (half weights: eta / 2)   -- eqs. 33, 35 */
    for (j = 0; j < m; j++) {
        double *w = W1h + (size_t)j * L1;
        for (k = 0; k < L1; k++) w[k] += acc[j] * Ia[k];
    }
    B->cache = 0;
}

/* Step 4. The network input I(t) = [y(t) .. y(t-y_lags+1), u(t-1) .. u(t-u_lags)]
 * (eq. 26), shifted in place, and the prediction f0hat(t+d) on it, clipped to
 * [-f_max, f_max] for the linear unit.  With d > 1, I(t-1) is kept first for the
 * history of inputs Ih (the training of step 3 only reads the input). */
void hs_net_predict(hs_block *B, const double *y, double *f0)
{
    const hs_config *c = &B->cfg;
    int n = B->n, yl = c->y_lags, ul = c->u_lags, j;
    double *Ia = ARR(B, A_IA);
    const double *u1 = CARR(B, A_UH);   /* uh[0] = u(t-1) */
    size_t row = (size_t)n * sizeof(double);
    if (B->D > 1) memcpy(ARR(B, A_IPREV), Ia, (size_t)(B->L + 1) * sizeof(double));   /* I(t-1) */
    if (yl > 1) memmove(Ia + n, Ia, (size_t)(yl - 1) * row);
    memcpy(Ia, y, row);
    if (ul) {
        if (ul > 1) memmove(Ia + (size_t)(yl + 1) * n, Ia + (size_t)yl * n, (size_t)(ul - 1) * row);
        memcpy(Ia + (size_t)yl * n, u1, row);
    }
    net_forward(B, Ia, f0);
    B->cache = 1;
    if (c->output == HS_OUTPUT_LINEAR)
        for (j = 0; j < n; j++) f0[j] = pmin(pmax(f0[j], -c->f_max), c->f_max);
}
