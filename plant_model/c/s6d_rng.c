/* numpy's default_rng(seed) streams in C99 (see s6d_rng.h; docs/toolchain.md §11). 128-bit arithmetic on two uint64 halves. */
#include "s6d_rng.h"

#include <float.h>
#include <math.h>
#include <stdio.h>

#include "s6d_ziggurat.h"

#if !defined(FLT_EVAL_METHOD) || FLT_EVAL_METHOD != 0
#error "s6d_rng needs double arithmetic without excess precision (x86: -msse2 -mfpmath=sse)"
#endif

/* The state is exactly 4 contiguous uint64 (members are in order; no padding). */
typedef char s6d_rng_layout_check[sizeof(s6d_pcg64) == S6D_RNG_WORDS * sizeof(uint64_t) ? 1 : -1];

/* ---------------------------------------------------------------- SeedSequence
 * numpy.random.SeedSequence with pool_size 4 (numpy's bit_generator.pyx): uint32 words,
 * arithmetic modulo 2³². */
#define SS_POOL 4
#define SS_INIT_A 0x43b0d7e5u
#define SS_MULT_A 0x931e8875u
#define SS_INIT_B 0x8b51f9ddu
#define SS_MULT_B 0x58f38dedu
#define SS_MIX_MULT_L 0xca01f9ddu
#define SS_MIX_MULT_R 0x4973f715u
#define SS_XSHIFT 16

static uint32_t mul32(uint32_t a, uint32_t b) /* a·b mod 2³² whatever the width of int */
{
    return (uint32_t)((uint64_t)a * b);
}

static uint32_t ss_hashmix(uint32_t value, uint32_t *hash_const)
{
    value ^= *hash_const;
    *hash_const = mul32(*hash_const, SS_MULT_A);
    value = mul32(value, *hash_const);
    return value ^ (value >> SS_XSHIFT);
}

static uint32_t ss_mix(uint32_t x, uint32_t y)
{
    uint32_t result = mul32(SS_MIX_MULT_L, x) - mul32(SS_MIX_MULT_R, y);
    return result ^ (result >> SS_XSHIFT);
}

/* SeedSequence.mix_entropy: the pool from the entropy words. */
static void ss_mix_entropy(uint32_t pool[SS_POOL], const uint32_t *entropy, size_t n)
{
    uint32_t hc = SS_INIT_A;
    size_t i, j;
    for (i = 0; i < SS_POOL; ++i)
        pool[i] = ss_hashmix(i < n ? entropy[i] : 0u, &hc);
    for (i = 0; i < SS_POOL; ++i)
        for (j = 0; j < SS_POOL; ++j)
            if (i != j)
                pool[j] = ss_mix(pool[j], ss_hashmix(pool[i], &hc));
    for (i = SS_POOL; i < n; ++i)
        for (j = 0; j < SS_POOL; ++j)
            pool[j] = ss_mix(pool[j], ss_hashmix(entropy[i], &hc));
}

/* SeedSequence.generate_state(n64, uint64): 2·n64 uint32 words, paired little-endian. */
static void ss_generate_state(const uint32_t pool[SS_POOL], uint64_t *out, size_t n64)
{
    uint32_t hc = SS_INIT_B;
    size_t k;
    for (k = 0; k < 2 * n64; ++k) {
        uint32_t v = pool[k % SS_POOL] ^ hc;
        hc = mul32(hc, SS_MULT_B);
        v = mul32(v, hc);
        v ^= v >> SS_XSHIFT;
        if (k % 2 == 0)
            out[k / 2] = v;
        else
            out[k / 2] |= (uint64_t)v << 32;
    }
}

/* ---------------------------------------------------------------- PCG64 (XSL-RR)
 * state ← state·M + inc (mod 2¹²⁸), M = PCG_DEFAULT_MULTIPLIER_128. */
#define PCG_MULT_HI UINT64_C(2549297995355413924)
#define PCG_MULT_LO UINT64_C(4865540595714422341)

/* The high 64 bits of the 128-bit product a·b, from 32-bit limbs. */
static uint64_t mulhi64(uint64_t a, uint64_t b)
{
    const uint64_t m32 = UINT64_C(0xffffffff);
    uint64_t a0 = a & m32, a1 = a >> 32, b0 = b & m32, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & m32) + (p10 & m32);
    return p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

static void pcg_step(s6d_pcg64 *g)
{
    uint64_t hi = mulhi64(g->state_lo, PCG_MULT_LO) + g->state_hi * PCG_MULT_LO + g->state_lo * PCG_MULT_HI;
    uint64_t lo = g->state_lo * PCG_MULT_LO;
    g->state_lo = lo + g->inc_lo;
    g->state_hi = hi + g->inc_hi + (g->state_lo < lo);
}

/* pcg_setseq_128_srandom_r: state 0, inc = 2·seq + 1, step, state += init, step. */
static void pcg_set_seed(s6d_pcg64 *g, const uint64_t words[S6D_RNG_WORDS])
{
    uint64_t lo;
    g->inc_hi = (words[2] << 1) | (words[3] >> 63);
    g->inc_lo = (words[3] << 1) | 1u;
    g->state_hi = 0;
    g->state_lo = 0;
    pcg_step(g);
    lo = g->state_lo;
    g->state_lo = lo + words[1];
    g->state_hi += words[0] + (g->state_lo < lo);
    pcg_step(g);
}

