/*
 * A minimal FMI 2.0 co-simulation host in C, without FMI headers or libraries (tests/test_c_host.py).
 *
 * usage: c_host [--exit] LIBRARY RESOURCE_URI GUID STEP N_STEPS OUTPUT_VR [VR=VALUE ...]
 *
 * Loads the FMU binary LIBRARY (binaries/linux64/<modelIdentifier>.so of an extracted FMU) with
 * dlopen, instantiates it with the resources URI and GUID, sets every VR=VALUE with
 * fmi2SetReal before initialisation (parameters and inputs; inputs stay held), initialises at
 * t = 0, then steps N_STEPS times by STEP and prints "time value" of the Real OUTPUT_VR after
 * every step, with 17 significant digits. The FMU's log goes to stderr. It leaves with _exit
 * (see the end of main), or with --exit by unloading the library and returning from main, as
 * a host should (the native FMUs must survive that). Exit status 0 on success, 2 for bad arguments, 3 when the library or
 * a function cannot be loaded, 4 when an FMI call fails.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef const char *fmi2String;
typedef int fmi2Boolean;
typedef double fmi2Real;
typedef unsigned int fmi2ValueReference;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                     fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*SetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*ComponentCall)(fmi2Component);
typedef fmi2Status (*SetReal)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
typedef fmi2Status (*GetReal)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef void (*FreeInstance)(fmi2Component);

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s %d %s] ", instance ? instance : "", (int)status, category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message ? message : "", args);
    va_end(args);
    fputc('\n', stderr);
}

static void *symbol(void *library, const char *name) {
    void *function = dlsym(library, name);
    if (function == NULL) {
        fprintf(stderr, "c_host: %s not found: %s\n", name, dlerror());
        exit(3);
    }
    return function;
}

static void check(fmi2Status status, const char *function) {
    if (status > fmi2Warning) {
        fprintf(stderr, "c_host: %s returned status %d\n", function, (int)status);
        exit(4);
    }
}

int main(int argc, char **argv) {
    int normal_exit = 0;
    if (argc > 1 && strcmp(argv[1], "--exit") == 0) {
        normal_exit = 1;
        argv++;
        argc--;
    }
    if (argc < 7) {
        fprintf(stderr, "usage: c_host LIBRARY RESOURCE_URI GUID STEP N_STEPS OUTPUT_VR [VR=VALUE ...]\n");
        return 2;
    }
    const char *path = argv[1], *resources = argv[2], *guid = argv[3];
    double step = strtod(argv[4], NULL);
    long n_steps = strtol(argv[5], NULL, 10);
    fmi2ValueReference output = (fmi2ValueReference)strtoul(argv[6], NULL, 10);
    if (!(step > 0.0) || n_steps < 1) {
        fprintf(stderr, "c_host: STEP must be > 0 and N_STEPS >= 1\n");
        return 2;
    }

    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "c_host: cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    Instantiate instantiate = (Instantiate)symbol(library, "fmi2Instantiate");
    SetupExperiment setup = (SetupExperiment)symbol(library, "fmi2SetupExperiment");
    ComponentCall enter = (ComponentCall)symbol(library, "fmi2EnterInitializationMode");
    ComponentCall leave = (ComponentCall)symbol(library, "fmi2ExitInitializationMode");
    ComponentCall terminate = (ComponentCall)symbol(library, "fmi2Terminate");
    SetReal set_real = (SetReal)symbol(library, "fmi2SetReal");
    GetReal get_real = (GetReal)symbol(library, "fmi2GetReal");
    DoStep do_step = (DoStep)symbol(library, "fmi2DoStep");
    FreeInstance free_instance = (FreeInstance)symbol(library, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component instance = instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks, 0, 1);
    if (instance == NULL) {
        fprintf(stderr, "c_host: fmi2Instantiate failed\n");
        return 4;
    }
    for (int i = 7; i < argc; ++i) {
        char *equals = strchr(argv[i], '=');
        if (equals == NULL) {
            fprintf(stderr, "c_host: argument %s is not VR=VALUE\n", argv[i]);
            return 2;
        }
        fmi2ValueReference reference = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
        fmi2Real value = strtod(equals + 1, NULL);
        check(set_real(instance, &reference, 1, &value), "fmi2SetReal");
    }
    check(setup(instance, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment");
    check(enter(instance), "fmi2EnterInitializationMode");
    check(leave(instance), "fmi2ExitInitializationMode");
    for (long k = 0; k < n_steps; ++k) {
        double time = k * step; /* communication points k h, never accumulated */
        check(do_step(instance, time, step, 1), "fmi2DoStep");
        fmi2Real value;
        check(get_real(instance, &output, 1, &value), "fmi2GetReal");
        printf("%.17g %.17g\n", (k + 1) * step, value);
    }
    check(terminate(instance), "fmi2Terminate");
    free_instance(instance);
    if (normal_exit) {
        if (dlclose(library) != 0) {
            fprintf(stderr, "c_host: dlclose failed: %s\n", dlerror());
            return 3;
        }
        return 0;
    }
    /* Leave without exit handlers: pythonfmu 0.7's Linux binary resets a static shared_ptr from a
       library destructor after exit() has destroyed it, which corrupts the heap (valgrind: invalid
       read in finalizePythonInterpreter) and aborts the process in a later exit handler. */
    fflush(stdout);
    fflush(stderr);
    _exit(0);
}
