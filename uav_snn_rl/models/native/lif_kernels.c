/* Fused leaky integrate-and-fire time loops (float32, CPU), the same arithmetic as snntorch.Leaky.
 *
 * Layout: a layer's T steps of M = batch*neurons values are [T, M] row-major. Per value and step:
 *     u = beta * u + I_t;   u = u - r * thr;   s = (u - thr > 0)      (r = previous step's spike)
 * in exactly this order (compiled with -ffp-contract=off, so no fused multiply-add changes the rounding).
 * The backward passes implement snnTorch's fast-sigmoid surrogate 1 / (slope*|u - thr| + 1)^2 with the
 * reset detached, as snnTorch does.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Hidden layer forward. cur: [T, M], or [M] when constant (the same current every step).
 * spk_out: [T, M] spikes (0/1). mem_out: [T, M] membranes after each step (for the backward), or NULL.
 * cnt_out: [M] spike count per value summed over steps, or NULL. */
void lif_forward(const float *restrict cur, int constant, int64_t T, int64_t M, float beta, float thr,
                 float *restrict spk_out, float *restrict mem_out, float *restrict cnt_out) {
    float *restrict u = (float *)calloc((size_t)M, sizeof(float));
    float *restrict r = (float *)calloc((size_t)M, sizeof(float));
    if (cnt_out) memset(cnt_out, 0, (size_t)M * sizeof(float));
    for (int64_t t = 0; t < T; ++t) {
        const float *restrict I = constant ? cur : cur + t * M;
        float *restrict s = spk_out + t * M;
        for (int64_t m = 0; m < M; ++m) {
            float v = beta * u[m] + I[m];
            v = v - r[m] * thr;
            float fire = (v - thr > 0.0f) ? 1.0f : 0.0f;
            u[m] = v;
            r[m] = fire;
            s[m] = fire;
        }
        if (mem_out) memcpy(mem_out + t * M, u, (size_t)M * sizeof(float));
        if (cnt_out)
            for (int64_t m = 0; m < M; ++m) cnt_out[m] += s[m];
    }
    free(u);
    free(r);
}

/* Hidden layer backward. g_spk, mem: [T, M]. g_cur: [T, M], or [M] (summed over steps) when constant. */
void lif_backward(const float *restrict g_spk, const float *restrict mem, int constant, int64_t T, int64_t M,
                  float beta, float thr, float slope, float *restrict g_cur) {
    float *restrict gu = (float *)calloc((size_t)M, sizeof(float));
    if (constant) memset(g_cur, 0, (size_t)M * sizeof(float));
    for (int64_t t = T - 1; t >= 0; --t) {
        const float *restrict g = g_spk + t * M, *restrict v = mem + t * M;
        float *restrict out = constant ? g_cur : g_cur + t * M;
        for (int64_t m = 0; m < M; ++m) {
            float d = slope * fabsf(v[m] - thr) + 1.0f;
            float val = g[m] / (d * d) + beta * gu[m];
            gu[m] = val;
            if (constant) out[m] += val; else out[m] = val;
        }
    }
    free(gu);
}

/* Output-head forward: only the final membrane [M] is read; the reset still acts each step. */
void lif_final_forward(const float *restrict cur, int64_t T, int64_t M, float beta, float thr,
                       float *restrict mem_final) {
    float *restrict r = (float *)calloc((size_t)M, sizeof(float));
    memset(mem_final, 0, (size_t)M * sizeof(float));
    for (int64_t t = 0; t < T; ++t) {
        const float *restrict I = cur + t * M;
        for (int64_t m = 0; m < M; ++m) {
            float v = beta * mem_final[m] + I[m];
            v = v - r[m] * thr;
            r[m] = (v - thr > 0.0f) ? 1.0f : 0.0f;
            mem_final[m] = v;
        }
    }
    free(r);
}

/* Output-head backward: dU_T/dI_t = beta^(T-1-t) (the reset carries no gradient). */
void lif_final_backward(const float *restrict g_mem, int64_t T, int64_t M, float beta, float *restrict g_cur) {
    for (int64_t m = 0; m < M; ++m) g_cur[(T - 1) * M + m] = g_mem[m];
    for (int64_t t = T - 2; t >= 0; --t)
        for (int64_t m = 0; m < M; ++m) g_cur[t * M + m] = beta * g_cur[(t + 1) * M + m];
}
