/*
 * robocosim FMU loader shim: binaries/linux64/<modelIdentifier>.so of every robocosim FMU.
 *
 * Why this exists. pythonfmu's export library (shipped next to this file as
 * <modelIdentifier>_pythonfmu.so) calls the Python C API but does not link libpython, so a
 * host that is not itself a Python process fails to load it (undefined symbol _Py_NoneStruct).
 * Loading libpython from inside the FMU has two more traps: a libpython pulled in with
 * RTLD_LOCAL hides its symbols from the stdlib's extension modules (math, numpy fail to import),
 * and an interpreter initialized without an explicit program name looks for `python3` on PATH
 * and may take the prefix of another Python (e.g. the OS's) and find no stdlib.
 *
 * What it does, once per process, on the first fmi2Instantiate:
 *   1. If the Python C API is already in the global symbol scope (the host is a Python process,
 *      e.g. fmpy), use that interpreter as is.
 *   2. Otherwise dlopen() the libpython recorded at build time in resources/robocosim_python.cfg
 *      (override: ROBOCOSIM_LIBPYTHON) with RTLD_NOW | RTLD_GLOBAL, and initialize it with
 *      program_name = the build interpreter's executable (override: ROBOCOSIM_PYTHON), so that
 *      its prefix and, for a virtual environment, its pyvenv.cfg and site-packages are found
 *      exactly as when that executable runs. Then release the GIL for pythonfmu.
 *   3. dlopen() pythonfmu's real library and forward every fmi2 function to it.
 *
 * Around each fmi2Instantiate it also works around two memory bugs of pythonfmu 0.7.0 that
 * crash any host, Python or not (see prepay_module_dict_reference and
 * real_finalizePythonInterpreter below).
 *
 * Per instance it interposes the logger callback: pythonfmu only reports a Python exception,
 * as fmi2Fatal, and has no way for a slave to return fmi2Error or fmi2Warning. A slave logs a
 * message with status fmi2Error (or fmi2Warning) instead; the shim sees it during the call and
 * returns that status. Messages of status Warning and above always reach the host; lower ones
 * follow the host's loggingOn and categories (pythonfmu itself is always run with logging on so
 * that the shim sees every message). The message text is passed to the host as "%s" data, never
 * as a format string.
 *
 * Direct calls (the hot path of a co-simulation). pythonfmu's C++ layer costs about 1 us per
 * call on top of the slave's own Python method: it builds the value-reference list anew
 * (one Python int per reference), looks the method up by name and re-creates its log-field
 * names on every call. Right after fmi2Instantiate (and fmi2Reset) the shim takes the new
 * slave object from fmus.slavekit.FAST_PATH_HANDOFF (a weak reference keyed by the thread that
 * built it, checked against the instance name and FAST_PATH_VERSION) and from then on calls its
 * get_real, get_boolean, set_real and do_step itself: bound methods looked up once, a small
 * cache of value-reference tuples, the slave's log queue drained after each call exactly as
 * pythonfmu drains it, a Python exception reported as fmi2Fatal with its message as pythonfmu
 * does, do_step's False as fmi2Discard, and the last successful time kept for
 * fmi2GetRealStatus. Everything else still goes through pythonfmu. ROBOCOSIM_FMU_FAST_PATH=0
 * turns the direct calls off (every call then goes through pythonfmu, as before).
 *
 * Only the Python C API names are taken from Python.h (types and layouts of the build
 * interpreter); every function is looked up with dlsym so this library has no undefined Python
 * symbol and loads in any host.
 */

#define _GNU_SOURCE
#include <Python.h>

#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- FMI 2.0 types (fmi2TypesPlatform.h / fmi2FunctionTypes.h, standard layout) ---------- */
typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void* (*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void*);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* ---- the real pythonfmu library ----------------------------------------------------------- */
#define REAL_FUNCTIONS(X)                                                                       \
    X(fmi2SetDebugLogging, fmi2Status, (fmi2Component, fmi2Boolean, size_t, const fmi2String*)) \
    X(fmi2Instantiate, fmi2Component,                                                           \
      (fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions*, fmi2Boolean, \
       fmi2Boolean))                                                                            \
    X(fmi2FreeInstance, void, (fmi2Component))                                                  \
    X(fmi2SetupExperiment, fmi2Status,                                                          \
      (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real))                  \
    X(fmi2EnterInitializationMode, fmi2Status, (fmi2Component))                                 \
    X(fmi2ExitInitializationMode, fmi2Status, (fmi2Component))                                  \
    X(fmi2Terminate, fmi2Status, (fmi2Component))                                               \
    X(fmi2Reset, fmi2Status, (fmi2Component))                                                   \
    X(fmi2GetReal, fmi2Status, (fmi2Component, const fmi2ValueReference*, size_t, fmi2Real*))  \
    X(fmi2GetInteger, fmi2Status,                                                               \
      (fmi2Component, const fmi2ValueReference*, size_t, fmi2Integer*))                         \
    X(fmi2GetBoolean, fmi2Status,                                                               \
      (fmi2Component, const fmi2ValueReference*, size_t, fmi2Boolean*))                         \
    X(fmi2GetString, fmi2Status, (fmi2Component, const fmi2ValueReference*, size_t, fmi2String*))\
    X(fmi2SetReal, fmi2Status,                                                                  \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Real*))                      \
    X(fmi2SetInteger, fmi2Status,                                                               \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Integer*))                   \
    X(fmi2SetBoolean, fmi2Status,                                                               \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Boolean*))                   \
    X(fmi2SetString, fmi2Status,                                                                \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2String*))                    \
    X(fmi2GetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate*))                              \
    X(fmi2SetFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate))                               \
    X(fmi2FreeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate*))                             \
    X(fmi2SerializedFMUstateSize, fmi2Status, (fmi2Component, fmi2FMUstate, size_t*))           \
    X(fmi2SerializeFMUstate, fmi2Status, (fmi2Component, fmi2FMUstate, fmi2Byte*, size_t))      \
    X(fmi2DeSerializeFMUstate, fmi2Status,                                                      \
      (fmi2Component, const fmi2Byte*, size_t, fmi2FMUstate*))                                  \
    X(fmi2GetDirectionalDerivative, fmi2Status,                                                 \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2ValueReference*, size_t,     \
       const fmi2Real*, fmi2Real*))                                                             \
    X(fmi2SetRealInputDerivatives, fmi2Status,                                                  \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Integer*, const fmi2Real*))  \
    X(fmi2GetRealOutputDerivatives, fmi2Status,                                                 \
      (fmi2Component, const fmi2ValueReference*, size_t, const fmi2Integer*, fmi2Real*))        \
    X(fmi2DoStep, fmi2Status, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))                 \
    X(fmi2CancelStep, fmi2Status, (fmi2Component))                                              \
    X(fmi2GetStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Status*))            \
    X(fmi2GetRealStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Real*))          \
    X(fmi2GetIntegerStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Integer*))    \
    X(fmi2GetBooleanStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2Boolean*))    \
    X(fmi2GetStringStatus, fmi2Status, (fmi2Component, const fmi2StatusKind, fmi2String*))

