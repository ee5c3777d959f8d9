/* numpy's SeedSequence + PCG64 in C (see hs_rng.h). */
#include "hs_rng.h"

/* SeedSequence constants (numpy/random/bit_generator.pyx) */
#define HS_SS_POOL 4
#define HS_SS_INIT_A 0x43b0d7e5u
#define HS_SS_MULT_A 0x931e8875u
#define HS_SS_INIT_B 0x8b51f9ddu
#define HS_SS_MULT_B 0x58f38dedu
#define HS_SS_MIX_L 0xca01f9ddu
#define HS_SS_MIX_R 0x4973f715u
#define HS_SS_XSHIFT 16

/* PCG_DEFAULT_MULTIPLIER_128 */
#define HS_PCG_MULT_HI 0x2360ED051FC65DA4ull
#define HS_PCG_MULT_LO 0x4385DF649FCCF645ull

/* hashmix: value ^= h; h *= MULT_A; value *= h; value ^= value >> XSHIFT */
static uint32_t hashmix(uint32_t value, uint32_t *hash_const)
{
    value ^= *hash_const;
    *hash_const *= HS_SS_MULT_A;
    value *= *hash_const;
    value ^= value >> HS_SS_XSHIFT;
    return value;
}

static uint32_t mix(uint32_t x, uint32_t y)
{
    uint32_t result = HS_SS_MIX_L * x - HS_SS_MIX_R * y;
    result ^= result >> HS_SS_XSHIFT;
    return result;
}

void hs_seedseq_generate(unsigned long long seed, uint32_t *out, int n_words)
{
    /* the entropy: the seed's 32-bit words, least significant first ([0] for 0) */
    uint32_t entropy[2];
    int n_entropy = 0, i, j;
    uint32_t pool[HS_SS_POOL];
    uint32_t hash_const = HS_SS_INIT_A;
    unsigned long long s = seed;
    do {
        entropy[n_entropy++] = (uint32_t)(s & 0xFFFFFFFFull);
        s >>= 32;
    } while (s > 0 && n_entropy < 2);

    /* mix_entropy: hash the words into the pool, then mix every word into every other */
    for (i = 0; i < HS_SS_POOL; i++)
        pool[i] = hashmix(i < n_entropy ? entropy[i] : 0u, &hash_const);
    for (i = 0; i < HS_SS_POOL; i++)
        for (j = 0; j < HS_SS_POOL; j++)
            if (i != j)
                pool[j] = mix(pool[j], hashmix(pool[i], &hash_const));
    /* (at most two entropy words: none is left beyond the pool size) */

    /* generate_state: cycle through the pool, hashing with a second constant */
    hash_const = HS_SS_INIT_B;
    for (i = 0; i < n_words; i++) {
        uint32_t v = pool[i % HS_SS_POOL];
        v ^= hash_const;
        hash_const *= HS_SS_MULT_B;
        v *= hash_const;
        v ^= v >> HS_SS_XSHIFT;
        out[i] = v;
    }
}

/* 128-bit LCG step: state = state * MULT + inc (mod 2^128). */
static void lcg_step(hs_pcg64 *g)
{
#if defined(__SIZEOF_INT128__) && !defined(HS_RNG_NO_INT128)
    __extension__ typedef unsigned __int128 u128;
    u128 st = ((u128)g->state_hi << 64) | g->state_lo;
    u128 mult = ((u128)HS_PCG_MULT_HI << 64) | HS_PCG_MULT_LO;
    u128 inc = ((u128)g->inc_hi << 64) | g->inc_lo;
    st = st * mult + inc;
    g->state_hi = (uint64_t)(st >> 64);
    g->state_lo = (uint64_t)st;
#else
    /* portable: low x low gives 128 bits from 32-bit halves, the cross terms only their low 64 */
    uint64_t a = g->state_lo, b = HS_PCG_MULT_LO;
    uint64_t a0 = a & 0xFFFFFFFFull, a1 = a >> 32, b0 = b & 0xFFFFFFFFull, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xFFFFFFFFull) + (p10 & 0xFFFFFFFFull);
    uint64_t lo = (p00 & 0xFFFFFFFFull) | (mid << 32);
    uint64_t hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    hi += g->state_hi * HS_PCG_MULT_LO + g->state_lo * HS_PCG_MULT_HI;
    /* + inc, with the carry of the low half */
    lo += g->inc_lo;
    hi += g->inc_hi + (lo < g->inc_lo ? 1u : 0u);
    g->state_hi = hi;
    g->state_lo = lo;
#endif
}

void hs_pcg64_seed(hs_pcg64 *g, unsigned long long seed)
{
    /* generate_state(4, uint64): little-endian pairs of 32-bit words */
    uint32_t w[8];
    uint64_t v[4];
    int i;
    hs_seedseq_generate(seed, w, 8);
    for (i = 0; i < 4; i++)
        v[i] = (uint64_t)w[2 * i] | ((uint64_t)w[2 * i + 1] << 32);
    /* pcg64_set_seed: initstate = (v0, v1), initseq = (v2, v3), high half first;
       pcg_setseq_128_srandom_r: state = 0, inc = initseq << 1 | 1, step, state += initstate, step */
    g->state_hi = 0;
    g->state_lo = 0;
    g->inc_hi = (v[2] << 1) | (v[3] >> 63);
    g->inc_lo = (v[3] << 1) | 1u;
    lcg_step(g);
    g->state_lo += v[1];
    g->state_hi += v[0] + (g->state_lo < v[1] ? 1u : 0u);
    lcg_step(g);
}

uint64_t hs_pcg64_next64(hs_pcg64 *g)
{
    /* XSL-RR: rotate (high ^ low) right by the top six bits of the new state */
    uint64_t x;
    unsigned rot;
    lcg_step(g);
    x = g->state_hi ^ g->state_lo;
    rot = (unsigned)(g->state_hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

double hs_pcg64_double(hs_pcg64 *g)
{
    return (double)(hs_pcg64_next64(g) >> 11) * (1.0 / 9007199254740992.0);
}

double hs_pcg64_uniform(hs_pcg64 *g, double low, double high)
{
    double range = high - low;
    return low + range * hs_pcg64_double(g);
}
