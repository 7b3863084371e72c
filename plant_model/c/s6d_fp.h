/* The same bits on every target (docs/realtime.md §5): included first by every C source
 * of a native FMU (through s6d_common.h; OSQP's generated sources get it at staging).
 *
 * - No contraction of a * b + c into a fused multiply-add, whatever the compiler's
 *   default (gcc and clang contract on aarch64, armhf, ppc64le …): clang and other C99
 *   compilers read the standard pragma; gcc ignores it (and warns), so it gets its own,
 *   which applies to every function defined after it.
 * - No excess precision: x87 arithmetic (FLT_EVAL_METHOD != 0, i386 without
 *   -msse2 -mfpmath=sse) rounds differently, and is refused at compile time.
 */
#ifndef S6D_FP_H
#define S6D_FP_H

#include <float.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#else
#pragma STDC FP_CONTRACT OFF
#endif

#if !defined(FLT_EVAL_METHOD) || FLT_EVAL_METHOD != 0
#error "stage6dof needs double arithmetic without excess precision (FLT_EVAL_METHOD 0; x86: -msse2 -mfpmath=sse)"
#endif

#endif /* S6D_FP_H */
