/* What the FMI 2.0 and FMI 3.0 glues share (s6d_glue.h). */
#include "s6d_glue.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GLUE_STATE_MAGIC 0x53364453u /* "S6DS" */
#define GLUE_DEAD_MAGIC 0xdeadbeefu

S6D_API s6d_glue_state *s6d_glue_state_of(void *p)
{
    s6d_glue_state *s = p;
    return (s != NULL && s->magic == GLUE_STATE_MAGIC) ? s : NULL;
}

S6D_API int s6d_glue_store(void **slot, unsigned char *bytes, size_t size)
{
    s6d_glue_state *s = s6d_glue_state_of(*slot);
    if (s == NULL) {
        s = malloc(sizeof *s);
        if (s == NULL) {
            free(bytes);
            return -1;
        }
        s->magic = GLUE_STATE_MAGIC;
        *slot = s;
    } else {
        free(s->bytes);
    }
    s->bytes = bytes;
    s->size = size;
    return 0;
}

S6D_API int s6d_glue_free_state(void **slot)
{
    s6d_glue_state *s = s6d_glue_state_of(*slot);
    if (s == NULL) {
        return -1;
    }
    free(s->bytes);
    s->magic = GLUE_DEAD_MAGIC;
    free(s);
    *slot = NULL;
    return 0;
}

S6D_API unsigned char *s6d_glue_copy(const void *bytes, size_t size)
{
    unsigned char *copy = malloc(size ? size : 1);
    if (copy != NULL && size > 0) {
        memcpy(copy, bytes, size);
    }
    return copy;
}

S6D_API s6d_model_status s6d_glue_save(void *model, const char *guid, double time, unsigned mode_code,
                                       unsigned char **bytes, size_t *size, int *bounds)
{
    s6d_state_header h;
    s6d_state_writer w;
    snprintf(h.guid, sizeof h.guid, "%s", guid);
    h.time = time;
    h.mode = mode_code;
    *bytes = NULL;
    *bounds = 0;
    s6d_state_begin(&w, &h);
    s6d_model_status st = s6d_model_save_state(model, &w);
    if (st >= S6D_MODEL_ERROR || s6d_state_end(&w) != 0) {
        *bounds = st < S6D_MODEL_ERROR;
        s6d_state_writer_free(&w);
        return st >= S6D_MODEL_ERROR ? st : S6D_MODEL_ERROR;
    }
    *bytes = w.buf;
    *size = w.len;
    return st;
}

S6D_API int s6d_glue_resources_are_ours(const char *resources, const char *guid, char *found, size_t nfound)
{
    char path[4096], line[256] = {0};
    snprintf(path, sizeof path, "%s/%s", resources, S6D_GUID_FILE);
    snprintf(found, nfound, "no readable %s", S6D_GUID_FILE);
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        return 0;
    }
    char *r = fgets(line, sizeof line, f);
    fclose(f);
    if (r == NULL) {
        return 0;
    }
    line[strcspn(line, "\r\n")] = '\0';
    snprintf(found, nfound, "%s", line);
    return strcmp(line, guid) == 0;
}
