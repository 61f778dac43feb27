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
    int host_logging;
    size_t n_categories;
    char** categories;
    fmi2Status worst;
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
    w->worst = fmi2OK;
    /* pythonfmu wants the plain path of the resources directory, in a file URI. */
    char uri[4300];
    snprintf(uri, sizeof uri, "file://%s", resources);
    pthread_mutex_lock(&load_lock);
    prepay_module_dict_reference(resources);
    w->inner = real_fmi2Instantiate(instanceName, fmuType, guid, uri, &w->mine, visible, 1);
    real_finalizePythonInterpreter();
    pthread_mutex_unlock(&load_lock);
    if (w->inner == NULL) {
        free(w->instance_name);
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
    real_fmi2FreeInstance(w->inner);
    free_categories(w);
    free(w->instance_name);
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

/* Forward one call; a message of status Warning/Error logged during it raises the status. */
#define FORWARD(call)                                  \
    Wrapper* w = (Wrapper*)c;                          \
    if (w == NULL) return fmi2Error;                   \
    w->worst = fmi2OK;                                 \
    fmi2Status s = call;                               \
    if (s < fmi2Error && w->worst > s) s = w->worst;   \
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
EXPORT fmi2Status fmi2Reset(fmi2Component c) { FORWARD(real_fmi2Reset(w->inner)) }
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              fmi2Real v[])
{
    FORWARD(real_fmi2GetReal(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer v[])
{
    FORWARD(real_fmi2GetInteger(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean v[])
{
    FORWARD(real_fmi2GetBoolean(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String v[])
{
    FORWARD(real_fmi2GetString(w->inner, vr, n, v))
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real v[])
{
    FORWARD(real_fmi2SetReal(w->inner, vr, n, v))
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
    FORWARD(real_fmi2DoStep(w->inner, t, h, no_set))
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(real_fmi2CancelStep(w->inner)) }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v)
{
    FORWARD(real_fmi2GetStatus(w->inner, k, v))
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v)
{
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