#define DECLARE_POINTER(name, ret, args) static ret(*real_##name) args;
REAL_FUNCTIONS(DECLARE_POINTER)

/* pythonfmu keeps a static std::shared_ptr<PyState> whose only job is to start the interpreter
 * (already started here) and which it resets again from an __attribute__((destructor)) at
 * process exit, after the C++ runtime has already destroyed it: a double free that corrupts the
 * heap at exit (seen as "free(): corrupted unsorted chunks" in a C host). Resetting it right
 * after each instantiation, when it has done its work, leaves nothing for that destructor. */
static void (*real_finalizePythonInterpreter)(void);

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static int loaded = 0;

/* One per instance: the host's callbacks, ours (handed to pythonfmu, which keeps a pointer to
 * them, so they live as long as the instance), the host's logging choice and the worst status
 * logged during the current call. */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    char* instance_name;
    char* resources;     /* plain path of the FMU's resources folder */
    int host_logging;
    size_t n_categories;
    char** categories;
    fmi2Status worst;
    struct Fast* fast; /* the direct calls, or NULL: everything goes through pythonfmu */
    int fatal;           /* a call returned fmi2Fatal: every later call returns it too */
    int pythonfmu_fatal; /* ... and it came from pythonfmu (see fmi2FreeInstance) */
} Wrapper;

static void host_log(const fmi2CallbackFunctions* host, fmi2String name, fmi2Status status,
                     fmi2String category, const char* message)
{
    if (host != NULL && host->logger != NULL) {
        host->logger(host->componentEnvironment, name, status, category ? category : "logAll",
                     "%s", message);
    }
}

static void host_logf(const fmi2CallbackFunctions* host, fmi2String name, fmi2Status status,
                      const char* fmt, ...)
{
    char buffer[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buffer, sizeof buffer, fmt, ap);
    va_end(ap);
    host_log(host, name, status, "logStatusError", buffer);
}

static int category_enabled(const Wrapper* w, fmi2String category)
{
    if (!w->host_logging) return 0;
    if (w->n_categories == 0) return 1;
    for (size_t i = 0; i < w->n_categories; ++i) {
        if (category != NULL && strcmp(w->categories[i], category) == 0) return 1;
    }
    return 0;
}

/* pythonfmu passes the message as the format argument with no further arguments. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Wrapper* w = (Wrapper*)env;
    if (w == NULL) return;
    if ((status == fmi2Warning || status == fmi2Error) && status > w->worst) w->worst = status;
    if (status >= fmi2Warning || category_enabled(w, category)) {
        host_log(&w->host, name, status, category, message ? message : "");
    }
}

/* ---- direct calls into the slave object ------------------------------------------------- */
/* The Python C API as functions only (no macro that reads object layouts), looked up once. */
static struct {
    PyGILState_STATE (*gil_ensure)(void);
    void (*gil_release)(PyGILState_STATE);
    PyObject* (*import_module)(const char*);
    PyObject* (*getattr)(PyObject*, const char*);
    PyObject* (*call)(PyObject*, ...);
    PyObject* (*dict_getitem)(PyObject*, PyObject*);
    int (*dict_delitem)(PyObject*, PyObject*);
    int (*dict_setitem)(PyObject*, PyObject*, PyObject*);
    PyObject* (*long_from_ulong)(unsigned long);
    long (*long_as_long)(PyObject*);
    unsigned long (*thread_ident)(void);
    PyObject* (*float_from)(double);
    double (*float_as)(PyObject*);
    PyObject* (*tuple_new)(Py_ssize_t);
    int (*tuple_setitem)(PyObject*, Py_ssize_t, PyObject*);
    PyObject* (*list_new)(Py_ssize_t);
    int (*list_setitem)(PyObject*, Py_ssize_t, PyObject*);
    Py_ssize_t (*list_size)(PyObject*);
    PyObject* (*list_getitem)(PyObject*, Py_ssize_t);
    int (*list_setslice)(PyObject*, Py_ssize_t, Py_ssize_t, PyObject*);
    int (*is_true)(PyObject*);
    PyObject* (*err_occurred)(void);
    void (*err_fetch)(PyObject**, PyObject**, PyObject**);
    void (*err_clear)(void);
    PyObject* (*str)(PyObject*);
    const char* (*utf8)(PyObject*);
    PyObject* (*unicode_from)(const char*);
    void (*incref)(PyObject*);
    void (*decref)(PyObject*);
} py;
static int py_api = -1; /* -1 not looked up yet, 0 missing, 1 ready */

