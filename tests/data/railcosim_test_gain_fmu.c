/* A small foreign FMI 2.0 co-simulation FMU in C for the failure tests (tests/cosim/test_fmu_crash.py):
 * y = gain * u(t + h) + offset, where u over the step is the value and the input derivatives set by
 * fmi2SetRealInputDerivatives (canInterpolateInputs), so a non-finite value reaching u within a
 * Gauss-Seidel step reaches y in the same step, as in an FMU with feed-through.
 *
 * From t + h >= fail_time, mode 1 returns y = NaN (a foreign FMU that does not check its results), mode 2
 * dereferences a null pointer inside fmi2DoStep (a crashing FMU). With strict = 1 a non-finite input
 * makes fmi2DoStep return fmi2Error (as railcosim's own FMUs refuse one).
 *
 * Value references: 0 gain, 1 offset, 2 mode, 3 fail_time, 4 strict (parameters), 5 u (input), 6 y (output).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum { GAIN, OFFSET, MODE, FAIL_TIME, STRICT, U, Y, N_VALUES };

typedef struct {
    double values[N_VALUES];
    double rates[2]; /* du/dt, d2u/dt2 */
} State;

typedef struct {
    State state;
    fmi2CallbackFunctions callbacks;
    char name[64];
} Instance;

static void logged(Instance *c, fmi2Status status, const char *message) {
    if (c->callbacks.logger) c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status, "error", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *callbacks, fmi2Boolean visible, fmi2Boolean logging) {
    (void)type; (void)guid; (void)resources; (void)visible; (void)logging;
    Instance *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->callbacks = *callbacks;
    strncpy(c->name, name ? name : "", sizeof c->name - 1);
    c->state.values[GAIN] = 1.0;
    c->state.values[FAIL_TIME] = INFINITY;
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tolerance_defined; (void)tolerance; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    State *s = &((Instance *)c)->state;
    s->values[Y] = s->values[GAIN] * s->values[U] + s->values[OFFSET];
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    State *s = &((Instance *)c)->state;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= N_VALUES) return fmi2Error;
        value[k] = s->values[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    State *s = &((Instance *)c)->state;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] >= N_VALUES || vr[k] == Y) return fmi2Error;
        s->values[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)c; (void)vr; (void)n; (void)value;
    return n ? fmi2Error : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    State *copy = *state ? (State *)*state : malloc(sizeof *copy);
    if (!copy) return fmi2Error;
    *copy = ((Instance *)c)->state;
    *state = copy;
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ((Instance *)c)->state = *(State *)state;
    return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    free(*state);
    *state = NULL;
    return fmi2OK;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c; (void)state;
    *size = sizeof(State);
    return fmi2OK;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    (void)c;
    if (size < sizeof(State)) return fmi2Error;
    memcpy(bytes, state, sizeof(State));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    (void)c;
    if (size < sizeof(State)) return fmi2Error;
    State *copy = malloc(sizeof *copy);
    if (!copy) return fmi2Error;
    memcpy(copy, bytes, sizeof *copy);
    *state = copy;
    return fmi2OK;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknown[], size_t n_unknown,
                                        const fmi2ValueReference known[], size_t n_known, const fmi2Real seed[],
                                        fmi2Real sensitivity[]) {
    (void)c; (void)unknown; (void)n_unknown; (void)known; (void)n_known; (void)seed; (void)sensitivity;
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    State *s = &((Instance *)c)->state;
    for (size_t k = 0; k < n; k++) {
        if (vr[k] != U || order[k] < 1 || order[k] > 2) return fmi2Error;
        s->rates[order[k] - 1] = value[k];
    }
    return fmi2OK;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c; (void)vr; (void)order; (void)value;
    return n ? fmi2Error : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean new_step) {
    (void)new_step;
    Instance *instance = (Instance *)c;
    State *s = &instance->state;
    const double u = s->values[U] + h * (s->rates[0] + 0.5 * h * s->rates[1]);
    if (s->values[STRICT] != 0.0 && !isfinite(u)) {
        logged(instance, fmi2Error, "input u is not finite; step refused");
        return fmi2Error;
    }
    const int failing = t + h >= s->values[FAIL_TIME] - 1e-9 * h;
    if (failing && s->values[MODE] == 2.0) {
        volatile int *nowhere = NULL;
        *nowhere = 1; /* the crash the tests look for */
    }
    s->values[Y] = failing && s->values[MODE] == 1.0 ? NAN : s->values[GAIN] * u + s->values[OFFSET];
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    (void)c; (void)kind; (void)value;
    return fmi2Discard;
}
