/* A serialised FMU state: data, never code (docs/interfaces.md §5; layout in the README).
 *
 * Little-endian throughout:
 *
 *   magic        8 bytes  "S6DSTATE"
 *   version      u32      S6D_STATE_VERSION
 *   guid length  u32      g, 1 … S6D_STATE_MAX_GUID
 *   guid         g bytes  the FMU's GUID (its model description's)
 *   time         f64      the instance's current time (finite)
 *   mode         u32      the instance's FMI state: 1 instantiated, 2 initialisation
 *                         mode, 3 step mode, 4 step failed, 5 terminated
 *   count        u32      n records, 0 … S6D_STATE_MAX_RECORDS
 *   n records:   name length u16 (1 … S6D_STATE_MAX_NAME), name bytes ([A-Za-z0-9_.]),
 *                type u8 (1 f64, 2 i64, 3 u64, 4 u8, 5 UTF-8 text), ndim u8 (0 … 4),
 *                dims u64 × ndim, byte length u64 (= product of dims × item size),
 *                data
 *   crc          u32      CRC-32 (IEEE 802.3, zlib's) of every byte before it
 *
 * Reading checks the size bound, the magic, the version, the CRC, the GUID, then every
 * length against the bytes that remain before anything is allocated or copied; the
 * model then checks the records against the names, types and shapes it expects.
 */
#ifndef S6D_STATE_H
#define S6D_STATE_H

#include <stddef.h>
#include <stdint.h>

#include "s6d_common.h"

#define S6D_STATE_MAGIC "S6DSTATE"
#define S6D_STATE_VERSION 1u
#define S6D_STATE_MAX_GUID 128u
#define S6D_STATE_MAX_NAME 128u
#define S6D_STATE_MAX_RECORDS 1024u
#define S6D_STATE_MAX_NDIM 4u
#define S6D_STATE_MAX_BYTES (64u * 1024u * 1024u)

typedef enum { S6D_REC_F64 = 1, S6D_REC_I64 = 2, S6D_REC_U64 = 3, S6D_REC_U8 = 4, S6D_REC_TEXT = 5 } s6d_rec_type;

typedef struct {
    const char *name; /* not NUL-terminated when read from a state: use name_len */
    size_t name_len;
    s6d_rec_type type;
    unsigned ndim;
    uint64_t dims[S6D_STATE_MAX_NDIM];
    const unsigned char *data; /* little-endian items, not aligned */
    size_t nbytes;
} s6d_record;

/* The records of a checked state, pointing into its bytes. */
typedef struct {
    unsigned mode; /* the state's mode (its header's): a model checks its records against it */
    size_t count;
    s6d_record rec[S6D_STATE_MAX_RECORDS];
} s6d_state_records;

typedef struct {
    char guid[S6D_STATE_MAX_GUID + 1];
    double time;
    unsigned mode;
} s6d_state_header;

/* A growing buffer the glue and the model write a state into. */
typedef struct {
    unsigned char *buf;
    size_t len, cap;
    uint32_t count;
    size_t count_at; /* offset of the record count, patched at the end */
    int failed;      /* out of memory or a bound exceeded: the state is not usable */
} s6d_state_writer;

S6D_API size_t s6d_rec_item_size(s6d_rec_type type);

/* Writer: begin (header), records, end (count + CRC). 0 ok, -1 failed. */
S6D_API int s6d_state_begin(s6d_state_writer *w, const s6d_state_header *h);
S6D_API int s6d_state_put(s6d_state_writer *w, const char *name, s6d_rec_type type, unsigned ndim, const uint64_t *dims,
                  const void *data);
S6D_API int s6d_state_end(s6d_state_writer *w);
S6D_API void s6d_state_writer_free(s6d_state_writer *w);

/* Parse and check `bytes`; fills `h` and `out`. 0 ok; -1 with a one-line reason in `why`. */
S6D_API int s6d_state_parse(const unsigned char *bytes, size_t size, const char *expected_guid, s6d_state_header *h,
                    s6d_state_records *out, char *why, size_t nwhy);

/* The record named `name`, or NULL. */
S6D_API const s6d_record *s6d_state_find(const s6d_state_records *r, const char *name);
/* 1 if `rec` has this type and shape (ndim dims), else 0 and a reason in `why`. */
S6D_API int s6d_record_is(const s6d_record *rec, s6d_rec_type type, unsigned ndim, const uint64_t *dims, char *why,
                  size_t nwhy);
/* Item i of a numeric record (bounds checked by the caller). */
S6D_API double s6d_record_f64(const s6d_record *rec, size_t i);
S6D_API int64_t s6d_record_i64(const s6d_record *rec, size_t i);
S6D_API uint64_t s6d_record_u64(const s6d_record *rec, size_t i);

S6D_API uint32_t s6d_crc32(const unsigned char *p, size_t n);

#endif /* S6D_STATE_H */
