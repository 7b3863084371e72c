/*
 * fmi_host.c - a small generic FMI 2.0 co-simulation host (C; dlopen, or LoadLibrary on Windows).
 *
 * Usage:  fmi_host [-q] [-t] [-l] [-s] [-m] [-n] [-a] [-g N] [-o FILE] PLAN [PLAN ...]
 *   -q  do not print the outputs (benchmarking)
 *   -l  instantiate with loggingOn = fmi2True (debug logging)
 *   -t  print the stepping loop's wall time to stderr as
 *       "TIMING steps=<N> fmus=<M> seconds=<s> us_per_step=<us> cpu_us_per_step=<us>"
 *       (the CPU time is the C library's clock(): the process's, on Windows wall time)
 *   -s  start values: after initialisation every plan's outputs are read, so a link
 *       takes the initial output at step 0 (as our master and libcosim copy the connected
 *       outputs into the inputs before the first step); the step lines' values are then
 *       used only for inputs without a link
 *   -m  (Linux) print every file mapped into the process to stderr after initialisation,
 *       one "MAP <path>" line each (/proc/self/maps): which libraries the FMUs pulled in
 *   -n  instantiate with a NULL fmuResourceLocation (an FMU that needs no file: docs/realtime.md §2)
 *   -a  the host's memory: allocateMemory/freeMemory count every block, and after the run
 *       "MEMORY allocs=<n> frees=<n> live_bytes=<n> peak_bytes=<n> stray=<n>" goes to
 *       stderr; built with -DHOST_COUNT_MALLOC -rdynamic (Linux), stray counts the calls of
 *       malloc, calloc and realloc made from an FMU's own code (binaries/…) — the ones that
 *       bypass the callbacks — else it is -1 (not counted)
 *   -g N  every N steps, each FMU's state round trip: fmi2GetFMUstate, fmi2SerializeFMUstate,
 *       fmi2DeSerializeFMUstate, fmi2SetFMUstate of the copy, both freed (the rows do not change)
 *   -o FILE  record: one row of float64 (native byte order) per step into FILE, time
 *       t_k+1 first, then every plan's outputs in plan order (real, integer, boolean);
 *       with -s also a first row at t_0; the file is written through a 1 MiB buffer,
 *       and "RECORD columns=<C> rows=<R>" goes to stderr
 *
 * Every PLAN names one unpacked FMU.  All FMUs are loaded (dlopen), instantiated, given
 * their parameters, set up, and initialised first, in argument order, so several FMUs
 * (e.g. two pythonfmu FMUs sharing one embedded interpreter) live in one process.  Then
 * they are stepped in lockstep: for step k = 0..N-1, for each plan in order: set its real
 * inputs, fmi2DoStep(t_k, h) with t_k = t_start + k*h, get its real outputs and print
 *
 *     <plan index> <k> <output 1> <output 2> ...      (values with %.17g)
 *
 * to stdout.  N is the largest step count of all plans; a plan with fewer step lines
 * reuses its last one.  Afterwards every FMU is terminated and freed, and every library
 * dlclose'd.  Exit status: 0 on success, 1 if an FMI call returned fmi2Discard, fmi2Error
 * or fmi2Fatal (or instantiation failed), 2 on usage or plan errors.  The FMU's log goes
 * to stderr as "[<status>] <instance> <category>: <message>".
 *
 * Plan file format (text; '#' starts a comment; blank lines are ignored; tokens are
 * separated by blanks):
 *
 *     fmu <unpacked FMU directory> <modelIdentifier>    required, first directive
 *     instance <name>                                   optional (default "fmu<index>")
 *     time <t_start> <step_size>                        optional (default 0 1e-4)
 *     nsteps <N>                                        optional minimum step count
 *     real <vr> <value>                                 set before fmi2SetupExperiment
 *     integer <vr> <value>                              (any number, in file order)
 *     boolean <vr> <0|1>
 *     string <vr> <value without blanks>
 *     inputs <vr> <vr> ...                              real input value references
 *     outputs <vr> <vr> ...                             real output value references
 *     integer_outputs <vr> ...                          optional: Integer outputs (printed
 *     boolean_outputs <vr> ...                          and recorded after the reals)
 *     link <input pos> <plan index> <output pos>        optional: input at position
 *                 <input pos> (0-based, in the inputs list) takes the latest value of
 *                 output <output pos> of plan <plan index> (from the same step if that
 *                 plan stepped earlier in the loop, else from the previous step; before
 *                 the first value exists the step line's value is used)
 *     steps                                             the rest of the file: one line
 *                 per step holding one real value per input (an empty input list takes
 *                 lines with the single token "-")
 *
 * The FMU's GUID is read from <dir>/modelDescription.xml; the binary is
 * <dir>/binaries/linux64/<modelIdentifier>.so (Windows: binaries/win64/<id>.dll); the
 * resource location is file://<absolute dir>/resources (Windows: file:///C:/...).
 *
 * Build: gcc -O2 -Wall -Wextra -I<dir with fmi2Functions.h> fmi_host.c -o fmi_host -ldl
 *        x86_64-w64-mingw32-gcc -O2 -Wall -Wextra -I<dir> fmi_host.c -o fmi_host.exe
 * The platform's calls (loading a library, absolute paths, the clock) are in the small
 * wrapper below; the rest is C99 with stdio.
 * Run a pythonfmu FMU with LD_PRELOAD=libpython3.11.so, PYTHONHOME and PYTHONPATH set
 * (fmus/binary.py: host_env()).
 */
