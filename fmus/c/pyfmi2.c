/*
 * pyfmi2.c - FMI 2.0 co-simulation binary for pythonfmu slaves (no C++).
 *
 * Replaces binaries/linux64/<modelIdentifier>.so of an FMU built by pythonfmu 0.7.0 and
 * drives the same Python slave class (a subclass of pythonfmu.Fmi2Slave named in
 * resources/slavemodule.txt).  Differences to pythonfmu's own C++ binary:
 *
 *  - Python is initialised once (Py_InitializeEx(0)) only when the hosting process has no
 *    interpreter yet, and it is NEVER finalised: no static destructors, no unload hook,
 *    nothing runs at process exit (pythonfmu's binary writes into freed memory there).
 *  - Every entry point takes the GIL with PyGILState_Ensure/Release.
 *  - The slave class is found in the imported module's namespace (the class whose MRO holds
 *    "Fmi2Slave" deepest, first one wins), without re-executing the module's source.
 *  - Hot path: do_step/get_real/set_real are bound once per instance.  When the slave's
 *    class does not override get_real/set_real, each Real variable's getter/setter callable
 *    is looked up once (lazily) and called directly, with the same semantics as
 *    Fmi2Slave.get_real (float(getter())) and Fmi2Slave.set_real (setter(float)).
 *  - Every Python exception becomes fmi2Error (never a crash) and is reported to the host
 *    logger (category "logStatusError") as "<where>: <Type>: <message> (File ..., line N,
 *    in func)".  The slave's own log queue (self.log(...)) is drained after every call.
 *  - Logging policy: messages with status >= fmi2Warning are always forwarded; fmi2OK
 *    messages only when debug logging is on (and, if categories were given to
 *    fmi2SetDebugLogging, only for those categories).  '%' is escaped as "%%" because the
 *    FMI logger treats the message as a printf format.
 *  - fmi2Reset calls slave.reset() when the slave has one, else re-creates the slave
 *    object with the same arguments (what pythonfmu's binary does).
 *
 * Build: gcc -O2 -Wall -Wextra -Werror -fPIC -shared -I<python include> pyfmi2.c
 * (not linked against libpython: the symbols come from the hosting process).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <pthread.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* The interpreter version this binary needs (tests override the minor to provoke a mismatch). */
#ifndef PYFMI2_EXPECT_MAJOR
#define PYFMI2_EXPECT_MAJOR PY_MAJOR_VERSION
#endif
#ifndef PYFMI2_EXPECT_MINOR
#define PYFMI2_EXPECT_MINOR PY_MINOR_VERSION
#endif

#ifndef S6D_FMU_GUID
#error "S6D_FMU_GUID must be defined: the build compiles the model description's GUID in"
#endif

#define COMP_MAGIC 0x50594d49u  /* "PYMI" */
#define STATE_MAGIC 0x50595354u /* "PYST" */
#define FREED_MAGIC 0xdeadbeefu
#define MAX_CACHED_VR 1000000u

typedef struct {
    uint32_t magic;
    fmi2CallbackFunctions cb;
    char *instance_name;
    char *resources;     /* decoded filesystem path of resources/ */
    int visible;
    int logging_on;
    char **categories;
    size_t ncategories;
    PyObject *cls;       /* slave class */
    PyObject *slave;     /* slave instance */
    PyObject *log_queue; /* slave._get_log_queue() */
    PyObject *vars;      /* slave.vars */
    PyObject *m_do_step, *m_get_real, *m_set_real;
    int fast_get, fast_set;
    PyObject **getters, **setters; /* per value reference; NULL = not resolved yet */
    unsigned char *resolved;       /* 0 unknown, 1 fast, 2 no fast path */
    size_t ncache;
    PyObject *str_results; /* keeps fmi2GetString results alive */
    /* The value-table protocol of our adapters (fmus/adapters/base.py): the slave's
     * `_values` list indexed by value reference, and per value reference the flags
     * TABLE_REAL (a Real variable) and TABLE_REAL_INPUT (a Real input, settable in
     * any mode).  Real get/set then read and write the list directly, without a
     * Python call; anything else (a parameter, a non-finite value) goes to the slave's
     * own set_real/get_real, which checks and names the variable. */
    PyObject *table;
    unsigned char *table_flags;
    size_t ntable;
    double last_successful_time;
    int wants_terminate;
} Comp;

typedef struct {
    uint32_t magic;
    PyObject *state;
    PyObject *bytes; /* cached serialisation (SerializedFMUstateSize -> SerializeFMUstate) */
} State;

/* Process-wide objects, created once under the GIL and never released. */
static pthread_mutex_t g_init_lock = PTHREAD_MUTEX_INITIALIZER;
static PyObject *g_real_cls;      /* pythonfmu.variables.Real */
static PyObject *g_base_get_real; /* pythonfmu.fmi2slave.Fmi2Slave.get_real */
static PyObject *g_base_set_real;

/* ------------------------------------------------------------------------------------ */
/* logging                                                                               */

static void raw_log(const fmi2CallbackFunctions *cb, const char *instance, fmi2Status st,
                    const char *category, const char *msg)
{
    if (cb == NULL || cb->logger == NULL) {
        return;
    }
    size_t n = 0;
    for (const char *p = msg; *p; ++p) {
        n += (*p == '%') ? 2 : 1;
    }
    char *esc = malloc(n + 1);
    if (esc == NULL) {
        return;
    }
    char *q = esc;
    for (const char *p = msg; *p; ++p) {
        *q++ = *p;
        if (*p == '%') {
            *q++ = '%';
        }
    }
    *q = '\0';
    cb->logger(cb->componentEnvironment, instance ? instance : "", st, category, esc);
    free(esc);
}

static void comp_log(Comp *c, fmi2Status st, const char *category, const char *msg)
{
    if (st == fmi2OK || st == fmi2Pending) {
        if (!c->logging_on) {
            return;
        }
        if (c->ncategories > 0) {
            int found = 0;
            for (size_t i = 0; i < c->ncategories && !found; ++i) {
                found = category != NULL && strcmp(c->categories[i], category) == 0;
            }
            if (!found) {
                return;
            }
        }
    }
    raw_log(&c->cb, c->instance_name, st, category, msg);
}