static int python_api_ready(void)
{
    if (py_api >= 0) return py_api;
#define LOOKUP(field, symbol)                                          \
    *(void**)(&py.field) = dlsym(RTLD_DEFAULT, symbol);                \
    if (py.field == NULL) {                                            \
        py_api = 0;                                                    \
        return 0;                                                      \
    }
    LOOKUP(gil_ensure, "PyGILState_Ensure")
    LOOKUP(gil_release, "PyGILState_Release")
    LOOKUP(import_module, "PyImport_ImportModule")
    LOOKUP(getattr, "PyObject_GetAttrString")
    LOOKUP(call, "PyObject_CallFunctionObjArgs")
    LOOKUP(dict_getitem, "PyDict_GetItem")
    LOOKUP(dict_delitem, "PyDict_DelItem")
    LOOKUP(dict_setitem, "PyDict_SetItem")
    LOOKUP(long_from_ulong, "PyLong_FromUnsignedLong")
    LOOKUP(long_as_long, "PyLong_AsLong")
    LOOKUP(thread_ident, "PyThread_get_thread_ident")
    LOOKUP(float_from, "PyFloat_FromDouble")
    LOOKUP(float_as, "PyFloat_AsDouble")
    LOOKUP(tuple_new, "PyTuple_New")
    LOOKUP(tuple_setitem, "PyTuple_SetItem")
    LOOKUP(list_new, "PyList_New")
    LOOKUP(list_setitem, "PyList_SetItem")
    LOOKUP(list_size, "PyList_Size")
    LOOKUP(list_getitem, "PyList_GetItem")
    LOOKUP(list_setslice, "PyList_SetSlice")
    LOOKUP(is_true, "PyObject_IsTrue")
    LOOKUP(err_occurred, "PyErr_Occurred")
    LOOKUP(err_fetch, "PyErr_Fetch")
    LOOKUP(err_clear, "PyErr_Clear")
    LOOKUP(str, "PyObject_Str")
    LOOKUP(utf8, "PyUnicode_AsUTF8")
    LOOKUP(unicode_from, "PyUnicode_FromString")
    LOOKUP(incref, "Py_IncRef")
    LOOKUP(decref, "Py_DecRef")
#undef LOOKUP
    py_api = 1;
    return 1;
}

/* A host asks for the same few lists of value references every step: their tuples are kept. */
#define VR_CACHE 8
typedef struct {
    size_t n;
    fmi2ValueReference* vr;
    PyObject* tuple;
} VrTuple;

typedef struct Fast {
    PyObject* slave;
    PyObject* get_real;
    PyObject* get_boolean;
    PyObject* set_real;
    PyObject* do_step;
    PyObject* log_queue;
    VrTuple vrs[VR_CACHE];
    int next_vrs;
    int stepped;        /* a direct doStep happened: fmi2GetRealStatus answers from here */
    double last_ok;     /* fmi2LastSuccessfulTime */
} Fast;

static void clear_ref(PyObject** o)
{
    if (*o != NULL) py.decref(*o);
    *o = NULL;
}

/* With the GIL held. */
static void fast_free(Fast* f)
{
    clear_ref(&f->slave);
    clear_ref(&f->get_real);
    clear_ref(&f->get_boolean);
    clear_ref(&f->set_real);
    clear_ref(&f->do_step);
    clear_ref(&f->log_queue);
    for (int i = 0; i < VR_CACHE; ++i) {
        clear_ref(&f->vrs[i].tuple);
        free(f->vrs[i].vr);
    }
    free(f);
}

static int fast_path_wanted(void)
{
    const char* env = getenv("ROBOCOSIM_FMU_FAST_PATH");
    return env == NULL || strcmp(env, "0") != 0;
}

/* ---- the FMU's Python modules kept apart from the host's ---------------------------------
 * resources/robocosim_module_isolation.py (fmus/native/module_isolation.py) runs once per
 * process as the private module ISOLATION_MODULE (its cache of each FMU's modules must outlive
 * this library, which a host may unload and load again); its enter() and leave() run around
 * pythonfmu's fmi2Instantiate and fmi2Reset, so that the FMU imports and uses the packages it
 * ships, and the host's sys.modules and sys.path are as before afterwards. Without the file
 * (or if it fails), the modules are shared as pythonfmu shares them. */
#define ISOLATION_FILE "robocosim_module_isolation.py"
#define ISOLATION_MODULE "_robocosim_module_isolation_1"
static int isolation_state = -1; /* -1 not loaded yet, 0 unavailable, 1 ready */
static PyObject* isolation_enter_fn = NULL;
static PyObject* isolation_leave_fn = NULL;

static char* read_text_file(const char* path)
{
    FILE* f = fopen(path, "rb");
    if (f == NULL) return NULL;
    char* buf = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long n = ftell(f);
        if (n >= 0 && n < (1L << 20) && fseek(f, 0, SEEK_SET) == 0) {
            buf = (char*)malloc((size_t)n + 1);
            if (buf != NULL && fread(buf, 1, (size_t)n, f) == (size_t)n) {
                buf[n] = '\0';
            } else {
                free(buf);
                buf = NULL;
            }
        }
    }
    fclose(f);
    return buf;
}

/* The isolation module: the one this process already has, or a new one from the FMU's file.
 * New reference or NULL. With the GIL held. */
static PyObject* isolation_module(const char* resources)
{
    PyObject* sys = py.import_module("sys");
    PyObject* modules = sys ? py.getattr(sys, "modules") : NULL;
    PyObject* key = py.unicode_from(ISOLATION_MODULE);
    PyObject* module = modules && key ? py.dict_getitem(modules, key) : NULL; /* borrowed */
    if (module != NULL) {
        py.incref(module);
    } else if (modules != NULL && key != NULL) {
        char path[4400];
        snprintf(path, sizeof path, "%s/%s", resources, ISOLATION_FILE);
        char* text = read_text_file(path);
        PyObject* builtins = text ? py.import_module("builtins") : NULL;
        PyObject* types = text ? py.import_module("types") : NULL;
        PyObject* compile = builtins ? py.getattr(builtins, "compile") : NULL;
        PyObject* exec = builtins ? py.getattr(builtins, "exec") : NULL;
        PyObject* module_type = types ? py.getattr(types, "ModuleType") : NULL;
        PyObject* src = text ? py.unicode_from(text) : NULL;
        PyObject* name = py.unicode_from(path);
        PyObject* mode = py.unicode_from("exec");
        free(text);
        PyObject* code = compile && src && name && mode
                             ? py.call(compile, src, name, mode, NULL) : NULL;
        PyObject* fresh = code && module_type ? py.call(module_type, key, NULL) : NULL;
        PyObject* ns = fresh ? py.getattr(fresh, "__dict__") : NULL;
        PyObject* done = ns && exec ? py.call(exec, code, ns, NULL) : NULL;
        if (done != NULL && py.dict_setitem(modules, key, fresh) == 0) {
            module = fresh;
            fresh = NULL;
        }
        PyObject* refs[] = {builtins, types, compile, exec, module_type, src, name, mode, code,
                            fresh, ns, done};
        for (size_t i = 0; i < sizeof refs / sizeof refs[0]; ++i) {
            if (refs[i] != NULL) py.decref(refs[i]);
        }
    }
    if (key != NULL) py.decref(key);
    if (modules != NULL) py.decref(modules);
    if (sys != NULL) py.decref(sys);
    py.err_clear();
    return module;
}

