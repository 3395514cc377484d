/*
 * A plain C host that drives a native FMU, FMI 2.0 or 3.0, through the illegal call sequences of issue 24
 * and, for FMI 2.0, through the input-derivative semantics (tests/fmus/test_c_conformance.py). No FMI
 * headers, no libraries but libc and libdl.
 *
 * usage: c_conformance VERSION LIBRARY RESOURCES TOKEN FIXED_VR INPUT_VR FEEDTHROUGH_VR STATE_VR
 *
 * VERSION 2 or 3; LIBRARY the FMU binary of an extracted FMU; RESOURCES its resources folder (FMI 2.0: a
 * file URI, FMI 3.0: a path ending with '/'); TOKEN the GUID or instantiation token; FIXED_VR a Real
 * parameter of variability fixed; INPUT_VR a Real input whose value enters the output FEEDTHROUGH_VR
 * with coefficient 1 (the Bogie's em_force and body_force); STATE_VR an output that is a state (the
 * Bogie's displacement).
 *
 * Each check prints "ok NAME" or "FAIL NAME: why". An illegal call must return Error (3) and log, with the
 * category logStatusError, a message containing the expected text. Exit status 0 when every check
 * passes, 1 when one fails, 2 for bad arguments, 3 when the library or a function cannot be loaded.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { OK = 0, ERROR = 3 };
#define STEP 1e-3
#define RATE 1.0e4 /* N/s: the input derivative of the derivative checks */

/* ------------------------------------------------------------------ FMI 2.0 and 3.0 types */
typedef void *Instance;
typedef void (*Logger2)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Logger2 logger;
    void *(*allocate)(size_t, size_t);
    void (*release)(void *);
    void (*step_finished)(void *, int);
    void *environment;
} Callbacks2;
typedef Instance (*Instantiate2)(const char *, int, const char *, const char *, const Callbacks2 *, int, int);
typedef int (*Setup2)(Instance, int, double, double, int, double);
typedef int (*Call)(Instance);
typedef void (*Free)(Instance);
typedef int (*SetReal2)(Instance, const unsigned *, size_t, const double *);
typedef int (*GetReal2)(Instance, const unsigned *, size_t, double *);
typedef int (*Derivatives2)(Instance, const unsigned *, size_t, const int *, const double *);
typedef int (*DoStep2)(Instance, double, double, int);

typedef void (*Logger3)(void *, int, const char *, const char *);
typedef Instance (*Instantiate3)(const char *, const char *, const char *, bool, bool, bool, bool, const unsigned *,
                                 size_t, void *, Logger3, void *);
typedef int (*Enter3)(Instance, bool, double, double, bool, double);
typedef int (*SetReal3)(Instance, const unsigned *, size_t, const double *, size_t);
typedef int (*GetReal3)(Instance, const unsigned *, size_t, double *, size_t);
typedef int (*DoStep3)(Instance, double, double, bool, bool *, bool *, bool *, double *);

/* ------------------------------------------------------------------ the host */
static int version;
static const char *token, *resources;
static unsigned fixed_vr, input_vr, feedthrough_vr, state_vr;
static void *library;
static int failures;

/* the last message logged and its category */
static char last_message[4096], last_category[128];
static int n_messages;

static void record(const char *category, const char *message) {
    snprintf(last_category, sizeof last_category, "%s", category ? category : "(null)");
    snprintf(last_message, sizeof last_message, "%s", message ? message : "(null)");
    n_messages++;
}

static void logger2(void *environment, const char *instance, int status, const char *category, const char *format,
                    ...) {
    char message[4096];
    va_list args;
    (void)environment, (void)instance, (void)status;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    record(category, message);
}

static void logger3(void *environment, int status, const char *category, const char *message) {
    (void)environment, (void)status;
    record(category, message);
}

static void *function(const char *name) {
    void *f = dlsym(library, name);
    if (f == NULL) {
        fprintf(stderr, "c_conformance: %s not found: %s\n", name, dlerror());
        exit(3);
    }
    return f;
}

