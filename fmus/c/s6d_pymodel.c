/* Model hooks (s6d_model.h) for our pythonfmu slaves: the Python bootstrap and the calls.
 *
 * The slave class (a subclass of pythonfmu.Fmi2Slave named in resources/slavemodule.txt)
 * follows the contract of fmus/adapters/contract.py (a typing.Protocol):
 *
 *  - the value table: `value_table` (a list indexed by value reference) with `value_is_real`,
 *    `value_is_real_input` (lists of bools of the same length) and `value_kinds` (2 an
 *    Integer, 3 a Boolean). Real get/set of those entries
 *    read and write the list directly, without a Python call; anything else (a parameter,
 *    a non-finite value, another type) goes to the slave's get_X and set_X methods, which check and
 *    name the variable;
 *  - do_step(t, h) -> bool, setup_experiment, enter/exit_initialization_mode, terminate,
 *    reset();
 *  - state_records() -> [(name, type, shape, bytes)] and load_state_records(records): the
 *    FMU state as typed records (s6d_state.h), never pickled code.
 *
 * Python is initialised (Py_InitializeEx(0)) only when the host has no interpreter, and is
 * NEVER finalised (pythonfmu's own binary writes into freed memory at process exit:
 * docs/toolchain.md); every hook holds the GIL; every exception becomes S6D_MODEL_ERROR with
 * a log line "<call>: <Type>: <message>", followed by " (File …, line N, in f)" where the
 * exception is not a ValueError (an input error's message names the value); the slave's log queue
 * is forwarded after every call. The interpreter must be the Python version the binary
 * was compiled for (docs/interfaces.md §5).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_model.h"

/* The interpreter version this binary needs (tests override the minor to provoke a mismatch). */
#ifndef PYFMI2_EXPECT_MAJOR
#define PYFMI2_EXPECT_MAJOR PY_MAJOR_VERSION
#endif
#ifndef PYFMI2_EXPECT_MINOR
#define PYFMI2_EXPECT_MINOR PY_MINOR_VERSION
#endif

#define TABLE_REAL 1u
#define TABLE_REAL_INPUT 2u
#define TABLE_INTEGER 4u
#define TABLE_BOOLEAN 8u

typedef struct {
    s6d_host host;
    PyObject *cls, *slave, *log_queue;
    PyObject *m_do_step, *m_get_real, *m_set_real;
    PyObject *table; /* slave.value_table */
    unsigned char *table_flags;
    size_t ntable;
    PyObject *str_results; /* keeps get_string's results alive */
} PyModel;

static pthread_mutex_t g_init_lock = PTHREAD_MUTEX_INITIALIZER;

/* --- logging and exceptions (GIL held) ------------------------------------------------- */

static void say(PyModel *m, s6d_model_status st, const char *category, const char *msg)
{
    m->host.log(m->host.glue, st, category, msg);
}

/* The last traceback entry of `tb` as " (File "f", line N, in g)" (new ref or NULL). */
static PyObject *where_line(PyObject *tb)
{
    PyObject *last = tb, *out = NULL;
    Py_INCREF(last);
    for (PyObject *next; (next = PyObject_GetAttrString(last, "tb_next")) != NULL && next != Py_None;) {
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
        out = PyUnicode_FromFormat(" (File \"%S\", line %S, in %S)", fname, lineno, func);
    }
    PyErr_Clear();
    Py_XDECREF(lineno);
    Py_XDECREF(frame);
    Py_XDECREF(code);
    Py_XDECREF(fname);
    Py_XDECREF(func);
    Py_DECREF(last);
    return out;
}