#ifdef _WIN32
#define __USE_MINGW_ANSI_STDIO 1 /* correctly rounded strtod and printf("%.17g") */
#include <windows.h>
#else
#define _GNU_SOURCE
#include <dlfcn.h>
#endif
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

/* --- the platform: shared libraries, absolute paths, the clock ------------------------ */
#ifndef PATH_MAX
#define PATH_MAX 4096
#endif
#ifdef _WIN32
#define HOST_PLATFORM "win64"
#define HOST_LIB_EXT ".dll"
typedef HMODULE host_lib;

static host_lib host_open(const char *path)
{
    return LoadLibraryA(path);
}

static void *host_sym(host_lib lib, const char *name)
{
    FARPROC f = GetProcAddress(lib, name);
    void *p;
    memcpy(&p, &f, sizeof p); /* a function pointer as data, without a cast warning */
    return p;
}

static void host_close(host_lib lib)
{
    FreeLibrary(lib);
}

static const char *host_lib_error(char *buf, size_t n)
{
    snprintf(buf, n, "LoadLibrary error %lu", (unsigned long)GetLastError());
    return buf;
}

/* The absolute path of an existing directory, '\\' turned into '/'; NULL if none. */
static char *host_abspath(const char *in, char *out)
{
    DWORD n = GetFullPathNameA(in, PATH_MAX, out, NULL);
    if (n == 0 || n >= PATH_MAX || GetFileAttributesA(out) == INVALID_FILE_ATTRIBUTES) {
        return NULL;
    }
    for (char *c = out; *c; ++c) {
        *c = *c == '\\' ? '/' : *c;
    }
    return out;
}

static const char *host_uri_prefix(void)
{
    return "file:///"; /* file:///C:/dir */
}

static double host_seconds(void)
{
    LARGE_INTEGER f, t;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&t);
    return (double)t.QuadPart / (double)f.QuadPart;
}
#else
#define HOST_PLATFORM "linux64"
#define HOST_LIB_EXT ".so"
typedef void *host_lib;

static host_lib host_open(const char *path)
{
    return dlopen(path, RTLD_NOW | RTLD_LOCAL);
}

static void *host_sym(host_lib lib, const char *name)
{
    return dlsym(lib, name);
}

static void host_close(host_lib lib)
{
    dlclose(lib);
}

static const char *host_lib_error(char *buf, size_t n)
{
    snprintf(buf, n, "%s", dlerror());
    return buf;
}

static char *host_abspath(const char *in, char *out)
{
    return realpath(in, out);
}

static const char *host_uri_prefix(void)
{
    return "file://"; /* file:///dir */
}

static double host_seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
#endif

/* One line of any length into *buf (grown as needed); -1 at the end of the file. */
static long host_read_line(char **buf, size_t *cap, FILE *f)
{
    size_t n = 0;
    int ch;
    while ((ch = fgetc(f)) != EOF) {
        if (n + 2 > *cap) {
            size_t c = *cap ? 2 * *cap : 256;
            char *b = realloc(*buf, c);
            if (b == NULL) {
                return -1;
            }
            *buf = b;
            *cap = c;
        }
        (*buf)[n++] = (char)ch;
        if (ch == '\n') {
            break;
        }
    }
    if (n == 0 && ch == EOF) {
        return -1;
    }
    (*buf)[n] = '\0';
    return (long)n;
}

/* The next blank-separated token of *save (strtok_r's contract, in C99). */
static char *host_token(char *s, char **save)
{
    static const char *blanks = " \t\r\n";
    char *p = s != NULL ? s : *save;
    if (p == NULL) {
        return NULL;
    }
    p += strspn(p, blanks);
    if (*p == '\0') {
        *save = p;
        return NULL;
    }
    char *end = p + strcspn(p, blanks);
    if (*end != '\0') {
        *end++ = '\0';
    }
    *save = end;
    return p;
}

static char *host_strdup(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    return d != NULL ? memcpy(d, s, n) : NULL;
}

#define MAX_VR 256
#define MAX_PARAMS 256
#define MAX_PLANS 8

typedef struct {
    char kind; /* 'r', 'i', 'b', 's' */
    fmi2ValueReference vr;
    double r;
    int i;
    char *s;
} Param;

typedef struct {
    int input_pos, plan, output_pos;
} Link;

