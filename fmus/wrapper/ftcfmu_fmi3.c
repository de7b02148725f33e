/*
 * ftcfmu's FMI 3.0 co-simulation wrapper for pythonfmu3 slaves (Linux).
 *
 * The FMI 3.0 counterpart of ftcfmu_fmi2.c, same design (read that file's header): it
 * hosts any pythonfmu3 ``Fmi3SlaveBase`` subclass through pythonfmu3's public Python
 * slave API (constructor kwargs, setup_experiment(start_time),
 * enter/exit_initialization_mode, do_step, get_/set_ float64/int32/int64/boolean/string,
 * _get/_set_fmu_state, _fmu_state_to_bytes/_from_bytes, terminate, the log queue).
 *
 * - No link-time libpython: the C-API is resolved with dlsym; a host without Python
 *   gets a log message and NULL from fmi3InstantiateCoSimulation.
 * - A Python already in the process is used as is; otherwise the libpython recorded
 *   at build time (resources/ftcfmu_python.txt; FTCFMU_LIBPYTHON) is loaded
 *   RTLD_GLOBAL and started, with the recorded site-packages (FTCFMU_PYTHONPATH).
 * - The interpreter is NEVER finalized and there is no library destructor (the
 *   pythonfmu3 0.3.4 stock binary crashes at exit like pythonfmu 0.7.0's did,
 *   measured by benchmarks/bench_hosts.py --fmi-version 3).
 * - Co-simulation only, no event mode, no early return, no intermediate update; the
 *   value types are the ones pythonfmu3 has (Float64, Int32, Int64, Boolean, String),
 *   scalars or arrays (nValues values for nValueReferences references).  Every other
 *   FMI 3.0 function is exported (hosts such as fmpy load them all) and returns
 *   fmi3Error with a log message.
 *
 * The Python run-time part (PY_FUNCS ... ensure_python, drain_log, find_class) is
 * ftcfmu_fmi2.c's, with the FMI 3.0 types and logger.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

/* ------------------------------------------------------------------------- */
/* FMI 3.0 types (as in the standard's fmi3PlatformTypes.h/fmi3FunctionTypes.h) */
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef double fmi3Float64;
typedef int32_t fmi3Int32;
typedef int64_t fmi3Int64;
typedef bool fmi3Boolean;
typedef const char *fmi3String;
typedef uint8_t fmi3Byte;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean, fmi3Boolean,
                                               fmi3Boolean, fmi3Boolean, fmi3Boolean *, fmi3Float64 *);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

#define EXPORT __attribute__((visibility("default")))

/* ------------------------------------------------------------------------- */
/* Python stable-ABI subset, resolved at run time                              */
typedef struct _object PyObject;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
typedef struct _ts PyThreadState;

#define PY_FUNCS(X) \
    X(int, Py_IsInitialized, (void)) \
    X(void, Py_InitializeEx, (int)) \
    X(PyThreadState *, PyEval_SaveThread, (void)) \
    X(PyGILState_STATE, PyGILState_Ensure, (void)) \
    X(void, PyGILState_Release, (PyGILState_STATE)) \
    X(void, Py_IncRef, (PyObject *)) \
    X(void, Py_DecRef, (PyObject *)) \
    X(PyObject *, PyImport_ImportModule, (const char *)) \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *)) \
    X(int, PyObject_SetAttrString, (PyObject *, const char *, PyObject *)) \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *)) \
    X(PyObject *, PyObject_CallObject, (PyObject *, PyObject *)) \
    X(PyObject *, PyObject_CallFunctionObjArgs, (PyObject *, ...)) \
    X(int, PyObject_IsTrue, (PyObject *)) \
    X(int, PyObject_IsInstance, (PyObject *, PyObject *)) \
    X(int, PyObject_IsSubclass, (PyObject *, PyObject *)) \
    X(PyObject *, PyObject_Str, (PyObject *)) \
    X(int, PyObject_RichCompareBool, (PyObject *, PyObject *, int)) \
    X(PyObject *, PyTuple_New, (Py_ssize_t)) \
    X(PyObject *, PyDict_New, (void)) \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *)) \
    X(int, PyDict_Next, (PyObject *, Py_ssize_t *, PyObject **, PyObject **)) \
    X(PyObject *, PyList_New, (Py_ssize_t)) \
    X(Py_ssize_t, PyList_Size, (PyObject *)) \
    X(PyObject *, PyList_GetItem, (PyObject *, Py_ssize_t)) \
    X(int, PyList_SetItem, (PyObject *, Py_ssize_t, PyObject *)) \
    X(int, PyList_Insert, (PyObject *, Py_ssize_t, PyObject *)) \
    X(int, PyList_SetSlice, (PyObject *, Py_ssize_t, Py_ssize_t, PyObject *)) \
    X(Py_ssize_t, PySequence_Size, (PyObject *)) \
    X(PyObject *, PySequence_GetItem, (PyObject *, Py_ssize_t)) \
    X(int, PySequence_Contains, (PyObject *, PyObject *)) \
    X(PyObject *, PyLong_FromLong, (long)) \
    X(PyObject *, PyLong_FromUnsignedLong, (unsigned long)) \
    X(long, PyLong_AsLong, (PyObject *)) \
    X(PyObject *, PyFloat_FromDouble, (double)) \
    X(double, PyFloat_AsDouble, (PyObject *)) \
    X(PyObject *, PyBool_FromLong, (long)) \
    X(PyObject *, PyUnicode_FromString, (const char *)) \
    X(PyObject *, PyUnicode_AsUTF8String, (PyObject *)) \
    X(PyObject *, PyBytes_FromStringAndSize, (const char *, Py_ssize_t)) \
    X(int, PyBytes_AsStringAndSize, (PyObject *, char **, Py_ssize_t *)) \
    X(PyObject *, PySys_GetObject, (const char *)) \
    X(PyObject *, PyErr_Occurred, (void)) \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_NormalizeException, (PyObject **, PyObject **, PyObject **)) \
    X(void, PyErr_Clear, (void))

static struct {
#define X(ret, name, args) ret(*name) args;
    PY_FUNCS(X)
#undef X
    PyObject *None;
    PyObject *Type; /* &PyType_Type */
} py;

/* Process-wide Python state: shared by all instances of this library copy. */
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready = 0;        /* py table filled and an initialized interpreter exists */
static int g_instances = 0;
static char g_error[2048];     /* why Python could not be made available (sticky) */


