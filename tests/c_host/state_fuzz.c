/* Mutates a valid FMU state N times and reads each mutant as the glue does (run under valgrind).
 *
 * usage: state_fuzz GOOD.bin GUID N
 * Each mutant: flipped bits, a cut, a spliced copy of a stretch, random bytes over a
 * field — with the CRC left as it is or recomputed (so the parser's inner checks run).
 * Every mutant is parsed with s6d_state_parse; an accepted one has every item of every
 * record read. Prints "mutations: N accepted: A" and exits 0.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_state.h"

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;

static uint64_t next(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

static size_t mutate(const unsigned char *good, size_t n, unsigned char *out, size_t cap)
{
    size_t len = n;
    memcpy(out, good, n);
    switch (next() % 4) {
    case 0: /* flip bits */
        for (int k = 0, m = 1 + (int)(next() % 8); k < m; ++k) {
            out[next() % len] ^= (unsigned char)(1u << (next() % 8));
        }
        break;
    case 1: /* cut */
        len = next() % n;
        break;
    case 2: { /* splice a stretch elsewhere, possibly growing */
        size_t from = next() % n, to = next() % n, k = 1 + next() % 64;
        for (size_t i = 0; i < k && to + i < cap && from + i < n; ++i) {
            out[to + i] = good[from + i];
        }
        len = (to + k < cap && to + k > n) ? to + k : n;
        break;
    }
    default: /* random bytes over a stretch (often a length or a count) */
        for (size_t i = 0, at = next() % n, k = 1 + next() % 9; i < k && at + i < len; ++i) {
            out[at + i] = (unsigned char)next();
        }
    }
    if (len >= 4 && next() % 2) { /* recompute the CRC: the inner checks must hold by themselves */
        uint32_t crc = s6d_crc32(out, len - 4);
        for (int i = 0; i < 4; ++i) {
            out[len - 4 + i] = (unsigned char)(crc >> (8 * i));
        }
    }
    return len;
}

static double touch(const s6d_state_records *r)
{
    double sum = 0;
    for (size_t i = 0; i < r->count; ++i) {
        const s6d_record *rec = &r->rec[i];
        size_t item = s6d_rec_item_size(rec->type);
        for (size_t k = 0; k < rec->nbytes / item; ++k) {
            sum += rec->type == S6D_REC_F64 ? s6d_record_f64(rec, k) : (double)rec->data[k * item];
        }
    }
    return sum;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: state_fuzz GOOD.bin GUID N\n");
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    static unsigned char good[1 << 20], buf[(1 << 20) + 128];
    size_t n = f ? fread(good, 1, sizeof good, f) : 0;
    if (f) {
        fclose(f);
    }
    s6d_state_records *records = malloc(sizeof *records);
    s6d_state_header h;
    char why[512];
    if (n == 0 || records == NULL || s6d_state_parse(good, n, argv[2], &h, records, why, sizeof why) != 0) {
        fprintf(stderr, "the good state does not parse\n");
        return 2;
    }
    long count = atol(argv[3]), accepted = 0;
    double sink = 0;
    for (long i = 0; i < count; ++i) {
        size_t len = mutate(good, n, buf, sizeof buf);
        unsigned char *exact = malloc(len ? len : 1); /* exactly len bytes: valgrind sees any overread */
        memcpy(exact, buf, len);
        if (s6d_state_parse(exact, len, argv[2], &h, records, why, sizeof why) == 0) {
            accepted += 1;
            sink += touch(records);
        }
        free(exact);
    }
    free(records);
    printf("mutations: %ld accepted: %ld (%g)\n", count, accepted, sink > 0 ? 1.0 : 0.0);
    return 0;
}
