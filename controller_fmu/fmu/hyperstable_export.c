/*
 * hyperstable_export.c -- the FMI 2.0 co-simulation binary of hyperstable's FMUs.
 *
 * Replaces pythonfmu's stock export library (it needs libpython from its host and
 * aborts at process exit in a plain C host; see README "The controller FMU") for three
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
 * Start-up and isolation:
 *  - Python is started at most once per process, under a mutex of this library and
 *    an flock on the libpython file (several FMU libraries in one process, each its
 *    own copy of this code, share that file): 8 threads making their first
 *    fmi2Instantiate at once start it once.  The lock is never held while waiting
 *    for the GIL (GIL discipline: mutex, then GIL; never the reverse).
 *  - The bridge is loaded from the FMU's own resources/ by importlib (one module
 *    object per resource folder, never entered in sys.modules, sys.path
 *    untouched); it loads the FMU's code privately (see hyperstable_fmi_bridge).
 *  - A NULL or empty fmuResourceLocation, NULL callbacks or a GUID that is not the
 *    FMU's fail fmi2Instantiate with a logged message.
 *  - Every function checks its component and pointer arguments (fmi2Error, logged);
 *    an fmi2FMUstate must be one this instance issued.
 *  - Statuses (FMI 2.0 section 4.2.3): fmi2GetBooleanStatus(fmi2Terminated) is OK
 *    and false, fmi2GetRealStatus(fmi2LastSuccessfulTime) the end of the last step
 *    that completed; every status this FMU cannot give is fmi2Discard.
 *
 * All logic lives in the Python module hyperstable_fmi_bridge (in resources/),
 * whose Instance methods return an int: the fmi2Status, plus 16 when log messages
 * are waiting; this file only marshals arguments and forwards the log.  Messages
 * of status fmi2Discard and worse always reach the importer's logger (a refused
 * input or parameter must never be silent); the rest only with loggingOn.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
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
static double (*p_AsDouble)(PyObject *);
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
static int g_started = 0;          /* this library started Python (a plain C host) */
static void *g_lib = NULL;
/* guards the start of Python; taken before the GIL, never while holding it */
static pthread_mutex_t g_start_lock = PTHREAD_MUTEX_INITIALIZER;
/* Serialises the Python part of fmi2Instantiate (taken before the GIL, like g_start_lock):
 * the bridge imports an FMU's code under the global import lock, and two threads importing
 * at once could each wait for a lock the other holds (the import lock against a module
 * lock); seen as a hang in 1 of about 100 runs of 8 threads instantiating at once. */
static pthread_mutex_t g_instantiate_lock = PTHREAD_MUTEX_INITIALIZER;

/* one bridge module per resource folder (touched only while holding the GIL) */
typedef struct Bridge { char *resources; PyObject *mod; struct Bridge *next; } Bridge;
static Bridge *g_bridges = NULL;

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
    PyObject *strings;             /* keeps the strings of the last fmi2GetString alive */
    void **states;                 /* the fmi2FMUstates this instance issued and not yet freed */
    size_t nstates, capstates;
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

/* The fmi2Status of res, the code a bridge method returned (a new reference, released here),
 * with the messages the bridge queued forwarded; NULL: the method raised, the exception is
 * logged as from `where` and the status is fmi2Error.  Called with the GIL held. */