/* With the GIL held. */
static int isolation_ready(const char* resources)
{
    if (isolation_state >= 0) return isolation_state;
    isolation_state = 0;
    PyObject* module = isolation_module(resources);
    if (module == NULL) return 0;
    isolation_enter_fn = py.getattr(module, "enter");
    isolation_leave_fn = py.getattr(module, "leave");
    py.decref(module);
    if (isolation_enter_fn != NULL && isolation_leave_fn != NULL) {
        isolation_state = 1;
    } else {
        clear_ref(&isolation_enter_fn);
        clear_ref(&isolation_leave_fn);
    }
    py.err_clear();
    return isolation_state;
}

/* The token to give back to isolation_leave (NULL: nothing to undo). No GIL held. */
static PyObject* isolation_enter(const char* resources)
{
    if (resources == NULL || !python_api_ready()) return NULL;
    PyGILState_STATE gil = py.gil_ensure();
    PyObject* token = NULL;
    if (isolation_ready(resources)) {
        PyObject* res = py.unicode_from(resources);
        token = res ? py.call(isolation_enter_fn, res, NULL) : NULL;
        if (res != NULL) py.decref(res);
    }
    py.err_clear();
    py.gil_release(gil);
    return token;
}

static void isolation_leave(const char* resources, PyObject* token)
{
    if (token == NULL) return;
    PyGILState_STATE gil = py.gil_ensure();
    PyObject* res = py.unicode_from(resources);
    PyObject* r = res ? py.call(isolation_leave_fn, res, token, NULL) : NULL;
    if (r != NULL) py.decref(r);
    if (res != NULL) py.decref(res);
    py.decref(token);
    py.err_clear();
    py.gil_release(gil);
}

/* Take the slave that this thread just built out of the hand-off table (NULL if none). */
static PyObject* take_new_slave(const char* instance_name)
{
    PyObject* module = py.import_module("fmus.slavekit");
    if (module == NULL) return NULL;
    PyObject* version = py.getattr(module, "FAST_PATH_VERSION");
    PyObject* table = py.getattr(module, "FAST_PATH_HANDOFF");
    py.decref(module);
    PyObject* slave = NULL;
    if (version != NULL && table != NULL && py.long_as_long(version) == 1) {
        PyObject* key = py.long_from_ulong(py.thread_ident());
        PyObject* ref = key ? py.dict_getitem(table, key) : NULL; /* borrowed */
        if (ref != NULL) {
            slave = py.call(ref, NULL); /* the weak reference's object, or None */
            py.dict_delitem(table, key);
        }
        if (key != NULL) py.decref(key);
    }
    if (version != NULL) py.decref(version);
    if (table != NULL) py.decref(table);
    if (slave != NULL) { /* it must be the instance pythonfmu just built under this name */
        PyObject* name = py.getattr(slave, "instance_name");
        const char* s = name ? py.utf8(name) : NULL;
        int same = s != NULL && strcmp(s, instance_name) == 0;
        if (name != NULL) py.decref(name);
        if (!same) clear_ref(&slave);
    }
    py.err_clear();
    return slave;
}

/* After fmi2Instantiate or fmi2Reset (pythonfmu built a new slave object). No GIL held. */
static void fast_attach(Wrapper* w)
{
    if (!python_api_ready()) return;
    PyGILState_STATE gil = py.gil_ensure();
    if (w->fast != NULL) {
        fast_free(w->fast);
        w->fast = NULL;
    }
    PyObject* slave = take_new_slave(w->instance_name);
    if (slave != NULL && fast_path_wanted()) {
        Fast* f = (Fast*)calloc(1, sizeof(Fast));
        if (f != NULL) {
            f->slave = slave;
            slave = NULL;
            f->get_real = py.getattr(f->slave, "get_real");
            f->get_boolean = py.getattr(f->slave, "get_boolean");
            f->set_real = py.getattr(f->slave, "set_real");
            f->do_step = py.getattr(f->slave, "do_step");
            PyObject* getter = py.getattr(f->slave, "_get_log_queue");
            f->log_queue = getter ? py.call(getter, NULL) : NULL;
            if (getter != NULL) py.decref(getter);
            if (f->get_real && f->get_boolean && f->set_real && f->do_step && f->log_queue &&
                py.list_size(f->log_queue) >= 0) {
                f->last_ok = 0.0;
                w->fast = f;
            } else {
                fast_free(f);
            }
        }
    }
    int direct = w->fast != NULL;
    if (slave != NULL) py.decref(slave);
    py.err_clear();
    py.gil_release(gil);
    /* Which path this instance takes, for the host's log (debug level). */
    shim_logger((fmi2ComponentEnvironment)w, w->instance_name, fmi2OK, "logAll",
                direct ? "robocosim FMU loader: direct calls into the slave"
                       : "robocosim FMU loader: every call through pythonfmu");
}

static void fast_detach(Wrapper* w)
{
    if (w->fast == NULL) return;
    PyGILState_STATE gil = py.gil_ensure();
    fast_free(w->fast);
    w->fast = NULL;
    py.gil_release(gil);
}

/* pythonfmu's clearLogBuffer: every queued message to the logger, then empty the queue. */
static void drain_log(Wrapper* w)
{
    PyObject* queue = w->fast->log_queue;
    Py_ssize_t n = py.list_size(queue);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject* m = py.list_getitem(queue, i); /* borrowed */
        PyObject* status = m ? py.getattr(m, "status") : NULL;
        PyObject* category = m ? py.getattr(m, "category") : NULL;
        PyObject* text = m ? py.getattr(m, "msg") : NULL;
        long st = status ? py.long_as_long(status) : (long)fmi2OK;
        const char* cat = category ? py.utf8(category) : NULL; /* None: no category */
        if (cat == NULL) py.err_clear();
        const char* msg = text ? py.utf8(text) : NULL;
        if (msg == NULL) py.err_clear();
        shim_logger((fmi2ComponentEnvironment)w, w->instance_name, (fmi2Status)st,
                    cat && *cat ? cat : NULL, msg ? msg : "");
        if (status != NULL) py.decref(status);
        if (category != NULL) py.decref(category);
        if (text != NULL) py.decref(text);
    }
    if (n > 0) py.list_setslice(queue, 0, n, NULL);
    py.err_clear();
}