S6D_API void s6d_rng_seed_words(s6d_pcg64 *g, const uint32_t *entropy, size_t n_words)
{
    uint32_t pool[SS_POOL];
    uint64_t words[S6D_RNG_WORDS]; /* state hi, state lo, seq hi, seq lo */
    ss_mix_entropy(pool, entropy, n_words);
    ss_generate_state(pool, words, S6D_RNG_WORDS);
    pcg_set_seed(g, words);
}

/* SeedSequence(int): the integer's 32-bit words, least significant first ([0] for 0). */
S6D_API void s6d_rng_seed(s6d_pcg64 *g, uint64_t seed)
{
    uint32_t w[2];
    w[0] = (uint32_t)(seed & UINT64_C(0xffffffff));
    w[1] = (uint32_t)(seed >> 32);
    s6d_rng_seed_words(g, w, w[1] != 0 ? 2 : 1);
}

S6D_API uint64_t s6d_rng_next64(s6d_pcg64 *g)
{
    uint64_t v;
    unsigned rot;
    pcg_step(g);
    v = g->state_hi ^ g->state_lo;
    rot = (unsigned)(g->state_hi >> 58);
    return (v >> rot) | (v << ((64u - rot) & 63u));
}

S6D_API double s6d_rng_double(s6d_pcg64 *g)
{
    return (double)(s6d_rng_next64(g) >> 11) * (1.0 / 9007199254740992.0);
}

S6D_API double s6d_rng_uniform(s6d_pcg64 *g, double lo, double hi)
{
    double range = hi - lo;
    return lo + range * s6d_rng_double(g);
}

S6D_API int s6d_rng_uniform_check(double lo, double hi, s6d_error *err)
{
    double range = hi - lo;
    if (isfinite(range) && range >= 0.0)
        return S6D_OK;
    if (err != NULL)
        snprintf(err->msg, sizeof err->msg, "uniform range hi - lo = %.17g (lo = %.17g, hi = %.17g): "
                 "must be finite and >= 0", range, lo, hi);
    return S6D_ERROR;
}

/* ---------------------------------------------------------------- standard normal
 * numpy's random_standard_normal: 8 bits layer, 1 bit sign, 52 bits magnitude per draw;
 * the rectangle (99.2 %), else the wedge against exp, or (layer 0) the tail beyond r by
 * Marsaglia's exponential method with log1p(−U) (numpy's 1 − U variant).
 *
 * Both rejection loops stop after S6D_RNG_NORMAL_TRIES attempts (docs/worst-case.md §3):
 * every attempt is accepted with probability > 0.9, so numpy's stream is kept unless
 * S6D_RNG_NORMAL_TRIES attempts in a row are rejected (probability < 1e-16 per draw);
 * then the last candidate is returned, where numpy would draw again. */
static double normal_tail(s6d_pcg64 *g, uint64_t rabs)
{
    double xx = 0.0;
    int k;
    for (k = 0; k < S6D_RNG_NORMAL_TRIES; ++k) {
        double yy;
        xx = -S6D_ZIG_INV_R * log1p(-s6d_rng_double(g));
        yy = -log1p(-s6d_rng_double(g));
        if (yy + yy > xx * xx)
            break;
    }
    return ((rabs >> 8) & 1u) ? -(S6D_ZIG_R + xx) : S6D_ZIG_R + xx;
}

static double normal_draw(s6d_pcg64 *g)
{
    double x = 0.0;
    int k;
    for (k = 0; k < S6D_RNG_NORMAL_TRIES; ++k) {
        uint64_t r = s6d_rng_next64(g);
        unsigned idx = (unsigned)(r & 0xffu);
        uint64_t rabs = (r >> 9) & UINT64_C(0x000fffffffffffff);
        x = (double)rabs * s6d_zig_wi[idx];
        if ((r >> 8) & 1u)
            x = -x;
        if (rabs < s6d_zig_ki[idx])
            return x;
        if (idx == 0)
            return normal_tail(g, rabs);
        if ((s6d_zig_fi[idx - 1] - s6d_zig_fi[idx]) * s6d_rng_double(g) + s6d_zig_fi[idx] < exp(-0.5 * x * x))
            return x;
    }
    return x; /* past the bound: the last candidate */
}

S6D_API double s6d_rng_standard_normal(s6d_pcg64 *g)
{
    return normal_draw(g);
}

S6D_API void s6d_rng_fill_normal(s6d_pcg64 *g, double *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        out[i] = normal_draw(g);
}

S6D_API size_t s6d_rng_fields(s6d_pcg64 *g, const char *name, s6d_field *out)
{
    out[0].name = name;
    out[0].type = S6D_U64;
    out[0].count = S6D_RNG_WORDS;
    out[0].data = g;
    return S6D_RNG_NFIELDS;
}