static fmi2Status code_status(Inst *in, PyObject *res, const char *where)
{
    if (!res) {
        log_exception(in, where);
        return fmi2Error;
    }
    long c = p_AsLong(res);
    if (c & 16) flush_log(in);
    p_DecRef(res);
    return (fmi2Status)(c & 15);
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

/* Initialise the interpreter unless someone did.  Several copies of this library
 * (one per FMU) may race here from different threads: an flock on the libpython
 * file serialises them (flock locks of separate open()s conflict within a process
 * too).  Called with g_start_lock held. */
static void initialize_locked(void)
{
    Dl_info info;
    int fd = -1;
    if (dladdr(*(void **)&p_IsInitialized, &info) && info.dli_fname)
        fd = open(info.dli_fname, O_RDONLY | O_CLOEXEC);
    if (fd >= 0) flock(fd, LOCK_EX);
    if (!p_IsInitialized()) {
        p_InitializeEx(0);      /* no signal handlers: the host owns them */
        p_SaveThread();         /* release the GIL; every call takes it again */
        g_started = 1;          /* never finalised: nothing of Python runs at process exit */
    }
    if (fd >= 0) { flock(fd, LOCK_UN); close(fd); }
}

static int start_python_locked(const char *resources, char *err, size_t errlen)
{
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
    RESOLVE(p_AsDouble, "PyFloat_AsDouble");
    RESOLVE(p_MemView, "PyMemoryView_FromMemory");
    RESOLVE(p_BytesAsString, "PyBytes_AsString");
    RESOLVE(p_BytesSize, "PyBytes_Size");
    RESOLVE(p_TupleGet, "PyTuple_GetItem");
    RESOLVE(p_TupleSize, "PyTuple_Size");
    RESOLVE(p_DecRef, "Py_DecRef");
    RESOLVE(p_IncRef, "Py_IncRef");
    if (!p_IsInitialized()) initialize_locked();
    g_ready = 1;
    return 1;
fail:
    snprintf(err, errlen, "the Python runtime lacks '%s' (not a CPython 3 libpython?)", missing);
    return 0;
}

static int start_python(const char *resources, char *err, size_t errlen)
{
    pthread_mutex_lock(&g_start_lock);
    int ok = g_ready || start_python_locked(resources, err, errlen);
    pthread_mutex_unlock(&g_start_lock);
    return ok;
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

/* The bridge module of a resource folder, loaded from its file by importlib (not via
 * sys.path, not entered in sys.modules).  Called with the GIL held; a new reference. */
static PyObject *bridge_for(const char *resources)
{
    for (Bridge *b = g_bridges; b; b = b->next)
        if (!strcmp(b->resources, resources)) { p_IncRef(b->mod); return b->mod; }
    char path[4200];
    snprintf(path, sizeof path, "%s/hyperstable_fmi_bridge.py", resources);
    PyObject *util = p_Import("importlib.util");
    PyObject *spec = util ? call_attr(util, "spec_from_file_location",
                                      build("(ss)", "_hyperstable_fmi_bridge", path)) : NULL;
    PyObject *mod = spec ? call_attr(util, "module_from_spec", build("(O)", spec)) : NULL;
    PyObject *loader = (spec && mod) ? p_GetAttr(spec, "loader") : NULL;
    PyObject *r = loader ? call_attr(loader, "exec_module", build("(O)", mod)) : NULL;
    if (r) p_DecRef(r);
    if (loader) p_DecRef(loader);
    if (spec) p_DecRef(spec);
    if (util) p_DecRef(util);
    if (!r) { if (mod) p_DecRef(mod); return NULL; }
    /* loading released the GIL now and then: another thread may have loaded it meanwhile */
    for (Bridge *b = g_bridges; b; b = b->next)
        if (!strcmp(b->resources, resources)) { p_DecRef(mod); p_IncRef(b->mod); return b->mod; }
    Bridge *b = calloc(1, sizeof *b);
    if (!b) return mod;
    b->resources = strdup(resources);
    b->mod = mod;
    p_IncRef(mod);
    b->next = g_bridges;
    g_bridges = b;
    return mod;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)visible;
    char resources[4096], err[4096];
    const char *name = instanceName ? instanceName : "";
    if (!functions) {
        log_c(NULL, name, fmi2Error, "logStatusError", "fmi2Instantiate: functions (the callbacks) is NULL");
        return NULL;
    }
    if (!functions->allocateMemory || !functions->freeMemory) {   /* FMI 2.0 requires both, as the native FMUs do */
        log_c(functions, name, fmi2Error, "logStatusError",
              "fmi2Instantiate: the callbacks allocateMemory and freeMemory must not be NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_c(functions, name, fmi2Error, "logStatusError",
              "this FMU supports co-simulation only (fmuType = %d)", (int)fmuType);
        return NULL;
    }
    if (!fmuResourceLocation || !*fmuResourceLocation) {
        log_c(functions, name, fmi2Error, "logStatusError",
              "fmi2Instantiate: fmuResourceLocation is %s; this FMU needs the URI of its resources folder "
              "(file:///.../resources)", fmuResourceLocation ? "empty" : "NULL");
        return NULL;
    }
    uri_to_path(fmuResourceLocation, resources, sizeof resources);
    if (resources[0] != '/' || access(resources, R_OK) != 0) {
        log_c(functions, name, fmi2Error, "logStatusError",
              "fmi2Instantiate: fmuResourceLocation = '%s' is not the URI of a readable folder (file:///...)",
              fmuResourceLocation);
        return NULL;
    }
    if (!start_python(resources, err, sizeof err)) {
        log_c(functions, name, fmi2Error, "logStatusError", "fmi2Instantiate: %s", err);
        return NULL;
    }
    Inst *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->cb = *functions;
    in->name = strdup(name);
    in->logging_on = loggingOn ? 1 : 0;
    pthread_mutex_lock(&g_instantiate_lock);
    int gil = p_GILEnsure();
    PyObject *bridge = bridge_for(resources);
    PyObject *res = bridge ? call_attr(bridge, "instantiate",
                                       build("(sssii)", resources, name, fmuGUID ? fmuGUID : "",
                                             in->logging_on, g_started))
                           : NULL;
    if (bridge) p_DecRef(bridge);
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
                Py_ssize_t_ nk = kinds ? p_BytesSize(kinds) : 0;
                if (nk > 0) {
                    in->nfast = (size_t)nk;
                    /* one slot more: the phase flags (FAST_GET, FAST_SET) the bridge keeps there */
                    in->fast = calloc((size_t)nk + 1, sizeof(double));
                    in->fast_kind = malloc((size_t)nk);
                    memcpy(in->fast_kind, p_BytesAsString(kinds), (size_t)nk);
                    PyObject *view = VIEW(in->fast, nk + 1, sizeof(double), PyBUF_WRITE);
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
    pthread_mutex_unlock(&g_instantiate_lock);
    if (!ok) {
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

/* ---- argument checks -------------------------------------------------------------------- */
#define CHECK_C(fn) Inst *in = (Inst *)c; if (!in) return fmi2Error
#define NOT_NULL(fn, p) do { if (!(p)) { log_c(&in->cb, in->name, fmi2Error, "logStatusError", \
    "%s: argument %s is NULL", fn, #p); return fmi2Error; } } while (0)
#define ARRAY(fn, p, n) do { if ((n) > 0 && !(p)) { log_c(&in->cb, in->name, fmi2Error, "logStatusError", \
    "%s: argument %s is NULL with nvr = %zu", fn, #p, (size_t)(n)); return fmi2Error; } } while (0)

static int issued(Inst *in, void *s)
{
    for (size_t i = 0; i < in->nstates; i++) if (in->states[i] == s) return 1;
    return 0;
}

static int remember(Inst *in, void *s)
{
    if (in->nstates == in->capstates) {
        size_t cap = in->capstates ? 2 * in->capstates : 8;
        void **p = realloc(in->states, cap * sizeof *p);
        if (!p) return 0;
        in->states = p;
        in->capstates = cap;
    }
    in->states[in->nstates++] = s;
    return 1;
}

static void forget(Inst *in, void *s)
{
    for (size_t i = 0; i < in->nstates; i++)
        if (in->states[i] == s) { in->states[i] = in->states[--in->nstates]; return; }
}

#define KNOWN_STATE(fn, s) do { if (!issued(in, (s))) { log_c(&in->cb, in->name, fmi2Error, "logStatusError", \
    "%s: the FMU state was not made by this instance (or was freed)", fn); return fmi2Error; } } while (0)

void fmi2FreeInstance(fmi2Component c)
{
    Inst *in = (Inst *)c;
    if (!in) return;
    call(in, "free", NULL, NULL);
    int gil = p_GILEnsure();
    if (in->strings) p_DecRef(in->strings);
    for (size_t i = 0; i < in->nstates; i++) p_DecRef((PyObject *)in->states[i]);
    for (int m = 0; m < M_COUNT; m++) if (in->methods[m]) p_DecRef(in->methods[m]);
    p_DecRef(in->obj);
    p_GILRelease(gil);
    free(in->states);
    free(in->fast);
    free(in->fast_kind);
    free(in->name);
    free(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    (void)categories;
    CHECK_C("fmi2SetDebugLogging");
    ARRAY("fmi2SetDebugLogging", categories, nCategories);
    in->logging_on = loggingOn ? 1 : 0;
    return call(in, "set_debug_logging", NULL, "(i)", in->logging_on);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined; (void)tolerance;
    CHECK_C("fmi2SetupExperiment");
    return call(in, "setup_experiment", NULL, "(did)", startTime, (int)stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{ CHECK_C("fmi2EnterInitializationMode"); return call(in, "enter_initialization_mode", NULL, NULL); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{ CHECK_C("fmi2ExitInitializationMode"); return call(in, "exit_initialization_mode", NULL, NULL); }
fmi2Status fmi2Terminate(fmi2Component c) { CHECK_C("fmi2Terminate"); return call(in, "terminate", NULL, NULL); }
fmi2Status fmi2Reset(fmi2Component c) { CHECK_C("fmi2Reset"); return call(in, "reset", NULL, NULL); }


/* Call in->obj.<method>(view of vr, view of values) in one hold of the GIL. */
static fmi2Status call_views(Inst *in, int method, const fmi2ValueReference vr[], size_t nvr,
                             const void *values, size_t size, int flags)
{
    if (nvr == 0) return fmi2OK;
    int gil = p_GILEnsure();
    PyObject *a = VIEW(vr, nvr, sizeof(fmi2ValueReference), PyBUF_READ);
    PyObject *b = VIEW(values, nvr, size, flags);
    PyObject *args = (a && b) ? build("(OO)", a, b) : NULL;
    PyObject *res = args ? p_CallObject(in->methods[method], args) : NULL;
    if (args) p_DecRef(args);
    if (a) p_DecRef(a);
    if (b) p_DecRef(b);
    fmi2Status st = code_status(in, res, METHOD_NAMES[method]);
    p_GILRelease(gil);
    return st;
}

/* The bridge's phase flags in the slot after the fast values: the fast path serves a get or
 * set only in a phase that allows it; otherwise the call goes to Python, which refuses it. */
#define FAST_GET 1
#define FAST_SET 2

/* all value references fast (kind in [min_kind, max_kind]) and the phase allows the access? */
static int all_fast(const Inst *in, const fmi2ValueReference vr[], size_t nvr, unsigned char min_kind,
                     unsigned char max_kind)
{
    if (!in->fast) return 0;
    if (!((int)in->fast[in->nfast] & (max_kind == 1 ? FAST_SET : FAST_GET))) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= in->nfast || in->fast_kind[vr[i]] < min_kind || in->fast_kind[vr[i]] > max_kind) return 0;
    return 1;
}

#define GETTER(fn, method, type)                                                              \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, type value[])   \
    {                                                                                         \
        CHECK_C(#fn); ARRAY(#fn, vr, nvr); ARRAY(#fn, value, nvr);                            \
        return call_views(in, method, vr, nvr, value, sizeof(type), PyBUF_WRITE);             \
    }
#define SETTER(fn, method, type)                                                                  \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const type value[]) \
    {                                                                                             \
        CHECK_C(#fn); ARRAY(#fn, vr, nvr); ARRAY(#fn, value, nvr);                                \
        return call_views(in, method, vr, nvr, value, sizeof(type), PyBUF_READ);                 \
    }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    CHECK_C("fmi2GetReal"); ARRAY("fmi2GetReal", vr, nvr); ARRAY("fmi2GetReal", value, nvr);
    if (all_fast(in, vr, nvr, 1, 2)) {
        for (size_t i = 0; i < nvr; i++) value[i] = in->fast[vr[i]];
        return fmi2OK;
    }
    return call_views(in, M_GET_REAL, vr, nvr, value, sizeof(fmi2Real), PyBUF_WRITE);
}
GETTER(fmi2GetInteger, M_GET_INTEGER, fmi2Integer)
GETTER(fmi2GetBoolean, M_GET_BOOLEAN, fmi2Boolean)

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    CHECK_C("fmi2SetReal"); ARRAY("fmi2SetReal", vr, nvr); ARRAY("fmi2SetReal", value, nvr);
    if (all_fast(in, vr, nvr, 1, 1)) {          /* inputs only: store, Python reads them in doStep */
        for (size_t i = 0; i < nvr; i++) in->fast[vr[i]] = value[i];
        return fmi2OK;
    }
    return call_views(in, M_SET_REAL, vr, nvr, value, sizeof(fmi2Real), PyBUF_READ);
}
SETTER(fmi2SetInteger, M_SET_INTEGER, fmi2Integer)
SETTER(fmi2SetBoolean, M_SET_BOOLEAN, fmi2Boolean)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    CHECK_C("fmi2GetString"); ARRAY("fmi2GetString", vr, nvr); ARRAY("fmi2GetString", value, nvr);
    if (nvr == 0) return fmi2OK;
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    CHECK_C("fmi2SetString"); ARRAY("fmi2SetString", vr, nvr); ARRAY("fmi2SetString", value, nvr);
    if (nvr == 0) return fmi2OK;
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* ---- FMU state: a Python object this instance issued (remembered until freed) ----------- */
static fmi2Status adopt_state(Inst *in, PyObject *s, fmi2FMUstate *state)
{
    int gil = p_GILEnsure();
    if (*state && issued(in, *state)) {          /* fmi2GetFMUstate may reuse a state it issued */
        forget(in, *state);
        p_DecRef((PyObject *)*state);
    }
    if (!remember(in, s)) { p_DecRef(s); p_GILRelease(gil); return fmi2Error; }
    p_GILRelease(gil);
    *state = s;
    return fmi2OK;
}

/* The state `s` a bridge method returned with status `st` (a new reference or NULL) made the
 * FMU state *state (adopt_state); on a failed call, or no state, it is released and the
 * status is the call's error, else fmi2Error. */
static fmi2Status adopt_result(Inst *in, fmi2Status st, PyObject *s, fmi2FMUstate *state)
{
    if (st > fmi2Warning || !s) {
        if (s) { int gil = p_GILEnsure(); p_DecRef(s); p_GILRelease(gil); }
        return st > fmi2Warning ? st : fmi2Error;
    }
    return adopt_state(in, s, state) == fmi2OK ? st : fmi2Error;
}

/* The bridge's serialization of `state`: its length into *length (when length is not NULL), or
 * its bytes into bytes[0 .. size-1] (fmi2Error, logged, when they do not fit). */
static fmi2Status serialize(Inst *in, fmi2FMUstate state, fmi2Byte bytes[], size_t size, size_t *length)
{
    PyObject *b = NULL;
    fmi2Status st = call(in, "serialize_fmu_state", &b, "(O)", (PyObject *)state);
    if (st > fmi2Warning || !b) return st > fmi2Warning ? st : fmi2Error;
    int gil = p_GILEnsure();
    size_t n = (size_t)p_BytesSize(b);
    if (length) {
        *length = n;
    } else if (n > size) {
        p_DecRef(b);
        p_GILRelease(gil);
        log_c(&in->cb, in->name, fmi2Error, "logStatusError",
              "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size, n);
        return fmi2Error;
    } else {
        memcpy(bytes, p_BytesAsString(b), n);
    }
    p_DecRef(b);
    p_GILRelease(gil);
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_C("fmi2GetFMUstate");
    NOT_NULL("fmi2GetFMUstate", state);
    PyObject *s = NULL;
    fmi2Status st = call(in, "get_fmu_state", &s, NULL);
    return adopt_result(in, st, s, state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    CHECK_C("fmi2SetFMUstate");
    NOT_NULL("fmi2SetFMUstate", state);
    KNOWN_STATE("fmi2SetFMUstate", state);
    return call(in, "set_fmu_state", NULL, "(O)", (PyObject *)state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    CHECK_C("fmi2FreeFMUstate");
    if (!state || !*state) return fmi2OK;        /* nothing to free */
    KNOWN_STATE("fmi2FreeFMUstate", *state);
    int gil = p_GILEnsure();
    forget(in, *state);
    p_DecRef((PyObject *)*state);
    p_GILRelease(gil);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    CHECK_C("fmi2SerializedFMUstateSize");
    NOT_NULL("fmi2SerializedFMUstateSize", state);
    NOT_NULL("fmi2SerializedFMUstateSize", size);
    KNOWN_STATE("fmi2SerializedFMUstateSize", state);
    return serialize(in, state, NULL, 0, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    CHECK_C("fmi2SerializeFMUstate");
    NOT_NULL("fmi2SerializeFMUstate", state);
    NOT_NULL("fmi2SerializeFMUstate", bytes);
    KNOWN_STATE("fmi2SerializeFMUstate", state);
    return serialize(in, state, bytes, size, NULL);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *state)
{
    CHECK_C("fmi2DeSerializeFMUstate");
    NOT_NULL("fmi2DeSerializeFMUstate", serializedState);
    NOT_NULL("fmi2DeSerializeFMUstate", state);
    int gil = p_GILEnsure();
    PyObject *view = VIEW(serializedState, size, 1, PyBUF_READ);
    p_GILRelease(gil);
    if (!view) return fmi2Error;
    PyObject *s = NULL;
    fmi2Status st = call(in, "deserialize_fmu_state", &s, "(N)", view);
    return adopt_result(in, st, s, state);
}

static fmi2Status unsupported(Inst *in, const char *what)
{
    log_c(&in->cb, in->name, fmi2Error, "logStatusError", "%s is not supported by this FMU", what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    CHECK_C("fmi2GetDirectionalDerivative");
    return unsupported(in, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    CHECK_C("fmi2SetRealInputDerivatives");
    return unsupported(in, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    CHECK_C("fmi2GetRealOutputDerivatives");
    return unsupported(in, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_C("fmi2DoStep");
    int gil = p_GILEnsure();
    PyObject *args = build("(dd)", currentCommunicationPoint, communicationStepSize);
    PyObject *res = args ? p_CallObject(in->methods[M_DO_STEP], args) : NULL;
    if (args) p_DecRef(args);
    fmi2Status st = code_status(in, res, "do_step");
    p_GILRelease(gil);
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c) { CHECK_C("fmi2CancelStep"); return unsupported(in, "fmi2CancelStep"); }

/* FMI 2.0 section 4.2.3: "fmi2Discard is returned also if the slave is not able to
   return the required status information" */
static fmi2Status no_status(Inst *in, const char *fn, int kind)
{
    if (in->logging_on)
        log_c(&in->cb, in->name, fmi2Discard, "logStatusDiscard",
              "%s: status kind %d is not available from this FMU", fn, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    CHECK_C("fmi2GetStatus");
    NOT_NULL("fmi2GetStatus", value);
    return no_status(in, "fmi2GetStatus", (int)s);   /* doStep never returns fmi2Pending */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    CHECK_C("fmi2GetRealStatus");
    NOT_NULL("fmi2GetRealStatus", value);
    if (s != fmi2LastSuccessfulTime) return no_status(in, "fmi2GetRealStatus", (int)s);
    PyObject *t = NULL;
    fmi2Status st = call(in, "last_successful_time", &t, NULL);
    if (!t) return st > fmi2Warning ? st : fmi2Error;
    int gil = p_GILEnsure();
    double v = p_AsDouble(t);
    p_DecRef(t);
    p_GILRelease(gil);
    if (st <= fmi2Warning) *value = v;
    return st;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    CHECK_C("fmi2GetIntegerStatus");
    NOT_NULL("fmi2GetIntegerStatus", value);
    return no_status(in, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    CHECK_C("fmi2GetBooleanStatus");
    NOT_NULL("fmi2GetBooleanStatus", value);
    if (s != fmi2Terminated) return no_status(in, "fmi2GetBooleanStatus", (int)s);
    *value = fmi2False;            /* this FMU never asks the master to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    CHECK_C("fmi2GetStringStatus");
    NOT_NULL("fmi2GetStringStatus", value);
    return no_status(in, "fmi2GetStringStatus", (int)s);   /* nothing is ever pending */
}