/* A Python exception in the slave's method: logged and fmi2Fatal, as pythonfmu reports it. */
static fmi2Status python_failure(Wrapper* w, const char* call)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.err_fetch(&type, &value, &tb);
    PyObject* text = value ? py.str(value) : (type ? py.str(type) : NULL);
    const char* msg = text ? py.utf8(text) : NULL;
    char buffer[4096];
    snprintf(buffer, sizeof buffer, "[%s] the slave raised: %s", call,
             msg ? msg : "(no message)");
    if (text != NULL) py.decref(text);
    if (type != NULL) py.decref(type);
    if (value != NULL) py.decref(value);
    if (tb != NULL) py.decref(tb);
    py.err_clear();
    shim_logger((fmi2ComponentEnvironment)w, w->instance_name, fmi2Fatal, NULL, buffer);
    return fmi2Fatal;
}

static fmi2Status bad_result(Wrapper* w, const char* call, size_t n)
{
    char buffer[256];
    snprintf(buffer, sizeof buffer, "[%s] the slave did not return %zu values", call, n);
    py.err_clear();
    shim_logger((fmi2ComponentEnvironment)w, w->instance_name, fmi2Error, NULL, buffer);
    return fmi2Error;
}

/* Borrowed tuple of the value references (cached), or NULL with a Python error set. */
static PyObject* vr_tuple(Fast* f, const fmi2ValueReference* vr, size_t n)
{
    for (int i = 0; i < VR_CACHE; ++i) {
        VrTuple* c = &f->vrs[i];
        if (c->tuple != NULL && c->n == n &&
            (n == 0 || memcmp(c->vr, vr, n * sizeof *vr) == 0)) {
            return c->tuple;
        }
    }
    PyObject* t = py.tuple_new((Py_ssize_t)n);
    if (t == NULL) return NULL;
    for (size_t j = 0; j < n; ++j) {
        PyObject* x = py.long_from_ulong(vr[j]);
        if (x == NULL || py.tuple_setitem(t, (Py_ssize_t)j, x) != 0) {
            py.decref(t);
            return NULL;
        }
    }
    fmi2ValueReference* copy = (fmi2ValueReference*)malloc(n ? n * sizeof *vr : 1);
    if (copy == NULL) {
        py.decref(t);
        return NULL;
    }
    if (n) memcpy(copy, vr, n * sizeof *vr);
    VrTuple* slot = &f->vrs[f->next_vrs];
    f->next_vrs = (f->next_vrs + 1) % VR_CACHE;
    clear_ref(&slot->tuple);
    free(slot->vr);
    slot->n = n;
    slot->vr = copy;
    slot->tuple = t;
    return t;
}

/* get_real / get_boolean: results into doubles or fmi2Booleans. */
static fmi2Status fast_get(Wrapper* w, int boolean, const fmi2ValueReference* vr, size_t n,
                           double* reals, fmi2Boolean* bools)
{
    const char* call = boolean ? "fmi2GetBoolean" : "fmi2GetReal";
    Fast* f = w->fast;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = py.gil_ensure();
    PyObject* t = vr_tuple(f, vr, n);
    PyObject* res = t ? py.call(boolean ? f->get_boolean : f->get_real, t, NULL) : NULL;
    if (res == NULL) {
        status = python_failure(w, call);
    } else {
        if (py.list_size(res) != (Py_ssize_t)n) {
            status = bad_result(w, call, n);
        } else {
            for (size_t i = 0; i < n; ++i) {
                PyObject* x = py.list_getitem(res, (Py_ssize_t)i);
                if (boolean) {
                    int b = x ? py.is_true(x) : -1;
                    if (b < 0) {
                        status = bad_result(w, call, n);
                        break;
                    }
                    bools[i] = b;
                } else {
                    double d = x ? py.float_as(x) : -1.0;
                    if (d == -1.0 && (x == NULL || py.err_occurred() != NULL)) {
                        status = bad_result(w, call, n);
                        break;
                    }
                    reals[i] = d;
                }
            }
        }
        py.decref(res);
    }
    drain_log(w);
    py.gil_release(gil);
    return status;
}

static fmi2Status fast_set_real(Wrapper* w, const fmi2ValueReference* vr, size_t n,
                                const fmi2Real* v)
{
    Fast* f = w->fast;
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = py.gil_ensure();
    PyObject* t = vr_tuple(f, vr, n);
    PyObject* values = t ? py.list_new((Py_ssize_t)n) : NULL;
    for (size_t i = 0; values != NULL && i < n; ++i) {
        PyObject* x = py.float_from(v[i]);
        if (x == NULL || py.list_setitem(values, (Py_ssize_t)i, x) != 0) clear_ref(&values);
    }
    PyObject* res = values ? py.call(f->set_real, t, values, NULL) : NULL;
    if (res == NULL) {
        status = python_failure(w, "fmi2SetReal");
    } else {
        py.decref(res);
    }
    if (values != NULL) py.decref(values);
    drain_log(w);
    py.gil_release(gil);
    return status;
}

static fmi2Status fast_do_step(Wrapper* w, fmi2Real t, fmi2Real h)
{
    Fast* f = w->fast;
    fmi2Status status;
    PyGILState_STATE gil = py.gil_ensure();
    PyObject* a = py.float_from(t);
    PyObject* b = py.float_from(h);
    PyObject* res = a && b ? py.call(f->do_step, a, b, NULL) : NULL;
    if (a != NULL) py.decref(a);
    if (b != NULL) py.decref(b);
    if (res == NULL) {
        status = python_failure(w, "fmi2DoStep");
    } else {
        int ok = py.is_true(res);
        py.decref(res);
        f->stepped = 1;
        if (ok > 0) {
            f->last_ok = t + h;
            status = fmi2OK;
        } else { /* pythonfmu: a step the slave refused is fmi2Discard */
            f->last_ok = t;
            status = ok < 0 ? python_failure(w, "fmi2DoStep") : fmi2Discard;
        }
    }
    drain_log(w);
    py.gil_release(gil);
    return status;
}

