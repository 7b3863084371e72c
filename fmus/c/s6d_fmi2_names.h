/* The FMI 2.0 function names, with FMI2_FUNCTION_PREFIX when it is defined.
 *
 * The standard's headers come from the pinned fmpy (fmpy/c-code, copied into each
 * native FMU's sources/ by the build; docs/fmus/README.md §2). fmpy's fmi2Functions.h
 * always names the functions without a prefix; the FMI 2.0 standard names them
 * <FMI2_FUNCTION_PREFIX><name> when the macro is defined, so that several source FMUs
 * link into one application. This header, included in place of fmi2Functions.h, gives
 * that rule back without editing the standard's header: the header's #define of each
 * function name goes through fmi2FullName, which is redefined here, after it.
 */
#ifndef S6D_FMI2_NAMES_H
#define S6D_FMI2_NAMES_H

#include "fmi2Functions.h"

#if defined(FMI2_FUNCTION_PREFIX)
#undef fmi2FullName
#define s6d_fmi2_paste(a, b) a##b
#define s6d_fmi2_paste_expanded(a, b) s6d_fmi2_paste(a, b)
#define fmi2FullName(name) s6d_fmi2_paste_expanded(FMI2_FUNCTION_PREFIX, name)
#endif

#endif /* S6D_FMI2_NAMES_H */
