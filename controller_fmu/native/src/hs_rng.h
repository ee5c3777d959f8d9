/* numpy's default generator in C: SeedSequence + PCG64 (XSL-RR) + random().
 *
 * np.random.default_rng(seed) for an integer seed is PCG64(SeedSequence(seed)):
 * the seed's 32-bit words are hashed into a pool of four words, the pool is
 * expanded into four 64-bit words (the 128-bit LCG's initial state and
 * increment), and each double is the top 53 bits of one 64-bit output times
 * 2^-53.  These functions give the same bits as numpy for every seed in
 * [0, 2^64 - 1], so that the native controller draws the same initial
 * network weights as the Python core.
 *
 * References: M. E. O'Neill, "PCG: A family of simple fast space-efficient
 * statistically good algorithms for random number generation", 2014;
 * numpy/random/bit_generator.pyx (SeedSequence), numpy/random/src/pcg64/pcg64.h.
 *
 * C99, no global state, no heap.
 */
#ifndef HS_RNG_H
#define HS_RNG_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The 128-bit state and increment of the LCG, as two 64-bit halves each. */
typedef struct {
    uint64_t state_hi, state_lo;
    uint64_t inc_hi, inc_lo;
} hs_pcg64;

/* SeedSequence(seed).generate_state(n_words, uint32) into out[0 .. n_words-1]. */
void hs_seedseq_generate(unsigned long long seed, uint32_t *out, int n_words);

/* PCG64(SeedSequence(seed)): the generator numpy.random.default_rng(seed) holds. */
void hs_pcg64_seed(hs_pcg64 *g, unsigned long long seed);

/* The next 64-bit output (advance the LCG, then the XSL-RR output function). */
uint64_t hs_pcg64_next64(hs_pcg64 *g);

/* Generator.random(): a double in [0, 1) from the top 53 bits of next64. */
double hs_pcg64_double(hs_pcg64 *g);

/* Generator.uniform(low, high): low + (high - low) * random(). */
double hs_pcg64_uniform(hs_pcg64 *g, double low, double high);

#ifdef __cplusplus
}
#endif

#endif
