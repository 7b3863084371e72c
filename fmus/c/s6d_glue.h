/* What the FMI 2.0 and FMI 3.0 glues share (s6d_fmi2.c, s6d_fmi3.c): the FMU-state objects
 * a host holds, the state's bytes written from and read into the model, the resources check.
 *
 * An FMU state (fmi2FMUstate, fmi3FMUState: both void *) is an s6d_glue_state holding the
 * serialised bytes of s6d_state.h; in-memory and serialised states are the same bytes.
 */
#ifndef S6D_GLUE_H
#define S6D_GLUE_H

#include <stddef.h>
#include <stdint.h>

#include "s6d_common.h"
#include "s6d_model.h"
#include "s6d_state.h"

/* The file in resources/ that names the FMU's GUID (FMI 3.0: its instantiation token). */
#define S6D_GUID_FILE "fmu_guid.txt"

typedef struct {
    uint32_t magic;
    unsigned char *bytes;
    size_t size;
} s6d_glue_state;

/* The state object at p, or NULL for NULL or a pointer that is not one of ours. */
S6D_API s6d_glue_state *s6d_glue_state_of(void *p);
/* Put `bytes` (taken) into *slot: a new state, or the one there overwritten. 0 ok, -1 out of memory. */
S6D_API int s6d_glue_store(void **slot, unsigned char *bytes, size_t size);
/* Free *slot and set it NULL; -1 (nothing freed) when it is not one of ours. */
S6D_API int s6d_glue_free_state(void **slot);
/* A copy of `size` bytes (NULL when out of memory). */
S6D_API unsigned char *s6d_glue_copy(const void *bytes, size_t size);

/* The model's state as bytes: header (guid, time, mode code), the model's records, CRC.
 * Returns the model's status; S6D_MODEL_ERROR with *bytes NULL when the state exceeds its
 * bounds (`bounds` is then set to 1). */
S6D_API s6d_model_status s6d_glue_save(void *model, const char *guid, double time, unsigned mode_code,
                                       unsigned char **bytes, size_t *size, int *bounds);

/* 1 when resources/fmu_guid.txt names `guid` (another FMU's resources: 0, and what it
 * says — or that it is missing — in `found`). */
S6D_API int s6d_glue_resources_are_ours(const char *resources, const char *guid, char *found, size_t nfound);

#endif /* S6D_GLUE_H */