/* ---- configuration written by the builder ------------------------------------------------ */
typedef struct {
    char libpython[4096];
    char executable[4096];
    char version[64];
} Config;

static void strip_newline(char* s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r')) s[--n] = '\0';
}

/* fmuResourceLocation is a file URI (file:///abs/path or file:/abs/path, %XX escaped). */
static void uri_to_path(const char* uri, char* out, size_t size)
{
    const char* p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    size_t n = 0;
    while (*p && n + 1 < size) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            out[n++] = (char)strtol(hex, NULL, 16);
            p += 3;
        } else {
            out[n++] = *p++;
        }
    }
    out[n] = '\0';
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
}

static int read_config(const char* resources, Config* cfg, char* err, size_t errsize)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/robocosim_python.cfg", resources);
    FILE* f = fopen(path, "r");
    if (f == NULL) {
        snprintf(err, errsize, "cannot open %s", path);
        return -1;
    }
    char line[4200];
    memset(cfg, 0, sizeof *cfg);
    while (fgets(line, sizeof line, f) != NULL) {
        strip_newline(line);
        char* eq = strchr(line, '=');
        if (eq == NULL || line[0] == '#') continue;
        *eq = '\0';
        const char* value = eq + 1;
        if (strcmp(line, "libpython") == 0) snprintf(cfg->libpython, sizeof cfg->libpython, "%s", value);
        if (strcmp(line, "executable") == 0) snprintf(cfg->executable, sizeof cfg->executable, "%s", value);
        if (strcmp(line, "version") == 0) snprintf(cfg->version, sizeof cfg->version, "%s", value);
    }
    fclose(f);
    const char* env_lib = getenv("ROBOCOSIM_LIBPYTHON");
    const char* env_exe = getenv("ROBOCOSIM_PYTHON");
    if (env_lib && *env_lib) snprintf(cfg->libpython, sizeof cfg->libpython, "%s", env_lib);
    if (env_exe && *env_exe) snprintf(cfg->executable, sizeof cfg->executable, "%s", env_exe);
    return 0;
}

/* pythonfmu 0.7.0's findClass() (run by every fmi2Instantiate) calls Py_DECREF on the borrowed
 * result of PyModule_GetDict(slave module): each instantiation steals one reference from the
 * slave module's __dict__, which is then freed while the module still uses it (a segfault at
 * the second instantiation in one process, or in a later garbage collection). Before each
 * fmi2Instantiate the shim imports the slave module itself, as pythonfmu is about to
 * (resources/ first on sys.path), and adds the one reference findClass() will take away. If
 * pythonfmu then fails before that point, one reference leaks, which is harmless. */
#define PYFN(name) __typeof__(&name) name##_fn = (__typeof__(&name))dlsym(RTLD_DEFAULT, #name)

static void prepay_module_dict_reference(const char* resources)
{
    char path[4300], module[512] = "";
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    FILE* f = fopen(path, "r");
    if (f == NULL) return;
    if (fgets(module, sizeof module, f) == NULL) module[0] = '\0';
    fclose(f);
    strip_newline(module);
    if (module[0] == '\0') return;

    PYFN(PyGILState_Ensure);
    PYFN(PyGILState_Release);
    PYFN(PySys_GetObject);
    PYFN(PyUnicode_FromString);
    PYFN(PySequence_Contains);
    PYFN(PyList_Insert);
    PYFN(PyImport_ImportModule);
    PYFN(PyModule_GetDict);
    PYFN(PyErr_Clear);
    PYFN(Py_IncRef);
    PYFN(Py_DecRef);
    if (!Py_IncRef_fn || !Py_DecRef_fn) return;
    if (!PyGILState_Ensure_fn || !PyGILState_Release_fn || !PySys_GetObject_fn ||
        !PyUnicode_FromString_fn || !PySequence_Contains_fn || !PyList_Insert_fn ||
        !PyImport_ImportModule_fn || !PyModule_GetDict_fn || !PyErr_Clear_fn) {
        return;
    }
    PyGILState_STATE gil = PyGILState_Ensure_fn();
    PyObject* sys_path = PySys_GetObject_fn("path"); /* borrowed */
    PyObject* entry = PyUnicode_FromString_fn(resources);
    if (sys_path != NULL && entry != NULL && PySequence_Contains_fn(sys_path, entry) == 0) {
        PyList_Insert_fn(sys_path, 0, entry);
    }
    if (entry != NULL) Py_DecRef_fn(entry);
    PyObject* m = PyImport_ImportModule_fn(module);
    if (m != NULL) {
        PyObject* d = PyModule_GetDict_fn(m); /* borrowed */
        if (d != NULL) Py_IncRef_fn(d);        /* the reference findClass() will drop */
        Py_DecRef_fn(m);
    }
    PyErr_Clear_fn(); /* an import error is reported by pythonfmu itself */
    PyGILState_Release_fn(gil);
}