/* The pending exception as one line (written into buf); clears it. */
static void format_exception(const char *call, char *buf, size_t n)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    PyErr_Fetch(&type, &value, &tb);
    if (type == NULL) {
        snprintf(buf, n, "%s: failed (no Python exception set)", call);
        return;
    }
    PyErr_NormalizeException(&type, &value, &tb);
    const char *tname = PyType_Check(type) ? ((PyTypeObject *)type)->tp_name : "Exception";
    PyObject *vstr = value ? PyObject_Str(value) : NULL;
    PyErr_Clear();
    /* The models' input errors are ValueErrors (FmuInputError, StateError, ParameterError …) whose
       message says it all; any other exception is a bug, and where it was raised helps its report. */
    int input_error = PyErr_GivenExceptionMatches(type, PyExc_ValueError);
    PyObject *where = tb && !input_error ? where_line(tb) : NULL;
    PyObject *msg = where ? PyUnicode_FromFormat("%s: %s: %S%S", call, tname, vstr ? vstr : Py_None, where)
                          : PyUnicode_FromFormat("%s: %s: %S", call, tname, vstr ? vstr : Py_None);
    const char *utf8 = msg ? PyUnicode_AsUTF8(msg) : NULL;
    snprintf(buf, n, "%s", utf8 ? utf8 : "Python exception (could not be formatted)");
    PyErr_Clear();
    Py_XDECREF(msg);
    Py_XDECREF(vstr);
    Py_XDECREF(where);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
}

/* Forwards the slave's queued log messages to the host. */
static void drain_log(PyModel *m)
{
    if (m->log_queue == NULL || !PyList_Check(m->log_queue) || PyList_GET_SIZE(m->log_queue) == 0) {
        return;
    }
    Py_ssize_t n = PyList_GET_SIZE(m->log_queue);
    PyObject *items = PyList_GetSlice(m->log_queue, 0, n);
    if (items == NULL || PyList_SetSlice(m->log_queue, 0, n, NULL) != 0) {
        PyErr_Clear();
        Py_XDECREF(items);
        return;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *item = PyList_GET_ITEM(items, i);
        PyObject *st = PyObject_GetAttrString(item, "status");
        PyObject *cat = PyObject_GetAttrString(item, "category");
        PyObject *msg = PyObject_GetAttrString(item, "msg");
        PyObject *ms = msg ? PyObject_Str(msg) : NULL;
        long status = st ? PyLong_AsLong(st) : 0;
        PyErr_Clear();
        const char *cs = (cat && PyUnicode_Check(cat)) ? PyUnicode_AsUTF8(cat) : NULL;
        const char *text = ms ? PyUnicode_AsUTF8(ms) : NULL;
        PyErr_Clear();
        if (text != NULL) {
            say(m, (status >= 0 && status <= 4) ? (s6d_model_status)status : S6D_MODEL_OK, cs ? cs : "logAll", text);
        }
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
        Py_XDECREF(ms);
    }
    Py_DECREF(items);
}

static s6d_model_status py_error(PyModel *m, const char *call)
{
    char buf[1024];
    format_exception(call, buf, sizeof buf);
    drain_log(m);
    say(m, S6D_MODEL_ERROR, "logStatusError", buf);
    return S6D_MODEL_ERROR;
}

/* A call's end: `res` (stolen) NULL → the exception; else drain the log. */
static s6d_model_status finish(PyModel *m, PyObject *res, const char *call)
{
    if (res == NULL) {
        return py_error(m, call);
    }
    Py_DECREF(res);
    drain_log(m);
    return S6D_MODEL_OK;
}

#define WITH_GIL(expr)                                                                                             \
    PyGILState_STATE gil_ = PyGILState_Ensure();                                                                   \
    s6d_model_status st_ = (expr);                                                                                 \
    PyGILState_Release(gil_);                                                                                      \
    return st_;

/* --- Python and the slave ------------------------------------------------------------- */

static int ensure_python(char *err, size_t nerr)
{
    const char *v = Py_GetVersion();
    int major = 0, minor = 0;
    if (v == NULL || sscanf(v, "%d.%d", &major, &minor) != 2 || major != PYFMI2_EXPECT_MAJOR ||
        minor != PYFMI2_EXPECT_MINOR) {
        snprintf(err, nerr,
                 "fmi2Instantiate: Python version mismatch: this FMU binary was compiled for Python %d.%d but the "
                 "running interpreter is Python %d.%d (%s)",
                 PYFMI2_EXPECT_MAJOR, PYFMI2_EXPECT_MINOR, major, minor, v ? v : "?");
        return -1;
    }
    pthread_mutex_lock(&g_init_lock);
    if (!Py_IsInitialized()) {
        Py_InitializeEx(0);
        if (Py_IsInitialized()) {
            (void)PyEval_SaveThread(); /* release the GIL; Python lives until process exit */
        }
    }
    int ok = Py_IsInitialized();
    pthread_mutex_unlock(&g_init_lock);
    if (!ok) {
        snprintf(err, nerr, "fmi2Instantiate: Py_InitializeEx failed");
    }
    return ok ? 0 : -1;
}

