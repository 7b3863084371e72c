/* stage6dof C algorithms: conventions shared by every C source of the project.
 *
 * - C99 and the C standard library (libm) only; compiled with -std=c99 -Wall -Wextra
 *   -Werror -ffp-contract=off (a fused multiply-add changes results: docs/toolchain.md).
 * - No global mutable state: every algorithm keeps its data in a struct the caller owns.
 * - No allocation in a step function: memory is the caller's, sized at instantiation.
 * - Every function that is not static is declared with S6D_API and named s6d_<module>_…,
 *   so that a source FMU can compile every source into one translation unit (S6D_UNITY,
 *   below): several source FMUs then link into one application without clashes.
 * - Errors: functions return S6D_OK (0) or S6D_ERROR and write one line naming the bad
 *   quantity and value into a caller-provided buffer (s6d_error), each module through a
 *   printf-style static helper of its own.
 */
#ifndef S6D_COMMON_H
#define S6D_COMMON_H

#include "s6d_fp.h" /* no fused multiply-add, no x87: the same bits everywhere */

#include <stddef.h>

/* A source FMU compiles every source into one translation unit (S6D_UNITY): then the
 * project's functions are static, and the ones a model does not call are not warned of. */
#ifndef S6D_API
#if defined(S6D_UNITY) && (defined(__GNUC__) || defined(__clang__))
#define S6D_API static __attribute__((unused))
#elif defined(S6D_UNITY)
#define S6D_API static
#else
#define S6D_API
#endif
#endif

enum { S6D_OK = 0, S6D_ERROR = 1 };

/* A caller-provided message buffer; s6d_fail() writes into it (printf-style). */
typedef struct {
    char msg[512];
} s6d_error;

/* One named piece of an algorithm's mutable state (what an FMU state must carry):
 * `count` elements of `type` at `data`. A model lists its fields in a fixed order; the
 * FMI glue serialises and restores them (docs/interfaces.md §5). Constants derived from the
 * parameters at initialisation are not state: they are rebuilt from the parameters. */
typedef enum { S6D_F64 = 1, S6D_I64 = 2, S6D_U64 = 3, S6D_U8 = 4 } s6d_type;

typedef struct {
    const char *name;
    s6d_type type;
    size_t count;
    void *data;
} s6d_field;

#endif /* S6D_COMMON_H */