/* Formats the pending Python exception (GIL held) into a new UTF-8 C string; clears it. */
static char *format_exception(const char *where)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) {
        size_t n = strlen(where) + 64;
        char *s = malloc(n);
        if (s) {
            snprintf(s, n, "%s: failed (no Python exception set)", where);
        }
        return s;
    }
    PyErr_NormalizeException(&type, &value, &tb);
    const char *tname = PyType_Check(type) ? ((PyTypeObject *)type)->tp_name : "Exception";
    PyObject *vstr = value ? PyObject_Str(value) : NULL;
    if (vstr == NULL) {
        PyErr_Clear();
    }
    PyObject *where_line = NULL;
    if (tb != NULL) {
        PyObject *last = tb;
        Py_INCREF(last);
        for (;;) {
            PyObject *next = PyObject_GetAttrString(last, "tb_next");
            if (next == NULL || next == Py_None) {
                Py_XDECREF(next);
                break;
            }
            Py_DECREF(last);
            last = next;
        }
        PyErr_Clear();
        PyObject *lineno = PyObject_GetAttrString(last, "tb_lineno");
        PyObject *frame = PyObject_GetAttrString(last, "tb_frame");
        PyObject *code = frame ? PyObject_GetAttrString(frame, "f_code") : NULL;
        PyObject *fname = code ? PyObject_GetAttrString(code, "co_filename") : NULL;
        PyObject *func = code ? PyObject_GetAttrString(code, "co_name") : NULL;
        if (lineno && fname && func) {
            where_line = PyUnicode_FromFormat(" (File \"%S\", line %S, in %S)", fname, lineno, func);
        }
        PyErr_Clear();
        Py_XDECREF(lineno);
        Py_XDECREF(frame);
        Py_XDECREF(code);
        Py_XDECREF(fname);
        Py_XDECREF(func);
        Py_DECREF(last);
    }
    PyObject *msg = where_line
        ? PyUnicode_FromFormat("%s: %s: %S%S", where, tname, vstr ? vstr : Py_None, where_line)
        : PyUnicode_FromFormat("%s: %s: %S", where, tname, vstr ? vstr : Py_None);
    char *out = NULL;
    const char *utf8 = msg ? PyUnicode_AsUTF8(msg) : NULL;
    if (utf8 != NULL) {
        out = strdup(utf8);
    }
    PyErr_Clear();
    Py_XDECREF(msg);
    Py_XDECREF(vstr);
    Py_XDECREF(where_line);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    if (out == NULL) {
        out = strdup("Python exception (could not be formatted)");
    }
    return out;
}

/* Forwards the slave's queued LogMsg objects to the host logger (GIL held). */
static void drain_log(Comp *c)
{
    if (c->log_queue == NULL || !PyList_Check(c->log_queue)) {
        return;
    }
    Py_ssize_t n = PyList_GET_SIZE(c->log_queue);
    if (n == 0) {
        return;
    }
    PyObject *items = PyList_GetSlice(c->log_queue, 0, n);
    if (items == NULL || PyList_SetSlice(c->log_queue, 0, n, NULL) != 0) {
        PyErr_Clear();
        Py_XDECREF(items);
        return;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *item = PyList_GET_ITEM(items, i);
        PyObject *st = PyObject_GetAttrString(item, "status");
        PyObject *cat = PyObject_GetAttrString(item, "category");
        PyObject *m = PyObject_GetAttrString(item, "msg");
        PyObject *ms = m ? PyObject_Str(m) : NULL;
        long status = st ? PyLong_AsLong(st) : 0;
        if (status < fmi2OK || status > fmi2Pending) {
            status = fmi2OK;
        }
        PyErr_Clear();
        const char *cs = (cat && PyUnicode_Check(cat)) ? PyUnicode_AsUTF8(cat) : NULL;
        const char *mstr = ms ? PyUnicode_AsUTF8(ms) : NULL;
        PyErr_Clear();
        if (mstr != NULL) {
            comp_log(c, (fmi2Status)status, cs, mstr);
        }
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(m);
        Py_XDECREF(ms);
    }
    Py_DECREF(items);
}

/* Reports the pending exception; returns fmi2Error.  GIL held. */
static fmi2Status py_error(Comp *c, const char *where)
{
    char *msg = format_exception(where);
    drain_log(c);
    comp_log(c, fmi2Error, "logStatusError", msg ? msg : where);
    free(msg);
    return fmi2Error;
}

/* Common end of a call: result -> status, drain log.  Steals `res`.  GIL held. */
static fmi2Status finish(Comp *c, PyObject *res, const char *where)
{
    if (res == NULL) {
        return py_error(c, where);
    }
    Py_DECREF(res);
    drain_log(c);
    return fmi2OK;
}

static Comp *get_comp(fmi2Component comp)
{
    Comp *c = (Comp *)comp;
    if (c == NULL || c->magic != COMP_MAGIC || c->slave == NULL) {
        return NULL;
    }
    return c;
}