static char *slave_module_name(const char *resources)
{
    char path[4096], line[512] = {0};
    if (resources == NULL) { /* the host gave no resources folder: the Python slave lives there */
        return NULL;
    }
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        return NULL;
    }
    char *r = fgets(line, sizeof line, f);
    fclose(f);
    if (r == NULL) {
        return NULL;
    }
    line[strcspn(line, " \t\r\n")] = '\0';
    if (line[0] == '\0') {
        return NULL;
    }
    char *out = malloc(strlen(line) + 1);
    if (out != NULL) {
        strcpy(out, line);
    }
    return out;
}

/* New reference to the class in `module` whose MRO holds "Fmi2Slave" deepest. */
static PyObject *find_slave_class(PyObject *module)
{
    PyObject *dict = PyModule_GetDict(module); /* borrowed */
    PyObject *key, *value, *best = NULL;
    Py_ssize_t pos = 0, best_depth = 0;
    while (PyDict_Next(dict, &pos, &key, &value)) {
        PyObject *mro = PyType_Check(value) ? ((PyTypeObject *)value)->tp_mro : NULL;
        for (Py_ssize_t i = 0; mro != NULL && i < PyTuple_GET_SIZE(mro); ++i) {
            const char *name = ((PyTypeObject *)PyTuple_GET_ITEM(mro, i))->tp_name;
            const char *dot = strrchr(name, '.');
            if (i > best_depth && strcmp(dot ? dot + 1 : name, "Fmi2Slave") == 0) {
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

static void release_slave(PyModel *m)
{
    Py_CLEAR(m->table);
    free(m->table_flags);
    m->table_flags = NULL;
    m->ntable = 0;
    Py_CLEAR(m->m_do_step);
    Py_CLEAR(m->m_get_real);
    Py_CLEAR(m->m_set_real);
    Py_CLEAR(m->log_queue);
    Py_CLEAR(m->str_results);
    Py_CLEAR(m->slave);
}

static int list_of(PyObject *o, Py_ssize_t n)
{
    return o != NULL && PyList_CheckExact(o) && (n < 0 || PyList_GET_SIZE(o) == n);
}

/* Binds the value table when the slave offers one; never raises. */
static void bind_value_table(PyModel *m)
{
    PyObject *values = PyObject_GetAttrString(m->slave, "value_table");
    PyObject *reals = values ? PyObject_GetAttrString(m->slave, "value_is_real") : NULL;
    PyObject *inputs = reals ? PyObject_GetAttrString(m->slave, "value_is_real_input") : NULL;
    PyObject *kinds = inputs ? PyObject_GetAttrString(m->slave, "value_kinds") : NULL;
    PyErr_Clear();
    Py_ssize_t n = list_of(values, -1) ? PyList_GET_SIZE(values) : -1;
    if (n >= 0 && list_of(reals, n) && list_of(inputs, n) && (m->table_flags = calloc((size_t)n + 1, 1)) != NULL) {
        int with_kinds = list_of(kinds, n);
        for (Py_ssize_t i = 0; i < n; ++i) {
            long kind = with_kinds ? PyLong_AsLong(PyList_GET_ITEM(kinds, i)) : 0;
            m->table_flags[i] = (unsigned char)((PyObject_IsTrue(PyList_GET_ITEM(reals, i)) == 1 ? TABLE_REAL : 0) |
                                                (PyObject_IsTrue(PyList_GET_ITEM(inputs, i)) == 1 ? TABLE_REAL_INPUT
                                                                                                   : 0) |
                                                (kind == 2 ? TABLE_INTEGER : kind == 3 ? TABLE_BOOLEAN : 0));
        }
        PyErr_Clear();
        m->table = values;
        m->ntable = (size_t)n;
        values = NULL;
    }
    Py_XDECREF(values);
    Py_XDECREF(reals);
    Py_XDECREF(inputs);
    Py_XDECREF(kinds);
}

/* 1 when every vr is a table entry with all of `flags` (and the table kept its size). */
static int table_covers(const PyModel *m, const unsigned vr[], size_t n, unsigned char flags)
{
    if (m->table == NULL || (size_t)PyList_GET_SIZE(m->table) != m->ntable) {
        return 0;
    }
    for (size_t i = 0; i < n; ++i) {
        if (vr[i] >= m->ntable || (m->table_flags[vr[i]] & flags) != flags) {
            return 0;
        }
    }
    return 1;
}

static int create_slave(PyModel *m)
{
    release_slave(m);
    PyObject *kwargs = Py_BuildValue("{s:s,s:s,s:n,s:O}", "instance_name", m->host.instance_name, "resources",
                                     m->host.resource_dir, "logger", (Py_ssize_t)(intptr_t)m, "visible",
                                     m->host.visible ? Py_True : Py_False);
    PyObject *args = kwargs ? PyTuple_New(0) : NULL;
    m->slave = args ? PyObject_Call(m->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (m->slave == NULL) {
        return -1;
    }
    m->log_queue = PyObject_CallMethod(m->slave, "_get_log_queue", NULL);
    PyErr_Clear();
    m->m_do_step = PyObject_GetAttrString(m->slave, "do_step");
    m->m_get_real = m->m_do_step ? PyObject_GetAttrString(m->slave, "get_real") : NULL;
    m->m_set_real = m->m_get_real ? PyObject_GetAttrString(m->slave, "set_real") : NULL;
    if (m->m_set_real == NULL) {
        release_slave(m);
        return -1;
    }
    bind_value_table(m);
    return 0;
}

/* Imports the slave module from resources/ and creates the slave. GIL held. */
static int load_slave(PyModel *m, const char **where)
{
    char *modname = slave_module_name(m->host.resource_dir);
    if (modname == NULL) {
        *where = "fmi2Instantiate: cannot read resources/slavemodule.txt";
        PyErr_SetString(PyExc_FileNotFoundError, m->host.resource_dir ? m->host.resource_dir : "(no resources folder)");
        return -1;
    }
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *res = PyUnicode_DecodeFSDefault(m->host.resource_dir);
    int ok = sys_path != NULL && res != NULL &&
             (PySequence_Contains(sys_path, res) == 1 || PyList_Insert(sys_path, 0, res) == 0);
    Py_XDECREF(res);
    *where = "fmi2Instantiate: import the slave module";
    PyObject *module = ok ? PyImport_ImportModule(modname) : NULL;
    free(modname);
    if (module == NULL) {
        return -1;
    }
    m->cls = find_slave_class(module);
    Py_DECREF(module);
    *where = "fmi2Instantiate: create the slave";
    return (m->cls != NULL && create_slave(m) == 0) ? 0 : -1;
}

void *s6d_model_instantiate(const s6d_host *host)
{
    char err[512];
    if (ensure_python(err, sizeof err) != 0) {
        host->log(host->glue, S6D_MODEL_ERROR, "logStatusError", err);
        return NULL;
    }
    PyModel *m = calloc(1, sizeof *m);
    if (m == NULL) {
        return NULL;
    }
    m->host = *host;
    PyGILState_STATE gil = PyGILState_Ensure();
    const char *where = "fmi2Instantiate";
    int ok = load_slave(m, &where) == 0;
    if (ok) {
        drain_log(m);
    } else {
        py_error(m, where);
        release_slave(m);
        Py_CLEAR(m->cls);
    }
    PyGILState_Release(gil);
    if (!ok) {
        free(m);
        return NULL;
    }
    return m;
}

void s6d_model_free(void *model)
{
    PyModel *m = model;
    PyGILState_STATE gil = PyGILState_Ensure();
    drain_log(m);
    release_slave(m);
    Py_CLEAR(m->cls);
    PyGILState_Release(gil);
    free(m);
}

/* --- lifecycle ------------------------------------------------------------------------ */

static s6d_model_status call0(PyModel *m, const char *method, const char *call)
{
    return finish(m, PyObject_CallMethod(m->slave, method, NULL), call);
}

static s6d_model_status setup(PyModel *m, double start, int stop_defined, double stop)
{
    PyObject *stop_o = stop_defined ? PyFloat_FromDouble(stop) : Py_NewRef(Py_None);
    PyObject *res = stop_o ? PyObject_CallMethod(m->slave, "setup_experiment", "(dOO)", start, stop_o, Py_None)
                           : NULL;
    Py_XDECREF(stop_o);
    return finish(m, res, "fmi2SetupExperiment");
}

s6d_model_status s6d_model_setup(void *model, double start_time, int stop_defined, double stop_time)
{
    WITH_GIL(setup(model, start_time, stop_defined, stop_time))
}

s6d_model_status s6d_model_enter_init(void *model)
{
    WITH_GIL(call0(model, "enter_initialization_mode", "fmi2EnterInitializationMode"))
}

s6d_model_status s6d_model_exit_init(void *model)
{
    WITH_GIL(call0(model, "exit_initialization_mode", "fmi2ExitInitializationMode"))
}

s6d_model_status s6d_model_terminate(void *model)
{
    WITH_GIL(call0(model, "terminate", "fmi2Terminate"))
}

/* slave.reset() when it has one (then the value table is bound again: reset may replace
 * it), else a new slave with the same arguments (what pythonfmu's own binary does). */
static s6d_model_status reset(PyModel *m)
{
    PyObject *fn = PyObject_GetAttrString(m->slave, "reset");
    PyErr_Clear();
    if (fn == NULL || !PyCallable_Check(fn)) {
        Py_XDECREF(fn);
        drain_log(m);
        return create_slave(m) == 0 ? S6D_MODEL_OK : py_error(m, "fmi2Reset: re-create the slave");
    }
    s6d_model_status st = finish(m, PyObject_CallNoArgs(fn), "fmi2Reset");
    Py_DECREF(fn);
    Py_CLEAR(m->table);
    free(m->table_flags);
    m->table_flags = NULL;
    m->ntable = 0;
    bind_value_table(m);
    return st;
}

s6d_model_status s6d_model_reset(void *model)
{
    WITH_GIL(reset(model))
}

static s6d_model_status do_step(PyModel *m, double t, double h)
{
    PyObject *args[2] = {PyFloat_FromDouble(t), PyFloat_FromDouble(h)};
    PyObject *res = (args[0] && args[1]) ? PyObject_Vectorcall(m->m_do_step, args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (res == NULL) {
        return py_error(m, "fmi2DoStep");
    }
    int ok = res == Py_True ? 1 : PyObject_IsTrue(res);
    Py_DECREF(res);
    if (ok < 0) {
        return py_error(m, "fmi2DoStep: the truth value of do_step's result");
    }
    drain_log(m);
    if (!ok) {
        say(m, S6D_MODEL_DISCARD, "logStatusDiscard", "fmi2DoStep: the slave's do_step returned False");
        return S6D_MODEL_DISCARD;
    }
    return S6D_MODEL_OK;
}

s6d_model_status s6d_model_do_step(void *model, double t, double h)
{
    WITH_GIL(do_step(model, t, h))
}

/* --- values --------------------------------------------------------------------------- */

static PyObject *vr_list(const unsigned vr[], size_t n)
{
    PyObject *l = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; l != NULL && i < n; ++i) {
        PyObject *o = PyLong_FromUnsignedLong(vr[i]);
        if (o == NULL) {
            Py_CLEAR(l);
            break;
        }
        PyList_SET_ITEM(l, (Py_ssize_t)i, o);
    }
    return l;
}

/* slave.<method>(vrs) as a new tuple of exactly n items. */
static PyObject *get_values(PyModel *m, PyObject *bound, const char *method, const unsigned vr[], size_t n)
{
    PyObject *vrs = vr_list(vr, n);
    PyObject *res = vrs == NULL ? NULL
                    : bound    ? PyObject_CallOneArg(bound, vrs)
                               : PyObject_CallMethod(m->slave, method, "(O)", vrs);
    Py_XDECREF(vrs);
    PyObject *t = res ? PySequence_Tuple(res) : NULL;
    Py_XDECREF(res);
    if (t != NULL && (size_t)PyTuple_GET_SIZE(t) != n) {
        PyErr_Format(PyExc_ValueError, "%s returned %zd values for %zu value references", method,
                     PyTuple_GET_SIZE(t), n);
        Py_CLEAR(t);
    }
    return t;
}

/* slave.<method>(vrs, values) with `values` a new list (stolen). */
static s6d_model_status set_values(PyModel *m, PyObject *bound, const char *method, const unsigned vr[], size_t n,
                                   PyObject *values, const char *call)
{
    PyObject *vrs = values ? vr_list(vr, n) : NULL;
    PyObject *res = vrs == NULL ? NULL
                    : bound    ? PyObject_CallFunctionObjArgs(bound, vrs, values, NULL)
                               : PyObject_CallMethod(m->slave, method, "(OO)", vrs, values);
    Py_XDECREF(vrs);
    Py_XDECREF(values);
    return finish(m, res, call);
}

static s6d_model_status get_float64(PyModel *m, const unsigned vr[], size_t n, double value[])
{
    PyObject *t = NULL;
    int table = table_covers(m, vr, n, TABLE_REAL);
    if (!table && (t = get_values(m, m->m_get_real, "get_real", vr, n)) == NULL) {
        return py_error(m, "fmi2GetReal");
    }
    for (size_t i = 0; i < n; ++i) {
        PyObject *o = table ? PyList_GET_ITEM(m->table, (Py_ssize_t)vr[i]) : PyTuple_GET_ITEM(t, (Py_ssize_t)i);
        double d = PyFloat_CheckExact(o) ? PyFloat_AS_DOUBLE(o) : PyFloat_AsDouble(o);
        if (d == -1.0 && PyErr_Occurred()) {
            Py_XDECREF(t);
            return py_error(m, "fmi2GetReal");
        }
        value[i] = d;
    }
    Py_XDECREF(t);
    if (!table) {
        drain_log(m);
    }
    return S6D_MODEL_OK;
}

s6d_model_status s6d_model_get_float64(void *model, const unsigned vr[], size_t n, double value[])
{
    WITH_GIL(get_float64(model, vr, n, value))
}

static s6d_model_status set_float64(PyModel *m, const unsigned vr[], size_t n, const double value[])
{
    int table = table_covers(m, vr, n, TABLE_REAL | TABLE_REAL_INPUT);
    for (size_t i = 0; table && i < n; ++i) {
        table = isfinite(value[i]); /* a NaN/inf goes to the slave, which refuses it by name */
    }
    if (table) {
        for (size_t i = 0; i < n; ++i) {
            PyObject *v = PyFloat_FromDouble(value[i]);
            if (v == NULL || PyList_SetItem(m->table, (Py_ssize_t)vr[i], v) < 0) { /* steals v */
                return py_error(m, "fmi2SetReal");
            }
        }
        return S6D_MODEL_OK;
    }
    PyObject *vals = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; vals != NULL && i < n; ++i) {
        PyList_SET_ITEM(vals, (Py_ssize_t)i, PyFloat_FromDouble(value[i]));
    }
    return set_values(m, m->m_set_real, "set_real", vr, n, vals, "fmi2SetReal");
}

s6d_model_status s6d_model_set_float64(void *model, const unsigned vr[], size_t n, const double value[])
{
    WITH_GIL(set_float64(model, vr, n, value))
}

/* Integer or Boolean values straight from the value table (no Python call); 0 if not covered. */
static int table_ints(PyModel *m, const unsigned vr[], size_t n, int value[], int as_bool)
{
    if (!table_covers(m, vr, n, as_bool ? TABLE_BOOLEAN : TABLE_INTEGER)) {
        return 0;
    }
    for (size_t i = 0; i < n; ++i) {
        PyObject *o = PyList_GET_ITEM(m->table, (Py_ssize_t)vr[i]);
        long v = as_bool ? PyObject_IsTrue(o) : PyLong_AsLong(o);
        if ((v == -1 && PyErr_Occurred()) || (!as_bool && (v < INT32_MIN || v > INT32_MAX))) {
            PyErr_Clear();
            return 0; /* the slave's own get names the problem */
        }
        value[i] = (int)v;
    }
    return 1;
}

static s6d_model_status get_int(PyModel *m, const char *method, const char *call, const unsigned vr[], size_t n,
                                int value[], int as_bool)
{
    if (table_ints(m, vr, n, value, as_bool)) {
        return S6D_MODEL_OK;
    }
    PyObject *t = get_values(m, NULL, method, vr, n);
    for (size_t i = 0; t != NULL && i < n; ++i) {
        PyObject *o = PyTuple_GET_ITEM(t, (Py_ssize_t)i);
        long v = as_bool ? PyObject_IsTrue(o) : PyLong_AsLong(o);
        if ((v == -1 && PyErr_Occurred()) || (!as_bool && (v < INT32_MIN || v > INT32_MAX))) {
            if (!PyErr_Occurred()) {
                PyErr_Format(PyExc_OverflowError, "value %ld does not fit an FMI Integer", v);
            }
            Py_CLEAR(t);
            break;
        }
        value[i] = (int)v;
    }
    s6d_model_status st = t ? S6D_MODEL_OK : py_error(m, call);
    Py_XDECREF(t);
    if (st == S6D_MODEL_OK) {
        drain_log(m);
    }
    return st;
}

s6d_model_status s6d_model_get_int32(void *model, const unsigned vr[], size_t n, int value[])
{
    WITH_GIL(get_int(model, "get_integer", "fmi2GetInteger", vr, n, value, 0))
}

s6d_model_status s6d_model_get_bool(void *model, const unsigned vr[], size_t n, int value[])
{
    WITH_GIL(get_int(model, "get_boolean", "fmi2GetBoolean", vr, n, value, 1))
}

static s6d_model_status set_int(PyModel *m, const char *method, const char *call, const unsigned vr[], size_t n,
                                const int value[], int as_bool)
{
    PyObject *vals = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; vals != NULL && i < n; ++i) {
        PyList_SET_ITEM(vals, (Py_ssize_t)i, as_bool ? PyBool_FromLong(value[i]) : PyLong_FromLong(value[i]));
    }
    return set_values(m, NULL, method, vr, n, vals, call);
}

s6d_model_status s6d_model_set_int32(void *model, const unsigned vr[], size_t n, const int value[])
{
    WITH_GIL(set_int(model, "set_integer", "fmi2SetInteger", vr, n, value, 0))
}

s6d_model_status s6d_model_set_bool(void *model, const unsigned vr[], size_t n, const int value[])
{
    WITH_GIL(set_int(model, "set_boolean", "fmi2SetBoolean", vr, n, value, 1))
}

static s6d_model_status get_string(PyModel *m, const unsigned vr[], size_t n, const char *value[])
{
    PyObject *t = get_values(m, NULL, "get_string", vr, n);
    for (size_t i = 0; t != NULL && i < n; ++i) {
        PyObject *s = PyTuple_GET_ITEM(t, (Py_ssize_t)i);
        const char *u = PyUnicode_Check(s) ? PyUnicode_AsUTF8(s) : NULL;
        if (u == NULL) {
            if (!PyErr_Occurred()) {
                PyErr_Format(PyExc_TypeError, "get_string returned a non-str value %R", s);
            }
            Py_CLEAR(t);
            break;
        }
        value[i] = u; /* valid while m->str_results holds the tuple */
    }
    if (t == NULL) {
        return py_error(m, "fmi2GetString");
    }
    Py_XSETREF(m->str_results, t);
    drain_log(m);
    return S6D_MODEL_OK;
}

s6d_model_status s6d_model_get_string(void *model, const unsigned vr[], size_t n, const char *value[])
{
    WITH_GIL(get_string(model, vr, n, value))
}

static s6d_model_status set_string(PyModel *m, const unsigned vr[], size_t n, const char *const value[])
{
    PyObject *vals = PyList_New((Py_ssize_t)n);
    for (size_t i = 0; vals != NULL && i < n; ++i) {
        PyObject *v = PyUnicode_DecodeUTF8(value[i], (Py_ssize_t)strlen(value[i]), "strict");
        if (v == NULL) {
            Py_CLEAR(vals);
            break;
        }
        PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
    }
    if (vals == NULL) {
        return py_error(m, "fmi2SetString (not UTF-8)");
    }
    return set_values(m, NULL, "set_string", vr, n, vals, "fmi2SetString");
}

s6d_model_status s6d_model_set_string(void *model, const unsigned vr[], size_t n, const char *const value[])
{
    WITH_GIL(set_string(model, vr, n, value))
}

/* --- FMU state as records ------------------------------------------------------------- */

/* One (name, type, shape, bytes) tuple of state_records() into the writer. */
static int put_record(s6d_state_writer *w, PyObject *item)
{
    const char *name;
    int type;
    PyObject *shape, *data;
    if (!PyArg_ParseTuple(item, "siO!S", &name, &type, &PyTuple_Type, &shape, &data)) {
        return -1;
    }
    Py_ssize_t ndim = PyTuple_GET_SIZE(shape);
    uint64_t dims[S6D_STATE_MAX_NDIM], items = 1;
    if (ndim > (Py_ssize_t)S6D_STATE_MAX_NDIM || s6d_rec_item_size((s6d_rec_type)type) == 0) {
        PyErr_Format(PyExc_ValueError, "state record %s: type %d rank %zd not representable", name, type, ndim);
        return -1;
    }
    for (Py_ssize_t i = 0; i < ndim; ++i) {
        dims[i] = (uint64_t)PyLong_AsUnsignedLongLong(PyTuple_GET_ITEM(shape, i));
        items *= dims[i];
    }
    if (PyErr_Occurred() || items * s6d_rec_item_size((s6d_rec_type)type) != (uint64_t)PyBytes_GET_SIZE(data)) {
        PyErr_Format(PyExc_ValueError, "state record %s: %zd bytes do not match its shape", name,
                     PyBytes_GET_SIZE(data));
        return -1;
    }
    if (s6d_state_put(w, name, (s6d_rec_type)type, (unsigned)ndim, dims, PyBytes_AS_STRING(data)) != 0) {
        PyErr_Format(PyExc_ValueError, "state record %s: exceeds the state's bounds", name);
        return -1;
    }
    return 0;
}

static s6d_model_status save_state(PyModel *m, s6d_state_writer *w)
{
    PyObject *records = PyObject_CallMethod(m->slave, "state_records", NULL);
    PyObject *seq = records ? PySequence_Fast(records, "state_records() must return a list") : NULL;
    Py_XDECREF(records);
    int ok = seq != NULL;
    for (Py_ssize_t i = 0; ok && i < PySequence_Fast_GET_SIZE(seq); ++i) {
        ok = put_record(w, PySequence_Fast_GET_ITEM(seq, i)) == 0;
    }
    Py_XDECREF(seq);
    if (!ok) {
        return py_error(m, "fmi2GetFMUstate");
    }
    drain_log(m);
    return S6D_MODEL_OK;
}

s6d_model_status s6d_model_save_state(void *model, s6d_state_writer *w)
{
    WITH_GIL(save_state(model, w))
}

/* The checked records as [(name, type, shape, bytes)] for load_state_records. */
static PyObject *records_list(const s6d_state_records *r)
{
    PyObject *list = PyList_New((Py_ssize_t)r->count);
    for (size_t i = 0; list != NULL && i < r->count; ++i) {
        const s6d_record *rec = &r->rec[i];
        PyObject *shape = PyTuple_New(rec->ndim);
        for (unsigned k = 0; shape != NULL && k < rec->ndim; ++k) {
            PyTuple_SET_ITEM(shape, k, PyLong_FromUnsignedLongLong(rec->dims[k]));
        }
        PyObject *item = shape ? Py_BuildValue("(s#iNy#)", rec->name, (Py_ssize_t)rec->name_len, (int)rec->type,
                                               shape, (const char *)rec->data, (Py_ssize_t)rec->nbytes)
                               : NULL;
        if (item == NULL) {
            Py_CLEAR(list);
            break;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, item);
    }
    return list;
}

static s6d_model_status load_state(PyModel *m, const s6d_state_records *records)
{
    PyObject *list = records_list(records);
    PyObject *res = list ? PyObject_CallMethod(m->slave, "load_state_records", "(O)", list) : NULL;
    Py_XDECREF(list);
    return finish(m, res, "fmi2SetFMUstate");
}

s6d_model_status s6d_model_load_state(void *model, const s6d_state_records *records)
{
    WITH_GIL(load_state(model, records))
}
