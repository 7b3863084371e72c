/* Loading an FMU's shared library and the log ring its callbacks fill (see s6d_fmu.h). */
#include "s6d_fmu.h"

#include <dlfcn.h>
#include <stdio.h>
#include <string.h>

void *s6d_fmu_sym(s6d_fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) snprintf(f->err, sizeof f->err, "the FMU's library lacks %s", name);
    return p;
}

void s6d_fmu_log(s6d_fmu *f, const char *category, const char *message) {
    char *line = f->log[f->log_n % S6D_LOG_LINES];
    snprintf(line, S6D_LOG_LEN, "[%s] %s", category ? category : "", message ? message : "");
    for (char *p = line; *p; p++)
        if (*p == '\n' || *p == '\r' || *p == '\t') *p = ' ';
    f->log_n++;
}

int s6d_fmu_load(s6d_fmu *f, int version, const char *binary, const char *model_identifier, const char *token,
                 const char *resources) {
    memset(f, 0, sizeof *f);
    f->lib = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        snprintf(f->err, sizeof f->err, "cannot load %s: %s", binary, dlerror());
        return -1;
    }
    if (version == 2) return s6d_fmu2_open(f, model_identifier, token, resources);
    if (version == 3) return s6d_fmu3_open(f, model_identifier, token, resources);
    snprintf(f->err, sizeof f->err, "FMI version %d is not 2 or 3", version);
    return -1;
}
