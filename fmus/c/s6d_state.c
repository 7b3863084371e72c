/* The FMU-state container: writer and checked reader (layout in s6d_state.h). */
#include "s6d_state.h"

#include "s6d_mem.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

S6D_API size_t s6d_rec_item_size(s6d_rec_type type)
{
    switch (type) {
    case S6D_REC_F64:
    case S6D_REC_I64:
    case S6D_REC_U64:
        return 8;
    case S6D_REC_U8:
    case S6D_REC_TEXT:
        return 1;
    }
    return 0;
}

S6D_API uint32_t s6d_crc32(const unsigned char *p, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= p[i];
        for (int k = 0; k < 8; ++k) {
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
        }
    }
    return crc ^ 0xFFFFFFFFu;
}

/* --- little-endian scalars ------------------------------------------------------------ */

static uint64_t state_get_le(const unsigned char *p, unsigned nbytes)
{
    uint64_t v = 0;
    for (unsigned i = 0; i < nbytes; ++i) {
        v |= (uint64_t)p[i] << (8 * i);
    }
    return v;
}

static void state_put_le(unsigned char *p, uint64_t v, unsigned nbytes)
{
    for (unsigned i = 0; i < nbytes; ++i) {
        p[i] = (unsigned char)(v >> (8 * i));
    }
}

static uint64_t state_f64_bits(double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    return u;
}