static fmi2Status bad_args(Comp *c, const char *where)
{
    char buf[256];
    snprintf(buf, sizeof buf, "%s: invalid argument (NULL or foreign pointer)", where);
    comp_log(c, fmi2Error, "logStatusError", buf);
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------ */
/* Python setup                                                                          */

static int ensure_python(char *err, size_t nerr)
{
    const char *v = Py_GetVersion();
    int major = 0, minor = 0;
    if (v == NULL || sscanf(v, "%d.%d", &major, &minor) != 2 || major != PYFMI2_EXPECT_MAJOR ||
        minor != PYFMI2_EXPECT_MINOR) {
        snprintf(err, nerr,
                 "Python version mismatch: this FMU binary was compiled for Python %d.%d but "
                 "the running interpreter is Python %d.%d (%s)",
                 PYFMI2_EXPECT_MAJOR, PYFMI2_EXPECT_MINOR, major, minor, v ? v : "?");
        return -1;
    }
    pthread_mutex_lock(&g_init_lock);
    if (!Py_IsInitialized()) {
        Py_InitializeEx(0);
        if (!Py_IsInitialized()) {
            pthread_mutex_unlock(&g_init_lock);
            snprintf(err, nerr, "Py_InitializeEx failed");
            return -1;
        }
        (void)PyEval_SaveThread(); /* release the GIL; Python lives until process exit */
    }
    pthread_mutex_unlock(&g_init_lock);
    return 0;
}

/* GIL held.  Imports pythonfmu's Real class and base get_real/set_real once. */
static int ensure_globals(void)
{
    if (g_real_cls != NULL) {
        return 0;
    }
    PyObject *vars_mod = PyImport_ImportModule("pythonfmu.variables");
    PyObject *slave_mod = vars_mod ? PyImport_ImportModule("pythonfmu.fmi2slave") : NULL;
    PyObject *base = slave_mod ? PyObject_GetAttrString(slave_mod, "Fmi2Slave") : NULL;
    PyObject *real = vars_mod ? PyObject_GetAttrString(vars_mod, "Real") : NULL;
    PyObject *gr = base ? PyObject_GetAttrString(base, "get_real") : NULL;
    PyObject *sr = base ? PyObject_GetAttrString(base, "set_real") : NULL;
    Py_XDECREF(vars_mod);
    Py_XDECREF(slave_mod);
    Py_XDECREF(base);
    if (real == NULL || gr == NULL || sr == NULL) {
        Py_XDECREF(real);
        Py_XDECREF(gr);
        Py_XDECREF(sr);
        return -1;
    }
    g_real_cls = real;
    g_base_get_real = gr;
    g_base_set_real = sr;
    return 0;
}

static int hexval(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* file:///p, file:/p, file://localhost/p or a plain path -> decoded path (malloc'd). */
static char *uri_to_path(const char *uri)
{
    const char *p = uri;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            if (strncmp(p, "localhost/", 10) == 0) {
                p += 9;
            } else if (*p != '/') {
                return NULL; /* remote host */
            }
        }
    }
    size_t n = strlen(p);
    char *out = malloc(n + 1);
    if (out == NULL) {
        return NULL;
    }
    size_t j = 0;
    for (size_t i = 0; i < n; ++i) {
        int h1, h2;
        if (p[i] == '%' && i + 2 < n && (h1 = hexval(p[i + 1])) >= 0 &&
            (h2 = hexval(p[i + 2])) >= 0) {
            out[j++] = (char)(h1 * 16 + h2);
            i += 2;
        } else {
            out[j++] = p[i];
        }
    }
    while (j > 1 && out[j - 1] == '/') {
        --j;
    }
    out[j] = '\0';
    return out;
}

static char *read_first_line(const char *path)
{
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        return NULL;
    }
    char buf[1024];
    char *r = fgets(buf, sizeof buf, f);
    fclose(f);
    if (r == NULL) {
        return NULL;
    }
    size_t n = strlen(buf);
    while (n > 0 && (buf[n - 1] == '\n' || buf[n - 1] == '\r' || buf[n - 1] == ' ' ||
                     buf[n - 1] == '\t')) {
        buf[--n] = '\0';
    }
    char *s = buf;
    while (*s == ' ' || *s == '\t') {
        ++s;
    }
    return *s ? strdup(s) : NULL;
}

/* 1 if both files can be read and have identical bytes. */
static int same_file_contents(const char *a, const char *b)
{
    FILE *fa = fopen(a, "rb");
    FILE *fb = fopen(b, "rb");
    int same = fa != NULL && fb != NULL;
    while (same) {
        char ba[4096], bb[4096];
        size_t na = fread(ba, 1, sizeof ba, fa);
        size_t nb = fread(bb, 1, sizeof bb, fb);
        if (na != nb || memcmp(ba, bb, na) != 0) {
            same = 0;
        } else if (na == 0) {
            break;
        }
    }
    if (fa) fclose(fa);
    if (fb) fclose(fb);
    return same;
}

/* New reference to the class in `module` whose MRO holds "Fmi2Slave" at the deepest index. */
static PyObject *find_slave_class(PyObject *module)
{
    PyObject *dict = PyModule_GetDict(module); /* borrowed */
    PyObject *key, *value, *best = NULL;
    Py_ssize_t pos = 0, best_depth = 0;
    while (PyDict_Next(dict, &pos, &key, &value)) {
        if (!PyType_Check(value)) {
            continue;
        }
        PyObject *mro = ((PyTypeObject *)value)->tp_mro; /* borrowed tuple */
        if (mro == NULL || !PyTuple_Check(mro)) {
            continue;
        }
        for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(mro); ++i) {
            PyObject *t = PyTuple_GET_ITEM(mro, i);
            if (!PyType_Check(t)) {
                continue;
            }
            const char *name = ((PyTypeObject *)t)->tp_name;
            const char *dot = strrchr(name, '.');
            if (dot) {
                name = dot + 1;
            }
            if (i > best_depth && strcmp(name, "Fmi2Slave") == 0) {
                best = value;
                best_depth = i;
            }
        }
    }
    if (best == NULL) {
        PyErr_Format(PyExc_RuntimeError, "no subclass of Fmi2Slave found in module %R", module);
        return NULL;
    }
    Py_INCREF(best);
    return best;
}

static void clear_var_cache(Comp *c)
{
    for (size_t i = 0; i < c->ncache; ++i) {
        Py_XDECREF(c->getters[i]);
        Py_XDECREF(c->setters[i]);
    }
    free(c->getters);
    free(c->setters);
    free(c->resolved);
    c->getters = c->setters = NULL;
    c->resolved = NULL;
    c->ncache = 0;
}

static void release_slave(Comp *c)
{
    clear_var_cache(c);
    Py_CLEAR(c->table);
    free(c->table_flags);
    c->table_flags = NULL;
    c->ntable = 0;
    Py_CLEAR(c->m_do_step);
    Py_CLEAR(c->m_get_real);
    Py_CLEAR(c->m_set_real);
    Py_CLEAR(c->log_queue);
    Py_CLEAR(c->vars);
    Py_CLEAR(c->str_results);
    Py_CLEAR(c->slave);
}

/* Is `name` of type(slave) the base Fmi2Slave implementation? */
static int not_overridden(PyObject *slave, const char *name, PyObject *base_fn)
{
    PyObject *fn = PyObject_GetAttrString((PyObject *)Py_TYPE(slave), name);
    int same = fn != NULL && fn == base_fn;
    Py_XDECREF(fn);
    PyErr_Clear();
    return same;
}

