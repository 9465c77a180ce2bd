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
#if defined(__AVX2__)
#include <immintrin.h>
#endif

/* Values are independent, so the kernels walk M in chunks that stay in L1 for all T steps (membrane, reset and
 * counts live in a small local array instead of being streamed through memory every step) and split the chunks
 * over threads. Each value sees the same operations in the same order as in a plain step-by-step loop. */
#define CHUNK 4096  /* floats: membrane, reset and count of a chunk take 48 KB; 512 or 16384 measured slower */

static inline int64_t min64(int64_t a, int64_t b) { return a < b ? a : b; }

/* Hidden layer forward. cur: [T, M], or [M] when constant (the same current every step).
 * spk_out: [T, M] spikes (0/1). mem_out: [T, M] membranes after each step (for the backward), or NULL.
 * cnt_out: [M] spike count per value summed over steps, or NULL. */
void lif_forward(const float *restrict cur, int constant, int64_t T, int64_t M, float beta, float thr,
                 float *restrict spk_out, float *restrict mem_out, float *restrict cnt_out, int nthreads) {
#pragma omp parallel for num_threads(nthreads) schedule(static)
    for (int64_t c0 = 0; c0 < M; c0 += CHUNK) {
        const int64_t n = min64(CHUNK, M - c0);
        float u[CHUNK], r[CHUNK], cnt[CHUNK];
        for (int64_t k = 0; k < n; ++k) u[k] = r[k] = cnt[k] = 0.0f;
        for (int64_t t = 0; t < T; ++t) {
            const float *restrict I = (constant ? cur : cur + t * M) + c0;
            float *restrict s = spk_out + t * M + c0;
            for (int64_t k = 0; k < n; ++k) {
                float v = beta * u[k] + I[k];
                v = v - r[k] * thr;
                float fire = (v - thr > 0.0f) ? 1.0f : 0.0f;
                u[k] = v;
                r[k] = fire;
                s[k] = fire;
                cnt[k] += fire;
            }
            if (mem_out) memcpy(mem_out + t * M + c0, u, (size_t)n * sizeof(float));
        }
        if (cnt_out) memcpy(cnt_out + c0, cnt, (size_t)n * sizeof(float));
    }
}

/* One step of the surrogate backward: the gradient reaching the membrane at this step, from the spike's
 * gradient g, the membrane v, and the next step's value gu (snnTorch's fast sigmoid, reset detached). */
static inline float surrogate_step(float g, float v, float gu, float beta, float thr, float slope) {
    float d = slope * fabsf(v - thr) + 1.0f;
    return g / (d * d) + beta * gu;
}

/* The surrogate backward of one row of a layer with a constant input current, through its T steps: g [T, n]
 * the gradient reaching its spikes, v [T, n] its membranes; out [n] the current's gradient (the sum over
 * steps); gu, acc [n] scratch. lif_backward's arithmetic, in its order. */
static inline void surrogate_backward_constant(const float *restrict g, const float *restrict v, int64_t T,
                                               int64_t n, float beta, float thr, float slope, float *restrict gu,
                                               float *restrict acc, float *restrict out) {
    for (int64_t k = 0; k < n; ++k) gu[k] = acc[k] = 0.0f;
    for (int64_t t = T - 1; t >= 0; --t) {
        for (int64_t k = 0; k < n; ++k) {
            float val = surrogate_step(g[t * n + k], v[t * n + k], gu[k], beta, thr, slope);
            gu[k] = val;
            acc[k] += val;
        }
    }
    memcpy(out, acc, (size_t)n * sizeof(float));
}

/* surrogate_backward_constant for a carried membrane: gT [n] the gradient reaching the final membrane from the
 * next decision (added at the last step), g0 [n] out: the gradient of the initial membrane (beta times the first
 * step's). */
static inline void surrogate_backward_constant_state(const float *restrict g, const float *restrict v, int64_t T,
                                                     int64_t n, float beta, float thr, float slope,
                                                     const float *restrict gT, float *restrict gu,
                                                     float *restrict acc, float *restrict out, float *restrict g0) {
    for (int64_t k = 0; k < n; ++k) gu[k] = acc[k] = 0.0f;
    for (int64_t t = T - 1; t >= 0; --t) {
        for (int64_t k = 0; k < n; ++k) {
            float val = surrogate_step(g[t * n + k], v[t * n + k], gu[k], beta, thr, slope);
            if (t == T - 1) val += gT[k]; /* the final membrane's own gradient */
            gu[k] = val;
            acc[k] += val;
        }
    }
    memcpy(out, acc, (size_t)n * sizeof(float));
    for (int64_t k = 0; k < n; ++k) g0[k] = beta * gu[k];
}

/* Hidden layer backward. g_spk, mem: [T, M]. g_cur: [T, M], or [M] (summed over steps) when constant. */
void lif_backward(const float *restrict g_spk, const float *restrict mem, int constant, int64_t T, int64_t M,
                  float beta, float thr, float slope, float *restrict g_cur, int nthreads) {
#pragma omp parallel for num_threads(nthreads) schedule(static)
    for (int64_t c0 = 0; c0 < M; c0 += CHUNK) {
        const int64_t n = min64(CHUNK, M - c0);
        float gu[CHUNK], acc[CHUNK];
        for (int64_t k = 0; k < n; ++k) gu[k] = acc[k] = 0.0f;
        for (int64_t t = T - 1; t >= 0; --t) {
            const float *restrict g = g_spk + t * M + c0, *restrict v = mem + t * M + c0;
            float *restrict out = g_cur + t * M + c0;
            for (int64_t k = 0; k < n; ++k) {
                float val = surrogate_step(g[k], v[k], gu[k], beta, thr, slope);
                gu[k] = val;
                if (constant) acc[k] += val; else out[k] = val;
            }
        }
        if (constant) memcpy(g_cur + c0, acc, (size_t)n * sizeof(float));
    }
}

/* Output-head forward: only the final membrane [M] is read; the reset still acts each step (reset = 1), or the
 * heads are leaky integrators that never reset (reset = 0; r stays 0, and v - 0 * thr is v exactly). */