/* ------------------------------------------------------------------------- */
typedef struct {
    PyObject *obj; /* the pythonfmu3 state object */
} State;

typedef struct {
    char *name;
    char *resources;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int logging_on;
    char **categories;
    size_t n_categories;
    int visible;
    PyObject *cls, *inst, *log_queue;
    PyObject *m_set_real, *m_get_real, *m_do_step; /* set_float64, get_float64, do_step */
    char **strings; /* fmi3GetString results, valid until the next call */
    size_t n_strings;
    double last_successful_time;
} Comp;

/* ------------------------------------------------------------------------- */
/* logging                                                                     */
static int category_enabled(const Comp *c, const char *category)
{
    if (!c->logging_on) return 0;
    if (c->n_categories == 0) return 1;
    for (size_t i = 0; i < c->n_categories; i++)
        if (category && strcmp(c->categories[i], category) == 0) return 1;
    return 0;
}

/* Errors and fatal errors are always reported; the rest only with debug logging on. */
static void log_msg(const Comp *c, fmi3Status s, const char *category, const char *fmt, ...)
{
    char buf[4096];
    va_list ap;
    if (!c->logger) return;
    if (s < fmi3Error && !category_enabled(c, category)) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->logger(c->env, s, category ? category : "logAll", buf);
}

static void drain_log(Comp *c)
{
    Py_ssize_t n;
    if (!c->log_queue) return;
    n = py.PyList_Size(c->log_queue);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = py.PyList_GetItem(c->log_queue, i); /* borrowed */
        PyObject *st = py.PyObject_GetAttrString(m, "status");
        PyObject *cat = py.PyObject_GetAttrString(m, "category");
        PyObject *msg = py.PyObject_GetAttrString(m, "msg");
        PyObject *cat_s = cat && cat != py.None ? py.PyObject_Str(cat) : NULL;
        PyObject *msg_s = msg ? py.PyObject_Str(msg) : NULL;
        PyObject *cat_b = cat_s ? py.PyUnicode_AsUTF8String(cat_s) : NULL;
        PyObject *msg_b = msg_s ? py.PyUnicode_AsUTF8String(msg_s) : NULL;
        char *cat_c = NULL, *msg_c = NULL;
        Py_ssize_t len;
        long status = st ? py.PyLong_AsLong(st) : fmi3Error;
        if (cat_b) py.PyBytes_AsStringAndSize(cat_b, &cat_c, &len);
        if (msg_b) py.PyBytes_AsStringAndSize(msg_b, &msg_c, &len);
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        if (status < fmi3OK || status > fmi3Fatal) status = fmi3Error;
        log_msg(c, (fmi3Status)status, cat_c, "%s", msg_c ? msg_c : "(unprintable log message)");
        PyObject *objs[] = {st, cat, msg, cat_s, msg_s, cat_b, msg_b};
        for (size_t j = 0; j < sizeof objs / sizeof objs[0]; j++)
            if (objs[j]) py.Py_DecRef(objs[j]);
    }
    if (py.PyList_SetSlice(c->log_queue, 0, n, NULL) < 0) py.PyErr_Clear();
}

/* "Type: message" of the pending Python exception (cleared); GIL held. */
static void fetch_exception(char *out, size_t size)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    PyObject *name = NULL, *str = NULL, *nb = NULL, *sb = NULL;
    char *n = NULL, *s = NULL;
    Py_ssize_t len;
    py.PyErr_Fetch(&type, &value, &tb);
    if (!type) {
        snprintf(out, size, "unknown error (no Python exception set)");
        return;
    }
    py.PyErr_NormalizeException(&type, &value, &tb);
    name = py.PyObject_GetAttrString(type, "__name__");
    str = value ? py.PyObject_Str(value) : NULL;
    nb = name ? py.PyUnicode_AsUTF8String(name) : NULL;
    sb = str ? py.PyUnicode_AsUTF8String(str) : NULL;
    if (nb) py.PyBytes_AsStringAndSize(nb, &n, &len);
    if (sb) py.PyBytes_AsStringAndSize(sb, &s, &len);
    snprintf(out, size, "%s: %s", n ? n : "exception", s ? s : "");
    PyObject *objs[] = {type, value, tb, name, str, nb, sb};
    for (size_t j = 0; j < sizeof objs / sizeof objs[0]; j++)
        if (objs[j]) py.Py_DecRef(objs[j]);
    py.PyErr_Clear();
}

/* Log the pending exception of a failed call `what`, after the slave's own messages. */
static fmi3Status py_fail(Comp *c, const char *what)
{
    char exc[2048];
    fetch_exception(exc, sizeof exc);
    drain_log(c);
    log_msg(c, fmi3Error, "logStatusError", "%s: Python exception in %s: %s", c->name, what, exc);
    return fmi3Error;
}

/* ------------------------------------------------------------------------- */
/* Python availability                                                         */
static char *read_config(const char *resources, const char *key)
{
    /* resources/ftcfmu_python.txt: "key=value" lines, written by ftcfmu build */
    char path[4096], line[8192];
    size_t klen = strlen(key);
    FILE *f;
    snprintf(path, sizeof path, "%s/ftcfmu_python.txt", resources);
    f = fopen(path, "r");
    if (!f) return NULL;
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, key, klen) == 0 && line[klen] == '=') {
            char *v = line + klen + 1;
            v[strcspn(v, "\r\n")] = 0;
            fclose(f);
            return strdup(v);
        }
    }
    fclose(f);
    return NULL;
}