#define TABLE_REAL 1u
#define TABLE_REAL_INPUT 2u

/* Binds the slave's value table when it offers one (`_values`, `_real_vars`,
 * `_real_inputs`: lists of equal length).  GIL held; never raises. */
static void bind_value_table(Comp *c)
{
    PyObject *values = PyObject_GetAttrString(c->slave, "_values");
    PyObject *reals = values ? PyObject_GetAttrString(c->slave, "_real_vars") : NULL;
    PyObject *inputs = reals ? PyObject_GetAttrString(c->slave, "_real_inputs") : NULL;
    PyErr_Clear();
    if (inputs != NULL && PyList_CheckExact(values) && PyList_CheckExact(reals) && PyList_CheckExact(inputs)
        && PyList_GET_SIZE(values) == PyList_GET_SIZE(reals) && PyList_GET_SIZE(values) == PyList_GET_SIZE(inputs)) {
        size_t n = (size_t)PyList_GET_SIZE(values);
        unsigned char *flags = calloc(n ? n : 1, 1);
        if (flags != NULL) {
            for (size_t i = 0; i < n; ++i) {
                flags[i] = (unsigned char)((PyObject_IsTrue(PyList_GET_ITEM(reals, (Py_ssize_t)i)) == 1 ? TABLE_REAL : 0)
                                           | (PyObject_IsTrue(PyList_GET_ITEM(inputs, (Py_ssize_t)i)) == 1
                                                  ? TABLE_REAL_INPUT : 0));
            }
            PyErr_Clear();
            c->table = values;
            c->table_flags = flags;
            c->ntable = n;
            values = NULL; /* reference kept in c->table */
        }
    }
    Py_XDECREF(values);
    Py_XDECREF(reals);
    Py_XDECREF(inputs);
}

/* 1 when every vr is in the value table with all of `flags` (and the table still has its size). */
static int table_covers(const Comp *c, const fmi2ValueReference vr[], size_t nvr, unsigned char flags)
{
    if (c->table == NULL || (size_t)PyList_GET_SIZE(c->table) != c->ntable) {
        return 0;
    }
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= c->ntable || (c->table_flags[vr[i]] & flags) != flags) {
            return 0;
        }
    }
    return 1;
}

/* Creates the slave object and binds the hot methods.  GIL held.  0 ok, -1 exception. */
static int create_slave(Comp *c)
{
    release_slave(c);
    PyObject *kwargs = Py_BuildValue("{s:s,s:s,s:n,s:O}", "instance_name", c->instance_name,
                                     "resources", c->resources, "logger", (Py_ssize_t)(intptr_t)c,
                                     "visible", c->visible ? Py_True : Py_False);
    if (kwargs == NULL) {
        return -1;
    }
    PyObject *args = PyTuple_New(0);
    PyObject *slave = args ? PyObject_Call(c->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_DECREF(kwargs);
    if (slave == NULL) {
        return -1;
    }
    c->slave = slave;
    c->log_queue = PyObject_CallMethod(slave, "_get_log_queue", NULL);
    if (c->log_queue == NULL) {
        PyErr_Clear();
    }
    c->vars = PyObject_GetAttrString(slave, "vars");
    if (c->vars == NULL) {
        PyErr_Clear();
    }
    c->m_do_step = PyObject_GetAttrString(slave, "do_step");
    c->m_get_real = c->m_do_step ? PyObject_GetAttrString(slave, "get_real") : NULL;
    c->m_set_real = c->m_get_real ? PyObject_GetAttrString(slave, "set_real") : NULL;
    if (c->m_set_real == NULL) {
        release_slave(c);
        return -1;
    }
    c->fast_get = c->vars != NULL && g_real_cls != NULL && not_overridden(slave, "get_real", g_base_get_real);
    c->fast_set = c->vars != NULL && g_real_cls != NULL && not_overridden(slave, "set_real", g_base_set_real);
    bind_value_table(c);
    return 0;
}

/* Resolves the cached getter/setter of Real variable `vr`.  1 fast path, 0 not (no error). */
static int resolve_real(Comp *c, fmi2ValueReference vr)
{
    if (vr < c->ncache && c->resolved[vr]) {
        return c->resolved[vr] == 1;
    }
    if (vr >= MAX_CACHED_VR) {
        return 0;
    }
    if (vr >= c->ncache) {
        size_t n = c->ncache ? c->ncache : 16;
        while (n <= vr) {
            n *= 2;
        }
        PyObject **g = realloc(c->getters, n * sizeof *g);
        if (g == NULL) return 0;
        c->getters = g;
        PyObject **s = realloc(c->setters, n * sizeof *s);
        if (s == NULL) return 0;
        c->setters = s;
        unsigned char *r = realloc(c->resolved, n);
        if (r == NULL) return 0;
        c->resolved = r;
        for (size_t i = c->ncache; i < n; ++i) {
            c->getters[i] = c->setters[i] = NULL;
            c->resolved[i] = 0;
        }
        c->ncache = n;
    }
    c->resolved[vr] = 2;
    PyObject *key = PyLong_FromUnsignedLong(vr);
    PyObject *var = key ? PyObject_GetItem(c->vars, key) : NULL;
    Py_XDECREF(key);
    if (var == NULL) {
        PyErr_Clear();
        return 0;
    }
    if (PyObject_IsInstance(var, g_real_cls) == 1) {
        PyObject *g = PyObject_GetAttrString(var, "getter");
        PyObject *s = PyObject_GetAttrString(var, "setter");
        PyErr_Clear();
        if (g && s && PyCallable_Check(g) && PyCallable_Check(s)) {
            c->getters[vr] = g;
            c->setters[vr] = s;
            c->resolved[vr] = 1;
        } else {
            Py_XDECREF(g);
            Py_XDECREF(s);
        }
    }
    PyErr_Clear();
    Py_DECREF(var);
    return c->resolved[vr] == 1;
}

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *l = PyList_New((Py_ssize_t)nvr);
    if (l == NULL) {
        return NULL;
    }
    for (size_t i = 0; i < nvr; ++i) {
        PyObject *o = PyLong_FromUnsignedLong(vr[i]);
        if (o == NULL) {
            Py_DECREF(l);
            return NULL;
        }
        PyList_SET_ITEM(l, (Py_ssize_t)i, o);
    }
    return l;
}