static double state_bits_f64(uint64_t u)
{
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

/* --- writer --------------------------------------------------------------------------- */

static unsigned char *state_reserve(s6d_state_writer *w, size_t n)
{
    if (w->failed || n > S6D_STATE_MAX_BYTES - w->len) {
        w->failed = 1;
        return NULL;
    }
    if (w->len + n > w->cap) {
        size_t cap = w->cap ? w->cap : 1024;
        while (cap < w->len + n) {
            cap *= 2;
        }
        unsigned char *b = s6d_mem_realloc(w->buf, cap);
        if (b == NULL) {
            w->failed = 1;
            return NULL;
        }
        w->buf = b;
        w->cap = cap;
    }
    unsigned char *p = w->buf + w->len;
    w->len += n;
    return p;
}

static void state_put_u(s6d_state_writer *w, uint64_t v, unsigned nbytes)
{
    unsigned char *p = state_reserve(w, nbytes);
    if (p != NULL) {
        state_put_le(p, v, nbytes);
    }
}

S6D_API int s6d_state_begin(s6d_state_writer *w, const s6d_state_header *h)
{
    memset(w, 0, sizeof *w);
    size_t g = strlen(h->guid);
    if (g == 0 || g > S6D_STATE_MAX_GUID) {
        w->failed = 1;
        return -1;
    }
    unsigned char *m = state_reserve(w, 8);
    if (m != NULL) {
        memcpy(m, S6D_STATE_MAGIC, 8);
    }
    state_put_u(w, S6D_STATE_VERSION, 4);
    state_put_u(w, g, 4);
    unsigned char *gp = state_reserve(w, g);
    if (gp != NULL) {
        memcpy(gp, h->guid, g);
    }
    state_put_u(w, state_f64_bits(h->time), 8);
    state_put_u(w, h->mode, 4);
    w->count_at = w->len;
    state_put_u(w, 0, 4);
    return w->failed ? -1 : 0;
}

S6D_API int s6d_state_put(s6d_state_writer *w, const char *name, s6d_rec_type type, unsigned ndim, const uint64_t *dims,
                  const void *data)
{
    size_t nlen = strlen(name), item = s6d_rec_item_size(type);
    if (nlen == 0 || nlen > S6D_STATE_MAX_NAME || item == 0 || ndim > S6D_STATE_MAX_NDIM ||
        w->count >= S6D_STATE_MAX_RECORDS) {
        w->failed = 1;
        return -1;
    }
    uint64_t n = 1;
    for (unsigned i = 0; i < ndim; ++i) {
        if (dims[i] != 0 && n > S6D_STATE_MAX_BYTES / dims[i]) {
            w->failed = 1;
            return -1;
        }
        n *= dims[i];
    }
    if (n > S6D_STATE_MAX_BYTES / item) {
        w->failed = 1;
        return -1;
    }
    state_put_u(w, nlen, 2);
    unsigned char *np = state_reserve(w, nlen);
    if (np != NULL) {
        memcpy(np, name, nlen);
    }
    state_put_u(w, (uint64_t)type, 1);
    state_put_u(w, ndim, 1);
    for (unsigned i = 0; i < ndim; ++i) {
        state_put_u(w, dims[i], 8);
    }
    state_put_u(w, n * item, 8);
    unsigned char *dp = state_reserve(w, (size_t)(n * item));
    if (dp != NULL) {
        const unsigned char *src = data;
        if (item == 8) {
            for (uint64_t i = 0; i < n; ++i) { /* host order → little-endian */
                uint64_t v;
                memcpy(&v, src + 8 * i, 8);
                state_put_le(dp + 8 * i, v, 8);
            }
        } else if (n > 0) {
            memcpy(dp, src, (size_t)n);
        }
    }
    w->count += 1;
    return w->failed ? -1 : 0;
}

S6D_API int s6d_state_end(s6d_state_writer *w)
{
    if (w->failed) {
        return -1;
    }
    state_put_le(w->buf + w->count_at, w->count, 4);
    uint32_t crc = s6d_crc32(w->buf, w->len);
    state_put_u(w, crc, 4);
    return w->failed ? -1 : 0;
}

S6D_API void s6d_state_writer_free(s6d_state_writer *w)
{
    s6d_mem_free(w->buf);
    memset(w, 0, sizeof *w);
}

/* --- reader --------------------------------------------------------------------------- */

typedef struct {
    const unsigned char *p;
    size_t left;
} cursor;

static int state_take(cursor *c, size_t n, const unsigned char **out)
{
    if (n > c->left) {
        return -1;
    }
    *out = c->p;
    c->p += n;
    c->left -= n;
    return 0;
}

static int state_take_u(cursor *c, unsigned nbytes, uint64_t *v)
{
    const unsigned char *p;
    if (state_take(c, nbytes, &p) != 0) {
        return -1;
    }
    *v = state_get_le(p, nbytes);
    return 0;
}

static int state_valid_name(const unsigned char *s, size_t n)
{
    for (size_t i = 0; i < n; ++i) {
        unsigned char ch = s[i];
        int ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '_' ||
                 ch == '.';
        if (!ok) {
            return 0;
        }
    }
    return 1;
}

static int state_parse_record(cursor *c, size_t index, s6d_record *r, char *why, size_t nwhy)
{
    uint64_t nlen, type, ndim, nbytes;
    const unsigned char *name;
    if (state_take_u(c, 2, &nlen) != 0 || nlen == 0 || nlen > S6D_STATE_MAX_NAME || state_take(c, (size_t)nlen, &name) != 0 ||
        !state_valid_name(name, (size_t)nlen)) {
        snprintf(why, nwhy, "record %zu: bad or truncated name", index);
        return -1;
    }
    if (state_take_u(c, 1, &type) != 0 || s6d_rec_item_size((s6d_rec_type)type) == 0 || state_take_u(c, 1, &ndim) != 0 ||
        ndim > S6D_STATE_MAX_NDIM) {
        snprintf(why, nwhy, "record %zu (%.*s): bad type or rank", index, (int)nlen, (const char *)name);
        return -1;
    }
    uint64_t items = 1, item = s6d_rec_item_size((s6d_rec_type)type);
    for (unsigned i = 0; i < ndim; ++i) {
        if (state_take_u(c, 8, &r->dims[i]) != 0) {
            snprintf(why, nwhy, "record %zu: truncated shape", index);
            return -1;
        }
        if (r->dims[i] != 0 && items > UINT64_MAX / r->dims[i]) {
            items = UINT64_MAX; /* overflows: more than the bytes left, refused below */
        } else {
            items *= r->dims[i];
        }
    }
    if (state_take_u(c, 8, &nbytes) != 0 || items > c->left / item || nbytes != items * item || nbytes > c->left) {
        snprintf(why, nwhy, "record %zu (%.*s): its length does not match its shape or the bytes left", index,
                 (int)nlen, (const char *)name);
        return -1;
    }
    state_take(c, (size_t)nbytes, &r->data);
    r->name = (const char *)name;
    r->name_len = (size_t)nlen;
    r->type = (s6d_rec_type)type;
    r->ndim = (unsigned)ndim;
    r->nbytes = (size_t)nbytes;
    return 0;
}

static int state_parse_header(cursor *c, const char *expected_guid, s6d_state_header *h, uint64_t *count, char *why,
                        size_t nwhy)
{
    const unsigned char *magic, *guid;
    uint64_t version, glen, tbits, mode;
    if (state_take(c, 8, &magic) != 0 || memcmp(magic, S6D_STATE_MAGIC, 8) != 0) {
        snprintf(why, nwhy, "not a stage6dof FMU state (no %s magic)", S6D_STATE_MAGIC);
        return -1;
    }
    if (state_take_u(c, 4, &version) != 0 || version != S6D_STATE_VERSION) {
        snprintf(why, nwhy, "state layout version %llu, this FMU reads version %u", (unsigned long long)version,
                 S6D_STATE_VERSION);
        return -1;
    }
    if (state_take_u(c, 4, &glen) != 0 || glen == 0 || glen > S6D_STATE_MAX_GUID || state_take(c, (size_t)glen, &guid) != 0) {
        snprintf(why, nwhy, "bad GUID field");
        return -1;
    }
    memcpy(h->guid, guid, (size_t)glen);
    h->guid[glen] = '\0';
    if (strlen(h->guid) != glen || strcmp(h->guid, expected_guid) != 0) {
        snprintf(why, nwhy, "a state of another FMU (GUID %.*s, this FMU is %s)", (int)glen, (const char *)guid,
                 expected_guid);
        return -1;
    }
    if (state_take_u(c, 8, &tbits) != 0 || !isfinite(state_bits_f64(tbits)) || state_take_u(c, 4, &mode) != 0 || mode < 1 ||
        mode > 5 || state_take_u(c, 4, count) != 0 || *count > S6D_STATE_MAX_RECORDS) {
        snprintf(why, nwhy, "bad time, mode or record count");
        return -1;
    }
    h->time = state_bits_f64(tbits);
    h->mode = (unsigned)mode;
    return 0;
}

S6D_API int s6d_state_parse(const unsigned char *bytes, size_t size, const char *expected_guid, s6d_state_header *h,
                    s6d_state_records *out, char *why, size_t nwhy)
{
    if (bytes == NULL || size < 8 + 4 + 4 + 1 + 8 + 4 + 4 + 4 || size > S6D_STATE_MAX_BYTES) {
        snprintf(why, nwhy, "a state of %zu bytes: not a stage6dof FMU state (too short or too long)", size);
        return -1;
    }
    if (memcmp(bytes, S6D_STATE_MAGIC, 8) == 0 && s6d_crc32(bytes, size - 4) != (uint32_t)state_get_le(bytes + size - 4, 4)) {
        snprintf(why, nwhy, "corrupted state (CRC-32 mismatch over %zu bytes)", size - 4);
        return -1;
    }
    cursor c = {bytes, size - 4};
    uint64_t count;
    if (state_parse_header(&c, expected_guid, h, &count, why, nwhy) != 0) {
        return -1;
    }
    out->count = 0;
    for (size_t i = 0; i < count; ++i) {
        if (state_parse_record(&c, i, &out->rec[i], why, nwhy) != 0) {
            return -1;
        }
        out->count = i + 1;
    }
    if (c.left != 0) {
        snprintf(why, nwhy, "%zu unexpected bytes after the last record", c.left);
        return -1;
    }
    return 0;
}

S6D_API const s6d_record *s6d_state_find(const s6d_state_records *r, const char *name)
{
    size_t n = strlen(name);
    for (size_t i = 0; i < r->count; ++i) {
        if (r->rec[i].name_len == n && memcmp(r->rec[i].name, name, n) == 0) {
            return &r->rec[i];
        }
    }
    return NULL;
}

S6D_API int s6d_record_is(const s6d_record *rec, s6d_rec_type type, unsigned ndim, const uint64_t *dims, char *why,
                  size_t nwhy)
{
    int ok = rec->type == type && rec->ndim == ndim;
    for (unsigned i = 0; ok && i < ndim; ++i) {
        ok = rec->dims[i] == dims[i];
    }
    if (!ok) {
        snprintf(why, nwhy, "record %.*s has type %d rank %u, expected type %d rank %u (%llu elements first axis)",
                 (int)rec->name_len, rec->name, (int)rec->type, rec->ndim, (int)type, ndim,
                 ndim ? (unsigned long long)dims[0] : 1ull);
    }
    return ok;
}

S6D_API double s6d_record_f64(const s6d_record *rec, size_t i)
{
    return state_bits_f64(state_get_le(rec->data + 8 * i, 8));
}

S6D_API int64_t s6d_record_i64(const s6d_record *rec, size_t i)
{
    uint64_t u = state_get_le(rec->data + 8 * i, 8);
    int64_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

S6D_API uint64_t s6d_record_u64(const s6d_record *rec, size_t i)
{
    return state_get_le(rec->data + 8 * i, 8);
}