void lif_final_forward(const float *restrict cur, int64_t T, int64_t M, float beta, float thr, int reset,
                       float *restrict mem_final) {
    float *restrict r = (float *)calloc((size_t)M, sizeof(float));
    memset(mem_final, 0, (size_t)M * sizeof(float));
    const float fire_to = reset ? 1.0f : 0.0f;
    for (int64_t t = 0; t < T; ++t) {
        const float *restrict I = cur + t * M;
        for (int64_t m = 0; m < M; ++m) {
            float v = beta * mem_final[m] + I[m];
            v = v - r[m] * thr;
            r[m] = (v - thr > 0.0f) ? fire_to : 0.0f;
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

/* Event lists: the indices of the presynaptic neurons that spiked, ascending. A list has room for n +
 * EVENT_SLACK entries (the AVX2 pass below writes 8 at a time). */
typedef int32_t event_t;
#define EVENT_SLACK 8
#define EVENTS_BYTES(n) ((size_t)((n) + EVENT_SLACK) * sizeof(event_t))

#if defined(__AVX2__)
/* pack_lut[m]: the positions of the set bits of the 8-bit mask m, ascending (then zeros) */
static int32_t pack_lut[256][8];
static void __attribute__((constructor)) build_pack_lut(void) {
    for (int m = 0; m < 256; ++m) {
        int c = 0;
        for (int q = 0; q < 8; ++q)
            if ((m >> q) & 1) pack_lut[m][c++] = q;
        while (c < 8) pack_lut[m][c++] = 0;
    }
}
#endif

/* The indices k < n with x[k] != 0, ascending (the events of a spike vector). With AVX2, 8 compares give one
 * bit mask whose set positions are stored at once from a table (no branch per spike: a branch per spike
 * mispredicted on most of them and cost more than the synapses); elsewhere a branch-free scalar pass.
 * Integers only: no float result depends on which path ran. */
static inline int64_t spike_events(const float *restrict x, int64_t n, event_t *restrict events) {
    int64_t count = 0, k = 0;
#if defined(__AVX2__)
    const __m256 zero = _mm256_setzero_ps();
    for (; k + 8 <= n; k += 8) {
        unsigned mask = (unsigned)_mm256_movemask_ps(_mm256_cmp_ps(_mm256_loadu_ps(x + k), zero, _CMP_NEQ_UQ));
        __m256i at = _mm256_add_epi32(_mm256_loadu_si256((const __m256i *)pack_lut[mask]),
                                      _mm256_set1_epi32((int32_t)k));
        _mm256_storeu_si256((__m256i *)(events + count), at);
        count += __builtin_popcount(mask);
    }
#endif
    for (; k < n; ++k) {
        events[count] = (event_t)k;
        count += (x[k] != 0.0f);
    }
    return count;
}

/* A row's membranes at the start of a decision: the carried ones u0 [n] (their reset is the spike they stand
 * for, fire_to where u0 - thr > 0), or rest (u0 == NULL: zeros, as every memoryless decision starts). */
static inline void start_row(float *restrict u, float *restrict r, const float *restrict u0, int64_t n, float thr,
                             float fire_to) {
    if (!u0) {
        memset(u, 0, (size_t)n * sizeof(float)); memset(r, 0, (size_t)n * sizeof(float));
        return;
    }
    for (int64_t k = 0; k < n; ++k) {
        u[k] = u0[k];
        r[k] = (u0[k] - thr > 0.0f) ? fire_to : 0.0f;
    }
}

/* One LIF step of n neurons (a vectorisable pass), then the list of those that fired (the events). */
static inline int64_t lif_step_events(float *restrict u, float *restrict r, const float *restrict cur, int64_t n,
                                      float beta, float thr, event_t *restrict events) {
    for (int64_t k = 0; k < n; ++k) {
        float v = beta * u[k] + cur[k];
        v = v - r[k] * thr;
        u[k] = v;
        r[k] = (v - thr > 0.0f) ? 1.0f : 0.0f;
    }
    return spike_events(r, n, events);
}

/* Postsynaptic currents: bias plus the weight row (w_t [pre, n_post]) of every presynaptic event, in
 * ascending presynaptic order. Every synaptic current in this file is this sum, so the layer-by-layer
 * kernels and the row-by-row inference below give the same bits (a spike is 0 or 1: s*w is w or an exact 0,
 * and adding 0 changes nothing, so this is also the dense sum of s*w taken in that order). With AVX2 the
 * outputs are summed 64 (then 8) at a time in registers, each output's sum in the same order (a vector add
 * rounds as the scalar one): gcc vectorised the plain loop across events with gathers, 10x slower. */
static inline void synaptic_events(float *restrict cur, const float *restrict bias, const float *restrict w_t,
                                   const event_t *restrict events, int64_t n_events, int64_t n_post) {
    int64_t j0 = 0;
#if defined(__AVX2__)
    for (; j0 + 64 <= n_post; j0 += 64) {
        __m256 acc[8];
        for (int q = 0; q < 8; ++q) acc[q] = _mm256_loadu_ps(bias + j0 + 8 * q);
        for (int64_t a = 0; a < n_events; ++a) {
            const float *restrict w = w_t + (int64_t)events[a] * n_post + j0;
            for (int q = 0; q < 8; ++q) acc[q] = _mm256_add_ps(acc[q], _mm256_loadu_ps(w + 8 * q));
        }
        for (int q = 0; q < 8; ++q) _mm256_storeu_ps(cur + j0 + 8 * q, acc[q]);
    }
    for (; j0 + 8 <= n_post; j0 += 8) {
        __m256 acc = _mm256_loadu_ps(bias + j0);
        for (int64_t a = 0; a < n_events; ++a)
            acc = _mm256_add_ps(acc, _mm256_loadu_ps(w_t + (int64_t)events[a] * n_post + j0));
        _mm256_storeu_ps(cur + j0, acc);
    }
#endif
    for (int64_t j = j0; j < n_post; ++j) cur[j] = bias[j];
    for (int64_t a = 0; a < n_events; ++a) {
        const float *restrict w = w_t + (int64_t)events[a] * n_post;
        for (int64_t j = j0; j < n_post; ++j) cur[j] += w[j];
    }
}

/* A linear layer fed by spikes: s [M, K] (each 0 or 1), w_t [K, N] (transposed), bias [N] -> out [M, N].
 * Only the weight rows of the inputs that spiked are added (with ~10% firing, a tenth of a dense matmul's
 * work). Rows are independent and each is summed in a fixed order, so the result does not depend on the
 * number of threads. */
void spike_linear(const float *restrict s, int64_t M, int64_t K, const float *restrict w_t,
                  const float *restrict bias, int64_t N, float *restrict out, int nthreads) {
#pragma omp parallel num_threads(nthreads)
    {
    event_t *restrict events = (event_t *)malloc(EVENTS_BYTES(K));
#pragma omp for schedule(static)
    for (int64_t m = 0; m < M; ++m) {
        int64_t count = spike_events(s + m * K, K, events);
        synaptic_events(out + m * N, bias, w_t, events, count, N);
    }
    free(events);
    }
}

/* Row-by-row inference of a whole spiking body (no gradient): layer-1 current c1 [B, N1] (constant over the
 * T steps, computed by torch) -> LIF -> synaptic events into N2 -> LIF -> events into H heads -> LIF (firing
 * and resetting when head_reset, else leaky integrators), read out as the heads' final membranes out [B, H];
 * counts [B, 2] = spikes of the two hidden layers. One row's whole state stays in cache over its T steps, as
 * on neuromorphic hardware. Neurons and synapses do the same arithmetic in the same order as lif_forward,
 * spike_linear and lif_final_forward layer by layer, so the output is bit-equal to that path. */
static void event_forward_rows(const float *restrict c1, const float *m1, const float *m2, const float *mh,
                               int64_t B, int64_t N1, int64_t N2, int64_t H, int64_t T,
                               const float *restrict w2t, const float *restrict b2, const float *restrict wht,
                               const float *restrict bh, float beta, float thr, int head_reset,
                               float *restrict out, float *restrict counts, float *m1_out, float *m2_out,
                               int nthreads) {
    const float fire_to = head_reset ? 1.0f : 0.0f;
    /* rows are independent: split them over threads (OpenMP when built with it), scratch per thread */
#pragma omp parallel num_threads(nthreads)
    {
    float *restrict u1 = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict r1 = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict u2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict r2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict i2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict rh = (float *)malloc((size_t)H * sizeof(float));
    float *restrict ih = (float *)malloc((size_t)H * sizeof(float));
    event_t *restrict act1 = (event_t *)malloc(EVENTS_BYTES(N1));
    event_t *restrict act2 = (event_t *)malloc(EVENTS_BYTES(N2));
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
        const float *restrict c = c1 + b * N1;
        float *restrict uh = out + b * H;
        start_row(u1, r1, m1 ? m1 + b * N1 : NULL, N1, thr, 1.0f);
        start_row(u2, r2, m2 ? m2 + b * N2 : NULL, N2, thr, 1.0f);
        start_row(uh, rh, mh ? mh + b * H : NULL, H, thr, fire_to);
        float n1 = 0.0f, n2 = 0.0f;
        for (int64_t t = 0; t < T; ++t) {
            int64_t na = lif_step_events(u1, r1, c, N1, beta, thr, act1);
            n1 += (float)na;
            synaptic_events(i2, b2, w2t, act1, na, N2);
            int64_t nb = lif_step_events(u2, r2, i2, N2, beta, thr, act2);
            n2 += (float)nb;
            synaptic_events(ih, bh, wht, act2, nb, H);
            for (int64_t h = 0; h < H; ++h) {
                float v = beta * uh[h] + ih[h];
                v = v - rh[h] * thr;
                rh[h] = (v - thr > 0.0f) ? fire_to : 0.0f;
                uh[h] = v;
            }
        }
        counts[2 * b] = n1;
        counts[2 * b + 1] = n2;
        if (m1_out) memcpy(m1_out + b * N1, u1, (size_t)N1 * sizeof(float));
        if (m2_out) memcpy(m2_out + b * N2, u2, (size_t)N2 * sizeof(float));
    }
    free(u1); free(r1); free(u2); free(r2); free(i2); free(rh); free(ih); free(act1); free(act2);
    }
}

void snn_event_forward(const float *restrict c1, int64_t B, int64_t N1, int64_t N2, int64_t H, int64_t T,
                       const float *restrict w2t, const float *restrict b2, const float *restrict wht,
                       const float *restrict bh, float beta, float thr, int head_reset, float *restrict out,
                       float *restrict counts, int nthreads) {
    event_forward_rows(c1, NULL, NULL, NULL, B, N1, N2, H, T, w2t, b2, wht, bh, beta, thr, head_reset, out, counts,
                       NULL, NULL, nthreads);
}

/* snn_event_forward from a carried state (model.memory=membrane): each row starts from its membranes m1 [B, N1],
 * m2 [B, N2] and mh [B, H] instead of rest, and ends with m1_out, m2_out (the heads' final membranes are out).
 * From zero membranes it computes exactly what snn_event_forward computes. */
void snn_event_forward_state(const float *restrict c1, const float *restrict m1, const float *restrict m2,
                             const float *restrict mh, int64_t B, int64_t N1, int64_t N2, int64_t H, int64_t T,
                             const float *restrict w2t, const float *restrict b2, const float *restrict wht,
                             const float *restrict bh, float beta, float thr, int head_reset, float *restrict out,
                             float *restrict counts, float *restrict m1_out, float *restrict m2_out, int nthreads) {
    event_forward_rows(c1, m1, m2, mh, B, N1, N2, H, T, w2t, b2, wht, bh, beta, thr, head_reset, out, counts,
                       m1_out, m2_out, nthreads);
}

/* --- model.memory=recurrent and adaptive: the forward (the torch loop of models/memory.py sums in the same order,
 * so both give the same bits), its backward further below. A hidden layer's row: membrane u, previous spike s (the reset),
 * and for adaptive thresholds the adaptation a and the threshold th; recurrent synapses vt [n, n] (transposed)
 * fed by the previous step's events. */

/* A row's hidden layer at the start of a decision: its carried membrane u0 (and adaptation a0, or NULL), the
 * spike it stands for (u0 above its threshold) as the first step's reset. */
static inline void start_memory_row(float *restrict u, float *restrict s, float *restrict a, float *restrict th,
                                    const float *restrict u0, const float *restrict a0, int64_t n, float thr,
                                    float strength) {
    for (int64_t k = 0; k < n; ++k) {
        float theta = thr;
        if (a0) {
            a[k] = a0[k];
            theta = th[k] = thr + strength * a0[k];
        }
        u[k] = u0[k];
        s[k] = (u0[k] - theta > 0.0f) ? 1.0f : 0.0f;
    }
}

/* One step of a hidden layer of n neurons fed ff [n] (plus, with vt, the recurrent current of the previous
 * step's events: 0 + their rows of vt, ascending, then added to ff, as the torch loop's ff + spike_linear(s, V, 0)):
 * the torch loop's operations in its order (adaptive: sub = s * th; a = decay * a + om * s; th = thr + strength *
 * a; u = (beta * u + I) - sub; s = u - th > 0). Returns the events of the new spikes. */
static inline int64_t memory_step_events(float *restrict u, float *restrict s, float *restrict a,
                                         float *restrict th, const float *restrict ff, float *restrict rec,
                                         const float *restrict vt, const float *restrict zeros,
                                         const event_t *restrict prev, int64_t n_prev, int64_t n, float beta,
                                         float thr, float decay, float om, float strength, event_t *restrict events) {
    const float *restrict cur = ff;
    if (vt) {
        synaptic_events(rec, zeros, vt, prev, n_prev, n);
        for (int64_t k = 0; k < n; ++k) rec[k] = ff[k] + rec[k];
        cur = rec;
    }
    if (a) {
        for (int64_t k = 0; k < n; ++k) {
            float sub = s[k] * th[k];
            a[k] = decay * a[k] + om * s[k];
            th[k] = thr + strength * a[k];
            float v = beta * u[k] + cur[k];
            v = v - sub;
            u[k] = v;
            s[k] = (v - th[k] > 0.0f) ? 1.0f : 0.0f;
        }
    } else {
        for (int64_t k = 0; k < n; ++k) {
            float v = beta * u[k] + cur[k];
            v = v - s[k] * thr;
            u[k] = v;
            s[k] = (v - thr > 0.0f) ? 1.0f : 0.0f;
        }
    }
    return spike_events(s, n, events);
}

/* A hidden layer's per-thread scratch: membrane, spike, adaptation, threshold, recurrent current, and two event
 * lists (this step's and the previous one's, swapped every step). */
typedef struct {
    float *u, *s, *a, *th, *rec;
    event_t *ev, *prev;
    int64_t n_prev;
} memory_layer;

static memory_layer memory_layer_alloc(int64_t n) {
    memory_layer l;
    l.u = (float *)malloc((size_t)n * sizeof(float)); l.s = (float *)malloc((size_t)n * sizeof(float));
    l.a = (float *)malloc((size_t)n * sizeof(float)); l.th = (float *)malloc((size_t)n * sizeof(float));
    l.rec = (float *)malloc((size_t)n * sizeof(float));
    l.ev = (event_t *)malloc(EVENTS_BYTES(n)); l.prev = (event_t *)malloc(EVENTS_BYTES(n));
    l.n_prev = 0;
    return l;
}

static void memory_layer_free(memory_layer *l) {
    free(l->u); free(l->s); free(l->a); free(l->th); free(l->rec); free(l->ev); free(l->prev);
}

static inline int64_t memory_layer_step(memory_layer *l, const float *restrict ff, const float *restrict vt,
                                        const float *restrict zeros, int adaptive, int64_t n, float beta, float thr,
                                        float decay, float om, float strength) {
    int64_t count = memory_step_events(l->u, l->s, adaptive ? l->a : NULL, l->th, ff, l->rec, vt, zeros, l->prev,
                                       l->n_prev, n, beta, thr, decay, om, strength, l->ev);
    event_t *swap = l->prev;
    l->prev = l->ev, l->ev = swap, l->n_prev = count;
    return count;
}

/* The two-hidden-layer body from a carried state with recurrent synapses (v1t [N1, N1], v2t [N2, N2], or NULL)
 * and/or adaptive thresholds (a1 [B, N1], a2 [B, N2] the initial adaptations, or NULL), row by row, without
 * gradient: m1, m2, mh the initial membranes; out [B, H] the heads' final membranes, counts [B, 2], and the final
 * m1_out, m2_out, a1_out, a2_out (the last two written only when adaptive). om = 1 - decay as the caller rounds it. */
void snn_memory_forward(const float *restrict c1, const float *restrict m1, const float *restrict m2,
                        const float *restrict mh, const float *restrict a1, const float *restrict a2,
                        const float *restrict v1t, const float *restrict v2t, int64_t B, int64_t N1, int64_t N2,
                        int64_t H, int64_t T, const float *restrict w2t, const float *restrict b2,
                        const float *restrict wht, const float *restrict bh, float beta, float thr, float decay,
                        float om, float strength, int head_reset, float *restrict out, float *restrict counts,
                        float *restrict m1_out, float *restrict m2_out, float *restrict a1_out,
                        float *restrict a2_out, int nthreads) {
    const float fire_to = head_reset ? 1.0f : 0.0f;
    const int adaptive = a1 != NULL;
#pragma omp parallel num_threads(nthreads)
    {
    memory_layer l1 = memory_layer_alloc(N1), l2 = memory_layer_alloc(N2);
    float *restrict i2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict rh = (float *)malloc((size_t)H * sizeof(float)), *restrict ih = (float *)malloc((size_t)H * sizeof(float));
    float *restrict zeros = (float *)calloc((size_t)(N1 > N2 ? N1 : N2), sizeof(float));
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
        float *restrict uh = out + b * H;
        start_memory_row(l1.u, l1.s, l1.a, l1.th, m1 + b * N1, adaptive ? a1 + b * N1 : NULL, N1, thr, strength);
        start_memory_row(l2.u, l2.s, l2.a, l2.th, m2 + b * N2, adaptive ? a2 + b * N2 : NULL, N2, thr, strength);
        start_row(uh, rh, mh + b * H, H, thr, fire_to);
        l1.n_prev = spike_events(l1.s, N1, l1.prev);
        l2.n_prev = spike_events(l2.s, N2, l2.prev);
        float n1 = 0.0f, n2 = 0.0f;
        for (int64_t t = 0; t < T; ++t) {
            int64_t na = memory_layer_step(&l1, c1 + b * N1, v1t, zeros, adaptive, N1, beta, thr, decay, om, strength);
            n1 += (float)na;
            synaptic_events(i2, b2, w2t, l1.prev, na, N2);
            int64_t nb = memory_layer_step(&l2, i2, v2t, zeros, adaptive, N2, beta, thr, decay, om, strength);
            n2 += (float)nb;
            synaptic_events(ih, bh, wht, l2.prev, nb, H);
            for (int64_t h = 0; h < H; ++h) {
                float v = beta * uh[h] + ih[h];
                v = v - rh[h] * thr;
                rh[h] = (v - thr > 0.0f) ? fire_to : 0.0f;
                uh[h] = v;
            }
        }
        counts[2 * b] = n1;
        counts[2 * b + 1] = n2;
        memcpy(m1_out + b * N1, l1.u, (size_t)N1 * sizeof(float));
        memcpy(m2_out + b * N2, l2.u, (size_t)N2 * sizeof(float));
        if (adaptive) {
            memcpy(a1_out + b * N1, l1.a, (size_t)N1 * sizeof(float));
            memcpy(a2_out + b * N2, l2.a, (size_t)N2 * sizeof(float));
        }
    }
    memory_layer_free(&l1); memory_layer_free(&l2);
    free(i2); free(rh); free(ih); free(zeros);
    }
}

/* The first hidden layer and the synapses it feeds, fused for training: the layer's input current c1 [B, N1]
 * is constant over the T steps, so its spikes and membranes are recomputed from c1 (cheap) rather than
 * written to memory ([T, B, N1] each) and read back. Forward: c2 [T, B, N2] = the synaptic currents of layer
 * 2, cnt [B] = spikes per row over neurons and steps; the same arithmetic as lif_forward then spike_linear
 * (same bits). */
void lif_spike_linear_forward(const float *restrict c1, int64_t B, int64_t N1, int64_t T, float beta, float thr,
                              const float *restrict w2t, const float *restrict b2, int64_t N2,
                              float *restrict c2, float *restrict cnt, int nthreads) {
#pragma omp parallel num_threads(nthreads)
    {
    float *restrict u = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict r = (float *)malloc((size_t)N1 * sizeof(float));
    event_t *restrict events = (event_t *)malloc(EVENTS_BYTES(N1));
#pragma omp for schedule(static)
    for (int64_t b = 0; b < B; ++b) {
        memset(u, 0, (size_t)N1 * sizeof(float)); memset(r, 0, (size_t)N1 * sizeof(float));
        float n = 0.0f;
        for (int64_t t = 0; t < T; ++t) {
            int64_t na = lif_step_events(u, r, c1 + b * N1, N1, beta, thr, events);
            n += (float)na;
            synaptic_events(c2 + (t * B + b) * N2, b2, w2t, events, na, N2);
        }
        cnt[b] = n;
    }
    free(u); free(r); free(events);
    }
}

/* Row blocks of the weight gradient: up to 16 blocks of at least 32 rows, a split fixed by B alone, so any
 * thread count gives the same sum (up to 32 rows, or none, are one block: no partial sums to clear and add). */
#define GRAD_BLOCKS 16
static inline int64_t grad_blocks(int64_t B) { return B <= 32 ? 1 : min64(GRAD_BLOCKS, (B + 31) / 32); }

/* P [R, N1] = G [R, N2] (rows ldg apart) @ W [N2, N1] (row-major), for R <= 6 rows: the input gradient of a
 * layer for R steps of one row. With AVX2 and FMA, a register tile of R x 16 outputs is accumulated over N2
 * with fused multiply-adds (the one place in this file that uses them: a gradient, compared with torch's
 * matmul to float rounding, not bit for bit); elsewhere, and for the last N1 % 16 columns, plain loops. */
static inline __attribute__((always_inline)) void gemm_rows(const float *restrict G, int64_t ldg,
                                                            const float *restrict W, int64_t N2, int64_t N1,
                                                            float *restrict P, const int R) {
    int64_t k0 = 0;
#if defined(__AVX2__) && defined(__FMA__)
    for (; k0 + 16 <= N1; k0 += 16) {
        __m256 acc[6][2];
        for (int r = 0; r < R; ++r) acc[r][0] = acc[r][1] = _mm256_setzero_ps();
        for (int64_t j = 0; j < N2; ++j) {
            const __m256 w0 = _mm256_loadu_ps(W + j * N1 + k0), w1 = _mm256_loadu_ps(W + j * N1 + k0 + 8);
            for (int r = 0; r < R; ++r) {
                const __m256 g = _mm256_broadcast_ss(G + r * ldg + j);
                acc[r][0] = _mm256_fmadd_ps(g, w0, acc[r][0]);
                acc[r][1] = _mm256_fmadd_ps(g, w1, acc[r][1]);
            }
        }
        for (int r = 0; r < R; ++r) {
            _mm256_storeu_ps(P + r * N1 + k0, acc[r][0]);
            _mm256_storeu_ps(P + r * N1 + k0 + 8, acc[r][1]);
        }
    }
#endif
    for (int r = 0; r < R; ++r) {
        float *restrict out = P + r * N1;
        for (int64_t k = k0; k < N1; ++k) out[k] = 0.0f;
        for (int64_t j = 0; j < N2; ++j) {
            const float g = G[r * ldg + j], *restrict w = W + j * N1;
            for (int64_t k = k0; k < N1; ++k) out[k] += g * w[k];
        }
    }
}

/* P [T, N1] = G [T, N2] @ W [N2, N1] in tiles of up to 6 rows (each tile size its own unrolled copy). */
static void gemm_steps(const float *restrict G, int64_t ldg, const float *restrict W, int64_t T, int64_t N2,
                       int64_t N1, float *restrict P) {
    for (int64_t t = 0; t < T; t += 6) {
        const float *g = G + t * ldg;
        float *out = P + t * N1;
        switch (min64(6, T - t)) {
            case 6: gemm_rows(g, ldg, W, N2, N1, out, 6); break;
            case 5: gemm_rows(g, ldg, W, N2, N1, out, 5); break;
            case 4: gemm_rows(g, ldg, W, N2, N1, out, 4); break;
            case 3: gemm_rows(g, ldg, W, N2, N1, out, 3); break;
            case 2: gemm_rows(g, ldg, W, N2, N1, out, 2); break;
            default: gemm_rows(g, ldg, W, N2, N1, out, 1); break;
        }
    }
}

/* Backward of lif_spike_linear_forward. g_c2 [T, B, N2]: the gradient of layer 2's currents; w2 [N2, N1]: its
 * weights (nn.Linear layout). Per row, the gradient reaching layer 1's spikes, g_s1 [T, N1] = g_c2 @ w2, is
 * computed into a scratch row (never a [T, B, N1] tensor in memory). Out: g_c1 [B, N1] (lif_backward's
 * arithmetic with a constant input), gw2t [N1, N2] = sum over every spike (t, b, k) of g_c2[t, b, :] into row
 * k, summed per block of rows in row order, then over the blocks in block order. Threads: at most one per
 * block. */
void lif_spike_linear_backward(const float *restrict c1, const float *restrict g_c2, const float *restrict w2,
                               int64_t B, int64_t N1, int64_t N2, int64_t T, float beta, float thr, float slope,
                               float *restrict g_c1, float *gw2t, int nthreads) {
    const int64_t nblocks = grad_blocks(B), per = (B + nblocks - 1) / nblocks;
    if (nthreads > nblocks) nthreads = (int)nblocks;
    /* one block: its sum is the gradient; else each block's sum in its own slice, added below */
    float *partials = nblocks == 1 ? gw2t : (float *)malloc((size_t)(nblocks * N1 * N2) * sizeof(float));
#pragma omp parallel num_threads(nthreads)
    {
    float *restrict mem = (float *)malloc((size_t)(T * N1) * sizeof(float));
    float *restrict u = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict r = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict gu = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict acc = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict g_s1 = (float *)malloc((size_t)(T * N1) * sizeof(float));
    event_t *restrict events = (event_t *)malloc(EVENTS_BYTES(N1));
#pragma omp for schedule(static)
    for (int64_t blk = 0; blk < nblocks; ++blk) {
        float *restrict part = partials + blk * N1 * N2;
        memset(part, 0, (size_t)(N1 * N2) * sizeof(float));
        for (int64_t b = blk * per; b < min64(B, (blk + 1) * per); ++b) {
            const float *restrict c = c1 + b * N1;
            /* recompute the layer over T steps (the forward's own step), keeping each step's membranes */
            memset(u, 0, (size_t)N1 * sizeof(float)); memset(r, 0, (size_t)N1 * sizeof(float));
            for (int64_t t = 0; t < T; ++t) {
                int64_t count = lif_step_events(u, r, c, N1, beta, thr, events);
                memcpy(mem + t * N1, u, (size_t)N1 * sizeof(float));
                /* the weight gradient: every spike adds its step's postsynaptic gradient to its row */
                const float *restrict g = g_c2 + (t * B + b) * N2;
                for (int64_t a = 0; a < count; ++a) {
                    float *restrict row = part + (int64_t)events[a] * N2;
                    for (int64_t j = 0; j < N2; ++j) row[j] += g[j];
                }
            }
            /* the gradient reaching this row's spikes, then the surrogate backward through the steps
             * (lif_backward's arithmetic, constant input) */
            gemm_steps(g_c2 + b * N2, B * N2, w2, T, N2, N1, g_s1);
            surrogate_backward_constant(g_s1, mem, T, N1, beta, thr, slope, gu, acc, g_c1 + b * N1);
        }
    }
    free(mem); free(u); free(r); free(gu); free(acc); free(g_s1); free(events);
    }
    if (nblocks == 1) return;
    /* the blocks' sums, in block order (each element on its own: any split over threads gives the same bits) */
#pragma omp parallel for num_threads(nthreads) schedule(static)
    for (int64_t e = 0; e < N1 * N2; ++e) {
        float s = 0.0f;
        for (int64_t blk = 0; blk < nblocks; ++blk) s += partials[blk * N1 * N2 + e];
        gw2t[e] = s;
    }
    free(partials);
}

/* One step's share of a spike-fed layer's weight and bias gradients: every presynaptic event adds the step's
 * postsynaptic gradient g [n_post] to its row of gw_t [pre, n_post] (ascending), and g is added to gb. */
static inline void spike_gradient(float *restrict gw_t, float *restrict gb, const float *restrict g,
                                  const event_t *restrict events, int64_t n_events, int64_t n_post) {
    for (int64_t a = 0; a < n_events; ++a) {
        float *restrict row = gw_t + (int64_t)events[a] * n_post;
        for (int64_t j = 0; j < n_post; ++j) row[j] += g[j];
    }
    for (int64_t j = 0; j < n_post; ++j) gb[j] += g[j];
}

/* Backward of a whole two-hidden-layer body trained row by row: the forward is snn_event_forward (c1 [B, N1]
 * -> LIF -> w2 -> LIF -> heads read out as their final membranes), g_out [B, H] the gradient of those
 * membranes. Per row, the forward is recomputed (its membranes and event lists kept in per-thread scratch,
 * never a [T, B, N] tensor in memory), then the gradient runs back through the heads (dU_T/dI_t =
 * beta^(T-1-t), the reset detached), layer 2 (lif_backward's arithmetic), the synapses w2 (g_s1 = g_c2 @ w2
 * by gemm_steps) and layer 1 (constant input). Weight and bias gradients are summed per block of rows as in
 * lif_spike_linear_backward (b, then t, then events ascending), then over the blocks in block order, so any
 * thread count gives the same bits. Weights: w2 [N2, N1] and wh [H, N2] (nn.Linear layout), w2t [N1, N2] and
 * wht [N2, H] (transposed, as the forward reads them). Out: g_c1 [B, N1], gw2t [N1, N2], gb2 [N2],
 * gwht [N2, H], gbh [H]. */
static void train_backward_rows(const float *restrict c1, const float *m1, const float *m2,
                                const float *restrict g_out, const float *g_m1, const float *g_m2, int64_t B,
                                int64_t N1, int64_t N2, int64_t H, int64_t T, const float *restrict w2,
                                const float *restrict w2t, const float *restrict b2, const float *restrict wh,
                                float beta, float thr, float slope, float *restrict g_c1, float *restrict gw2t,
                                float *restrict gb2, float *restrict gwht, float *restrict gbh, float *g_m1_0,
                                float *g_m2_0, float *g_mh_0, int nthreads) {
    const int64_t nblocks = grad_blocks(B), per = (B + nblocks - 1) / nblocks;
    const int64_t P = N1 * N2 + N2 + N2 * H + H; /* one block's weight and bias gradients */
    const int64_t L1 = N1 + EVENT_SLACK, L2 = N2 + EVENT_SLACK;
    if (nthreads > nblocks) nthreads = (int)nblocks;
    float *partials = (float *)malloc((size_t)(nblocks * P) * sizeof(float));
#pragma omp parallel num_threads(nthreads)
    {
    float *restrict mem1 = (float *)malloc((size_t)(T * N1) * sizeof(float));
    float *restrict mem2 = (float *)malloc((size_t)(T * N2) * sizeof(float));
    float *restrict u1 = (float *)malloc((size_t)N1 * sizeof(float)), *restrict r1 = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict u2 = (float *)malloc((size_t)N2 * sizeof(float)), *restrict r2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict i2 = (float *)malloc((size_t)N2 * sizeof(float)), *restrict gu2 = (float *)malloc((size_t)N2 * sizeof(float));
    float *restrict gu1 = (float *)malloc((size_t)N1 * sizeof(float)), *restrict acc1 = (float *)malloc((size_t)N1 * sizeof(float));
    float *restrict gch = (float *)malloc((size_t)(T * H) * sizeof(float));
    float *restrict gc2 = (float *)malloc((size_t)(T * N2) * sizeof(float));
    float *restrict gs1 = (float *)malloc((size_t)(T * N1) * sizeof(float));
    event_t *restrict ev1 = (event_t *)malloc((size_t)(T * L1) * sizeof(event_t));
    event_t *restrict ev2 = (event_t *)malloc((size_t)(T * L2) * sizeof(event_t));
    int64_t *restrict n1 = (int64_t *)malloc((size_t)T * sizeof(int64_t)), *restrict n2 = (int64_t *)malloc((size_t)T * sizeof(int64_t));
#pragma omp for schedule(static)
    for (int64_t blk = 0; blk < nblocks; ++blk) {
        float *restrict pw2t = partials + blk * P, *restrict pb2 = pw2t + N1 * N2;
        float *restrict pwht = pb2 + N2, *restrict pbh = pwht + N2 * H;
        memset(pw2t, 0, (size_t)P * sizeof(float));
        for (int64_t b = blk * per; b < min64(B, (blk + 1) * per); ++b) {
            /* the row's forward again (snn_event_forward's steps), keeping membranes and events */
            start_row(u1, r1, m1 ? m1 + b * N1 : NULL, N1, thr, 1.0f);
            start_row(u2, r2, m2 ? m2 + b * N2 : NULL, N2, thr, 1.0f);
            for (int64_t t = 0; t < T; ++t) {
                n1[t] = lif_step_events(u1, r1, c1 + b * N1, N1, beta, thr, ev1 + t * L1);
                memcpy(mem1 + t * N1, u1, (size_t)N1 * sizeof(float));
                synaptic_events(i2, b2, w2t, ev1 + t * L1, n1[t], N2);
                n2[t] = lif_step_events(u2, r2, i2, N2, beta, thr, ev2 + t * L2);
                memcpy(mem2 + t * N2, u2, (size_t)N2 * sizeof(float));
            }
            /* heads: the gradient of each step's head current (lif_final_backward's arithmetic) */
            for (int64_t h = 0; h < H; ++h) gch[(T - 1) * H + h] = g_out[b * H + h];
            for (int64_t t = T - 2; t >= 0; --t)
                for (int64_t h = 0; h < H; ++h) gch[t * H + h] = beta * gch[(t + 1) * H + h];
            if (g_mh_0)
                for (int64_t h = 0; h < H; ++h) g_mh_0[b * H + h] = beta * gch[h];
            for (int64_t t = 0; t < T; ++t) spike_gradient(pwht, pbh, gch + t * H, ev2 + t * L2, n2[t], H);
            /* layer 2: the spikes' gradient g_ch @ wh, then the surrogate back through the steps */
            memset(gu2, 0, (size_t)N2 * sizeof(float));
            for (int64_t t = T - 1; t >= 0; --t) {
                const float *restrict g = gch + t * H, *restrict v = mem2 + t * N2;
                float *restrict out = gc2 + t * N2;
                for (int64_t k = 0; k < N2; ++k) out[k] = 0.0f;
                for (int64_t h = 0; h < H; ++h)
                    for (int64_t k = 0; k < N2; ++k) out[k] += g[h] * wh[h * N2 + k];
                for (int64_t k = 0; k < N2; ++k) {
                    float val = surrogate_step(out[k], v[k], gu2[k], beta, thr, slope);
                    gu2[k] = val;
                    out[k] = val;
                }
                if (t == T - 1 && g_m2) /* the final membrane's own gradient, from the next decision */
                    for (int64_t k = 0; k < N2; ++k) out[k] = gu2[k] = gu2[k] + g_m2[b * N2 + k];
            }
            if (g_m2_0)
                for (int64_t k = 0; k < N2; ++k) g_m2_0[b * N2 + k] = beta * gu2[k];
            /* synapses w2: every layer-1 spike adds its step's layer-2 current gradient to its row */
            for (int64_t t = 0; t < T; ++t) spike_gradient(pw2t, pb2, gc2 + t * N2, ev1 + t * L1, n1[t], N2);
            /* layer 1: its spikes' gradient g_c2 @ w2, then the surrogate back through the steps (constant
             * input: the current's gradient is the sum over steps) */
            gemm_steps(gc2, N2, w2, T, N2, N1, gs1);
            if (g_m1)
                surrogate_backward_constant_state(gs1, mem1, T, N1, beta, thr, slope, g_m1 + b * N1, gu1, acc1,
                                                  g_c1 + b * N1, g_m1_0 + b * N1);
            else
                surrogate_backward_constant(gs1, mem1, T, N1, beta, thr, slope, gu1, acc1, g_c1 + b * N1);
        }
    }
    free(mem1); free(mem2); free(u1); free(r1); free(u2); free(r2); free(i2); free(gu2); free(gu1); free(acc1);
    free(gch); free(gc2); free(gs1); free(ev1); free(ev2); free(n1); free(n2);
    }
    /* the blocks' sums in block order, each element on its own (the first block's value, then the others
     * added: one block is its sum exactly) */
#pragma omp parallel for num_threads(nthreads) schedule(static)
    for (int64_t e = 0; e < P; ++e) {
        float s = partials[e];
        for (int64_t blk = 1; blk < nblocks; ++blk) s += partials[blk * P + e];
        if (e < N1 * N2) gw2t[e] = s;
        else if (e < N1 * N2 + N2) gb2[e - N1 * N2] = s;
        else if (e < N1 * N2 + N2 + N2 * H) gwht[e - N1 * N2 - N2] = s;
        else gbh[e - N1 * N2 - N2 - N2 * H] = s;
    }
    free(partials);
}

void snn_train_backward(const float *restrict c1, const float *restrict g_out, int64_t B, int64_t N1, int64_t N2,
                        int64_t H, int64_t T, const float *restrict w2, const float *restrict w2t,
                        const float *restrict b2, const float *restrict wh, float beta, float thr, float slope,
                        float *restrict g_c1, float *restrict gw2t, float *restrict gb2, float *restrict gwht,
                        float *restrict gbh, int nthreads) {
    train_backward_rows(c1, NULL, NULL, g_out, NULL, NULL, B, N1, N2, H, T, w2, w2t, b2, wh, beta, thr, slope, g_c1,
                        gw2t, gb2, gwht, gbh, NULL, NULL, NULL, nthreads);
}

/* snn_train_backward from a carried state (model.memory=membrane): the forward recomputed from the initial
 * membranes m1 [B, N1], m2 [B, N2] (the heads' never need recomputing: their reset carries no gradient); g_m1,
 * g_m2 the gradients reaching the final hidden membranes from the next decision (the heads' final membranes are
 * the output, whose gradient g_out already holds both uses). Out, besides snn_train_backward's: the gradients of
 * the initial membranes g_m1_0 [B, N1], g_m2_0 [B, N2], g_mh_0 [B, H] (the reset at the first step, the spike
 * an initial membrane stands for, carries no gradient, as every reset). */
void snn_train_backward_state(const float *restrict c1, const float *restrict m1, const float *restrict m2,
                              const float *restrict g_out, const float *restrict g_m1, const float *restrict g_m2,
                              int64_t B, int64_t N1, int64_t N2, int64_t H, int64_t T, const float *restrict w2,
                              const float *restrict w2t, const float *restrict b2, const float *restrict wh,
                              float beta, float thr, float slope, float *restrict g_c1, float *restrict gw2t,
                              float *restrict gb2, float *restrict gwht, float *restrict gbh,
                              float *restrict g_m1_0, float *restrict g_m2_0, float *restrict g_mh_0, int nthreads) {
    train_backward_rows(c1, m1, m2, g_out, g_m1, g_m2, B, N1, N2, H, T, w2, w2t, b2, wh, beta, thr, slope, g_c1,
                        gw2t, gb2, gwht, gbh, g_m1_0, g_m2_0, g_mh_0, nthreads);
}

/* --- the backward of snn_memory_forward (model.memory=recurrent and adaptive, training). Per row the forward is
 * recomputed (membranes, thresholds and event lists of every step in per-thread scratch), then the gradient runs
 * back through the heads, layer 2 and layer 1, each layer through its steps with its couplings: with s_t the
 * spikes, sigma_t the surrogate at u_t - theta_t and, per step, from the last to the first,
 *     ds_t = (downstream) + V^T dI_{t+1} + (1 - rho) da_{t+1}
 *     du_t = sigma_t ds_t + beta du_{t+1},   da_t = -b sigma_t ds_t + rho da_{t+1},   dI_t = du_t
 * (the final membrane's and adaptation's gradients from the next decision added at the last step), and for the
 * initial spike (the carried membrane's): ds_0 = V^T dI_1 + (1 - rho) da_1, du_0 = beta du_1 + sigma_0 ds_0,
 * da_0 = rho da_1 - b sigma_0 ds_0. The resets carry no gradient, as everywhere. */

typedef struct {
    float *mem, *th, *du, *da, *carry, *gi, *s0;
    event_t *ev, *ev0;
    int64_t *nev, nev0;
} memory_trace;

static memory_trace memory_trace_alloc(int64_t n, int64_t T) {
    memory_trace r;
    r.mem = (float *)malloc((size_t)(T * n) * sizeof(float)); r.th = (float *)malloc((size_t)(T * n) * sizeof(float));
    r.gi = (float *)malloc((size_t)(T * n) * sizeof(float));
    r.du = (float *)malloc((size_t)n * sizeof(float)); r.da = (float *)malloc((size_t)n * sizeof(float));
    r.carry = (float *)malloc((size_t)n * sizeof(float)); r.s0 = (float *)malloc((size_t)n * sizeof(float));
    r.ev = (event_t *)malloc((size_t)(T * (n + EVENT_SLACK)) * sizeof(event_t));
    r.ev0 = (event_t *)malloc(EVENTS_BYTES(n));
    r.nev = (int64_t *)malloc((size_t)T * sizeof(int64_t));
    r.nev0 = 0;
    return r;
}

static void memory_trace_free(memory_trace *r) {
    free(r->mem); free(r->th); free(r->gi); free(r->du); free(r->da); free(r->carry); free(r->s0); free(r->ev);
    free(r->ev0); free(r->nev);
}

static inline const event_t *trace_prev(const memory_trace *r, int64_t t, int64_t n, int64_t *count) {
    *count = t ? r->nev[t - 1] : r->nev0;
    return t ? r->ev + (t - 1) * (n + EVENT_SLACK) : r->ev0;
}

/* One hidden layer of a row backward through its T steps: gs [T, n] the gradient reaching its spikes from
 * downstream; out: r->gi [T, n] its input current's gradient per step, gvt [n, n] (pre, post) += its recurrent
 * weights' gradient (vt NULL: none), g_u0, g_a0 the initial state's (g_a0 only when adaptive). */
static void memory_layer_backward(memory_trace *r, const float *restrict gs, const float *restrict v,
                                  const float *restrict u0, const float *restrict a0, int adaptive, int64_t T,
                                  int64_t n, float beta, float thr, float decay, float om, float strength, float slope,
                                  const float *restrict g_uT, const float *restrict g_aT, float *restrict gvt,
                                  float *restrict g_u0, float *restrict g_a0) {
    for (int64_t k = 0; k < n; ++k) r->du[k] = r->da[k] = r->carry[k] = 0.0f;
    for (int64_t t = T - 1; t >= 0; --t) {
        float *restrict gi = r->gi + t * n;
        const float *restrict mem = r->mem + t * n, *restrict th = r->th + t * n;
        for (int64_t k = 0; k < n; ++k) {
            float x = mem[k] - (adaptive ? th[k] : thr), d = slope * fabsf(x) + 1.0f;
            float sg = (gs[t * n + k] + r->carry[k]) / (d * d);
            float du = sg + beta * r->du[k], da = -strength * sg + decay * r->da[k];
            if (t == T - 1) {
                du += g_uT[k];
                if (adaptive) da += g_aT[k];
            }
            gi[k] = r->du[k] = du;
            r->da[k] = da;
        }
        /* what reaches the previous step's spikes: V^T dI_t and (1 - rho) da_t; V's gradient from its events */
        for (int64_t k = 0; k < n; ++k) r->carry[k] = adaptive ? om * r->da[k] : 0.0f;
        if (v) {
            for (int64_t j = 0; j < n; ++j)
                for (int64_t k = 0; k < n; ++k) r->carry[k] += gi[j] * v[j * n + k];
            int64_t count;
            const event_t *prev = trace_prev(r, t, n, &count);
            for (int64_t a = 0; a < count; ++a) {
                float *restrict row = gvt + (int64_t)prev[a] * n;
                for (int64_t j = 0; j < n; ++j) row[j] += gi[j];
            }
        }
    }
    for (int64_t k = 0; k < n; ++k) {
        float theta0 = adaptive ? thr + strength * a0[k] : thr;
        float d = slope * fabsf(u0[k] - theta0) + 1.0f, sg = r->carry[k] / (d * d);
        g_u0[k] = beta * r->du[k] + sg;
        if (adaptive) g_a0[k] = decay * r->da[k] - strength * sg;
    }
}

/* A row's forward again (snn_memory_forward's steps), keeping each step's membranes, thresholds and events. */
static void memory_trace_forward(memory_trace *r, memory_layer *l, const float *restrict ff, int64_t ff_stride,
                                 const float *restrict vt, const float *restrict zeros, int adaptive, int64_t t,
                                 int64_t n, float beta, float thr, float decay, float om, float strength) {
    int64_t n_prev;
    const event_t *prev = trace_prev(r, t, n, &n_prev);
    r->nev[t] = memory_step_events(l->u, l->s, adaptive ? l->a : NULL, l->th, ff + t * ff_stride, l->rec, vt, zeros,
                                   prev, n_prev, n, beta, thr, decay, om, strength, r->ev + t * (n + EVENT_SLACK));
    memcpy(r->mem + t * n, l->u, (size_t)n * sizeof(float));
    if (adaptive) memcpy(r->th + t * n, l->th, (size_t)n * sizeof(float));
}

void snn_memory_backward(const float *restrict c1, const float *restrict m1, const float *restrict m2,
                         const float *restrict a1, const float *restrict a2, const float *restrict v1,
                         const float *restrict v1t, const float *restrict v2, const float *restrict v2t,
                         const float *restrict g_out, const float *restrict g_m1, const float *restrict g_m2,
                         const float *restrict g_a1, const float *restrict g_a2, int64_t B, int64_t N1, int64_t N2,
                         int64_t H, int64_t T, const float *restrict w2, const float *restrict w2t,
                         const float *restrict b2, const float *restrict wh, float beta, float thr, float decay,
                         float om, float strength, float slope, float *restrict g_c1, float *restrict gw2t,
                         float *restrict gb2, float *restrict gwht, float *restrict gbh, float *restrict gv1t,
                         float *restrict gv2t, float *restrict g_m1_0, float *restrict g_m2_0,
                         float *restrict g_mh_0, float *restrict g_a1_0, float *restrict g_a2_0, int nthreads) {
    const int adaptive = a1 != NULL, recurrent = v1 != NULL;
    const int64_t nblocks = grad_blocks(B), per = (B + nblocks - 1) / nblocks;
    const int64_t PW = N1 * N2 + N2 + N2 * H + H, P = PW + (recurrent ? N1 * N1 + N2 * N2 : 0);
    if (nthreads > nblocks) nthreads = (int)nblocks;
    float *partials = (float *)malloc((size_t)(nblocks * P) * sizeof(float));
#pragma omp parallel num_threads(nthreads)
    {
    memory_layer l1 = memory_layer_alloc(N1), l2 = memory_layer_alloc(N2);
    memory_trace r1 = memory_trace_alloc(N1, T), r2 = memory_trace_alloc(N2, T);
    float *restrict zeros = (float *)calloc((size_t)(N1 > N2 ? N1 : N2), sizeof(float));
    float *restrict i2 = (float *)malloc((size_t)(T * N2) * sizeof(float));
    float *restrict gch = (float *)malloc((size_t)(T * H) * sizeof(float));
    float *restrict gs2 = (float *)malloc((size_t)(T * N2) * sizeof(float));
    float *restrict gs1 = (float *)malloc((size_t)(T * N1) * sizeof(float));
#pragma omp for schedule(static)
    for (int64_t blk = 0; blk < nblocks; ++blk) {
        float *restrict pw2t = partials + blk * P, *restrict pb2 = pw2t + N1 * N2;
        float *restrict pwht = pb2 + N2, *restrict pbh = pwht + N2 * H;
        float *restrict pv1t = partials + blk * P + PW, *restrict pv2t = pv1t + N1 * N1;
        memset(pw2t, 0, (size_t)P * sizeof(float));
        for (int64_t b = blk * per; b < min64(B, (blk + 1) * per); ++b) {
            const float *u10 = m1 + b * N1, *u20 = m2 + b * N2;
            const float *a10 = adaptive ? a1 + b * N1 : NULL, *a20 = adaptive ? a2 + b * N2 : NULL;
            start_memory_row(l1.u, l1.s, l1.a, l1.th, u10, a10, N1, thr, strength);
            start_memory_row(l2.u, l2.s, l2.a, l2.th, u20, a20, N2, thr, strength);
            r1.nev0 = spike_events(l1.s, N1, r1.ev0);
            r2.nev0 = spike_events(l2.s, N2, r2.ev0);
            for (int64_t t = 0; t < T; ++t) {
                memory_trace_forward(&r1, &l1, c1 + b * N1, 0, v1t, zeros, adaptive, t, N1, beta, thr, decay, om, strength);
                synaptic_events(i2 + t * N2, b2, w2t, r1.ev + t * (N1 + EVENT_SLACK), r1.nev[t], N2);
                memory_trace_forward(&r2, &l2, i2, N2, v2t, zeros, adaptive, t, N2, beta, thr, decay, om, strength);
            }
            /* heads: each step's current gradient, the head weights' gradient, the initial head membranes' */
            for (int64_t h = 0; h < H; ++h) gch[(T - 1) * H + h] = g_out[b * H + h];
            for (int64_t t = T - 2; t >= 0; --t)
                for (int64_t h = 0; h < H; ++h) gch[t * H + h] = beta * gch[(t + 1) * H + h];
            for (int64_t h = 0; h < H; ++h) g_mh_0[b * H + h] = beta * gch[h];
            for (int64_t t = 0; t < T; ++t) {
                spike_gradient(pwht, pbh, gch + t * H, r2.ev + t * (N2 + EVENT_SLACK), r2.nev[t], H);
                float *restrict g = gs2 + t * N2;
                for (int64_t k = 0; k < N2; ++k) g[k] = 0.0f;
                for (int64_t h = 0; h < H; ++h)
                    for (int64_t k = 0; k < N2; ++k) g[k] += gch[t * H + h] * wh[h * N2 + k];
            }
            memory_layer_backward(&r2, gs2, v2, u20, a20, adaptive, T, N2, beta, thr, decay, om, strength, slope,
                                  g_m2 + b * N2, adaptive ? g_a2 + b * N2 : NULL, pv2t, g_m2_0 + b * N2,
                                  adaptive ? g_a2_0 + b * N2 : NULL);
            for (int64_t t = 0; t < T; ++t)
                spike_gradient(pw2t, pb2, r2.gi + t * N2, r1.ev + t * (N1 + EVENT_SLACK), r1.nev[t], N2);
            gemm_steps(r2.gi, N2, w2, T, N2, N1, gs1);
            memory_layer_backward(&r1, gs1, v1, u10, a10, adaptive, T, N1, beta, thr, decay, om, strength, slope,
                                  g_m1 + b * N1, adaptive ? g_a1 + b * N1 : NULL, pv1t, g_m1_0 + b * N1,
                                  adaptive ? g_a1_0 + b * N1 : NULL);
            float *restrict gc = g_c1 + b * N1; /* a constant current: the sum over steps */
            for (int64_t k = 0; k < N1; ++k) gc[k] = 0.0f;
            for (int64_t t = T - 1; t >= 0; --t)
                for (int64_t k = 0; k < N1; ++k) gc[k] += r1.gi[t * N1 + k];
        }
    }
    memory_layer_free(&l1); memory_layer_free(&l2); memory_trace_free(&r1); memory_trace_free(&r2);
    free(zeros); free(i2); free(gch); free(gs2); free(gs1);
    }
    /* the blocks' sums in block order, each element on its own (any thread count: the same bits) */
#pragma omp parallel for num_threads(nthreads) schedule(static)
    for (int64_t e = 0; e < P; ++e) {
        float sum = partials[e];
        for (int64_t blk = 1; blk < nblocks; ++blk) sum += partials[blk * P + e];
        if (e < N1 * N2) gw2t[e] = sum;
        else if (e < N1 * N2 + N2) gb2[e - N1 * N2] = sum;
        else if (e < N1 * N2 + N2 + N2 * H) gwht[e - N1 * N2 - N2] = sum;
        else if (e < PW) gbh[e - N1 * N2 - N2 - N2 * H] = sum;
        else if (e < PW + N1 * N1) gv1t[e - PW] = sum;
        else gv2t[e - PW - N1 * N1] = sum;
    }
    free(partials);
}