/* Calls slave.<method>(vrs) and returns a new reference to a tuple of exactly nvr items. */
static PyObject *call_getter(Comp *c, PyObject *bound, const char *method,
                             const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *vrs = vr_list(vr, nvr);
    if (vrs == NULL) {
        return NULL;
    }
    PyObject *res = bound ? PyObject_CallOneArg(bound, vrs)
                          : PyObject_CallMethod(c->slave, method, "(O)", vrs);
    Py_DECREF(vrs);
    if (res == NULL) {
        return NULL;
    }
    PyObject *t = PySequence_Tuple(res);
    Py_DECREF(res);
    if (t != NULL && (size_t)PyTuple_GET_SIZE(t) != nvr) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references",
                     method, PyTuple_GET_SIZE(t), nvr);
        Py_CLEAR(t);
    }
    return t;
}

/* Calls slave.<method>(vrs, values) with `values` a new list (stolen). */
static PyObject *call_setter(Comp *c, PyObject *bound, const char *method,
                             const fmi2ValueReference vr[], size_t nvr, PyObject *values)
{
    if (values == NULL) {
        return NULL;
    }
    PyObject *vrs = vr_list(vr, nvr);
    if (vrs == NULL) {
        Py_DECREF(values);
        return NULL;
    }
    PyObject *res = bound ? PyObject_CallFunctionObjArgs(bound, vrs, values, NULL)
                          : PyObject_CallMethod(c->slave, method, "(OO)", vrs, values);
    Py_DECREF(vrs);
    Py_DECREF(values);
    return res;
}

/* ------------------------------------------------------------------------------------ */
/* FMI 2.0 API                                                                           */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nCategories > 0 && categories == NULL) {
        return bad_args(c, "fmi2SetDebugLogging");
    }
    for (size_t i = 0; i < c->ncategories; ++i) {
        free(c->categories[i]);
    }
    free(c->categories);
    c->categories = NULL;
    c->ncategories = 0;
    c->logging_on = loggingOn ? 1 : 0;
    if (nCategories > 0) {
        c->categories = calloc(nCategories, sizeof *c->categories);
        if (c->categories == NULL) {
            return fmi2Error;
        }
        for (size_t i = 0; i < nCategories; ++i) {
            if (categories[i] != NULL) {
                c->categories[c->ncategories++] = strdup(categories[i]);
            }
        }
    }
    return fmi2OK;
}

static void free_comp_memory(Comp *c)
{
    for (size_t i = 0; i < c->ncategories; ++i) {
        free(c->categories[i]);
    }
    free(c->categories);
    free(c->instance_name);
    free(c->resources);
    c->magic = FREED_MAGIC;
    free(c);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    const char *iname = instanceName ? instanceName : "";
    char err[512];
    if (functions == NULL) {
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, S6D_FMU_GUID) != 0) {
        snprintf(err, sizeof err, "fmi2Instantiate: GUID %s is not this binary's %s",
                 fmuGUID ? fmuGUID : "(null)", S6D_FMU_GUID);
        raw_log(functions, iname, fmi2Error, "logStatusError", err);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        raw_log(functions, iname, fmi2Error, "logStatusError",
                "fmi2Instantiate: this FMU supports co-simulation only");
        return NULL;
    }
    if (fmuResourceLocation == NULL) {
        raw_log(functions, iname, fmi2Error, "logStatusError",
                "fmi2Instantiate: fmuResourceLocation is NULL");
        return NULL;
    }
    if (ensure_python(err, sizeof err) != 0) {
        raw_log(functions, iname, fmi2Error, "logStatusError", err);
        return NULL;
    }
    Comp *c = calloc(1, sizeof *c);
    if (c == NULL) {
        return NULL;
    }
    c->magic = COMP_MAGIC;
    c->cb = *functions;
    c->instance_name = strdup(iname);
    c->resources = uri_to_path(fmuResourceLocation);
    c->visible = visible ? 1 : 0;
    c->logging_on = loggingOn ? 1 : 0;
    if (c->instance_name == NULL || c->resources == NULL) {
        snprintf(err, sizeof err, "fmi2Instantiate: cannot use resource location '%s'",
                 fmuResourceLocation);
        raw_log(functions, iname, fmi2Error, "logStatusError", err);
        free_comp_memory(c);
        return NULL;
    }
    size_t plen = strlen(c->resources) + 32;
    char *txt = malloc(plen);
    char *modname = NULL;
    char *guid_file = NULL;
    if (txt != NULL) {
        snprintf(txt, plen, "%s/fmu_guid.txt", c->resources);
        guid_file = read_first_line(txt);
    }
    if (guid_file == NULL || strcmp(guid_file, S6D_FMU_GUID) != 0) {
        snprintf(err, sizeof err, "fmi2Instantiate: the resources at %s are not this FMU's "
                 "(fmu_guid.txt says %s, this binary is %s)", c->resources,
                 guid_file ? guid_file : "nothing", S6D_FMU_GUID);
        raw_log(functions, iname, fmi2Error, "logStatusError", err);
        free(guid_file);
        free(txt);
        free_comp_memory(c);
        return NULL;
    }
    free(guid_file);
    if (txt != NULL) {
        snprintf(txt, plen, "%s/slavemodule.txt", c->resources);
        modname = read_first_line(txt);
        free(txt);
    }
    if (modname == NULL) {
        snprintf(err, sizeof err, "fmi2Instantiate: cannot read %s/slavemodule.txt",
                 c->resources);
        raw_log(functions, iname, fmi2Error, "logStatusError", err);
        free_comp_memory(c);
        return NULL;
    }

    PyGILState_STATE gil = PyGILState_Ensure();
    const char *where = "fmi2Instantiate";
    PyObject *module = NULL;
    int ok = 0;
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *res_str = PyUnicode_DecodeFSDefault(c->resources);
    if (sys_path == NULL || res_str == NULL) {
        Py_XDECREF(res_str);
        where = "fmi2Instantiate: sys.path";
        goto done;
    }
    int has = PySequence_Contains(sys_path, res_str);
    if (has == 0) {
        has = PyList_Insert(sys_path, 0, res_str) == 0 ? 1 : -1;
    }
    Py_DECREF(res_str);
    if (has < 0) {
        where = "fmi2Instantiate: sys.path";
        goto done;
    }
    if (ensure_globals() != 0) {
        PyErr_Clear(); /* no fast path for get_real/set_real; the slave import decides */
    }
    module = PyImport_ImportModule(modname);
    if (module == NULL) {
        where = "fmi2Instantiate: import slave module";
        goto done;
    }
    /* Same module name already imported from another FMU's resources (TOOLCHAIN.md): the
       loaded one is used.  Warn if its source differs from this FMU's, else note it. */
    PyObject *file = PyObject_GetAttrString(module, "__file__");
    const char *fs = (file && PyUnicode_Check(file)) ? PyUnicode_AsUTF8(file) : NULL;
    if (fs != NULL && strncmp(fs, c->resources, strlen(c->resources)) != 0) {
        size_t n = strlen(c->resources) + strlen(modname) + 8;
        char *mine = malloc(n);
        int same = 0;
        if (mine != NULL) {
            snprintf(mine, n, "%s/%s.py", c->resources, modname);
            same = same_file_contents(fs, mine);
            free(mine);
        }
        snprintf(err, sizeof err,
                 "module '%s' was already imported from %s (%s), not from this FMU's "
                 "resources %s: the loaded module is used",
                 modname, fs, same ? "same source" : "DIFFERENT or unreadable source",
                 c->resources);
        comp_log(c, same ? fmi2OK : fmi2Warning, same ? "logAll" : "logStatusWarning", err);
    }
    Py_XDECREF(file);
    PyErr_Clear();
    c->cls = find_slave_class(module);
    if (c->cls == NULL) {
        where = "fmi2Instantiate: find slave class";
        goto done;
    }
    if (create_slave(c) != 0) {
        where = "fmi2Instantiate: create slave";
        goto done;
    }
    drain_log(c);
    ok = 1;
