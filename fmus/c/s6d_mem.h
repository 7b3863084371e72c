/* The memory of an FMU instance: the host's, a static pool, or the C library's (docs/realtime.md §3).
 *
 * Every allocation an FMU makes — the instance, its model and value table, the strings a
 * host sets, FMU states and their bytes, the scratch of a restore, a Trajectory's CSV
 * table — goes through s6d_mem_alloc / s6d_mem_free:
 *
 * - given FMI 2.0's allocateMemory/freeMemory (both non-NULL), the block comes from them;
 * - without them (FMI 3.0 has none, or a host passes NULL), from calloc/free;
 * - built with -DS6D_STATIC_MEMORY, from a static pool of S6D_STATIC_POOL_BYTES bytes
 *   (default 4 MiB) and never from the host or the C library; the glue then allows one
 *   live instance at a time.
 *
 * Each block carries a small header naming where it came from, so it always returns
 * there, whichever instance frees it. The glue names the allocator of the calls that
 * follow on the calling thread (s6d_mem_use) at each entry point. In a source FMU's one
 * translation unit (S6D_UNITY) malloc, calloc, realloc and free of every source that
 * follows this header are these functions, so the algorithms' own sources need no change.
 */
#ifndef S6D_MEM_H
#define S6D_MEM_H

#include <stddef.h>
#include <stdlib.h> /* before the macros below: its prototypes keep their names */

#include "s6d_common.h"

/* FMI 2.0's allocateMemory and freeMemory (fmi2CallbackAllocateMemory, …FreeMemory). */
typedef void *(*s6d_mem_alloc_fn)(size_t nobj, size_t size);
typedef void (*s6d_mem_free_fn)(void *obj);

typedef struct {
    s6d_mem_alloc_fn alloc_fn; /* NULL: the C library (or the static pool) */
    s6d_mem_free_fn free_fn;
} s6d_mem_host;

#ifndef S6D_STATIC_POOL_BYTES
#define S6D_STATIC_POOL_BYTES (4096u * 1024u)
#endif

/* The allocator of the following allocations on this thread (NULL or an empty one: the C library's). */
S6D_API void s6d_mem_use(const s6d_mem_host *host);
/* `size` zeroed bytes, or NULL. */
S6D_API void *s6d_mem_alloc(size_t size);
S6D_API void *s6d_mem_calloc(size_t n, size_t size);
/* realloc's contract; the block stays with the allocator it came from. */
S6D_API void *s6d_mem_realloc(void *p, size_t size);
/* Back to where it came from (NULL: nothing). */
S6D_API void s6d_mem_free(void *p);
/* 1 in a static-memory build. */
S6D_API int s6d_mem_is_static(void);

#ifdef S6D_UNITY
#define malloc(size) s6d_mem_alloc(size)
#define calloc(n, size) s6d_mem_calloc((n), (size))
#define realloc(p, size) s6d_mem_realloc((p), (size))
#define free(p) s6d_mem_free(p)
#endif

#endif /* S6D_MEM_H */
