/*
 * fmi_host.c - a small generic FMI 2.0 co-simulation host (C, dlopen).
 *
 * Usage:  fmi_host [-q] [-t] [-l] PLAN [PLAN ...]
 *   -q  do not print the outputs (benchmarking)
 *   -l  instantiate with loggingOn = fmi2True (debug logging)
 *   -t  print the stepping loop's wall time to stderr as
 *       "TIMING steps=<N> fmus=<M> seconds=<s> us_per_step=<us>"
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
 * <dir>/binaries/linux64/<modelIdentifier>.so; the resource location is
 * file://<absolute dir>/resources.
 *
 * Build: gcc -O2 -Wall -Wextra -I<dir with fmi2Functions.h> fmi_host.c -o fmi_host -ldl
 * Run a pythonfmu FMU with LD_PRELOAD=libpython3.11.so, PYTHONHOME and PYTHONPATH set
 * (fmus/binary.py: host_env()).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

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
    fmi2ValueReference in_vr[MAX_VR], out_vr[MAX_VR];
    int nin, nout;
    Link links[MAX_VR];
    int nlinks;
    double *steps; /* nsteps x nin */
    long nsteps;
    double in[MAX_VR], out[MAX_VR];
    int have_out;
    /* runtime */
    void *lib;
    fmi2Component comp;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2SetStringTYPE *set_string;
    fmi2DoStepTYPE *do_step;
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
    while (rc == 0 && getline(&line, &cap, f) >= 0) {
        ++lineno;
        char *hash = strchr(line, '#');
        if (hash) {
            *hash = '\0';
        }
        char *save = NULL;
        char *tok = strtok_r(line, " \t\r\n", &save);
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
                for (; tok != NULL; tok = strtok_r(NULL, " \t\r\n", &save)) {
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
        char *a1 = strtok_r(NULL, " \t\r\n", &save);
        char *a2 = strtok_r(NULL, " \t\r\n", &save);
        if (p->dir[0] == '\0' && strcmp(tok, "fmu") != 0) {
            rc = fail(file, lineno, "the first directive must be 'fmu'");
        } else if (strcmp(tok, "fmu") == 0) {
            if (a1 == NULL || a2 == NULL || realpath(a1, p->dir) == NULL) {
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
            q->s = strdup(a2);
        } else if (strcmp(tok, "inputs") == 0 || strcmp(tok, "outputs") == 0) {
            int is_in = tok[0] == 'i';
            fmi2ValueReference *vrs = is_in ? p->in_vr : p->out_vr;
            int *n = is_in ? &p->nin : &p->nout;
            *n = 0;
            for (char *t = a1; t != NULL && rc == 0;) {
                if (*n == MAX_VR) {
                    rc = fail(file, lineno, "too many value references");
                    break;
                }
                vrs[(*n)++] = (fmi2ValueReference)strtoul(t, NULL, 10);
                t = (t == a1) ? a2 : strtok_r(NULL, " \t\r\n", &save);
            }
        } else if (strcmp(tok, "link") == 0 && a1 && a2) {
            char *a3 = strtok_r(NULL, " \t\r\n", &save);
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
    void *s = dlsym(p->lib, name);
    if (s == NULL) {
        fprintf(stderr, "fmi_host: %s: missing symbol %s\n", p->model_id, name);
        *missing = 1;
    }
    return s;
}

static int load(Plan *p)
{
    char path[PATH_MAX + 300];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", p->dir, p->model_id);
    p->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (p->lib == NULL) {
        fprintf(stderr, "fmi_host: dlopen %s: %s\n", path, dlerror());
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
    p->set_integer = (fmi2SetIntegerTYPE *)sym(p, "fmi2SetInteger", &missing);
    p->set_boolean = (fmi2SetBooleanTYPE *)sym(p, "fmi2SetBoolean", &missing);
    p->set_string = (fmi2SetStringTYPE *)sym(p, "fmi2SetString", &missing);
    p->do_step = (fmi2DoStepTYPE *)sym(p, "fmi2DoStep", &missing);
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

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int init(Plan *p, fmi2Boolean logging_on)
{
    char uri[PATH_MAX + 32];
    snprintf(uri, sizeof uri, "file://%s/resources", p->dir);
    p->comp = p->instantiate(p->instance, fmi2CoSimulation, p->guid, uri, &callbacks, fmi2False,
                             logging_on);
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
        check(p, "fmi2DoStep", p->do_step(p->comp, t, p->h, fmi2True)) ||
        (p->nout > 0 && check(p, "fmi2GetReal", p->get_real(p->comp, p->out_vr, (size_t)p->nout, p->out)))) {
        return -1;
    }
    p->have_out = 1;
    if (!quiet) {
        printf("%d %ld", k, n);
        for (int i = 0; i < p->nout; ++i) {
            printf(" %.17g", p->out[i]);
        }
        putchar('\n');
    }
    return 0;
}

int main(int argc, char **argv)
{
    int quiet = 0, timing = 0, first = 1;
    fmi2Boolean logging_on = fmi2False;
    for (; first < argc && argv[first][0] == '-'; ++first) {
        if (strcmp(argv[first], "-q") == 0) {
            quiet = 1;
        } else if (strcmp(argv[first], "-t") == 0) {
            timing = 1;
        } else if (strcmp(argv[first], "-l") == 0) {
            logging_on = fmi2True;
        } else {
            break;
        }
    }
    int nplans = argc - first;
    if (nplans < 1 || nplans > MAX_PLANS) {
        fprintf(stderr, "usage: %s [-q] [-t] [-l] PLAN [PLAN ...]   (at most %d plans)\n", argv[0],
                MAX_PLANS);
        return 2;
    }
    Plan *plans = calloc((size_t)nplans, sizeof *plans);
    if (plans == NULL) {
        return 2;
    }
    int rc = 0;
    long nsteps = 0;
    for (int k = 0; k < nplans && rc == 0; ++k) {
        if (parse_plan(argv[first + k], &plans[k], k) != 0 || read_guid(&plans[k]) != 0) {
            rc = 2;
        } else {
            for (int i = 0; i < plans[k].nlinks; ++i) {
                if (plans[k].links[i].plan < 0 || plans[k].links[i].plan >= nplans) {
                    fprintf(stderr, "fmi_host: %s: link to a plan that does not exist\n", argv[first + k]);
                    rc = 2;
                }
            }
            long n = plans[k].nsteps > plans[k].nsteps_min ? plans[k].nsteps : plans[k].nsteps_min;
            nsteps = n > nsteps ? n : nsteps;
        }
    }
    for (int k = 0; k < nplans && rc == 0; ++k) {
        if (load(&plans[k]) != 0 || init(&plans[k], logging_on) != 0) {
            rc = 1;
        }
    }
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long n = 0; n < nsteps && rc == 0; ++n) {
        for (int k = 0; k < nplans && rc == 0; ++k) {
            if (step(plans, k, n, quiet) != 0) {
                rc = 1;
            }
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    if (timing && rc == 0) {
        double s = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
        fprintf(stderr, "TIMING steps=%ld fmus=%d seconds=%.6f us_per_step=%.3f\n", nsteps, nplans,
                s, nsteps ? 1e6 * s / (double)nsteps : 0.0);
    }
    fflush(stdout);
    for (int k = 0; k < nplans; ++k) {
        Plan *p = &plans[k];
        if (p->comp != NULL) {
            if (check(p, "fmi2Terminate", p->terminate(p->comp)) && rc == 0) {
                rc = 1;
            }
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
            dlclose(p->lib);
        }
        for (int i = 0; i < p->nparams; ++i) {
            free(p->params[i].s);
        }
        free(p->steps);
    }
    free(plans);
    return rc;
}
