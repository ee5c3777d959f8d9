/*
 * hyperstable_export.c -- the FMI 2.0 co-simulation binary of hyperstable's FMUs.
 *
 * Replaces pythonfmu's stock export library (see ../shared/FMI_NOTES.md) for three
 * reasons:
 *  1. It links to nothing but libc and libdl.  Every Python C-API function is looked
 *     up with dlsym at fmi2Instantiate: in a Python host they are already in the
 *     process; in a plain C host the libpython recorded at export (resources/
 *     python_runtime.txt, overridable by HYPERSTABLE_PYTHON_LIB and
 *     HYPERSTABLE_PYTHONHOME) is dlopen'ed RTLD_GLOBAL and initialised once.  So the
 *     FMU loads in C/C++ importers ("undefined symbol: _Py_NoneStruct" cannot occur).
 *  2. The interpreter it starts is never finalised, so nothing runs at process
 *     exit: the stock library's use-after-free in its interpreter teardown, which
 *     aborts C hosts at exit, has no counterpart here.
 *  3. A Python exception becomes fmi2Error with a logged message, never fmi2Fatal,
 *     and a slave may return any fmi2Status (e.g. fmi2Error from
 *     exit_initialization_mode for an invalid parameter).
 *
 * All logic lives in the Python module hyperstable_fmi_bridge (in resources/),
 * whose Instance methods return an int: the fmi2Status, plus 16 when log messages
 * are waiting; this file only marshals arguments and forwards the log.  Messages
 * of status fmi2Discard and worse always reach the importer's logger (a refused
 * input or parameter must never be silent); the rest only with loggingOn.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

typedef struct _object PyObject;
typedef long Py_ssize_t_;

/* ---- the C-API functions used, resolved at run time ----------------------- */
static int (*p_IsInitialized)(void);
static void (*p_InitializeEx)(int);
static void *(*p_SaveThread)(void);
static int (*p_GILEnsure)(void);
static void (*p_GILRelease)(int);
static PyObject *(*p_Import)(const char *);
static PyObject *(*p_GetAttr)(PyObject *, const char *);
static PyObject *(*p_CallObject)(PyObject *, PyObject *);
static PyObject *(*p_VaBuild)(const char *, va_list);
static PyObject *(*p_ErrOccurred)(void);
static void (*p_ErrFetch)(PyObject **, PyObject **, PyObject **);
static PyObject *(*p_Str)(PyObject *);
static const char *(*p_AsUTF8)(PyObject *);
static long (*p_AsLong)(PyObject *);
static PyObject *(*p_MemView)(char *, Py_ssize_t_, int);
static char *(*p_BytesAsString)(PyObject *);
static Py_ssize_t_ (*p_BytesSize)(PyObject *);
static PyObject *(*p_TupleGet)(PyObject *, Py_ssize_t_);
static Py_ssize_t_ (*p_TupleSize)(PyObject *);
static void (*p_DecRef)(PyObject *);
static void (*p_IncRef)(PyObject *);

#define PyBUF_READ 0x100
#define PyBUF_WRITE 0x200
/* value arrays travel as memoryviews over the caller's buffers (no copies) */
#define VIEW(ptr, count, size, flags) p_MemView((char *)(ptr), (Py_ssize_t_)((count) * (size)), flags)

static int g_ready = 0;
static void *g_lib = NULL;
static PyObject *g_bridge = NULL;

enum { M_GET_REAL, M_GET_INTEGER, M_GET_BOOLEAN, M_SET_REAL, M_SET_INTEGER, M_SET_BOOLEAN, M_DO_STEP, M_COUNT };
static const char *METHOD_NAMES[M_COUNT] = {"get_real", "get_integer", "get_boolean", "set_real",
                                            "set_integer", "set_boolean", "do_step"};

typedef struct {
    PyObject *obj;                 /* hyperstable_fmi_bridge.Instance */
    PyObject *methods[M_COUNT];    /* its bound methods of the per-step calls */
    double *fast;                  /* values of the fast Real variables, shared with Python */
    unsigned char *fast_kind;      /* per value reference: 0 Python, 1 input, 2 output */
    size_t nfast;
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    double last_time;
    PyObject *strings;             /* keeps the strings of the last fmi2GetString alive */
} Inst;