typedef struct {
    char dir[PATH_MAX];
    char model_id[256];
    char instance[256];
    char guid[256];
    double t_start, h;
    long nsteps_min;
    Param params[MAX_PARAMS];
    int nparams;
    fmi2ValueReference in_vr[MAX_VR], out_vr[MAX_VR], int_vr[MAX_VR], bool_vr[MAX_VR];
    int nin, nout, nint, nbool;
    Link links[MAX_VR];
    int nlinks;
    double *steps; /* nsteps x nin */
    long nsteps;
    double in[MAX_VR], out[MAX_VR];
    fmi2Integer int_out[MAX_VR];
    fmi2Boolean bool_out[MAX_VR];
    int have_out;
    /* runtime */
    host_lib lib;
    fmi2Component comp;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2SetStringTYPE *set_string;
    fmi2DoStepTYPE *do_step;
    fmi2GetFMUstateTYPE *get_state; /* -g */
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} Plan;

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"};
    return (s >= 0 && s <= fmi2Pending) ? names[s] : "?";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list ap;
    fprintf(stderr, "[%s] %s %s: ", status_name(status), instance ? instance : "",
            category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static int fail(const char *file, int line, const char *msg)
{
    fprintf(stderr, "fmi_host: %s:%d: %s\n", file, line, msg);
    return -1;
}

/* The value-reference list a directive fills: inputs, outputs, integer_outputs, boolean_outputs. */
static fmi2ValueReference *vr_list(Plan *p, const char *directive)
{
    static const char *names[] = {"inputs", "outputs", "integer_outputs", "boolean_outputs"};
    fmi2ValueReference *lists[] = {p->in_vr, p->out_vr, p->int_vr, p->bool_vr};
    for (int i = 0; i < 4; ++i) {
        if (strcmp(directive, names[i]) == 0) {
            return lists[i];
        }
    }
    return NULL;
}

static int *vr_count(Plan *p, const char *directive)
{
    fmi2ValueReference *list = vr_list(p, directive);
    return list == p->in_vr ? &p->nin : list == p->out_vr ? &p->nout : list == p->int_vr ? &p->nint : &p->nbool;
}

static int parse_plan(const char *file, Plan *p, int index)
{
    FILE *f = fopen(file, "r");
    if (f == NULL) {
        fprintf(stderr, "fmi_host: cannot open plan %s\n", file);
        return -1;
    }
    memset(p, 0, sizeof *p);
    p->h = 1e-4;
    snprintf(p->instance, sizeof p->instance, "fmu%d", index);
    char *line = NULL;
    size_t cap = 0;
    int lineno = 0, in_steps = 0, rc = 0;
    long steps_cap = 0;
    while (rc == 0 && host_read_line(&line, &cap, f) >= 0) {
        ++lineno;
        char *hash = strchr(line, '#');
        if (hash) {
            *hash = '\0';
        }
        char *save = NULL;
        char *tok = host_token(line, &save);
        if (tok == NULL) {
            continue;
        }
        if (in_steps) {
            if (p->nsteps == steps_cap) {
                steps_cap = steps_cap ? 2 * steps_cap : 1024;
                double *s = realloc(p->steps, (size_t)steps_cap * (size_t)(p->nin ? p->nin : 1) *
                                                  sizeof *s);
                if (s == NULL) {
                    rc = fail(file, lineno, "out of memory");
                    break;
                }
                p->steps = s;
            }
            double *row = p->steps + p->nsteps * p->nin;
            int n = 0;
            if (!(p->nin == 0 && strcmp(tok, "-") == 0)) {
                for (; tok != NULL; tok = host_token(NULL, &save)) {
                    if (n >= p->nin) {
                        break;
                    }
                    char *end;
                    row[n++] = strtod(tok, &end);
                    if (*end != '\0') {
                        rc = fail(file, lineno, "bad number in step line");
                        break;
                    }
                }
                if (rc == 0 && (n != p->nin || tok != NULL)) {
                    rc = fail(file, lineno, "step line must hold one value per input");
                }
            }
            p->nsteps++;
            continue;
        }
        char *a1 = host_token(NULL, &save);
        char *a2 = host_token(NULL, &save);
        if (p->dir[0] == '\0' && strcmp(tok, "fmu") != 0) {
            rc = fail(file, lineno, "the first directive must be 'fmu'");
        } else if (strcmp(tok, "fmu") == 0) {
            if (a1 == NULL || a2 == NULL || host_abspath(a1, p->dir) == NULL) {
                rc = fail(file, lineno, "fmu <existing directory> <modelIdentifier>");
            } else {
                snprintf(p->model_id, sizeof p->model_id, "%s", a2);
            }
        } else if (strcmp(tok, "instance") == 0 && a1) {
            snprintf(p->instance, sizeof p->instance, "%s", a1);
        } else if (strcmp(tok, "time") == 0 && a1 && a2) {
            p->t_start = strtod(a1, NULL);
            p->h = strtod(a2, NULL);
        } else if (strcmp(tok, "nsteps") == 0 && a1) {
            p->nsteps_min = strtol(a1, NULL, 10);
        } else if ((strcmp(tok, "real") == 0 || strcmp(tok, "integer") == 0 ||
                    strcmp(tok, "boolean") == 0 || strcmp(tok, "string") == 0) &&
                   a1 && a2) {
            if (p->nparams == MAX_PARAMS) {
                rc = fail(file, lineno, "too many parameters");
                break;
            }
            Param *q = &p->params[p->nparams++];
            q->kind = tok[0];
            q->vr = (fmi2ValueReference)strtoul(a1, NULL, 10);
            q->r = strtod(a2, NULL);
            q->i = (int)strtol(a2, NULL, 10);
            q->s = host_strdup(a2);
        } else if (vr_list(p, tok) != NULL) {
            fmi2ValueReference *vrs = vr_list(p, tok);
            int *n = vr_count(p, tok);
            *n = 0;
            for (char *t = a1; t != NULL && rc == 0;) {
                if (*n == MAX_VR) {
                    rc = fail(file, lineno, "too many value references");
                    break;
                }
                vrs[(*n)++] = (fmi2ValueReference)strtoul(t, NULL, 10);
                t = (t == a1) ? a2 : host_token(NULL, &save);
            }
        } else if (strcmp(tok, "link") == 0 && a1 && a2) {
            char *a3 = host_token(NULL, &save);
            if (a3 == NULL || p->nlinks == MAX_VR) {
                rc = fail(file, lineno, "link <input pos> <plan index> <output pos>");
            } else {
                Link *l = &p->links[p->nlinks++];
                l->input_pos = atoi(a1);
                l->plan = atoi(a2);
                l->output_pos = atoi(a3);
            }
        } else if (strcmp(tok, "steps") == 0) {
            in_steps = 1;
        } else {
            rc = fail(file, lineno, "unknown or incomplete directive");
        }
    }
    free(line);
    fclose(f);
    if (rc == 0 && p->dir[0] == '\0') {
        rc = fail(file, lineno, "no 'fmu' directive");
    }
    if (rc == 0 && p->nsteps == 0) {
        rc = fail(file, lineno, "no step lines (after 'steps')");
    }
    for (int i = 0; rc == 0 && i < p->nlinks; ++i) {
        if (p->links[i].input_pos < 0 || p->links[i].input_pos >= p->nin) {
            rc = fail(file, lineno, "link: input position out of range");
        }
    }
    return rc;
}

static int read_guid(Plan *p)
{
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/modelDescription.xml", p->dir);
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "fmi_host: cannot open %s\n", path);
        return -1;
    }
    char buf[8192];
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = '\0';
    char *g = strstr(buf, "guid=\"");
    if (g == NULL) {
        fprintf(stderr, "fmi_host: no guid in %s\n", path);
        return -1;
    }
    g += 6;
    char *e = strchr(g, '"');
    if (e == NULL || (size_t)(e - g) >= sizeof p->guid) {
        return -1;
    }
    memcpy(p->guid, g, (size_t)(e - g));
    p->guid[e - g] = '\0';
    return 0;
}

