/* The memory of an FMU instance (s6d_mem.h; docs/realtime.md §3). The C library's
 * functions are called as (malloc)(…) and (free)(…): in a source FMU's one translation
 * unit the plain names are this file's functions. */
#include "s6d_mem.h"

#include <string.h>

/* Where a block came from (its header's kind). */
enum { MEM_LIBC = 0, MEM_HOST = 1, MEM_POOL = 2 }; /* MEM_POOL: a static-memory build's only kind */

/* The header in front of every block, aligned for any object. */
typedef union {
    struct {
        s6d_mem_host host; /* the allocator of a MEM_HOST block */
        size_t size;       /* the caller's bytes */
        size_t chunk;      /* the bytes of a MEM_POOL block, this header included */
        int kind;
    } h;
    long double align_ld;
    void *align_p;
    double align_d;
} mem_head;

/* Where the calls of this thread allocate (s6d_mem_use): thread-local where the compiler has it. */
#if defined(S6D_STATIC_MEMORY)
#define MEM_THREAD
#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L && !defined(__STDC_NO_THREADS__)
#define MEM_THREAD _Thread_local
#elif defined(__GNUC__) || defined(__clang__)
#define MEM_THREAD __thread
#elif defined(_MSC_VER)
#define MEM_THREAD __declspec(thread)
#else
#define MEM_THREAD /* a compiler without thread-local storage: one host thread */
#endif

static MEM_THREAD s6d_mem_host mem_current;

S6D_API void s6d_mem_use(const s6d_mem_host *host)
{
    s6d_mem_host none = {NULL, NULL};
    mem_current = (host != NULL && host->alloc_fn != NULL && host->free_fn != NULL) ? *host : none;
}

S6D_API int s6d_mem_is_static(void)
{
#ifdef S6D_STATIC_MEMORY
    return 1;
#else
    return 0;
#endif
}

#ifdef S6D_STATIC_MEMORY
/* --- the static pool: first fit over an address-ordered free list, neighbours merged --- */

typedef struct mem_chunk {
    size_t size; /* bytes of the chunk, this struct included */
    struct mem_chunk *next;
} mem_chunk;

#define MEM_GRAIN sizeof(mem_head)

static union {
    mem_head align;
    unsigned char bytes[S6D_STATIC_POOL_BYTES];
} mem_pool;
static mem_chunk *mem_free_list;
static int mem_pool_ready;

static void *mem_pool_take(size_t total)
{
    if (!mem_pool_ready) {
        mem_free_list = (mem_chunk *)(void *)mem_pool.bytes;
        mem_free_list->size = sizeof mem_pool.bytes / MEM_GRAIN * MEM_GRAIN;
        mem_free_list->next = NULL;
        mem_pool_ready = 1;
    }
    total = (total + MEM_GRAIN - 1) / MEM_GRAIN * MEM_GRAIN;
    for (mem_chunk **link = &mem_free_list; *link != NULL; link = &(*link)->next) {
        mem_chunk *c = *link;
        if (c->size < total) {
            continue;
        }
        if (c->size - total >= 2 * MEM_GRAIN) { /* split: the rest stays free */
            mem_chunk *rest = (mem_chunk *)(void *)((unsigned char *)c + total);
            rest->size = c->size - total;
            rest->next = c->next;
            *link = rest;
        } else {
            total = c->size;
            *link = c->next;
        }
        c->size = total;
        return c;
    }
    return NULL;
}

static void mem_pool_give(void *p, size_t total)
{
    mem_chunk *c = p, **link = &mem_free_list;
    while (*link != NULL && *link < c) {
        link = &(*link)->next;
    }
    c->size = total;
    c->next = *link;
    *link = c;
    if (c->next != NULL && (unsigned char *)c + c->size == (unsigned char *)c->next) {
        c->size += c->next->size;
        c->next = c->next->next;
    }
    mem_chunk *prev = link == &mem_free_list ? NULL : (mem_chunk *)(void *)((unsigned char *)link - offsetof(mem_chunk, next));
    if (prev != NULL && (unsigned char *)prev + prev->size == (unsigned char *)c) {
        prev->size += c->size;
        prev->next = c->next;
    }
}
#endif

static mem_head *mem_raw(size_t size, int *kind, s6d_mem_host *host)
{
    size_t total = sizeof(mem_head) + size;
    if (total < size) {
        return NULL;
    }
#ifdef S6D_STATIC_MEMORY
    *kind = MEM_POOL;
    host->alloc_fn = NULL, host->free_fn = NULL;
    mem_head *h = mem_pool_take(total);
    if (h != NULL) {
        size_t chunk = ((mem_chunk *)(void *)h)->size;
        memset(h, 0, chunk);
        h->h.chunk = chunk;
    }
    return h;
#else
    *host = mem_current;
    *kind = host->alloc_fn != NULL ? MEM_HOST : MEM_LIBC;
    return *kind == MEM_HOST ? host->alloc_fn(1, total) : (calloc)(1, total);
#endif
}

S6D_API void *s6d_mem_alloc(size_t size)
{
    int kind;
    s6d_mem_host host;
    mem_head *h = mem_raw(size, &kind, &host);
    if (h == NULL) {
        return NULL;
    }
    if (kind == MEM_HOST) {
        memset(h, 0, sizeof *h + size); /* allocateMemory is calloc's contract; a host may not keep it */
        h->h.host = host;
    }
    h->h.size = size;
    h->h.kind = kind;
    return h + 1;
}

S6D_API void *s6d_mem_calloc(size_t n, size_t size)
{
    if (size != 0 && n > (size_t)-1 / size) {
        return NULL;
    }
    return s6d_mem_alloc(n * size);
}

S6D_API void s6d_mem_free(void *p)
{
    if (p == NULL) {
        return;
    }
    mem_head *h = (mem_head *)p - 1;
#ifdef S6D_STATIC_MEMORY
    mem_pool_give(h, h->h.chunk); /* every block is the pool's: the C library's allocator is never named */
#else
    if (h->h.kind == MEM_HOST) {
        h->h.host.free_fn(h);
    } else {
        (free)(h);
    }
#endif
}

S6D_API void *s6d_mem_realloc(void *p, size_t size)
{
    if (p == NULL) {
        return s6d_mem_alloc(size);
    }
    mem_head *h = (mem_head *)p - 1;
    if (size <= h->h.size) {
        h->h.size = size;
        return p;
    }
    s6d_mem_host saved = mem_current;
    if (h->h.kind == MEM_HOST) {
        mem_current = h->h.host; /* the block stays with its allocator */
    }
    void *q = s6d_mem_alloc(size);
    mem_current = saved;
    if (q != NULL) {
        memcpy(q, p, h->h.size);
        s6d_mem_free(p);
    }
    return q;
}