/* ---- logging ----------------------------------------------------------------- */
static void log_c(const fmi2CallbackFunctions *cb, const char *name, fmi2Status s,
                  const char *category, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (cb && cb->logger) {
        /* the message is the format string (importers that do not format, like
           fmpy, print it as it is): escape '%' so that those that do print it right */
        char esc[4096];
        size_t j = 0;
        for (size_t i = 0; buf[i] && j + 2 < sizeof esc; i++) {
            if (buf[i] == '%') esc[j++] = '%';
            esc[j++] = buf[i];
        }
        esc[j] = 0;
        cb->logger(cb->componentEnvironment, name ? name : "", s, category, esc);
    } else {
        fprintf(stderr, "[%s] %s\n", name ? name : "hyperstable", buf);
    }
}

/* An exception that escaped the bridge (it should not): log it, clear it. */
static void log_exception(Inst *in, const char *where)
{
    PyObject *t = NULL, *v = NULL, *tb = NULL;
    p_ErrFetch(&t, &v, &tb);
    const char *text = "unknown error";
    PyObject *s = v ? p_Str(v) : NULL;
    if (s) text = p_AsUTF8(s);
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "%s failed: %s", where,
          text ? text : "unknown error");
    if (s) p_DecRef(s);
    if (t) p_DecRef(t);
    if (v) p_DecRef(v);
    if (tb) p_DecRef(tb);
}

/* Forward the messages the bridge queued: a tuple of (status, category, text). */
static void flush_log(Inst *in)
{
    PyObject *m = p_GetAttr(in->obj, "take_log");
    PyObject *msgs = m ? p_CallObject(m, NULL) : NULL;
    if (m) p_DecRef(m);
    if (!msgs) { log_exception(in, "take_log"); return; }
    Py_ssize_t_ n = p_TupleSize(msgs);
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *item = p_TupleGet(msgs, i);
        int status = (int)p_AsLong(p_TupleGet(item, 0));
        const char *cat = p_AsUTF8(p_TupleGet(item, 1));
        const char *text = p_AsUTF8(p_TupleGet(item, 2));
        if (status >= fmi2Discard || in->logging_on)
            log_c(&in->cb, in->name, (fmi2Status)status, cat, "%s", text ? text : "");
    }
    p_DecRef(msgs);
}

/* Call in->obj.<method>(*args built from fmt) and return the fmi2Status it gives.
 * If out is not NULL the method returns (code, object) and *out gets a new
 * reference to the object. */
static fmi2Status call(Inst *in, const char *method, PyObject **out, const char *fmt, ...)
{
    int gil = p_GILEnsure();
    fmi2Status st = fmi2Error;
    PyObject *args = NULL;
    if (fmt) {
        va_list ap;
        va_start(ap, fmt);
        args = p_VaBuild(fmt, ap);
        va_end(ap);
    }
    PyObject *m = p_GetAttr(in->obj, method);
    PyObject *res = (m && (args || !fmt)) ? p_CallObject(m, args) : NULL;
    if (m) p_DecRef(m);
    if (args) p_DecRef(args);
    if (!res) {
        log_exception(in, method);
    } else {
        PyObject *code = out ? p_TupleGet(res, 0) : res;
        long c = code ? p_AsLong(code) : (long)fmi2Error;
        if (p_ErrOccurred()) { log_exception(in, method); c = fmi2Error; }
        st = (fmi2Status)(c & 15);
        if (out) {
            *out = p_TupleGet(res, 1);
            if (*out) p_IncRef(*out);
        }
        if (c & 16) flush_log(in);
        p_DecRef(res);
    }
    p_GILRelease(gil);
    return st;
}

/* ---- finding and starting Python ----------------------------------------------- */
static int read_runtime(const char *resources, char *lib, char *home, size_t len)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/python_runtime.txt", resources);
    FILE *f = fopen(path, "r");
    if (!f) return 0;
    char line[4000];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        if (!strncmp(line, "lib=", 4)) snprintf(lib, len, "%s", line + 4);
        if (!strncmp(line, "home=", 5)) snprintf(home, len, "%s", line + 5);
    }
    fclose(f);
    return 1;
}

#define RESOLVE(var, name) \
    do { *(void **)(&var) = dlsym(h, name); if (!var) { missing = name; goto fail; } } while (0)