static void *sym(Plan *p, const char *name, int *missing)
{
    void *s = host_sym(p->lib, name);
    if (s == NULL) {
        fprintf(stderr, "fmi_host: %s: missing symbol %s\n", p->model_id, name);
        *missing = 1;
    }
    return s;
}

static int load(Plan *p)
{
    char path[PATH_MAX + 300];
    char why[512];
    snprintf(path, sizeof path, "%s/binaries/" HOST_PLATFORM "/%s" HOST_LIB_EXT, p->dir, p->model_id);
    p->lib = host_open(path);
    if (p->lib == NULL) {
        fprintf(stderr, "fmi_host: loading %s: %s\n", path, host_lib_error(why, sizeof why));
        return -1;
    }
    int missing = 0;
    p->instantiate = (fmi2InstantiateTYPE *)sym(p, "fmi2Instantiate", &missing);
    p->free_instance = (fmi2FreeInstanceTYPE *)sym(p, "fmi2FreeInstance", &missing);
    p->setup = (fmi2SetupExperimentTYPE *)sym(p, "fmi2SetupExperiment", &missing);
    p->enter_init = (fmi2EnterInitializationModeTYPE *)sym(p, "fmi2EnterInitializationMode", &missing);
    p->exit_init = (fmi2ExitInitializationModeTYPE *)sym(p, "fmi2ExitInitializationMode", &missing);
    p->terminate = (fmi2TerminateTYPE *)sym(p, "fmi2Terminate", &missing);
    p->set_real = (fmi2SetRealTYPE *)sym(p, "fmi2SetReal", &missing);
    p->get_real = (fmi2GetRealTYPE *)sym(p, "fmi2GetReal", &missing);
    p->get_integer = (fmi2GetIntegerTYPE *)sym(p, "fmi2GetInteger", &missing);
    p->get_boolean = (fmi2GetBooleanTYPE *)sym(p, "fmi2GetBoolean", &missing);
    p->set_integer = (fmi2SetIntegerTYPE *)sym(p, "fmi2SetInteger", &missing);
    p->set_boolean = (fmi2SetBooleanTYPE *)sym(p, "fmi2SetBoolean", &missing);
    p->set_string = (fmi2SetStringTYPE *)sym(p, "fmi2SetString", &missing);
    p->do_step = (fmi2DoStepTYPE *)sym(p, "fmi2DoStep", &missing);
    p->get_state = (fmi2GetFMUstateTYPE *)sym(p, "fmi2GetFMUstate", &missing);
    p->set_state = (fmi2SetFMUstateTYPE *)sym(p, "fmi2SetFMUstate", &missing);
    p->free_state = (fmi2FreeFMUstateTYPE *)sym(p, "fmi2FreeFMUstate", &missing);
    p->state_size = (fmi2SerializedFMUstateSizeTYPE *)sym(p, "fmi2SerializedFMUstateSize", &missing);
    p->serialize = (fmi2SerializeFMUstateTYPE *)sym(p, "fmi2SerializeFMUstate", &missing);
    p->deserialize = (fmi2DeSerializeFMUstateTYPE *)sym(p, "fmi2DeSerializeFMUstate", &missing);
    return missing ? -1 : 0;
}