static int resolve(void *handle, const char *where)
{
#define X(ret, name, args) \
    if (!(py.name = (ret(*) args)dlsym(handle, #name))) { \
        snprintf(g_error, sizeof g_error, "%s lacks the Python C-API function " #name, where); \
        return -1; \
    }
    PY_FUNCS(X)
#undef X
    py.None = (PyObject *)dlsym(handle, "_Py_NoneStruct");
    py.Type = (PyObject *)dlsym(handle, "PyType_Type");
    if (!py.None || !py.Type) {
        snprintf(g_error, sizeof g_error, "%s lacks _Py_NoneStruct/PyType_Type", where);
        return -1;
    }
    return 0;
}

/* Add the site directories (':'-separated) to sys.path with site.addsitedir; GIL held. */
static int add_site_dirs(const char *dirs)
{
    PyObject *site = py.PyImport_ImportModule("site");
    PyObject *add = site ? py.PyObject_GetAttrString(site, "addsitedir") : NULL;
    int rc = add ? 0 : -1;
    char *copy = strdup(dirs), *save = NULL;
    for (char *d = strtok_r(copy, ":", &save); d && rc == 0; d = strtok_r(NULL, ":", &save)) {
        PyObject *s = py.PyUnicode_FromString(d);
        PyObject *r = s ? py.PyObject_CallFunctionObjArgs(add, s, NULL) : NULL;
        if (!r) rc = -1;
        if (r) py.Py_DecRef(r);
        if (s) py.Py_DecRef(s);
    }
    free(copy);
    if (add) py.Py_DecRef(add);
    if (site) py.Py_DecRef(site);
    return rc;
}

/* Make an initialized interpreter available (once per process and library copy).
 * Returns 0, or -1 with g_error set. */
static int ensure_python(const char *resources)
{
    int rc = 0;
    pthread_mutex_lock(&g_lock);
    if (g_ready) goto done;
    if (g_error[0]) { rc = -1; goto done; } /* a failed start-up is not retried */

    /* 1. a Python already in the process (the host is Python, or another FMU loaded it) */
    void *self = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (self && ((int (*)(void))self)()) {
        if (resolve(RTLD_DEFAULT, "the host process") == 0) { g_ready = 1; goto done; }
        rc = -1;
        goto done;
    }

    /* 2. load and start the Python recorded at build time */
    char *lib = getenv("FTCFMU_LIBPYTHON") ? strdup(getenv("FTCFMU_LIBPYTHON"))
                                            : read_config(resources, "libpython");
    char *sites = getenv("FTCFMU_PYTHONPATH") ? strdup(getenv("FTCFMU_PYTHONPATH"))
                                               : read_config(resources, "sitepackages");
    if (!lib || !*lib) {
        snprintf(g_error, sizeof g_error,
                 "no Python runtime: the host has no Python loaded and the FMU records no libpython "
                 "(resources/ftcfmu_python.txt); set FTCFMU_LIBPYTHON to a libpython3.x.so of a Python "
                 "with numpy and scipy, and FTCFMU_PYTHONPATH to its site-packages");
        rc = -1;
    } else {
        void *h = dlopen(lib, RTLD_NOW | RTLD_GLOBAL);
        if (!h) {
            snprintf(g_error, sizeof g_error,
                     "cannot load the Python runtime %s (%s); set FTCFMU_LIBPYTHON to the "
                     "libpython3.x.so of a Python with numpy and scipy installed, and "
                     "FTCFMU_PYTHONPATH to its site-packages", lib, dlerror());
            rc = -1;
        } else if (resolve(h, lib) != 0) {
            rc = -1;
        } else {
            if (!py.Py_IsInitialized()) {
                py.Py_InitializeEx(0); /* 0: leave the host's signal handlers alone */
                if (sites && *sites && add_site_dirs(sites) != 0) {
                    char exc[1024];
                    fetch_exception(exc, sizeof exc);
                    fprintf(stderr, "ftcfmu wrapper: adding site-packages %s failed: %s\n", sites, exc);
                }
                py.PyEval_SaveThread(); /* release the GIL; calls use PyGILState_Ensure */
            }
            g_ready = 1;
        }
    }
    free(lib);
    free(sites);
done:
    pthread_mutex_unlock(&g_lock);
    return rc;
}

/* ------------------------------------------------------------------------- */
/* instance                                                                    */
static void clear_strings(Comp *c)
{
    for (size_t i = 0; i < c->n_strings; i++) free(c->strings[i]);
    free(c->strings);
    c->strings = NULL;
    c->n_strings = 0;
}

static void drop_instance(Comp *c)
{
    PyObject **objs[] = {&c->inst, &c->log_queue, &c->m_set_real, &c->m_get_real, &c->m_do_step};
    for (size_t j = 0; j < sizeof objs / sizeof objs[0]; j++)
        if (*objs[j]) { py.Py_DecRef(*objs[j]); *objs[j] = NULL; }
}

/* The most derived Fmi3SlaveBase subclass defined in module `modname` (new ref) or NULL. */
static PyObject *find_class(Comp *c, const char *modname)
{
    PyObject *mod = py.PyImport_ImportModule(modname), *base = NULL, *fmi3 = NULL, *dict = NULL;
    PyObject *name = NULL, *best = NULL;
    Py_ssize_t best_depth = -1, pos = 0;
    PyObject *key, *val;
    if (!mod) return NULL;
    fmi3 = py.PyImport_ImportModule("pythonfmu3.fmi3slave");
    base = fmi3 ? py.PyObject_GetAttrString(fmi3, "Fmi3SlaveBase") : NULL;
    dict = base ? py.PyObject_GetAttrString(mod, "__dict__") : NULL;
    name = dict ? py.PyUnicode_FromString(modname) : NULL;
    while (name && py.PyDict_Next(dict, &pos, &key, &val)) {
        if (py.PyObject_IsInstance(val, py.Type) != 1 || val == base) continue;
        if (py.PyObject_IsSubclass(val, base) != 1) continue;
        PyObject *m = py.PyObject_GetAttrString(val, "__module__");
        int here = m && py.PyObject_RichCompareBool(m, name, 2 /* Py_EQ */) == 1;
        if (m) py.Py_DecRef(m);
        PyObject *mro = here ? py.PyObject_GetAttrString(val, "__mro__") : NULL;
        Py_ssize_t depth = mro ? py.PySequence_Size(mro) : -1;
        if (mro) py.Py_DecRef(mro);
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        if (depth > best_depth) { best_depth = depth; best = val; }
    }
    if (best) py.Py_IncRef(best);
    else if (name && !py.PyErr_Occurred())
        log_msg(c, fmi3Error, "logStatusError", "%s: module %s defines no pythonfmu3 Fmi3SlaveBase subclass",
                c->name, modname);
    PyObject *objs[] = {mod, fmi3, base, dict, name};
    for (size_t j = 0; j < sizeof objs / sizeof objs[0]; j++)
        if (objs[j]) py.Py_DecRef(objs[j]);
    return best;
}

/* (Re)create the Python slave object; GIL held. 0 or -1 (exception pending). */
static int make_instance(Comp *c)
{
    PyObject *args = py.PyTuple_New(0), *kw = py.PyDict_New();
    PyObject *v = NULL;
    int rc = -1;
    drop_instance(c);
    if (!args || !kw) goto out;
    if (!(v = py.PyUnicode_FromString(c->name)) || py.PyDict_SetItemString(kw, "instance_name", v)) goto out;
    py.Py_DecRef(v);
    if (!(v = py.PyUnicode_FromString(c->resources)) || py.PyDict_SetItemString(kw, "resources", v)) goto out;
    py.Py_DecRef(v);
    /* pythonfmu3's wrapper passes an opaque logger pointer; the Python side does not use it */
    if (!(v = py.PyLong_FromUnsignedLong((unsigned long)(size_t)c)) || py.PyDict_SetItemString(kw, "logger", v)) goto out;
    py.Py_DecRef(v);
    if (!(v = py.PyBool_FromLong(c->visible)) || py.PyDict_SetItemString(kw, "visible", v)) goto out;
    py.Py_DecRef(v);
    v = NULL;
    if (!(c->inst = py.PyObject_Call(c->cls, args, kw))) goto out;
    PyObject *getq = py.PyObject_GetAttrString(c->inst, "_get_log_queue");
    c->log_queue = getq ? py.PyObject_CallObject(getq, NULL) : NULL;
    if (getq) py.Py_DecRef(getq);
    if (!c->log_queue) goto out;
    /* bound methods of the hot path, looked up once */
    if (!(c->m_set_real = py.PyObject_GetAttrString(c->inst, "set_float64"))) goto out;
    if (!(c->m_get_real = py.PyObject_GetAttrString(c->inst, "get_float64"))) goto out;
    if (!(c->m_do_step = py.PyObject_GetAttrString(c->inst, "do_step"))) goto out;
    rc = 0;
out:
    if (v) py.Py_DecRef(v);
    if (args) py.Py_DecRef(args);
    if (kw) py.Py_DecRef(kw);
    return rc;
}

static char *uri_to_path(const char *uri)
{
    const char *p = uri ? uri : "";
    if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    if (strncmp(p, "localhost/", 10) == 0) p += 9;
    char *out = malloc(strlen(p) + 1), *o = out;
    for (; *p; p++) {
        unsigned int ch;
        if (*p == '%' && p[1] && p[2] && sscanf(p + 1, "%2x", &ch) == 1) { *o++ = (char)ch; p += 2; }
        else *o++ = *p;
    }
    *o = 0;
    size_t n = strlen(out);
    while (n > 1 && out[n - 1] == '/') out[--n] = 0;
    return out;
}

static void free_comp(Comp *c)
{
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    clear_strings(c);
    free(c->name);
    free(c->resources);
    free(c);
}


/* ------------------------------------------------------------------------- */
/* instantiation                                                              */
EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

static Comp *new_comp(fmi3String instanceName, fmi3String resourcePath, fmi3Boolean visible,
                      fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logger)
{
    Comp *c = calloc(1, sizeof *c);
    c->name = strdup(instanceName ? instanceName : "");
    c->resources = uri_to_path(resourcePath); /* FMI 3.0 passes a path; a file: URI is accepted too */
    c->env = env;
    c->logger = logger;
    c->logging_on = loggingOn;
    c->visible = visible;
    return c;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                fmi3String resourcePath, fmi3Boolean visible,
                                                fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                                fmi3Boolean earlyReturnAllowed,
                                                const fmi3ValueReference requiredIntermediateVariables[],
                                                size_t nRequiredIntermediateVariables,
                                                fmi3InstanceEnvironment instanceEnvironment,
                                                fmi3LogMessageCallback logMessage,
                                                fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)instantiationToken; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Comp *c = new_comp(instanceName, resourcePath, visible, loggingOn, instanceEnvironment, logMessage);
    if (eventModeUsed) {
        log_msg(c, fmi3Error, "logStatusError", "%s: this FMU has no event mode (eventModeUsed must be false)",
                c->name);
        free_comp(c);
        return NULL;
    }
    if (ensure_python(c->resources) != 0) {
        log_msg(c, fmi3Fatal, "logStatusFatal", "%s: ftcfmu wrapper: %s", c->name, g_error);
        free_comp(c);
        return NULL;
    }
    PyGILState_STATE g = py.PyGILState_Ensure();
    int ok = 0;
    /* the slave module and its vendored packages live in resources/ */
    PyObject *path = py.PySys_GetObject("path"); /* borrowed */
    PyObject *res = py.PyUnicode_FromString(c->resources);
    if (path && res && py.PySequence_Contains(path, res) == 0) py.PyList_Insert(path, 0, res);
    if (res) py.Py_DecRef(res);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    char *modname = NULL;
    {
        char fn[4096], line[1024];
        snprintf(fn, sizeof fn, "%s/slavemodule.txt", c->resources);
        FILE *f = fopen(fn, "r");
        if (f && fgets(line, sizeof line, f)) {
            line[strcspn(line, "\r\n")] = 0;
            modname = strdup(line);
        }
        if (f) fclose(f);
    }
    if (!modname) {
        log_msg(c, fmi3Fatal, "logStatusFatal", "%s: cannot read %s/slavemodule.txt", c->name, c->resources);
    } else if (!(c->cls = find_class(c, modname))) {
        if (py.PyErr_Occurred()) {
            char exc[2048];
            fetch_exception(exc, sizeof exc);
            log_msg(c, fmi3Fatal, "logStatusFatal",
                    "%s: cannot import the slave module %s: %s (the Python in use must have the FMU's "
                    "requirements, e.g. numpy and scipy; FTCFMU_PYTHONPATH adds site-packages)",
                    c->name, modname, exc);
        }
    } else if (make_instance(c) != 0) {
        py_fail(c, "the slave constructor");
    } else {
        ok = 1;
    }
    free(modname);
    if (ok) {
        drain_log(c);
        pthread_mutex_lock(&g_lock);
        g_instances++;
        pthread_mutex_unlock(&g_lock);
    } else {
        drop_instance(c);
        if (c->cls) py.Py_DecRef(c->cls);
    }
    py.PyGILState_Release(g);
    if (!ok) { free_comp(c); return NULL; }
    return c;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible,
                                                 fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken;
    Comp *c = new_comp(instanceName, resourcePath, visible, loggingOn, instanceEnvironment, logMessage);
    log_msg(c, fmi3Error, "logStatusError", "%s: this FMU supports co-simulation only", c->name);
    free_comp(c);
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    Comp *c = new_comp(instanceName, resourcePath, visible, loggingOn, instanceEnvironment, logMessage);
    log_msg(c, fmi3Error, "logStatusError", "%s: this FMU supports co-simulation only", c->name);
    free_comp(c);
    return NULL;
}

EXPORT void fmi3FreeInstance(fmi3Instance comp)
{
    Comp *c = comp;
    if (!c) return;
    PyGILState_STATE g = py.PyGILState_Ensure();
    drain_log(c);
    drop_instance(c);
    py.Py_DecRef(c->cls);
    pthread_mutex_lock(&g_lock);
    int last = --g_instances == 0;
    pthread_mutex_unlock(&g_lock);
    if (last) {
        /* the interpreter is never finalized: flush what slaves printed now */
        const char *names[] = {"stdout", "stderr"};
        for (int i = 0; i < 2; i++) {
            PyObject *s = py.PySys_GetObject(names[i]); /* borrowed */
            PyObject *fl = s && s != py.None ? py.PyObject_GetAttrString(s, "flush") : NULL;
            PyObject *r = fl ? py.PyObject_CallObject(fl, NULL) : NULL;
            if (r) py.Py_DecRef(r);
            if (fl) py.Py_DecRef(fl);
        }
        if (py.PyErr_Occurred()) py.PyErr_Clear();
    }
    py.PyGILState_Release(g);
    free_comp(c);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance comp, fmi3Boolean loggingOn, size_t nCategories,
                                      const fmi3String categories[])
{
    Comp *c = comp;
    for (size_t i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    c->categories = NULL;
    c->n_categories = 0;
    c->logging_on = loggingOn;
    if (nCategories > 0 && categories) {
        c->categories = calloc(nCategories, sizeof *c->categories);
        for (size_t i = 0; i < nCategories; i++)
            if (categories[i]) c->categories[c->n_categories++] = strdup(categories[i]);
    }
    return fmi3OK;
}

/* Call a method by name with the given new-reference arguments (stolen); GIL held. */
static fmi3Status call_method(Comp *c, const char *method, PyObject *a, PyObject *b, PyObject **result)
{
    PyObject *m = py.PyObject_GetAttrString(c->inst, method);
    PyObject *r = m ? py.PyObject_CallFunctionObjArgs(m, a, b, NULL) : NULL;
    if (m) py.Py_DecRef(m);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (!r) return py_fail(c, method);
    if (result) *result = r;
    else py.Py_DecRef(r);
    drain_log(c);
    return fmi3OK;
}

#define GIL_CALL(body) \
    do { \
        PyGILState_STATE g_ = py.PyGILState_Ensure(); \
        fmi3Status st_ = (body); \
        py.PyGILState_Release(g_); \
        return st_; \
    } while (0)

static fmi3Status enter_init(Comp *c, double start)
{
    /* pythonfmu3's slave API: setup_experiment(start_time), then enter_initialization_mode() */
    fmi3Status st = call_method(c, "setup_experiment", py.PyFloat_FromDouble(start), NULL, NULL);
    return st != fmi3OK ? st : call_method(c, "enter_initialization_mode", NULL, NULL, NULL);
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance comp, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                              fmi3Float64 startTime, fmi3Boolean stopTimeDefined,
                                              fmi3Float64 stopTime)
{
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    Comp *c = comp;
    c->last_successful_time = startTime;
    GIL_CALL(enter_init(c, startTime));
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    GIL_CALL(call_method(c, "exit_initialization_mode", NULL, NULL, NULL));
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c)
{
    GIL_CALL(call_method(c, "terminate", NULL, NULL, NULL));
}

static fmi3Status reset(Comp *c)
{
    c->last_successful_time = 0.0;
    if (make_instance(c) != 0) return py_fail(c, "fmi3Reset (slave constructor)");
    drain_log(c);
    return fmi3OK;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c) { GIL_CALL(reset(c)); }

/* ------------------------------------------------------------------------- */
/* values: one Python call per FMI call; nValues values for nvr references     */
enum { T_REAL, T_INT32, T_INT64, T_BOOL, T_STRING };

static PyObject *vr_list(const fmi3ValueReference vr[], size_t n)
{
    PyObject *l = py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; l && i < n; i++) {
        PyObject *v = py.PyLong_FromUnsignedLong(vr[i]);
        if (!v) { py.Py_DecRef(l); return NULL; }
        py.PyList_SetItem(l, (Py_ssize_t)i, v); /* steals */
    }
    return l;
}

static PyObject *to_py(int type, const void *values, size_t i)
{
    switch (type) {
    case T_REAL: return py.PyFloat_FromDouble(((const fmi3Float64 *)values)[i]);
    case T_INT32: return py.PyLong_FromLong(((const fmi3Int32 *)values)[i]);
    case T_INT64: return py.PyLong_FromLong((long)((const fmi3Int64 *)values)[i]);
    case T_BOOL: return py.PyBool_FromLong(((const fmi3Boolean *)values)[i]);
    default: {
        const char *s = ((const fmi3String *)values)[i];
        return py.PyUnicode_FromString(s ? s : "");
    }
    }
}

static const char *SETTERS[] = {"set_float64", "set_int32", "set_int64", "set_boolean", "set_string"};
static const char *GETTERS[] = {"get_float64", "get_int32", "get_int64", "get_boolean", "get_string"};

static fmi3Status set_values(Comp *c, int type, const fmi3ValueReference vr[], size_t nvr, const void *values,
                             size_t n)
{
    PyObject *vrs = vr_list(vr, nvr), *vals = py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; vals && i < n; i++) {
        PyObject *v = to_py(type, values, i);
        if (!v) break;
        py.PyList_SetItem(vals, (Py_ssize_t)i, v);
    }
    if (!vrs || !vals || py.PyErr_Occurred()) {
        if (vrs) py.Py_DecRef(vrs);
        if (vals) py.Py_DecRef(vals);
        return py_fail(c, SETTERS[type]);
    }
    if (type == T_REAL) {
        PyObject *r = py.PyObject_CallFunctionObjArgs(c->m_set_real, vrs, vals, NULL);
        py.Py_DecRef(vrs);
        py.Py_DecRef(vals);
        if (!r) return py_fail(c, "set_float64");
        py.Py_DecRef(r);
        drain_log(c);
        return fmi3OK;
    }
    return call_method(c, SETTERS[type], vrs, vals, NULL);
}

static int from_py(Comp *c, int type, PyObject *item, void *values, size_t i)
{
    switch (type) {
    case T_REAL: ((fmi3Float64 *)values)[i] = py.PyFloat_AsDouble(item); break;
    case T_INT32: ((fmi3Int32 *)values)[i] = (fmi3Int32)py.PyLong_AsLong(item); break;
    case T_INT64: ((fmi3Int64 *)values)[i] = (fmi3Int64)py.PyLong_AsLong(item); break;
    case T_BOOL: ((fmi3Boolean *)values)[i] = py.PyObject_IsTrue(item) > 0; break;
    default: {
        PyObject *s = py.PyObject_Str(item);
        PyObject *b = s ? py.PyUnicode_AsUTF8String(s) : NULL;
        char *p = NULL;
        Py_ssize_t len;
        if (b && py.PyBytes_AsStringAndSize(b, &p, &len) == 0) c->strings[i] = strdup(p);
        ((fmi3String *)values)[i] = c->strings[i] ? c->strings[i] : "";
        if (b) py.Py_DecRef(b);
        if (s) py.Py_DecRef(s);
    }
    }
    return py.PyErr_Occurred() ? -1 : 0;
}

static fmi3Status get_values(Comp *c, int type, const fmi3ValueReference vr[], size_t nvr, void *values, size_t n)
{
    PyObject *vrs = vr_list(vr, nvr), *r;
    if (!vrs) return py_fail(c, GETTERS[type]);
    if (type == T_STRING) {
        clear_strings(c);
        c->strings = calloc(n ? n : 1, sizeof *c->strings);
        c->n_strings = n;
    }
    if (type == T_REAL) {
        r = py.PyObject_CallFunctionObjArgs(c->m_get_real, vrs, NULL);
        py.Py_DecRef(vrs);
        if (!r) return py_fail(c, "get_float64");
    } else if (call_method(c, GETTERS[type], vrs, NULL, &r) != fmi3OK) {
        return fmi3Error;
    }
    /* pythonfmu3 returns a list (arrays flattened); any sequence of nValues items is accepted */
    Py_ssize_t len = py.PyList_Size(r);
    int is_list = len >= 0;
    if (!is_list) { py.PyErr_Clear(); len = py.PySequence_Size(r); }
    if (len != (Py_ssize_t)n) {
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        py.Py_DecRef(r);
        log_msg(c, fmi3Error, "logStatusError", "%s: %s returned %zd values, nValues is %zu",
                c->name, GETTERS[type], len, n);
        return fmi3Error;
    }
    for (size_t i = 0; i < n; i++) {
        PyObject *item = is_list ? py.PyList_GetItem(r, (Py_ssize_t)i) : py.PySequence_GetItem(r, (Py_ssize_t)i);
        int bad = !item || from_py(c, type, item, values, i) != 0;
        if (!is_list && item) py.Py_DecRef(item);
        if (bad) { py.Py_DecRef(r); return py_fail(c, GETTERS[type]); }
    }
    py.Py_DecRef(r);
    drain_log(c);
    return fmi3OK;
}

#define VALUE_FUNCS(Name, ctype, tag) \
    EXPORT fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                    const ctype values[], size_t n) \
    { \
        GIL_CALL(set_values(c, tag, vr, nvr, values, n)); \
    } \
    EXPORT fmi3Status fmi3Get##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, ctype values[], \
                                    size_t n) \
    { \
        GIL_CALL(get_values(c, tag, vr, nvr, values, n)); \
    }