static void report(const char *name, bool passed, const char *why) {
    if (passed) {
        printf("ok %s\n", name);
    } else {
        printf("FAIL %s: %s\n", name, why);
        failures++;
    }
}

/* An illegal call: it must have returned Error and logged `expected` under logStatusError. */
static void refused(const char *name, int status, const char *expected) {
    char why[4600];
    if (status != ERROR) {
        snprintf(why, sizeof why, "returned status %d, not Error (3)", status);
        report(name, false, why);
    } else if (n_messages == 0 || strstr(last_message, expected) == NULL) {
        snprintf(why, sizeof why, "no message containing \"%s\" (last: \"%s\")", expected,
                 n_messages ? last_message : "");
        report(name, false, why);
    } else if (strcmp(last_category, "logStatusError") != 0) {
        snprintf(why, sizeof why, "the message has category \"%s\", not logStatusError", last_category);
        report(name, false, why);
    } else {
        report(name, true, "");
    }
    n_messages = 0;
}

static void legal(const char *name, int status) {
    char why[64];
    snprintf(why, sizeof why, "returned status %d, not OK", status);
    report(name, status == OK, why);
}

/* ------------------------------------------------------------------ FMI 2.0 */
static Callbacks2 callbacks2 = {logger2, calloc, free, NULL, NULL};

static Instance instantiate2(const char *name) {
    Instance c = ((Instantiate2)function("fmi2Instantiate"))(name, 1, token, resources, &callbacks2, 0, 1);
    if (c == NULL) {
        fprintf(stderr, "c_conformance: fmi2Instantiate failed\n");
        exit(3);
    }
    return c;
}

static double get2(Instance c, unsigned vr) {
    double value = -1.0;
    if (((GetReal2)function("fmi2GetReal"))(c, &vr, 1, &value) != OK) report("fmi2GetReal", false, "not OK");
    return value;
}

static int set2(Instance c, unsigned vr, double value) {
    return ((SetReal2)function("fmi2SetReal"))(c, &vr, 1, &value);
}

static int derivative2(Instance c, unsigned vr, double value) {
    const int order = 1;
    return ((Derivatives2)function("fmi2SetRealInputDerivatives"))(c, &vr, 1, &order, &value);
}

static int step2(Instance c, double t) { return ((DoStep2)function("fmi2DoStep"))(c, t, STEP, 1); }

