/* numpy's default_rng(seed) streams in C99: SeedSequence → PCG64 → doubles, uniforms and
 * standard normals, equal bit for bit to numpy 2.4.6 (docs/interfaces.md §4: same seeds, same
 * run in every host; docs/toolchain.md §11).
 *
 * The plant's sensor noise draws rng.standard_normal(out=block) from default_rng(seed),
 * its misalignment default_rng(misalignment_seed).uniform(-m, m, (6, 6)) (docs/model.md §4,
 * plant_model/sensors.py): s6d_rng_fill_normal and s6d_rng_uniform reproduce both.
 *
 * Bit-for-bit needs IEEE double arithmetic without excess precision (FLT_EVAL_METHOD 0:
 * SSE2 on x86; on i386 compile with -msse2 -mfpmath=sse), no fused multiply-add
 * (-ffp-contract=off) and the libm numpy uses for exp and log1p (glibc on Linux; they are
 * called by 1.5 % and 0.03 % of the normal draws).
 */
#ifndef S6D_RNG_H
#define S6D_RNG_H

#include <stdint.h>

#include "s6d_common.h"

/* The whole generator state: numpy's PCG64 128-bit LCG state and increment as two 64-bit
 * halves, i.e. bit_generator.state["state"] = state_hi·2⁶⁴ + state_lo, ["inc"] likewise
 * (numpy's has_uint32 / uinteger serve only 32-bit draws, which this module never makes:
 * they stay 0). Plain uint64 data: an FMU state stores it as one U64 field of 4 words. */
typedef struct {
    uint64_t state_hi, state_lo;
    uint64_t inc_hi, inc_lo; /* odd */
} s6d_pcg64;

enum { S6D_RNG_NFIELDS = 1, S6D_RNG_WORDS = 4 };

/* The most attempts of each rejection loop of a standard normal (s6d_rng.c): a draw costs
 * at most 4 · S6D_RNG_NORMAL_TRIES raw outputs, S6D_RNG_NORMAL_TRIES exp and
 * 2 · S6D_RNG_NORMAL_TRIES log1p (docs/worst-case.md §3). */
#define S6D_RNG_NORMAL_TRIES 16

/* np.random.SeedSequence(entropy) with entropy a uint32 array of n_words words (entropy
 * may be NULL when n_words is 0), then PCG64 seeded from generate_state(4, uint64). */
S6D_API void s6d_rng_seed_words(s6d_pcg64 *g, const uint32_t *entropy, size_t n_words);

/* == np.random.default_rng(seed), for any 0 <= seed < 2**64. */
S6D_API void s6d_rng_seed(s6d_pcg64 *g, uint64_t seed);

/* Next raw 64-bit output (PCG64 XSL-RR): bit_generator.random_raw(). */
S6D_API uint64_t s6d_rng_next64(s6d_pcg64 *g);

/* Uniform on [0, 1) with 53 random bits: rng.random(). */
S6D_API double s6d_rng_double(s6d_pcg64 *g);

/* lo + (hi - lo)·u: rng.uniform(lo, hi), for the arguments s6d_rng_uniform_check accepts
 * (numpy raises for the others; here they give an unspecified value). */
S6D_API double s6d_rng_uniform(s6d_pcg64 *g, double lo, double hi);

/* S6D_OK if numpy's rng.uniform(lo, hi) accepts the bounds: hi - lo finite and >= 0;
 * otherwise S6D_ERROR and a message naming the range into err (which may be NULL). */
S6D_API int s6d_rng_uniform_check(double lo, double hi, s6d_error *err);

/* One standard normal: rng.standard_normal() (numpy's 256-layer ziggurat). */
S6D_API double s6d_rng_standard_normal(s6d_pcg64 *g);

/* out[0 … n-1] = n sequential standard normals: rng.standard_normal(out=out). */
S6D_API void s6d_rng_fill_normal(s6d_pcg64 *g, double *out, size_t n);

/* Writes the generator's state as S6D_RNG_NFIELDS field(s) into out (one S6D_U64 field
 * of S6D_RNG_WORDS words: state_hi, state_lo, inc_hi, inc_lo, named `name`, which must
 * outlive the fields); returns the number written. */
S6D_API size_t s6d_rng_fields(s6d_pcg64 *g, const char *name, s6d_field *out);

#endif /* S6D_RNG_H */