static int start_python(const char *resources, char *err, size_t errlen)
{
    if (g_ready) return 1;
    void *h = RTLD_DEFAULT;
    const char *missing = NULL;
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        char lib[4096] = "", home[4096] = "";
        read_runtime(resources, lib, home, sizeof lib);
        const char *env_lib = getenv("HYPERSTABLE_PYTHON_LIB");
        const char *env_home = getenv("HYPERSTABLE_PYTHONHOME");
        if (env_lib && *env_lib) snprintf(lib, sizeof lib, "%s", env_lib);
        if (env_home && *env_home) snprintf(home, sizeof home, "%s", env_home);
        if (!*lib || access(lib, R_OK) != 0) {
            snprintf(err, errlen,
                     "the Python runtime this FMU was exported with is missing: libpython '%s' "
                     "not found. Point the FMU at a Python (the same minor version, with numpy "
                     "installed) by setting HYPERSTABLE_PYTHON_LIB=/path/to/libpython3.X.so and "
                     "HYPERSTABLE_PYTHONHOME=<its prefix>, or re-export the FMU on this machine",
                     lib);
            return 0;
        }
        if (*home && access(home, R_OK) != 0) {
            snprintf(err, errlen,
                     "the Python home '%s' recorded at export is missing; set "
                     "HYPERSTABLE_PYTHONHOME to the prefix of the Python of '%s'", home, lib);
            return 0;
        }
        g_lib = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (!g_lib) {
            snprintf(err, errlen, "cannot load the Python runtime '%s': %s (set "
                     "HYPERSTABLE_PYTHON_LIB to a loadable libpython)", lib, dlerror());
            return 0;
        }
        h = g_lib;
        if (*home && !(getenv("PYTHONHOME") && *getenv("PYTHONHOME") && !env_home))
            setenv("PYTHONHOME", home, 1);
    }
    RESOLVE(p_IsInitialized, "Py_IsInitialized");
    RESOLVE(p_InitializeEx, "Py_InitializeEx");
    RESOLVE(p_SaveThread, "PyEval_SaveThread");
    RESOLVE(p_GILEnsure, "PyGILState_Ensure");
    RESOLVE(p_GILRelease, "PyGILState_Release");
    RESOLVE(p_Import, "PyImport_ImportModule");
    RESOLVE(p_GetAttr, "PyObject_GetAttrString");
    RESOLVE(p_CallObject, "PyObject_CallObject");
    RESOLVE(p_VaBuild, "Py_VaBuildValue");
    RESOLVE(p_ErrOccurred, "PyErr_Occurred");
    RESOLVE(p_ErrFetch, "PyErr_Fetch");
    RESOLVE(p_Str, "PyObject_Str");
    RESOLVE(p_AsUTF8, "PyUnicode_AsUTF8");
    RESOLVE(p_AsLong, "PyLong_AsLong");
    RESOLVE(p_MemView, "PyMemoryView_FromMemory");
    RESOLVE(p_BytesAsString, "PyBytes_AsString");
    RESOLVE(p_BytesSize, "PyBytes_Size");
    RESOLVE(p_TupleGet, "PyTuple_GetItem");
    RESOLVE(p_TupleSize, "PyTuple_Size");
    RESOLVE(p_DecRef, "Py_DecRef");
    RESOLVE(p_IncRef, "Py_IncRef");
    if (!p_IsInitialized()) {
        p_InitializeEx(0);      /* no signal handlers: the host owns them */
        p_SaveThread();         /* release the GIL; every call takes it again */
        /* never finalised: nothing of Python runs at process exit */
    }
    g_ready = 1;
    return 1;
fail:
    snprintf(err, errlen, "the Python runtime lacks '%s' (not a CPython 3 libpython?)", missing);
    return 0;
}

static PyObject *build(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    PyObject *o = p_VaBuild(fmt, ap);
    va_end(ap);
    return o;
}

/* getattr(owner, attr)(*args); a new reference or NULL with the exception set */
static PyObject *call_attr(PyObject *owner, const char *attr, PyObject *args)
{
    PyObject *m = owner ? p_GetAttr(owner, attr) : NULL;
    PyObject *r = m ? p_CallObject(m, args) : NULL;
    if (m) p_DecRef(m);
    if (args) p_DecRef(args);
    return r;
}

static void uri_to_path(const char *uri, char *out, size_t len)
{
    const char *s = uri ? uri : "";
    if (!strncmp(s, "file://", 7)) {
        s += 7;
        if (strncmp(s, "localhost/", 10) == 0) s += 9;
    } else if (!strncmp(s, "file:", 5)) {
        s += 5;
    }
    size_t j = 0;
    for (size_t i = 0; s[i] && j + 1 < len; i++) {
        if (s[i] == '%' && s[i + 1] && s[i + 2]) {
            char hex[3] = {s[i + 1], s[i + 2], 0};
            out[j++] = (char)strtol(hex, NULL, 16);
            i += 2;
        } else {
            out[j++] = s[i];
        }
    }
    out[j] = 0;
    while (j > 1 && out[j - 1] == '/') out[--j] = 0;
}