static int check(Plan *p, const char *what, fmi2Status st)
{
    if (st > fmi2Warning) {
        fprintf(stderr, "fmi_host: %s: %s returned %s\n", p->instance, what, status_name(st));
        return -1;
    }
    return 0;
}

/* -a: the host's memory, every block counted (a size header in front of it). */
typedef struct {
    long allocs, frees, stray;
    size_t live, peak;
} HostMemory;

#if defined(HOST_COUNT_MALLOC) && defined(__linux__)
static HostMemory host_memory = {0, 0, 0, 0, 0};
/* The C library's allocator under its own names; malloc, calloc and realloc below stand in
 * front of it for the whole process (-rdynamic) and count the calls an FMU's code makes. */
extern void *__libc_malloc(size_t size);
extern void *__libc_calloc(size_t nobj, size_t size);
extern void *__libc_realloc(void *p, size_t size);
#define HOST_CALLOC __libc_calloc
static int host_in_fmu(void *caller)
{
    static int busy; /* dladdr must not count itself */
    Dl_info info;
    if (busy) {
        return 0;
    }
    busy = 1;
    int in = dladdr(caller, &info) && info.dli_fname != NULL && strstr(info.dli_fname, "/binaries/") != NULL;
    busy = 0;
    return in;
}
#define HOST_NOTE_CALLER()                                                                                         \
    do {                                                                                                           \
        if (host_in_fmu(__builtin_return_address(0))) {                                                            \
            host_memory.stray += 1;                                                                                \
        }                                                                                                          \
    } while (0)
void *malloc(size_t size)
{
    HOST_NOTE_CALLER();
    return __libc_malloc(size);
}
void *calloc(size_t nobj, size_t size)
{
    HOST_NOTE_CALLER();
    return __libc_calloc(nobj, size);
}
void *realloc(void *p, size_t size)
{
    HOST_NOTE_CALLER();
    return __libc_realloc(p, size);
}
#else
static HostMemory host_memory = {0, 0, -1, 0, 0};
#define HOST_CALLOC calloc
#endif

#define HOST_BLOCK_HEAD 16 /* the block's size, keeping the caller's bytes aligned */

static void *count_alloc(size_t nobj, size_t size)
{
    if (size != 0 && nobj > ((size_t)-1 - HOST_BLOCK_HEAD) / size) {
        return NULL;
    }
    size_t n = nobj * size;
    unsigned char *p = HOST_CALLOC(1, n + HOST_BLOCK_HEAD);
    if (p == NULL) {
        return NULL;
    }
    memcpy(p, &n, sizeof n);
    host_memory.allocs += 1;
    host_memory.live += n;
    host_memory.peak = host_memory.live > host_memory.peak ? host_memory.live : host_memory.peak;
    return p + HOST_BLOCK_HEAD;
}