/* ---- interpreter start-up (only when the host is not a Python process) ------------------- */
static int start_python(const Config* cfg, char* err, size_t errsize)
{
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") == NULL) {
        if (cfg->libpython[0] == '\0') {
            snprintf(err, errsize,
                     "the build interpreter has no shared libpython; set ROBOCOSIM_LIBPYTHON");
            return -1;
        }
        /* RTLD_GLOBAL: extension modules (math, numpy) and pythonfmu resolve against it. */
        if (dlopen(cfg->libpython, RTLD_NOW | RTLD_GLOBAL) == NULL) {
            snprintf(err, errsize, "cannot load libpython %s: %s", cfg->libpython, dlerror());
            return -1;
        }
    }
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized == NULL) {
        snprintf(err, errsize, "Py_IsInitialized not found after loading %s", cfg->libpython);
        return -1;
    }
    if (is_initialized()) return 0; /* a Python host, or another robocosim FMU, did it */

    /* The PyConfig layout below is the build interpreter's: refuse another minor version. */
    const unsigned long* runtime_version = (const unsigned long*)dlsym(RTLD_DEFAULT, "Py_Version");
    if (runtime_version != NULL &&
        ((*runtime_version >> 16) & 0xFFFF) != ((PY_VERSION_HEX >> 16) & 0xFFFF)) {
        snprintf(err, errsize,
                 "libpython %s is Python %lu.%lu but these FMUs were built for %d.%d",
                 cfg->libpython, (*runtime_version >> 24) & 0xFF, (*runtime_version >> 16) & 0xFF,
                 PY_MAJOR_VERSION, PY_MINOR_VERSION);
        return -1;
    }

    __typeof__(&PyConfig_InitPythonConfig) init_config =
        (__typeof__(&PyConfig_InitPythonConfig))dlsym(RTLD_DEFAULT, "PyConfig_InitPythonConfig");
    __typeof__(&PyConfig_SetBytesString) set_bytes =
        (__typeof__(&PyConfig_SetBytesString))dlsym(RTLD_DEFAULT, "PyConfig_SetBytesString");
    __typeof__(&Py_InitializeFromConfig) init_from_config =
        (__typeof__(&Py_InitializeFromConfig))dlsym(RTLD_DEFAULT, "Py_InitializeFromConfig");
    __typeof__(&PyConfig_Clear) clear_config =
        (__typeof__(&PyConfig_Clear))dlsym(RTLD_DEFAULT, "PyConfig_Clear");
    __typeof__(&PyStatus_Exception) status_exception =
        (__typeof__(&PyStatus_Exception))dlsym(RTLD_DEFAULT, "PyStatus_Exception");
    __typeof__(&PyEval_SaveThread) save_thread =
        (__typeof__(&PyEval_SaveThread))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!init_config || !set_bytes || !init_from_config || !clear_config || !status_exception ||
        !save_thread) {
        snprintf(err, errsize, "libpython %s lacks the PyConfig API", cfg->libpython);
        return -1;
    }

    PyConfig config;
    init_config(&config);
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    config.parse_argv = 0;
    PyStatus status = {0};
    if (cfg->executable[0] != '\0') {
        status = set_bytes(&config, &config.program_name, cfg->executable);
    }
    if (!status_exception(status)) status = init_from_config(&config);
    clear_config(&config);
    if (status_exception(status)) {
        snprintf(err, errsize, "Python initialization failed (%s): %s",
                 status.func ? status.func : "?", status.err_msg ? status.err_msg : "?");
        return -1;
    }
    /* Release the GIL: pythonfmu takes it with PyGILState_Ensure from whatever thread calls. */
    save_thread();
    return 0;
}

static int load_real_library(char* err, size_t errsize)
{
    Dl_info info;
    if (dladdr((void*)&load_real_library, &info) == 0 || info.dli_fname == NULL) {
        snprintf(err, errsize, "dladdr failed: cannot locate the FMU binary");
        return -1;
    }
    char path[4200];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    size_t n = strlen(path);
    if (n > 3 && strcmp(path + n - 3, ".so") == 0) path[n - 3] = '\0';
    strncat(path, "_pythonfmu.so", sizeof path - strlen(path) - 1);
    void* handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        snprintf(err, errsize, "cannot load pythonfmu's library %s: %s", path, dlerror());
        return -1;
    }
#define RESOLVE(name, ret, args)                                                 \
    real_##name = (ret(*) args)dlsym(handle, #name);                             \
    if (real_##name == NULL) {                                                   \
        snprintf(err, errsize, "%s lacks %s", path, #name);                      \
        return -1;                                                               \
    }
    REAL_FUNCTIONS(RESOLVE)
    RESOLVE(finalizePythonInterpreter, void, (void))
#undef RESOLVE
    return 0;
}

static int ensure_loaded(const char* resources, const fmi2CallbackFunctions* host,
                         fmi2String name)
{
    char err[8400] = "";
    pthread_mutex_lock(&load_lock);
    int ok = loaded;
    if (!ok) {
        Config cfg;
        ok = read_config(resources, &cfg, err, sizeof err) == 0 &&
             start_python(&cfg, err, sizeof err) == 0 && load_real_library(err, sizeof err) == 0;
        loaded = ok;
    }
    pthread_mutex_unlock(&load_lock);
    if (!ok) host_logf(host, name, fmi2Fatal, "robocosim FMU loader: %s", err);
    return ok;
}

/* ---- exported FMI 2.0 functions ----------------------------------------------------------- */
EXPORT const char* fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char* fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation,
                                     const fmi2CallbackFunctions* functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    if (resourceLocation == NULL || functions == NULL) return NULL;
    char resources[4200];
    uri_to_path(resourceLocation, resources, sizeof resources);
    if (!ensure_loaded(resources, functions, instanceName)) return NULL;

    Wrapper* w = (Wrapper*)calloc(1, sizeof(Wrapper));
    if (w == NULL) return NULL;
    w->host = *functions;
    w->mine = *functions;
    w->mine.logger = shim_logger;
    w->mine.componentEnvironment = w;
    w->host_logging = loggingOn ? 1 : 0;
    w->instance_name = strdup(instanceName ? instanceName : "");
    w->resources = strdup(resources);
    w->worst = fmi2OK;
    /* pythonfmu wants the plain path of the resources directory, in a file URI. */
    char uri[4300];
    snprintf(uri, sizeof uri, "file://%s", resources);
    pthread_mutex_lock(&load_lock);
    PyObject* modules = isolation_enter(resources);
    prepay_module_dict_reference(resources);
    w->inner = real_fmi2Instantiate(instanceName, fmuType, guid, uri, &w->mine, visible, 1);
    real_finalizePythonInterpreter();
    if (w->inner != NULL) fast_attach(w); /* the hand-off table is in the FMU's slave kit */
    isolation_leave(resources, modules);
    pthread_mutex_unlock(&load_lock);
    if (w->inner == NULL) {
        free(w->instance_name);
        free(w->resources);
        free(w);
        return NULL;
    }
    return (fmi2Component)w;
}