static void initialize2(Instance c) {
    legal("fmi2SetupExperiment", ((Setup2)function("fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0));
    legal("fmi2EnterInitializationMode", ((Call)function("fmi2EnterInitializationMode"))(c));
    legal("fmi2ExitInitializationMode", ((Call)function("fmi2ExitInitializationMode"))(c));
}

static void release2(Instance c) { ((Free)function("fmi2FreeInstance"))(c); }

/* fmi2SetRealInputDerivatives (FMI 2.0, 4.2.1: "Inputs and their derivatives are set with respect to the
 * beginning of a communication time step"): the derivatives act on the next step only, the input keeps
 * the value set, and the outputs read after the step are at its end, u(t + h) = u + h u'. */
static void input_derivatives2(void) {
    Instance held = instantiate2("held"), ramp = instantiate2("ramp"), dropped = instantiate2("dropped"),
             renewed = instantiate2("renewed");
    Instance all[4];
    double force, d_held, d_ramp, d_dropped, d_renewed;
    int i;
    all[0] = held, all[1] = ramp, all[2] = dropped, all[3] = renewed;
    for (i = 0; i < 4; i++) {
        legal("fmi2SetReal of the input", set2(all[i], input_vr, 0.0));
        initialize2(all[i]);
        if (i > 0) legal("fmi2SetRealInputDerivatives", derivative2(all[i], input_vr, RATE));
        legal("fmi2DoStep", step2(all[i], 0.0));
    }
    d_held = get2(held, state_vr), d_ramp = get2(ramp, state_vr);
    report("a derivative changes the step it was set for", d_ramp != d_held, "the same state with and without it");
    report("the FMU keeps the input's value as set (fmi2GetReal of the input after the step)",
           get2(ramp, input_vr) == 0.0, "the input's value changed");
    force = get2(ramp, feedthrough_vr);
    legal("fmi2SetReal of the input to its value at the end of the step", set2(ramp, input_vr, STEP * RATE));
    report("the outputs after the step are at its end (the input's polynomial at t + h)",
           get2(ramp, feedthrough_vr) == force, "the feedthrough output differs from that at u + h u'");
    legal("fmi2SetReal of the input back to its held value", set2(ramp, input_vr, 0.0));
    report("setting the input recomputes the outputs", get2(ramp, feedthrough_vr) != force, "unchanged");
    legal("fmi2SetRealInputDerivatives of 0", derivative2(dropped, input_vr, 0.0));
    legal("fmi2SetRealInputDerivatives again", derivative2(renewed, input_vr, RATE));
    legal("fmi2DoStep without new derivatives", step2(ramp, STEP));
    legal("fmi2DoStep", step2(dropped, STEP));
    legal("fmi2DoStep", step2(renewed, STEP));
    d_ramp = get2(ramp, state_vr), d_dropped = get2(dropped, state_vr), d_renewed = get2(renewed, state_vr);
    report("a step without new derivatives holds the input (as with derivatives set to 0)", d_ramp == d_dropped,
           "the derivative of the previous step still acts");
    report("a derivative set again acts again", d_renewed != d_dropped, "no effect");
    for (i = 0; i < 4; i++) release2(all[i]);
}

/* ------------------------------------------------------------------ FMI 3.0 */
static Instance instantiate3(const char *name) {
    Instance c = ((Instantiate3)function("fmi3InstantiateCoSimulation"))(name, token, resources, false, true, false,
                                                                         false, NULL, 0, NULL, logger3, NULL);
    if (c == NULL) {
        fprintf(stderr, "c_conformance: fmi3InstantiateCoSimulation failed\n");
        exit(3);
    }
    return c;
}

static int step3(Instance c, double t) {
    bool event = false, stop = false, early = false;
    double reached = 0.0;
    return ((DoStep3)function("fmi3DoStep"))(c, t, STEP, true, &event, &stop, &early, &reached);
}

static double get3(Instance c, unsigned vr) {
    double value = -1.0;
    if (((GetReal3)function("fmi3GetFloat64"))(c, &vr, 1, &value, 1) != OK) report("fmi3GetFloat64", false, "not OK");
    return value;
}

/* ------------------------------------------------------------------ both versions */
static int enter2(Instance c) {
    legal("fmi2SetupExperiment", ((Setup2)function("fmi2SetupExperiment"))(c, 0, 0.0, 0.0, 0, 0.0));
    return ((Call)function("fmi2EnterInitializationMode"))(c);
}
static int setup_again2(Instance c) { return ((Setup2)function("fmi2SetupExperiment"))(c, 0, 0.0, 0.5, 0, 0.0); }
static int enter3(Instance c) { return ((Enter3)function("fmi3EnterInitializationMode"))(c, false, 0.0, 0.0, false, 0.0); }
static int enter_again3(Instance c) {
    return ((Enter3)function("fmi3EnterInitializationMode"))(c, false, 0.0, 0.5, false, 0.0);
}
static int set3(Instance c, unsigned vr, double value) {
    return ((SetReal3)function("fmi3SetFloat64"))(c, &vr, 1, &value, 1);
}
static void release3(Instance c) { ((Free)function("fmi3FreeInstance"))(c); }

/* What differs between the versions in the illegal sequences. */
typedef struct {
    const char *fmi;                /* "fmi2" / "fmi3": the prefix of the function names */
    const char *set_real;           /* the setter's name */
    const char *again;              /* the call that may not follow initialisation */
    Instance (*instantiate)(const char *);
    int (*enter)(Instance);         /* FMI 2: SetupExperiment (checked legal), then EnterInitializationMode */
    int (*enter_again)(Instance);   /* `again`, with a start time of 0.5 s */
    int (*step)(Instance, double);
    double (*get)(Instance, unsigned);
    int (*set)(Instance, unsigned, double);
    void (*release)(Instance);
} Api;

static const Api API[2] = {
    {"fmi2", "fmi2SetReal", "fmi2SetupExperiment", instantiate2, enter2, setup_again2, step2, get2, set2, release2},
    {"fmi3", "fmi3SetFloat64", "fmi3EnterInitializationMode", instantiate3, enter3, enter_again3, step3, get3, set3,
     release3},
};

/* The illegal sequences of issue 24 item 1, each refused with Error and its message. */
static void illegal_sequences(const Api *api) {
    char name[256], expected[256], call[64];
    Instance c = api->instantiate("sequences");
    double before;
#define NAME(...) (snprintf(name, sizeof name, __VA_ARGS__), name)
#define EXPECTED(...) (snprintf(expected, sizeof expected, __VA_ARGS__), expected)
#define CALL(f) (snprintf(call, sizeof call, "%s%s", api->fmi, f), call)
    refused(NAME("%sDoStep before %sEnterInitializationMode", api->fmi, api->fmi), api->step(c, 0.0),
            EXPECTED("%sDoStep: Illegal call sequence", api->fmi));
    legal(CALL("EnterInitializationMode"), api->enter(c));
    refused(NAME("%sDoStep in initialization mode", api->fmi), api->step(c, 0.0),
            EXPECTED("%sDoStep: Illegal call sequence: the instance is in Initialization Mode", api->fmi));
    legal(CALL("ExitInitializationMode"), ((Call)function(CALL("ExitInitializationMode")))(c));
    refused(NAME("%s after initialization", api->again), api->enter_again(c),
            EXPECTED("%s: Illegal call sequence", api->again));
    legal(NAME("%sDoStep from the start time (the refused call left the time unchanged)", api->fmi),
          api->step(c, 0.0));
    before = api->get(c, state_vr);
    refused(NAME("%sDoStep from a communication point that is not the FMU's time", api->fmi), api->step(c, 0.5),
            "is not the instance's time");
    report("the refused step changed nothing", api->get(c, state_vr) == before, "the state changed");
    refused(NAME("%s of a fixed parameter after initialization", api->set_real), api->set(c, fixed_vr, 1.0),
            "is fixed after initialisation");
    legal(NAME("%sDoStep from the FMU's time", api->fmi), api->step(c, STEP));
    legal(CALL("Terminate"), ((Call)function(CALL("Terminate")))(c));
    refused(NAME("%sDoStep after %sTerminate", api->fmi, api->fmi), api->step(c, 2 * STEP),
            EXPECTED("%sDoStep: Illegal call sequence: the instance is in Terminated", api->fmi));
#undef NAME
#undef EXPECTED
#undef CALL
    api->release(c);
}

int main(int argc, char **argv) {
    if (argc != 9 || (strcmp(argv[1], "2") != 0 && strcmp(argv[1], "3") != 0)) {
        fprintf(stderr, "usage: c_conformance 2|3 LIBRARY RESOURCES TOKEN FIXED_VR INPUT_VR FEEDTHROUGH_VR "
                        "STATE_VR\n");
        return 2;
    }
    version = atoi(argv[1]);
    resources = argv[3];
    token = argv[4];
    fixed_vr = (unsigned)strtoul(argv[5], NULL, 10);
    input_vr = (unsigned)strtoul(argv[6], NULL, 10);
    feedthrough_vr = (unsigned)strtoul(argv[7], NULL, 10);
    state_vr = (unsigned)strtoul(argv[8], NULL, 10);
    library = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "c_conformance: cannot load %s: %s\n", argv[2], dlerror());
        return 3;
    }
    illegal_sequences(&API[version - 2]);
    if (version == 2) input_derivatives2();
    if (dlclose(library) != 0) {
        fprintf(stderr, "c_conformance: dlclose failed: %s\n", dlerror());
        return 3;
    }
    return failures ? 1 : 0;
}