/* ---- FMI 2.0 ------------------------------------------------------------------------ */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)visible;
    char resources[4096], err[4096];
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation) {
        log_c(functions, name, fmi2Error, "logStatusError",
              "this FMU supports co-simulation only (fmuType = %d)", (int)fmuType);
        return NULL;
    }
    uri_to_path(fmuResourceLocation, resources, sizeof resources);
    if (!start_python(resources, err, sizeof err)) {
        log_c(functions, name, fmi2Error, "logStatusError", "fmi2Instantiate: %s", err);
        return NULL;
    }
    Inst *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    if (functions) in->cb = *functions;
    in->name = strdup(name);
    in->logging_on = loggingOn ? 1 : 0;
    int gil = p_GILEnsure();
    if (!g_bridge) {
        PyObject *sys = p_Import("sys");
        PyObject *path = sys ? p_GetAttr(sys, "path") : NULL;
        PyObject *r = path ? call_attr(path, "insert", build("(is)", 0, resources)) : NULL;
        if (r) p_DecRef(r);
        if (path) p_DecRef(path);
        if (sys) p_DecRef(sys);
        g_bridge = r ? p_Import("hyperstable_fmi_bridge") : NULL;
    }
    PyObject *res = g_bridge ? call_attr(g_bridge, "instantiate",
                                         build("(sssi)", resources, name,
                                               fmuGUID ? fmuGUID : "", in->logging_on))
                             : NULL;
    int ok = 0;
    if (!res) {
        log_exception(in, "fmi2Instantiate");
    } else {
        long code = p_AsLong(p_TupleGet(res, 0));
        PyObject *obj = p_TupleGet(res, 1);
        PyObject *logs = p_TupleGet(res, 2);
        Py_ssize_t_ n = p_TupleSize(logs);
        for (Py_ssize_t_ i = 0; i < n; i++) {
            PyObject *item = p_TupleGet(logs, i);
            int status = (int)p_AsLong(p_TupleGet(item, 0));
            if (status >= fmi2Discard || in->logging_on)
                log_c(&in->cb, in->name, (fmi2Status)status, p_AsUTF8(p_TupleGet(item, 1)),
                      "%s", p_AsUTF8(p_TupleGet(item, 2)));
        }
        if (code <= fmi2Warning) {
            in->obj = obj;
            p_IncRef(obj);
            ok = 1;
            for (int m = 0; m < M_COUNT && ok; m++) {
                in->methods[m] = p_GetAttr(obj, METHOD_NAMES[m]);
                if (!in->methods[m]) { log_exception(in, "fmi2Instantiate"); ok = 0; }
            }
            if (!ok) {
                for (int m = 0; m < M_COUNT; m++) if (in->methods[m]) p_DecRef(in->methods[m]);
                p_DecRef(obj);
            }
        }
        if (ok) {
            /* fast Real inputs and outputs: one shared array of doubles indexed by value
               reference; fmi2SetReal/GetReal on them never enter Python */
            PyObject *table = call_attr(in->obj, "fast_table", NULL);
            if (table) {
                PyObject *kinds = p_TupleGet(table, 0);
                Py_ssize_t_ n = kinds ? p_BytesSize(kinds) : 0;
                if (n > 0) {
                    in->nfast = (size_t)n;
                    in->fast = calloc((size_t)n, sizeof(double));
                    in->fast_kind = malloc((size_t)n);
                    memcpy(in->fast_kind, p_BytesAsString(kinds), (size_t)n);
                    PyObject *view = VIEW(in->fast, n, sizeof(double), PyBUF_WRITE);
                    PyObject *r = view ? call_attr(in->obj, "attach", build("(N)", view)) : NULL;
                    if (!r) {
                        log_exception(in, "fmi2Instantiate (attach)");
                        free(in->fast); free(in->fast_kind);
                        in->fast = NULL; in->fast_kind = NULL; in->nfast = 0;
                    } else {
                        p_DecRef(r);
                    }
                }
                p_DecRef(table);
            } else {
                log_exception(in, "fmi2Instantiate (fast_table)");
            }
        }
        p_DecRef(res);
    }
    p_GILRelease(gil);
    if (!ok) {
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Inst *in = (Inst *)c;
    if (!in) return;
    call(in, "free", NULL, NULL);
    int gil = p_GILEnsure();
    if (in->strings) p_DecRef(in->strings);
    for (int m = 0; m < M_COUNT; m++) if (in->methods[m]) p_DecRef(in->methods[m]);
    p_DecRef(in->obj);
    p_GILRelease(gil);
    free(in->fast);
    free(in->fast_kind);
    free(in->name);
    free(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)nCategories; (void)categories;
    Inst *in = (Inst *)c;
    in->logging_on = loggingOn ? 1 : 0;
    return call(in, "set_debug_logging", NULL, "(i)", in->logging_on);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined; (void)tolerance;
    return call((Inst *)c, "setup_experiment", NULL, "(did)", startTime, (int)stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{ return call((Inst *)c, "enter_initialization_mode", NULL, NULL); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ return call((Inst *)c, "exit_initialization_mode", NULL, NULL); }
fmi2Status fmi2Terminate(fmi2Component c) { return call((Inst *)c, "terminate", NULL, NULL); }
fmi2Status fmi2Reset(fmi2Component c) { return call((Inst *)c, "reset", NULL, NULL); }


/* Call in->obj.<method>(view of vr, view of values) in one hold of the GIL. */
static fmi2Status call_views(Inst *in, int method, const fmi2ValueReference vr[], size_t nvr,
                             const void *values, size_t size, int flags)
{
    if (nvr == 0) return fmi2OK;
    int gil = p_GILEnsure();
    fmi2Status st = fmi2Error;
    PyObject *a = VIEW(vr, nvr, sizeof(fmi2ValueReference), PyBUF_READ);
    PyObject *b = VIEW(values, nvr, size, flags);
    PyObject *args = (a && b) ? build("(OO)", a, b) : NULL;
    PyObject *res = args ? p_CallObject(in->methods[method], args) : NULL;
    if (args) p_DecRef(args);
    if (a) p_DecRef(a);
    if (b) p_DecRef(b);
    if (!res) {
        log_exception(in, METHOD_NAMES[method]);
    } else {
        long c = p_AsLong(res);
        st = (fmi2Status)(c & 15);
        if (c & 16) flush_log(in);
        p_DecRef(res);
    }
    p_GILRelease(gil);
    return st;
}

static fmi2Status get_values(Inst *in, int method, const fmi2ValueReference vr[],
                             size_t nvr, void *values, size_t size)
{
    return call_views(in, method, vr, nvr, values, size, PyBUF_WRITE);
}

static fmi2Status set_values(Inst *in, int method, const fmi2ValueReference vr[],
                             size_t nvr, const void *values, size_t size)
{
    return call_views(in, method, vr, nvr, values, size, PyBUF_READ);
}

/* all value references fast (kind >= min_kind)? */
static int all_fast(const Inst *in, const fmi2ValueReference vr[], size_t nvr, unsigned char min_kind,
                     unsigned char max_kind)
{
    if (!in->fast) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= in->nfast || in->fast_kind[vr[i]] < min_kind || in->fast_kind[vr[i]] > max_kind) return 0;
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Inst *in = (Inst *)c;
    if (all_fast(in, vr, nvr, 1, 2)) {
        for (size_t i = 0; i < nvr; i++) value[i] = in->fast[vr[i]];
        return fmi2OK;
    }
    return get_values(in, M_GET_REAL, vr, nvr, value, sizeof(fmi2Real));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{ return get_values((Inst *)c, M_GET_INTEGER, vr, nvr, value, sizeof(fmi2Integer)); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{ return get_values((Inst *)c, M_GET_BOOLEAN, vr, nvr, value, sizeof(fmi2Boolean)); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Inst *in = (Inst *)c;
    if (all_fast(in, vr, nvr, 1, 1)) {          /* inputs only: store, Python reads them in doStep */
        for (size_t i = 0; i < nvr; i++) in->fast[vr[i]] = value[i];
        return fmi2OK;
    }
    return set_values(in, M_SET_REAL, vr, nvr, value, sizeof(fmi2Real));
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{ return set_values((Inst *)c, M_SET_INTEGER, vr, nvr, value, sizeof(fmi2Integer)); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{ return set_values((Inst *)c, M_SET_BOOLEAN, vr, nvr, value, sizeof(fmi2Boolean)); }

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    Inst *in = (Inst *)c;
    if (nvr == 0) return fmi2OK;
    int gil = p_GILEnsure();
    PyObject *a = VIEW(vr, nvr, sizeof(fmi2ValueReference), PyBUF_READ);
    p_GILRelease(gil);
    PyObject *strs = NULL;
    fmi2Status st = call(in, "get_string", &strs, "(N)", a);
    if (st > fmi2Warning || !strs) { if (strs) { gil = p_GILEnsure(); p_DecRef(strs); p_GILRelease(gil); } return st > fmi2Warning ? st : fmi2Error; }
    gil = p_GILEnsure();
    for (size_t i = 0; i < nvr; i++) value[i] = p_AsUTF8(p_TupleGet(strs, (Py_ssize_t_)i));
    if (in->strings) p_DecRef(in->strings);
    in->strings = strs;             /* the pointers stay valid until the next call */
    p_GILRelease(gil);
    return st;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)vr; (void)value;
    Inst *in = (Inst *)c;
    if (nvr == 0) return fmi2OK;
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    Inst *in = (Inst *)c;
    PyObject *s = NULL;
    fmi2Status st = call(in, "get_fmu_state", &s, NULL);
    if (st > fmi2Warning || !s) { return st > fmi2Warning ? st : fmi2Error; }
    int gil = p_GILEnsure();
    if (*state) p_DecRef((PyObject *)*state);
    p_GILRelease(gil);
    *state = s;
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    if (!state) return fmi2Error;
    return call((Inst *)c, "set_fmu_state", NULL, "(O)", (PyObject *)state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    (void)c;
    if (state && *state) {
        int gil = p_GILEnsure();
        p_DecRef((PyObject *)*state);
        p_GILRelease(gil);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    PyObject *b = NULL;
    fmi2Status st = call((Inst *)c, "serialize_fmu_state", &b, "(O)", (PyObject *)state);
    if (st > fmi2Warning || !b) return st > fmi2Warning ? st : fmi2Error;
    int gil = p_GILEnsure();
    *size = (size_t)p_BytesSize(b);
    p_DecRef(b);
    p_GILRelease(gil);
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    PyObject *b = NULL;
    fmi2Status st = call((Inst *)c, "serialize_fmu_state", &b, "(O)", (PyObject *)state);
    if (st > fmi2Warning || !b) return st > fmi2Warning ? st : fmi2Error;
    int gil = p_GILEnsure();
    size_t n = (size_t)p_BytesSize(b);
    if (n > size) {
        p_DecRef(b);
        p_GILRelease(gil);
        Inst *in = (Inst *)c;
        log_c(&in->cb, in->name, fmi2Error, "logStatusError",
              "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size, n);
        return fmi2Error;
    }
    memcpy(bytes, p_BytesAsString(b), n);
    p_DecRef(b);
    p_GILRelease(gil);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *state)
{
    Inst *in = (Inst *)c;
    int gil = p_GILEnsure();
    PyObject *view = VIEW(serializedState, size, 1, PyBUF_READ);
    p_GILRelease(gil);
    PyObject *s = NULL;
    fmi2Status st = call(in, "deserialize_fmu_state", &s, "(N)", view);
    if (st > fmi2Warning || !s) return st > fmi2Warning ? st : fmi2Error;
    gil = p_GILEnsure();
    if (*state) p_DecRef((PyObject *)*state);
    p_GILRelease(gil);
    *state = s;
    return st;
}

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    Inst *in = (Inst *)c;
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "%s is not supported by this FMU", what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Inst *in = (Inst *)c;
    int gil = p_GILEnsure();
    fmi2Status st = fmi2Error;
    PyObject *args = build("(dd)", currentCommunicationPoint, communicationStepSize);
    PyObject *res = args ? p_CallObject(in->methods[M_DO_STEP], args) : NULL;
    if (args) p_DecRef(args);
    if (!res) {
        log_exception(in, "do_step");
    } else {
        long code = p_AsLong(res);
        st = (fmi2Status)(code & 15);
        if (code & 16) flush_log(in);
        p_DecRef(res);
    }
    p_GILRelease(gil);
    in->last_time = st <= fmi2Warning ? currentCommunicationPoint + communicationStepSize
                                      : currentCommunicationPoint;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Inst *in = (Inst *)c;
    if (s == fmi2LastSuccessfulTime) { *value = in->last_time; return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s; (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