VALUE_FUNCS(Float64, fmi3Float64, T_REAL)
VALUE_FUNCS(Int32, fmi3Int32, T_INT32)
VALUE_FUNCS(Int64, fmi3Int64, T_INT64)
VALUE_FUNCS(Boolean, fmi3Boolean, T_BOOL)
VALUE_FUNCS(String, fmi3String, T_STRING)

/* ------------------------------------------------------------------------- */
/* pythonfmu3's do_step returns an Fmi3StepResult (status, terminateSimulation, ...) or a bool */
static fmi3Status do_step(Comp *c, double t, double h, fmi3Boolean *terminate)
{
    PyObject *a = py.PyFloat_FromDouble(t), *b = py.PyFloat_FromDouble(h);
    PyObject *r = a && b ? py.PyObject_CallFunctionObjArgs(c->m_do_step, a, b, NULL) : NULL;
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (!r) return py_fail(c, "do_step");
    fmi3Status st = fmi3OK;
    PyObject *status = py.PyObject_GetAttrString(r, "status");
    if (status) {
        long s = py.PyLong_AsLong(status);
        st = s >= fmi3OK && s <= fmi3Fatal ? (fmi3Status)s : fmi3Error;
        py.Py_DecRef(status);
        PyObject *term = py.PyObject_GetAttrString(r, "terminateSimulation");
        if (term) {
            *terminate = py.PyObject_IsTrue(term) > 0;
            py.Py_DecRef(term);
        }
    } else {
        py.PyErr_Clear();
        int ok = py.PyObject_IsTrue(r);
        if (ok <= 0) {
            st = fmi3Discard;
            *terminate = true; /* pythonfmu: do_step returning False asks the master to stop */
        }
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    py.Py_DecRef(r);
    drain_log(c);
    if (st <= fmi3Warning) c->last_successful_time = t + h;
    return st;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance comp, fmi3Float64 currentCommunicationPoint,
                             fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Comp *c = comp;
    fmi3Boolean term = false;
    PyGILState_STATE g = py.PyGILState_Ensure();
    fmi3Status st = do_step(c, currentCommunicationPoint, communicationStepSize, &term);
    py.PyGILState_Release(g);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = term;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->last_successful_time;
    return st;
}

/* ------------------------------------------------------------------------- */
/* FMU state: a State box around pythonfmu3's state object                     */
static fmi3Status get_state(Comp *c, fmi3FMUState *state)
{
    PyObject *r;
    if (call_method(c, "_get_fmu_state", NULL, NULL, &r) != fmi3OK) return fmi3Error;
    State *s = *state;
    if (s) {
        if (s->obj) py.Py_DecRef(s->obj);
    } else {
        s = calloc(1, sizeof *s);
        *state = s;
    }
    s->obj = r;
    return fmi3OK;
}

static fmi3Status set_state(Comp *c, fmi3FMUState state)
{
    State *s = state;
    if (!s || !s->obj) {
        log_msg(c, fmi3Error, "logStatusError", "%s: fmi3SetFMUState with a NULL state", c->name);
        return fmi3Error;
    }
    py.Py_IncRef(s->obj);
    return call_method(c, "_set_fmu_state", s->obj, NULL, NULL);
}

static fmi3Status free_state(Comp *c, fmi3FMUState *state)
{
    (void)c;
    State *s = state ? *state : NULL;
    if (s) {
        if (s->obj) py.Py_DecRef(s->obj);
        free(s);
        *state = NULL;
    }
    return fmi3OK;
}

/* bytes of the state (new ref) via the class's _fmu_state_to_bytes */
static PyObject *state_bytes(Comp *c, fmi3FMUState state)
{
    State *s = state;
    PyObject *f = py.PyObject_GetAttrString(c->cls, "_fmu_state_to_bytes");
    PyObject *b = f && s && s->obj ? py.PyObject_CallFunctionObjArgs(f, s->obj, NULL) : NULL;
    if (f) py.Py_DecRef(f);
    return b;
}

static fmi3Status state_size(Comp *c, fmi3FMUState state, size_t *size)
{
    PyObject *b = state_bytes(c, state);
    char *p;
    Py_ssize_t n;
    if (!b || py.PyBytes_AsStringAndSize(b, &p, &n) != 0) {
        if (b) py.Py_DecRef(b);
        return py_fail(c, "_fmu_state_to_bytes");
    }
    *size = (size_t)n;
    py.Py_DecRef(b);
    return fmi3OK;
}

static fmi3Status serialize(Comp *c, fmi3FMUState state, fmi3Byte out[], size_t size)
{
    PyObject *b = state_bytes(c, state);
    char *p;
    Py_ssize_t n;
    if (!b || py.PyBytes_AsStringAndSize(b, &p, &n) != 0) {
        if (b) py.Py_DecRef(b);
        return py_fail(c, "_fmu_state_to_bytes");
    }
    if ((size_t)n > size) {
        py.Py_DecRef(b);
        log_msg(c, fmi3Error, "logStatusError", "%s: serialized state needs %zd bytes, buffer has %zu",
                c->name, n, size);
        return fmi3Error;
    }
    memcpy(out, p, (size_t)n);
    py.Py_DecRef(b);
    return fmi3OK;
}

static fmi3Status deserialize(Comp *c, const fmi3Byte in[], size_t size, fmi3FMUState *state)
{
    PyObject *f = py.PyObject_GetAttrString(c->cls, "_fmu_state_from_bytes");
    PyObject *b = py.PyBytes_FromStringAndSize((const char *)in, (Py_ssize_t)size);
    PyObject *r = f && b ? py.PyObject_CallFunctionObjArgs(f, b, NULL) : NULL;
    if (f) py.Py_DecRef(f);
    if (b) py.Py_DecRef(b);
    if (!r) return py_fail(c, "_fmu_state_from_bytes");
    State *s = *state;
    if (s) {
        if (s->obj) py.Py_DecRef(s->obj);
    } else {
        s = calloc(1, sizeof *s);
        *state = s;
    }
    s->obj = r;
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) { GIL_CALL(get_state(c, s)); }
EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) { GIL_CALL(set_state(c, s)); }
EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) { GIL_CALL(free_state(c, s)); }
EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *n)
{
    GIL_CALL(state_size(c, s, n));
}
EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n)
{
    GIL_CALL(serialize(c, s, b, n));
}
EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s)
{
    GIL_CALL(deserialize(c, b, n, s));
}