static void free_categories(Wrapper* w)
{
    for (size_t i = 0; i < w->n_categories; ++i) free(w->categories[i]);
    free(w->categories);
    w->categories = NULL;
    w->n_categories = 0;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Wrapper* w = (Wrapper*)c;
    if (w == NULL) return;
    fast_detach(w);
    /* pythonfmu 0.7.0 reports a Python exception after releasing its references to the slave
     * object, its class and its log queue (cleanPyObject in handle_py_exception) without
     * forgetting them, and its destructor releases them a second time: a use-after-free of
     * the slave class that crashes the host later. After such a fatal error its instance is
     * left allocated (a small leak) instead of destroyed. */
    if (!w->pythonfmu_fatal) real_fmi2FreeInstance(w->inner);
    free_categories(w);
    free(w->instance_name);
    free(w->resources);
    free(w);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                                      const fmi2String categories[])
{
    Wrapper* w = (Wrapper*)c;
    if (w == NULL) return fmi2Error;
    /* Kept here; pythonfmu stays at "log everything" so that errors are always seen. */
    free_categories(w);
    w->host_logging = loggingOn ? 1 : 0;
    if (n > 0 && categories != NULL) {
        w->categories = (char**)calloc(n, sizeof(char*));
        if (w->categories == NULL) return fmi2Error;
        for (size_t i = 0; i < n; ++i) w->categories[i] = strdup(categories[i] ? categories[i] : "");
        w->n_categories = n;
    }
    return fmi2OK;
}

/* Forward one call; a message of status Warning/Error logged during it raises the status.
 * After fmi2Fatal nothing is called any more (FMI 2.0: the instance is beyond repair; here
 * pythonfmu has also released its slave object, so a further call would touch freed memory). */
#define DISPATCH(direct, forwarded)                              \
    Wrapper* w = (Wrapper*)c;                                    \
    if (w == NULL) return fmi2Error;                             \
    if (w->fatal) return fmi2Fatal;                              \
    w->worst = fmi2OK;                                           \
    int direct_call = w->fast != NULL;                           \
    fmi2Status s = direct_call ? (direct) : (forwarded);         \
    if (s < fmi2Error && w->worst > s) s = w->worst;             \
    if (s == fmi2Fatal) {                                        \
        w->fatal = 1;                                            \
        if (!direct_call) w->pythonfmu_fatal = 1;                \
    }                                                            \
    return s;
/* Through pythonfmu, whether or not the instance has direct calls. */
#define FORWARD(call)                                            \
    Wrapper* w = (Wrapper*)c;                                    \
    if (w == NULL) return fmi2Error;                             \
    if (w->fatal) return fmi2Fatal;                              \
    w->worst = fmi2OK;                                           \
    fmi2Status s = call;                                         \
    if (s < fmi2Error && w->worst > s) s = w->worst;             \
    if (s == fmi2Fatal) w->fatal = w->pythonfmu_fatal = 1;       \
    return s;

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol,
                                      fmi2Real start, fmi2Boolean sd, fmi2Real stop)
{
    FORWARD(real_fmi2SetupExperiment(w->inner, td, tol, start, sd, stop))
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FORWARD(real_fmi2EnterInitializationMode(w->inner))
}
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    FORWARD(real_fmi2ExitInitializationMode(w->inner))
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(real_fmi2Terminate(w->inner)) }
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Wrapper* w = (Wrapper*)c;
    if (w == NULL) return fmi2Error;
    if (w->fatal) return fmi2Fatal;
    w->worst = fmi2OK;
    PyObject* modules = isolation_enter(w->resources);
    fmi2Status s = real_fmi2Reset(w->inner);
    if (s < fmi2Error && w->worst > s) s = w->worst;
    if (s == fmi2Fatal) {
        w->fatal = w->pythonfmu_fatal = 1;
        fast_detach(w);
    } else {
        fast_attach(w); /* pythonfmu's reset builds a new slave object */
    }
    isolation_leave(w->resources, modules);
    return s;
}
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real v[])
{
    DISPATCH(fast_get(w, 0, vr, n, v, NULL), real_fmi2GetReal(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer v[])
{
    FORWARD(real_fmi2GetInteger(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean v[])
{
    DISPATCH(fast_get(w, 1, vr, n, NULL, v), real_fmi2GetBoolean(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String v[])
{
    FORWARD(real_fmi2GetString(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real v[])
{
    DISPATCH(fast_set_real(w, vr, n, v), real_fmi2SetReal(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Integer v[])
{
    FORWARD(real_fmi2SetInteger(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Boolean v[])
{
    FORWARD(real_fmi2SetBoolean(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String v[])
{
    FORWARD(real_fmi2SetString(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state)
{
    FORWARD(real_fmi2GetFMUstate(w->inner, state))
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FORWARD(real_fmi2SetFMUstate(w->inner, state))
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* state)
{
    FORWARD(real_fmi2FreeFMUstate(w->inner, state))
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size)
{
    FORWARD(real_fmi2SerializedFMUstateSize(w->inner, state, size))
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                        size_t size)
{
    FORWARD(real_fmi2SerializeFMUstate(w->inner, state, bytes, size))
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate* state)
{
    FORWARD(real_fmi2DeSerializeFMUstate(w->inner, bytes, size, state))
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                               size_t nu, const fmi2ValueReference z[], size_t nz,
                                               const fmi2Real dv[], fmi2Real df[])
{
    FORWARD(real_fmi2GetDirectionalDerivative(w->inner, u, nu, z, nz, dv, df))
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t n, const fmi2Integer order[],
                                              const fmi2Real v[])
{
    FORWARD(real_fmi2SetRealInputDerivatives(w->inner, vr, n, order, v))
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t n, const fmi2Integer order[], fmi2Real v[])
{
    FORWARD(real_fmi2GetRealOutputDerivatives(w->inner, vr, n, order, v))
}
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set)
{
    DISPATCH(fast_do_step(w, t, h), real_fmi2DoStep(w->inner, t, h, no_set))
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(real_fmi2CancelStep(w->inner)) }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v)
{
    FORWARD(real_fmi2GetStatus(w->inner, k, v))
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v)
{
    Wrapper* fw = (Wrapper*)c;
    if (fw != NULL && !fw->fatal && fw->fast != NULL && fw->fast->stepped && k == fmi2LastSuccessfulTime &&
        v != NULL) {
        *v = fw->fast->last_ok; /* pythonfmu did not see the direct doSteps */
        return fmi2OK;
    }
    FORWARD(real_fmi2GetRealStatus(w->inner, k, v))
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* v)
{
    FORWARD(real_fmi2GetIntegerStatus(w->inner, k, v))
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v)
{
    FORWARD(real_fmi2GetBooleanStatus(w->inner, k, v))
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* v)
{
    FORWARD(real_fmi2GetStringStatus(w->inner, k, v))
}