static void count_free(void *obj)
{
    if (obj == NULL) {
        return;
    }
    unsigned char *p = (unsigned char *)obj - HOST_BLOCK_HEAD;
    size_t n;
    memcpy(&n, p, sizeof n);
    host_memory.frees += 1;
    host_memory.live -= n;
    free(p);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static const fmi2CallbackFunctions counting_callbacks = {logger, count_alloc, count_free, NULL, NULL};

static int init(Plan *p, fmi2Boolean logging_on, int null_resources, int count_memory)
{
    char uri[PATH_MAX + 32];
    snprintf(uri, sizeof uri, "%s%s/resources", host_uri_prefix(), p->dir);
    p->comp = p->instantiate(p->instance, fmi2CoSimulation, p->guid, null_resources ? NULL : uri,
                             count_memory ? &counting_callbacks : &callbacks, fmi2False, logging_on);
    if (p->comp == NULL) {
        fprintf(stderr, "fmi_host: %s: fmi2Instantiate failed\n", p->instance);
        return -1;
    }
    for (int i = 0; i < p->nparams; ++i) {
        Param *q = &p->params[i];
        fmi2Status st = fmi2OK;
        if (q->kind == 'r') {
            st = p->set_real(p->comp, &q->vr, 1, &q->r);
        } else if (q->kind == 'i') {
            st = p->set_integer(p->comp, &q->vr, 1, &q->i);
        } else if (q->kind == 'b') {
            fmi2Boolean b = q->i ? fmi2True : fmi2False;
            st = p->set_boolean(p->comp, &q->vr, 1, &b);
        } else {
            fmi2String s = q->s;
            st = p->set_string(p->comp, &q->vr, 1, &s);
        }
        if (check(p, "setting a parameter", st)) {
            return -1;
        }
    }
    if (check(p, "fmi2SetupExperiment", p->setup(p->comp, fmi2False, 0.0, p->t_start, fmi2False, 0.0)) ||
        check(p, "fmi2EnterInitializationMode", p->enter_init(p->comp)) ||
        check(p, "fmi2ExitInitializationMode", p->exit_init(p->comp))) {
        return -1;
    }
    return 0;
}

/* The plan's outputs after a step (or after initialisation, -s): reals, integers, booleans. */
static int fetch(Plan *p)
{
    if ((p->nout > 0 && check(p, "fmi2GetReal", p->get_real(p->comp, p->out_vr, (size_t)p->nout, p->out))) ||
        (p->nint > 0 &&
         check(p, "fmi2GetInteger", p->get_integer(p->comp, p->int_vr, (size_t)p->nint, p->int_out))) ||
        (p->nbool > 0 &&
         check(p, "fmi2GetBoolean", p->get_boolean(p->comp, p->bool_vr, (size_t)p->nbool, p->bool_out)))) {
        return -1;
    }
    p->have_out = 1;
    return 0;
}

static void print_outputs(const Plan *p, int k, long n)
{
    printf("%d %ld", k, n);
    for (int i = 0; i < p->nout; ++i) {
        printf(" %.17g", p->out[i]);
    }
    for (int i = 0; i < p->nint; ++i) {
        printf(" %d", (int)p->int_out[i]);
    }
    for (int i = 0; i < p->nbool; ++i) {
        printf(" %d", p->bool_out[i] ? 1 : 0);
    }
    putchar('\n');
}

static int step(Plan *plans, int k, long n, int quiet)
{
    Plan *p = &plans[k];
    long row = n < p->nsteps ? n : p->nsteps - 1;
    if (p->nin > 0) {
        memcpy(p->in, p->steps + row * p->nin, (size_t)p->nin * sizeof(double));
    }
    for (int i = 0; i < p->nlinks; ++i) {
        Plan *src = &plans[p->links[i].plan];
        if (src->have_out && p->links[i].output_pos < src->nout) {
            p->in[p->links[i].input_pos] = src->out[p->links[i].output_pos];
        }
    }
    double t = p->t_start + (double)n * p->h;
    if ((p->nin > 0 && check(p, "fmi2SetReal", p->set_real(p->comp, p->in_vr, (size_t)p->nin, p->in))) ||
        check(p, "fmi2DoStep", p->do_step(p->comp, t, p->h, fmi2True)) || fetch(p)) {
        return -1;
    }
    if (!quiet) {
        print_outputs(p, k, n);
    }
    return 0;
}

/* -g: the state round trip; the instance continues from the copy (the same rows). */
static int state_round_trip(Plan *p)
{
    fmi2FMUstate state = NULL, copy = NULL;
    size_t size = 0;
    int rc = check(p, "fmi2GetFMUstate", p->get_state(p->comp, &state)) ||
             check(p, "fmi2SerializedFMUstateSize", p->state_size(p->comp, state, &size));
    fmi2Byte *bytes = rc == 0 ? malloc(size ? size : 1) : NULL;
    rc = rc || bytes == NULL || check(p, "fmi2SerializeFMUstate", p->serialize(p->comp, state, bytes, size)) ||
         check(p, "fmi2DeSerializeFMUstate", p->deserialize(p->comp, bytes, size, &copy)) ||
         check(p, "fmi2SetFMUstate", p->set_state(p->comp, copy));
    free(bytes);
    if (state != NULL && check(p, "fmi2FreeFMUstate", p->free_state(p->comp, &state))) {
        rc = 1;
    }
    if (copy != NULL && check(p, "fmi2FreeFMUstate", p->free_state(p->comp, &copy))) {
        rc = 1;
    }
    return rc ? -1 : 0;
}

/* -o: the record file, one row of doubles per step (time, then every plan's outputs). */
typedef struct {
    FILE *f;
    char *buf;
    double *row;
    int columns;
    long rows;
} Record;

static int record_open(Record *r, const char *path, const Plan *plans, int nplans)
{
    r->columns = 1;
    for (int k = 0; k < nplans; ++k) {
        r->columns += plans[k].nout + plans[k].nint + plans[k].nbool;
    }
    r->f = fopen(path, "wb");
    r->buf = malloc((size_t)1 << 20);
    r->row = malloc((size_t)r->columns * sizeof(double));
    if (r->f == NULL || r->buf == NULL || r->row == NULL) {
        fprintf(stderr, "fmi_host: -o %s: cannot open for writing\n", path);
        return -1;
    }
    setvbuf(r->f, r->buf, _IOFBF, (size_t)1 << 20);
    return 0;
}

static int record_row(Record *r, double t, const Plan *plans, int nplans)
{
    double *x = r->row;
    *x++ = t;
    for (int k = 0; k < nplans; ++k) {
        const Plan *p = &plans[k];
        memcpy(x, p->out, (size_t)p->nout * sizeof(double));
        x += p->nout;
        for (int i = 0; i < p->nint; ++i) {
            *x++ = (double)p->int_out[i];
        }
        for (int i = 0; i < p->nbool; ++i) {
            *x++ = p->bool_out[i] ? 1.0 : 0.0;
        }
    }
    r->rows++;
    return fwrite(r->row, sizeof(double), (size_t)r->columns, r->f) == (size_t)r->columns ? 0 : -1;
}

static int record_close(Record *r)
{
    int rc = 0;
    if (r->f != NULL) {
        rc = fclose(r->f) == 0 ? 0 : -1;
        fprintf(stderr, "RECORD columns=%d rows=%ld\n", r->columns, r->rows);
    }
    free(r->buf);
    free(r->row);
    return rc;
}

#ifdef __linux__
/* -m: every file mapped into the process, once each, as "MAP <path>" on stderr. */
static void print_maps(void)
{
    FILE *f = fopen("/proc/self/maps", "r");
    char *line = NULL, last[PATH_MAX] = "";
    size_t cap = 0;
    if (f == NULL) {
        fprintf(stderr, "fmi_host: -m: cannot read /proc/self/maps\n");
        return;
    }
    while (host_read_line(&line, &cap, f) >= 0) {
        char *path = strchr(line, '/');
        if (path == NULL) {
            continue;
        }
        path[strcspn(path, "\r\n")] = '\0';
        if (strcmp(path, last) != 0) {
            fprintf(stderr, "MAP %s\n", path);
            snprintf(last, sizeof last, "%s", path);
        }
    }
    free(line);
    fclose(f);
}
#else
static void print_maps(void)
{
    fprintf(stderr, "fmi_host: -m: only on Linux (/proc/self/maps)\n");
}
#endif

typedef struct {
    int quiet, timing, start_values, maps, null_resources, count_memory;
    long state_every; /* -g */
    fmi2Boolean logging_on;
    const char *record;
    int first; /* argv index of the first plan */
} Options;

static int parse_options(int argc, char **argv, Options *o)
{
    memset(o, 0, sizeof *o);
    o->logging_on = fmi2False;
    for (o->first = 1; o->first < argc && argv[o->first][0] == '-'; ++o->first) {
        const char *a = argv[o->first];
        if (strcmp(a, "-q") == 0) {
            o->quiet = 1;
        } else if (strcmp(a, "-t") == 0) {
            o->timing = 1;
        } else if (strcmp(a, "-l") == 0) {
            o->logging_on = fmi2True;
        } else if (strcmp(a, "-s") == 0) {
            o->start_values = 1;
        } else if (strcmp(a, "-m") == 0) {
            o->maps = 1;
        } else if (strcmp(a, "-n") == 0) {
            o->null_resources = 1;
        } else if (strcmp(a, "-a") == 0) {
            o->count_memory = 1;
        } else if (strcmp(a, "-g") == 0 && o->first + 1 < argc) {
            o->state_every = strtol(argv[++o->first], NULL, 10);
            if (o->state_every < 1) {
                return -1;
            }
        } else if (strcmp(a, "-o") == 0 && o->first + 1 < argc) {
            o->record = argv[++o->first];
        } else {
            return -1;
        }
    }
    int nplans = argc - o->first;
    return nplans < 1 || nplans > MAX_PLANS ? -1 : 0;
}

/* Parse every plan and check its links; the step count of the run (-1 on an error). */
static long prepare(Plan *plans, int nplans, char **files)
{
    long nsteps = 0;
    for (int k = 0; k < nplans; ++k) {
        if (parse_plan(files[k], &plans[k], k) != 0 || read_guid(&plans[k]) != 0) {
            return -1;
        }
        for (int i = 0; i < plans[k].nlinks; ++i) {
            if (plans[k].links[i].plan < 0 || plans[k].links[i].plan >= nplans) {
                fprintf(stderr, "fmi_host: %s: link to a plan that does not exist\n", files[k]);
                return -1;
            }
        }
        long n = plans[k].nsteps > plans[k].nsteps_min ? plans[k].nsteps : plans[k].nsteps_min;
        nsteps = n > nsteps ? n : nsteps;
    }
    return nsteps;
}

/* The stepping loop (lockstep, plan order), recording each step; 0 or 1 (an FMI error). */
static int run_loop(Plan *plans, int nplans, long nsteps, const Options *o, Record *rec, double *seconds)
{
    int rc = 0;
    double t0 = host_seconds();
    for (long n = 0; n < nsteps && rc == 0; ++n) {
        for (int k = 0; k < nplans && rc == 0; ++k) {
            if (step(plans, k, n, o->quiet) != 0 ||
                (o->state_every > 0 && (n + 1) % o->state_every == 0 && state_round_trip(&plans[k]) != 0)) {
                rc = 1;
            }
        }
        if (rc == 0 && rec->f != NULL && record_row(rec, plans[0].t_start + (double)(n + 1) * plans[0].h, plans,
                                                    nplans) != 0) {
            fprintf(stderr, "fmi_host: -o %s: write failed\n", o->record);
            rc = 1;
        }
    }
    *seconds = host_seconds() - t0;
    return rc;
}

static int teardown(Plan *plans, int nplans, int rc)
{
    for (int k = 0; k < nplans; ++k) {
        Plan *p = &plans[k];
        if (p->comp != NULL && check(p, "fmi2Terminate", p->terminate(p->comp)) && rc == 0) {
            rc = 1;
        }
    }
    for (int k = 0; k < nplans; ++k) {
        Plan *p = &plans[k];
        if (p->comp != NULL) {
            p->free_instance(p->comp);
            p->comp = NULL;
        }
    }
    for (int k = 0; k < nplans; ++k) {
        Plan *p = &plans[k];
        if (p->lib != NULL) {
            host_close(p->lib);
        }
        for (int i = 0; i < p->nparams; ++i) {
            free(p->params[i].s);
        }
        free(p->steps);
    }
    return rc;
}

int main(int argc, char **argv)
{
    Options o;
    if (parse_options(argc, argv, &o) != 0) {
        fprintf(stderr, "usage: %s [-q] [-t] [-l] [-s] [-m] [-n] [-a] [-g N] [-o FILE] PLAN [PLAN ...]   (at most %d plans)\n",
                argv[0], MAX_PLANS);
        return 2;
    }
    int nplans = argc - o.first;
    Plan *plans = calloc((size_t)nplans, sizeof *plans);
    if (plans == NULL) {
        return 2;
    }
    Record rec = {NULL, NULL, NULL, 0, 0};
    long nsteps = prepare(plans, nplans, argv + o.first);
    int rc = nsteps < 0 ? 2 : 0;
    for (int k = 0; k < nplans && rc == 0; ++k) {
        if (load(&plans[k]) != 0 || init(&plans[k], o.logging_on, o.null_resources, o.count_memory) != 0) {
            rc = 1;
        }
    }
    for (int k = 0; k < nplans && rc == 0 && o.start_values; ++k) {
        rc = fetch(&plans[k]) != 0 ? 1 : 0;
    }
    if (rc == 0 && o.maps) {
        print_maps();
    }
    if (rc == 0 && o.record != NULL) {
        rc = record_open(&rec, o.record, plans, nplans) != 0 ? 2 : 0;
        if (rc == 0 && o.start_values && record_row(&rec, plans[0].t_start, plans, nplans) != 0) {
            rc = 1;
        }
    }
    double seconds = 0.0;
    clock_t cpu0 = clock();
    if (rc == 0) {
        rc = run_loop(plans, nplans, nsteps, &o, &rec, &seconds);
    }
    double cpu = (double)(clock() - cpu0) / CLOCKS_PER_SEC;
    if (o.timing && rc == 0) {
        fprintf(stderr, "TIMING steps=%ld fmus=%d seconds=%.6f us_per_step=%.3f cpu_us_per_step=%.3f\n", nsteps,
                nplans, seconds, nsteps ? 1e6 * seconds / (double)nsteps : 0.0,
                nsteps ? 1e6 * cpu / (double)nsteps : 0.0);
    }
    fflush(stdout);
    if (record_close(&rec) != 0 && rc == 0) {
        fprintf(stderr, "fmi_host: -o %s: write failed\n", o.record);
        rc = 1;
    }
    rc = teardown(plans, nplans, rc);
    free(plans);
    if (o.count_memory) {
        fprintf(stderr, "MEMORY allocs=%ld frees=%ld live_bytes=%zu peak_bytes=%zu stray=%ld\n", host_memory.allocs,
                host_memory.frees, host_memory.live, host_memory.peak, host_memory.stray);
    }
    return rc;
}