static fmi3Status unsupported(fmi3Instance comp, const char *what)
{
    Comp *c = comp;
    if (c) log_msg(c, fmi3Error, "logStatusError", "%s: %s is not supported by this FMU", c->name, what);
    return fmi3Error;
}

/* ------------------------------------------------------------------------- */
/* not supported: exported because hosts load every FMI 3.0 function          */
EXPORT fmi3Status fmi3ActivateModelPartition(void *instance, uint32_t clockReference, double activationTime)
{
    (void)clockReference; (void)activationTime; return unsupported(instance, "fmi3ActivateModelPartition");
}
EXPORT fmi3Status fmi3CompletedIntegratorStep(void *instance, bool noSetFMUStatePriorToCurrentPoint, bool *enterEventMode, bool *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation; return unsupported(instance, "fmi3CompletedIntegratorStep");
}
EXPORT fmi3Status fmi3EnterConfigurationMode(void *instance)
{
    return unsupported(instance, "fmi3EnterConfigurationMode");
}
EXPORT fmi3Status fmi3EnterContinuousTimeMode(void *instance)
{
    return unsupported(instance, "fmi3EnterContinuousTimeMode");
}
EXPORT fmi3Status fmi3EnterEventMode(void *instance)
{
    return unsupported(instance, "fmi3EnterEventMode");
}
EXPORT fmi3Status fmi3EnterStepMode(void *instance)
{
    return unsupported(instance, "fmi3EnterStepMode");
}
EXPORT fmi3Status fmi3EvaluateDiscreteStates(void *instance)
{
    return unsupported(instance, "fmi3EvaluateDiscreteStates");
}
EXPORT fmi3Status fmi3ExitConfigurationMode(void *instance)
{
    return unsupported(instance, "fmi3ExitConfigurationMode");
}
EXPORT fmi3Status fmi3GetAdjointDerivative(void *instance, const uint32_t *unknowns, size_t nUnknowns, const uint32_t *knowns, size_t nKnowns, double *seed, size_t nSeed, double *sensitivity, size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity; return unsupported(instance, "fmi3GetAdjointDerivative");
}
EXPORT fmi3Status fmi3GetBinary(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *valueSizes, const uint8_t **values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues; return unsupported(instance, "fmi3GetBinary");
}
EXPORT fmi3Status fmi3GetClock(void *instance, const uint32_t *valueReferences, size_t nValueReferences, bool *values)
{
    (void)valueReferences; (void)nValueReferences; (void)values; return unsupported(instance, "fmi3GetClock");
}
EXPORT fmi3Status fmi3GetContinuousStateDerivatives(void *instance, double *derivatives, size_t nContinuousStates)
{
    (void)derivatives; (void)nContinuousStates; return unsupported(instance, "fmi3GetContinuousStateDerivatives");
}
EXPORT fmi3Status fmi3GetContinuousStates(void *instance, double *continuousStates, size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates; return unsupported(instance, "fmi3GetContinuousStates");
}
EXPORT fmi3Status fmi3GetDirectionalDerivative(void *instance, const uint32_t *unknowns, size_t nUnknowns, const uint32_t *knowns, size_t nKnowns, double *seed, size_t nSeed, double *sensitivity, size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity; return unsupported(instance, "fmi3GetDirectionalDerivative");
}
EXPORT fmi3Status fmi3GetEventIndicators(void *instance, double *eventIndicators, size_t nEventIndicators)
{
    (void)eventIndicators; (void)nEventIndicators; return unsupported(instance, "fmi3GetEventIndicators");
}
EXPORT fmi3Status fmi3GetFloat32(void *instance, const uint32_t *valueReferences, size_t nValueReferences, float *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetFloat32");
}
EXPORT fmi3Status fmi3GetInt16(void *instance, const uint32_t *valueReferences, size_t nValueReferences, int16_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetInt16");
}
EXPORT fmi3Status fmi3GetInt8(void *instance, const uint32_t *valueReferences, size_t nValueReferences, int8_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetInt8");
}
EXPORT fmi3Status fmi3GetIntervalDecimal(void *instance, const uint32_t *valueReferences, size_t nValueReferences, double *intervals, int *qualifiers)
{
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers; return unsupported(instance, "fmi3GetIntervalDecimal");
}
EXPORT fmi3Status fmi3GetIntervalFraction(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *counters, size_t *resolutions, int *qualifiers)
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers; return unsupported(instance, "fmi3GetIntervalFraction");
}
EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(void *instance, double *nominals, size_t nContinuousStates)
{
    (void)nominals; (void)nContinuousStates; return unsupported(instance, "fmi3GetNominalsOfContinuousStates");
}
EXPORT fmi3Status fmi3GetNumberOfContinuousStates(void *instance, size_t *nContinuousStates)
{
    (void)nContinuousStates; return unsupported(instance, "fmi3GetNumberOfContinuousStates");
}
EXPORT fmi3Status fmi3GetNumberOfEventIndicators(void *instance, size_t *nEventIndicators)
{
    (void)nEventIndicators; return unsupported(instance, "fmi3GetNumberOfEventIndicators");
}
EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(void *instance, uint32_t valueReference, size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies; return unsupported(instance, "fmi3GetNumberOfVariableDependencies");
}
EXPORT fmi3Status fmi3GetOutputDerivatives(void *instance, const uint32_t *valueReferences, size_t nValueReferences, int *orders, double *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues; return unsupported(instance, "fmi3GetOutputDerivatives");
}
EXPORT fmi3Status fmi3GetShiftDecimal(void *instance, const uint32_t *valueReferences, size_t nValueReferences, double *shifts)
{
    (void)valueReferences; (void)nValueReferences; (void)shifts; return unsupported(instance, "fmi3GetShiftDecimal");
}
EXPORT fmi3Status fmi3GetShiftFraction(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *counters, size_t *resolutions)
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; return unsupported(instance, "fmi3GetShiftFraction");
}
EXPORT fmi3Status fmi3GetUInt16(void *instance, const uint32_t *valueReferences, size_t nValueReferences, uint16_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetUInt16");
}
EXPORT fmi3Status fmi3GetUInt32(void *instance, const uint32_t *valueReferences, size_t nValueReferences, const uint32_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetUInt32");
}
EXPORT fmi3Status fmi3GetUInt64(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetUInt64");
}
EXPORT fmi3Status fmi3GetUInt8(void *instance, const uint32_t *valueReferences, size_t nValueReferences, uint8_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3GetUInt8");
}
EXPORT fmi3Status fmi3GetVariableDependencies(void *instance, uint32_t dependent, size_t *elementIndicesOfDependent, const uint32_t *independents, size_t *elementIndicesOfIndependents, int *dependencyKinds, size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies; return unsupported(instance, "fmi3GetVariableDependencies");
}
EXPORT fmi3Status fmi3SetBinary(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *valueSizes, const uint8_t **values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues; return unsupported(instance, "fmi3SetBinary");
}
EXPORT fmi3Status fmi3SetClock(void *instance, const uint32_t *valueReferences, size_t nValueReferences, bool *values)
{
    (void)valueReferences; (void)nValueReferences; (void)values; return unsupported(instance, "fmi3SetClock");
}
EXPORT fmi3Status fmi3SetContinuousStates(void *instance, double *continuousStates, size_t nContinuousStates)
{
    (void)continuousStates; (void)nContinuousStates; return unsupported(instance, "fmi3SetContinuousStates");
}
EXPORT fmi3Status fmi3SetFloat32(void *instance, const uint32_t *valueReferences, size_t nValueReferences, float *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetFloat32");
}
EXPORT fmi3Status fmi3SetInt16(void *instance, const uint32_t *valueReferences, size_t nValueReferences, int16_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetInt16");
}
EXPORT fmi3Status fmi3SetInt8(void *instance, const uint32_t *valueReferences, size_t nValueReferences, int8_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetInt8");
}
EXPORT fmi3Status fmi3SetIntervalDecimal(void *instance, const uint32_t *valueReferences, size_t nValueReferences, double *intervals)
{
    (void)valueReferences; (void)nValueReferences; (void)intervals; return unsupported(instance, "fmi3SetIntervalDecimal");
}
EXPORT fmi3Status fmi3SetIntervalFraction(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *counters, size_t *resolutions)
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; return unsupported(instance, "fmi3SetIntervalFraction");
}
EXPORT fmi3Status fmi3SetShiftDecimal(void *instance, const uint32_t *valueReferences, size_t nValueReferences, double *shifts)
{
    (void)valueReferences; (void)nValueReferences; (void)shifts; return unsupported(instance, "fmi3SetShiftDecimal");
}
EXPORT fmi3Status fmi3SetShiftFraction(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *counters, size_t *resolutions)
{
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; return unsupported(instance, "fmi3SetShiftFraction");
}
EXPORT fmi3Status fmi3SetTime(void *instance, double time)
{
    (void)time; return unsupported(instance, "fmi3SetTime");
}
EXPORT fmi3Status fmi3SetUInt16(void *instance, const uint32_t *valueReferences, size_t nValueReferences, uint16_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetUInt16");
}
EXPORT fmi3Status fmi3SetUInt32(void *instance, const uint32_t *valueReferences, size_t nValueReferences, const uint32_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetUInt32");
}
EXPORT fmi3Status fmi3SetUInt64(void *instance, const uint32_t *valueReferences, size_t nValueReferences, size_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetUInt64");
}
EXPORT fmi3Status fmi3SetUInt8(void *instance, const uint32_t *valueReferences, size_t nValueReferences, uint8_t *values, size_t nValues)
{
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues; return unsupported(instance, "fmi3SetUInt8");
}
EXPORT fmi3Status fmi3UpdateDiscreteStates(void *instance, bool *discreteStatesNeedUpdate, bool *terminateSimulation, bool *nominalsOfContinuousStatesChanged, bool *valuesOfContinuousStatesChanged, bool *nextEventTimeDefined, double *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime; return unsupported(instance, "fmi3UpdateDiscreteStates");
}
