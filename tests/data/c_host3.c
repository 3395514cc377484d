/*
 * A minimal FMI 3.0 co-simulation host in C, without FMI headers or libraries (tests/test_native_fmus.py):
 * the FMI 3.0 twin of c_host.c, for the native FMI 3.0 FMUs.
 *
 * usage: c_host3 LIBRARY RESOURCE_PATH TOKEN STEP N_STEPS OUTPUT_VR [VR=VALUE ...]
 *
 * Loads the FMU binary LIBRARY (binaries/x86_64-linux/<modelIdentifier>.so of an extracted FMU) with
 * dlopen, instantiates it with fmi3InstantiateCoSimulation (RESOURCE_PATH: the resources folder as a
 * path ending with '/', TOKEN: the instantiation token), sets every scalar Float64 VR=VALUE with
 * fmi3SetFloat64 before initialisation (parameters and inputs; inputs stay held), initialises at
 * t = 0, steps N_STEPS times by STEP and prints "time value" of the Float64 OUTPUT_VR after every
 * step, with 17 significant digits. It ends as a host should: fmi3Terminate, fmi3FreeInstance,
 * dlclose, return from main. Exit status 0 on success, 2 for bad arguments, 3 when the library or a
 * function cannot be loaded, 4 when an FMI call fails.
 */
#include <dlfcn.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef const char *fmi3String;
typedef bool fmi3Boolean;
typedef double fmi3Float64;
typedef unsigned int fmi3ValueReference;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;

typedef void (*LogMessage)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void (*IntermediateUpdate)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                   fmi3Boolean, fmi3Boolean *, fmi3Float64 *);
typedef fmi3Instance (*Instantiate)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                    fmi3Boolean, const fmi3ValueReference *, size_t, fmi3InstanceEnvironment,
                                    LogMessage, IntermediateUpdate);
typedef fmi3Status (*EnterInitialization)(fmi3Instance, fmi3Boolean, fmi3Float64, fmi3Float64, fmi3Boolean,
                                          fmi3Float64);
typedef fmi3Status (*InstanceCall)(fmi3Instance);
typedef fmi3Status (*SetFloat64)(fmi3Instance, const fmi3ValueReference *, size_t, const fmi3Float64 *, size_t);
typedef fmi3Status (*GetFloat64)(fmi3Instance, const fmi3ValueReference *, size_t, fmi3Float64 *, size_t);
typedef fmi3Status (*DoStep)(fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Boolean *, fmi3Boolean *,
                             fmi3Boolean *, fmi3Float64 *);
typedef void (*FreeInstance)(fmi3Instance);

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category ? category : "", message ? message : "");
}

static void *symbol(void *library, const char *name) {
    void *function = dlsym(library, name);
    if (function == NULL) {
        fprintf(stderr, "c_host3: %s not found: %s\n", name, dlerror());
        exit(3);
    }
    return function;
}

static void check(fmi3Status status, const char *function) {
    if (status > fmi3Warning) {
        fprintf(stderr, "c_host3: %s returned status %d\n", function, (int)status);
        exit(4);
    }
}

int main(int argc, char **argv) {
    if (argc < 7) {
        fprintf(stderr, "usage: c_host3 LIBRARY RESOURCE_PATH TOKEN STEP N_STEPS OUTPUT_VR [VR=VALUE ...]\n");
        return 2;
    }
    const char *path = argv[1], *resources = argv[2], *token = argv[3];
    double step = strtod(argv[4], NULL);
    long n_steps = strtol(argv[5], NULL, 10);
    fmi3ValueReference output = (fmi3ValueReference)strtoul(argv[6], NULL, 10);
    if (!(step > 0.0) || n_steps < 1) {
        fprintf(stderr, "c_host3: STEP must be > 0 and N_STEPS >= 1\n");
        return 2;
    }

    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "c_host3: cannot load %s: %s\n", path, dlerror());
        return 3;
    }
    Instantiate instantiate = (Instantiate)symbol(library, "fmi3InstantiateCoSimulation");
    EnterInitialization enter = (EnterInitialization)symbol(library, "fmi3EnterInitializationMode");
    InstanceCall leave = (InstanceCall)symbol(library, "fmi3ExitInitializationMode");
    InstanceCall terminate = (InstanceCall)symbol(library, "fmi3Terminate");
    SetFloat64 set_float = (SetFloat64)symbol(library, "fmi3SetFloat64");
    GetFloat64 get_float = (GetFloat64)symbol(library, "fmi3GetFloat64");
    DoStep do_step = (DoStep)symbol(library, "fmi3DoStep");
    FreeInstance free_instance = (FreeInstance)symbol(library, "fmi3FreeInstance");

    fmi3Instance instance = instantiate("c_host3", token, resources, false, true, false, false, NULL, 0, NULL,
                                        log_message, NULL);
    if (instance == NULL) {
        fprintf(stderr, "c_host3: fmi3InstantiateCoSimulation failed\n");
        return 4;
    }
    for (int i = 7; i < argc; ++i) {
        char *equals = strchr(argv[i], '=');
        if (equals == NULL) {
            fprintf(stderr, "c_host3: argument %s is not VR=VALUE\n", argv[i]);
            return 2;
        }
        fmi3ValueReference reference = (fmi3ValueReference)strtoul(argv[i], NULL, 10);
        fmi3Float64 value = strtod(equals + 1, NULL);
        check(set_float(instance, &reference, 1, &value, 1), "fmi3SetFloat64");
    }
    check(enter(instance, false, 0.0, 0.0, false, 0.0), "fmi3EnterInitializationMode");
    check(leave(instance), "fmi3ExitInitializationMode");
    for (long k = 0; k < n_steps; ++k) {
        double time = k * step; /* communication points k h, never accumulated */
        fmi3Boolean event = false, stop = false, early = false;
        fmi3Float64 reached = 0.0;
        check(do_step(instance, time, step, true, &event, &stop, &early, &reached), "fmi3DoStep");
        fmi3Float64 value;
        check(get_float(instance, &output, 1, &value, 1), "fmi3GetFloat64");
        printf("%.17g %.17g\n", (k + 1) * step, value);
    }
    check(terminate(instance), "fmi3Terminate");
    free_instance(instance);
    if (dlclose(library) != 0) {
        fprintf(stderr, "c_host3: dlclose failed: %s\n", dlerror());
        return 3;
    }
    return 0;
}