done:
    if (!ok) {
        char *msg = format_exception(where);
        raw_log(functions, iname, fmi2Error, "logStatusError", msg ? msg : where);
        free(msg);
        release_slave(c);
        Py_CLEAR(c->cls);
    }
    Py_XDECREF(module);
    PyGILState_Release(gil);
    free(modname);
    if (!ok) {
        free_comp_memory(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return;
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    drain_log(c);
    release_slave(c);
    Py_CLEAR(c->cls);
    PyGILState_Release(gil);
    free_comp_memory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    c->last_successful_time = startTime;
    c->wants_terminate = 0;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : (Py_INCREF(Py_None), Py_None);
    PyObject *tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : (Py_INCREF(Py_None), Py_None);
    PyObject *res = (stop && tol) ? PyObject_CallMethod(c->slave, "setup_experiment", "(dOO)",
                                                        startTime, stop, tol)
                                  : NULL;
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    fmi2Status st = finish(c, res, "fmi2SetupExperiment");
    PyGILState_Release(gil);
    return st;
}

static fmi2Status call_noargs(fmi2Component comp, const char *method, const char *where)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *res = PyObject_CallMethod(c->slave, method, NULL);
    fmi2Status st = finish(c, res, where);
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return call_noargs(c, "enter_initialization_mode", "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return call_noargs(c, "exit_initialization_mode", "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    return call_noargs(c, "terminate", "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st;
    PyObject *reset = PyObject_GetAttrString(c->slave, "reset");
    if (reset != NULL && PyCallable_Check(reset)) {
        PyObject *res = PyObject_CallNoArgs(reset);
        Py_DECREF(reset);
        st = finish(c, res, "fmi2Reset");
        /* reset() may have replaced the variables or the log queue */
        clear_var_cache(c);
        PyObject *q = PyObject_CallMethod(c->slave, "_get_log_queue", NULL);
        PyObject *v = PyObject_GetAttrString(c->slave, "vars");
        PyErr_Clear();
        Py_XSETREF(c->log_queue, q);
        Py_XSETREF(c->vars, v);
        c->fast_get = c->fast_get && v != NULL;
        c->fast_set = c->fast_set && v != NULL;
    } else {
        Py_XDECREF(reset);
        PyErr_Clear();
        drain_log(c);
        st = create_slave(c) == 0 ? fmi2OK : py_error(c, "fmi2Reset: re-create slave");
        if (st == fmi2OK) {
            drain_log(c);
        }
    }
    c->wants_terminate = 0;
    PyGILState_Release(gil);
    return st;
}

/* --- Real ------------------------------------------------------------------------------ */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2GetReal");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st = fmi2OK;
    if (table_covers(c, vr, nvr, TABLE_REAL)) {
        for (size_t i = 0; i < nvr; ++i) {
            PyObject *o = PyList_GET_ITEM(c->table, (Py_ssize_t)vr[i]);
            double d = PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
            if (d == -1.0 && PyErr_Occurred()) {
                st = py_error(c, "fmi2GetReal");
                break;
            }
            value[i] = d;
        }
        PyGILState_Release(gil);
        return st;
    }
    int fast = c->fast_get;
    for (size_t i = 0; fast && i < nvr; ++i) {
        fast = resolve_real(c, vr[i]);
    }
    if (fast) {
        for (size_t i = 0; i < nvr; ++i) {
            PyObject *r = PyObject_CallNoArgs(c->getters[vr[i]]);
            if (r == NULL) {
                st = py_error(c, "fmi2GetReal");
                break;
            }
            double d = PyFloat_AsDouble(r);
            Py_DECREF(r);
            if (d == -1.0 && PyErr_Occurred()) {
                st = py_error(c, "fmi2GetReal");
                break;
            }
            value[i] = d;
        }
    } else {
        PyObject *t = call_getter(c, c->m_get_real, "get_real", vr, nvr);
        for (size_t i = 0; t != NULL && i < nvr; ++i) {
            double d = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
            if (d == -1.0 && PyErr_Occurred()) {
                Py_CLEAR(t);
                break;
            }
            value[i] = d;
        }
        st = t ? fmi2OK : py_error(c, "fmi2GetReal");
        Py_XDECREF(t);
    }
    if (st == fmi2OK) {
        drain_log(c);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2SetReal");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st = fmi2OK;
    int table = table_covers(c, vr, nvr, TABLE_REAL | TABLE_REAL_INPUT);
    for (size_t i = 0; table && i < nvr; ++i) {
        table = isfinite(value[i]); /* a NaN/inf goes to the slave, which refuses it by name */
    }
    if (table) {
        for (size_t i = 0; i < nvr; ++i) {
            PyObject *v = PyFloat_FromDouble(value[i]);
            if (v == NULL || PyList_SetItem(c->table, (Py_ssize_t)vr[i], v) < 0) { /* steals v */
                st = py_error(c, "fmi2SetReal");
                break;
            }
        }
        PyGILState_Release(gil);
        return st;
    }
    int fast = c->fast_set;
    for (size_t i = 0; fast && i < nvr; ++i) {
        fast = resolve_real(c, vr[i]);
    }
    if (fast) {
        for (size_t i = 0; i < nvr; ++i) {
            PyObject *v = PyFloat_FromDouble(value[i]);
            PyObject *r = v ? PyObject_CallOneArg(c->setters[vr[i]], v) : NULL;
            Py_XDECREF(v);
            if (r == NULL) {
                st = py_error(c, "fmi2SetReal");
                break;
            }
            Py_DECREF(r);
        }
        if (st == fmi2OK) {
            drain_log(c);
        }
    } else {
        PyObject *vals = PyList_New((Py_ssize_t)nvr);
        for (size_t i = 0; vals != NULL && i < nvr; ++i) {
            PyObject *v = PyFloat_FromDouble(value[i]);
            if (v == NULL) {
                Py_CLEAR(vals);
                break;
            }
            PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
        }
        st = finish(c, call_setter(c, c->m_set_real, "set_real", vr, nvr, vals), "fmi2SetReal");
    }
    PyGILState_Release(gil);
    return st;
}

/* --- Integer / Boolean / String ------------------------------------------------------ */

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2GetInteger");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *t = call_getter(c, NULL, "get_integer", vr, nvr);
    for (size_t i = 0; t != NULL && i < nvr; ++i) {
        long v = PyLong_AsLong(PyTuple_GET_ITEM(t, i));
        if (v == -1 && PyErr_Occurred()) {
            Py_CLEAR(t);
            break;
        }
        if (v < INT32_MIN || v > INT32_MAX) {
            PyErr_Format(PyExc_OverflowError, "Integer value %ld out of range", v);
            Py_CLEAR(t);
            break;
        }
        value[i] = (fmi2Integer)v;
    }
    fmi2Status st = t ? fmi2OK : py_error(c, "fmi2GetInteger");
    Py_XDECREF(t);
    if (st == fmi2OK) {
        drain_log(c);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2GetBoolean");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *t = call_getter(c, NULL, "get_boolean", vr, nvr);
    for (size_t i = 0; t != NULL && i < nvr; ++i) {
        int b = PyObject_IsTrue(PyTuple_GET_ITEM(t, i));
        if (b < 0) {
            Py_CLEAR(t);
            break;
        }
        value[i] = b ? fmi2True : fmi2False;
    }
    fmi2Status st = t ? fmi2OK : py_error(c, "fmi2GetBoolean");
    Py_XDECREF(t);
    if (st == fmi2OK) {
        drain_log(c);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2GetString");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *t = call_getter(c, NULL, "get_string", vr, nvr);
    for (size_t i = 0; t != NULL && i < nvr; ++i) {
        PyObject *s = PyTuple_GET_ITEM(t, i);
        const char *u = PyUnicode_Check(s) ? PyUnicode_AsUTF8(s) : NULL;
        if (u == NULL) {
            if (!PyErr_Occurred()) {
                PyErr_Format(PyExc_TypeError, "get_string returned a non-str value %R", s);
            }
            Py_CLEAR(t);
            break;
        }
        value[i] = u; /* valid while c->str_results holds the tuple */
    }
    fmi2Status st = fmi2OK;
    if (t != NULL) {
        Py_XSETREF(c->str_results, t);
        drain_log(c);
    } else {
        st = py_error(c, "fmi2GetString");
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2SetInteger");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *vals = PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; vals != NULL && i < nvr; ++i) {
        PyObject *v = PyLong_FromLong(value[i]);
        if (v == NULL) {
            Py_CLEAR(vals);
            break;
        }
        PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
    }
    fmi2Status st = finish(c, call_setter(c, NULL, "set_integer", vr, nvr, vals), "fmi2SetInteger");
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2SetBoolean");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *vals = PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; vals != NULL && i < nvr; ++i) {
        PyList_SET_ITEM(vals, (Py_ssize_t)i, PyBool_FromLong(value[i]));
    }
    fmi2Status st = finish(c, call_setter(c, NULL, "set_boolean", vr, nvr, vals), "fmi2SetBoolean");
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return bad_args(c, "fmi2SetString");
    }
    for (size_t i = 0; i < nvr; ++i) {
        if (value[i] == NULL) {
            return bad_args(c, "fmi2SetString");
        }
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *vals = PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; vals != NULL && i < nvr; ++i) {
        PyObject *v = PyUnicode_FromString(value[i]);
        if (v == NULL) {
            Py_CLEAR(vals);
            break;
        }
        PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
    }
    fmi2Status st = finish(c, call_setter(c, NULL, "set_string", vr, nvr, vals), "fmi2SetString");
    PyGILState_Release(gil);
    return st;
}

/* --- FMU state ------------------------------------------------------------------------ */

static State *get_state(fmi2FMUstate s)
{
    State *st = (State *)s;
    return (st != NULL && st->magic == STATE_MAGIC) ? st : NULL;
}

/* Stores `obj` (stolen) in *slot, reusing a valid existing State.  GIL held. */
static int store_state(fmi2FMUstate *slot, PyObject *obj)
{
    State *st = get_state(*slot);
    if (st == NULL) {
        st = calloc(1, sizeof *st);
        if (st == NULL) {
            Py_DECREF(obj);
            return -1;
        }
        st->magic = STATE_MAGIC;
        *slot = st;
    }
    Py_XSETREF(st->state, obj);
    Py_CLEAR(st->bytes);
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL) {
        return bad_args(c, "fmi2GetFMUstate");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st;
    PyObject *obj = PyObject_CallMethod(c->slave, "_get_fmu_state", NULL);
    if (obj == NULL) {
        st = py_error(c, "fmi2GetFMUstate");
    } else if (store_state(FMUstate, obj) != 0) {
        st = bad_args(c, "fmi2GetFMUstate: out of memory");
    } else {
        drain_log(c);
        st = fmi2OK;
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    State *s = get_state(FMUstate);
    if (s == NULL) {
        return bad_args(c, "fmi2SetFMUstate");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *res = PyObject_CallMethod(c->slave, "_set_fmu_state", "(O)", s->state);
    fmi2Status st = finish(c, res, "fmi2SetFMUstate");
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL || *FMUstate == NULL) {
        return fmi2OK;
    }
    State *s = get_state(*FMUstate);
    if (s == NULL) {
        return bad_args(c, "fmi2FreeFMUstate: not an FMU state of this binary");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    Py_CLEAR(s->state);
    Py_CLEAR(s->bytes);
    PyGILState_Release(gil);
    s->magic = FREED_MAGIC;
    free(s);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Ensures s->bytes holds the serialisation of s->state.  GIL held.  0 ok, -1 exception. */
static int serialize(Comp *c, State *s)
{
    if (s->bytes != NULL) {
        return 0;
    }
    PyObject *b = PyObject_CallMethod(c->slave, "_fmu_state_to_bytes", "(O)", s->state);
    if (b == NULL) {
        return -1;
    }
    if (!PyBytes_Check(b)) {
        PyObject *bb = PyBytes_FromObject(b);
        Py_DECREF(b);
        if (bb == NULL) {
            return -1;
        }
        b = bb;
    }
    s->bytes = b;
    return 0;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate, size_t *size)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    State *s = get_state(FMUstate);
    if (s == NULL || size == NULL) {
        return bad_args(c, "fmi2SerializedFMUstateSize");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st = fmi2OK;
    if (serialize(c, s) != 0) {
        st = py_error(c, "fmi2SerializedFMUstateSize");
    } else {
        *size = (size_t)PyBytes_GET_SIZE(s->bytes);
        drain_log(c);
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    State *s = get_state(FMUstate);
    if (s == NULL || (serializedState == NULL && size > 0)) {
        return bad_args(c, "fmi2SerializeFMUstate");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st = fmi2OK;
    if (serialize(c, s) != 0) {
        st = py_error(c, "fmi2SerializeFMUstate");
    } else {
        size_t n = (size_t)PyBytes_GET_SIZE(s->bytes);
        if (size < n) {
            char buf[160];
            snprintf(buf, sizeof buf,
                     "fmi2SerializeFMUstate: buffer of %zu bytes, the state needs %zu", size, n);
            comp_log(c, fmi2Error, "logStatusError", buf);
            st = fmi2Error;
        } else {
            memcpy(serializedState, PyBytes_AS_STRING(s->bytes), n);
            Py_CLEAR(s->bytes);
            drain_log(c);
        }
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (FMUstate == NULL || (serializedState == NULL && size > 0)) {
        return bad_args(c, "fmi2DeSerializeFMUstate");
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st;
    PyObject *b = PyBytes_FromStringAndSize(serializedState, (Py_ssize_t)size);
    PyObject *obj = b ? PyObject_CallMethod(c->slave, "_fmu_state_from_bytes", "(O)", b) : NULL;
    Py_XDECREF(b);
    if (obj == NULL) {
        st = py_error(c, "fmi2DeSerializeFMUstate");
    } else if (store_state(FMUstate, obj) != 0) {
        st = bad_args(c, "fmi2DeSerializeFMUstate: out of memory");
    } else {
        drain_log(c);
        st = fmi2OK;
    }
    PyGILState_Release(gil);
    return st;
}

/* --- not supported -------------------------------------------------------------------- */

static fmi2Status unsupported(fmi2Component comp, const char *what)
{
    Comp *c = get_comp(comp);
    if (c != NULL) {
        char buf[160];
        snprintf(buf, sizeof buf, "%s is not supported by this FMU", what);
        comp_log(c, fmi2Error, "logStatusError", buf);
    }
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep");
}

/* --- stepping and status -------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status st = fmi2OK;
    PyObject *args[2];
    args[0] = PyFloat_FromDouble(currentCommunicationPoint);
    args[1] = PyFloat_FromDouble(communicationStepSize);
    PyObject *res = (args[0] && args[1]) ? PyObject_Vectorcall(c->m_do_step, args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (res == NULL) {
        st = py_error(c, "fmi2DoStep");
    } else {
        int ok = (res == Py_True) ? 1 : PyObject_IsTrue(res);
        Py_DECREF(res);
        if (ok < 0) {
            st = py_error(c, "fmi2DoStep: truth value of do_step's result");
        } else {
            drain_log(c);
            if (ok) {
                c->last_successful_time = currentCommunicationPoint + communicationStepSize;
            } else {
                c->last_successful_time = currentCommunicationPoint;
                c->wants_terminate = 1;
                comp_log(c, fmi2Discard, "logStatusDiscard", "fmi2DoStep: do_step returned False");
                st = fmi2Discard;
            }
        }
    }
    PyGILState_Release(gil);
    return st;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (value == NULL) {
        return bad_args(c, "fmi2GetRealStatus");
    }
    if (s == fmi2LastSuccessfulTime) {
        *value = c->last_successful_time;
        return fmi2OK;
    }
    comp_log(c, fmi2Discard, "logStatusDiscard", "fmi2GetRealStatus: unsupported status kind");
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value)
{
    Comp *c = get_comp(comp);
    if (c == NULL) {
        return fmi2Error;
    }
    if (value == NULL) {
        return bad_args(c, "fmi2GetBooleanStatus");
    }
    if (s == fmi2Terminated) {
        *value = c->wants_terminate ? fmi2True : fmi2False;
        return fmi2OK;
    }
    comp_log(c, fmi2Discard, "logStatusDiscard", "fmi2GetBooleanStatus: unsupported status kind");
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

/* Model-exchange functions are declared in fmi2Functions.h but not exported: this binary is
   co-simulation only (the model description declares no ModelExchange). */
