/* railcosim native FMUs: the FMI 3.0 co-simulation API over core.c (the same model code as fmi2.c).
 *
 * Variables are FMI 3 variables, arrays where the FMI 2 FMUs have name[1] .. name[n] (config.h:
 * FMI3_VARIABLES, each a group and the core indices of its elements; the value reference is the
 * position in that table, 0 being the independent variable time). FMI 3.0 has no
 * fmi3SetRealInputDerivatives: an input's first and second time derivatives over the next step
 * are the input variables `<input>_rate` and `<input>_rate2` (0: held input), the convention of
 * the pythonfmu FMUs, and the state is advanced exactly for u + tau u' + tau^2/2 u''.
 * Functions for model exchange, scheduled execution, clocks and the integer types are in the
 * generated fmi3_stubs.c and return fmi3Error.
 *
 * Every function checks the instance's state first (core.h: RcState) against the states FMI 3.0's
 * co-simulation state machine allows it in (as the Reference FMUs keep them; without event mode,
 * fmi3ExitInitializationMode enters Step Mode) and refuses any other call with fmi3Error and
 * "Illegal call sequence", changing nothing.
 */
#include "fmi3Functions.h"

typedef struct {
    RcInstance *core;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
} Fmi3Component;

enum { G_REAL = 0, G_INPUT = 1, G_RATE = 2, G_RATE2 = 3, G_OUTPUT = 4, G_BOOL = 5, G_STRING = 6, G_TIME = 7 };

static void fmi3_forward(void *environment, const char *instance, RcStatus status, const char *category,
                         const char *message) {
    const Fmi3Component *c = (const Fmi3Component *)environment;
    static const fmi3Status map[] = {fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal};
    (void)instance;
    if (c->log != NULL) c->log(c->environment, map[status], category, message);
}

static fmi3Status fmi3_status(RcStatus status) {
    static const fmi3Status map[] = {fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal};
    return map[status];
}

#define CORE3(instance) (((Fmi3Component *)(instance))->core)

#define READ_STATES (RC_INITIALIZATION | RC_STEP | RC_TERMINATED)
#define WRITE_STATES (RC_INSTANTIATED | RC_INITIALIZATION | RC_STEP)

/* Refuse the call (fmi3Error, a logged message) unless the instance is in one of `states`. */
#define FMI3_ALLOWED(instance, states, function) \
    do { \
        if ((instance) == NULL) return fmi3Error; \
        if (!rc_allowed(CORE3(instance), (states), (function))) return fmi3Error; \
    } while (0)

/* The table entry of vr, or NULL (with a message) if vr is not one of `group`s (group < 0: any). */
static const Rc3Variable *fmi3_variable(RcInstance *c, fmi3ValueReference vr, int group, const char *type) {
    if (vr < N_FMI3_VARIABLES && (group < 0 || FMI3_VARIABLES[vr].group == group)) return &FMI3_VARIABLES[vr];
    rc_log(c, RC_ERROR, "%s: %u is not the value reference of a %s variable", c->name, vr, type);
    return NULL;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3SetDebugLogging");
    return fmi3_status(rc_set_debug_logging(CORE3(instance), loggingOn, nCategories, categories,
                                            "fmi3SetDebugLogging"));
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Fmi3Component *component;
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_GUID) != 0) {
        if (logMessage && loggingOn) {
            char message[512];
            snprintf(message, sizeof message, "%s: instantiation token %s does not match this binary's %s",
                     instanceName ? instanceName : "", instantiationToken ? instantiationToken : "(null)", MODEL_GUID);
            logMessage(instanceEnvironment, fmi3Error, LOG_CATEGORIES[RC_LOG_STATUS_ERROR], message);
        }
        return NULL;
    }
    if (eventModeUsed) {
        if (logMessage && loggingOn)
            logMessage(instanceEnvironment, fmi3Error, LOG_CATEGORIES[RC_LOG_STATUS_ERROR],
                       "this FMU has no event mode (hasEventMode=false)");
        return NULL;
    }
    component = (Fmi3Component *)calloc(1, sizeof(Fmi3Component));
    if (component == NULL) return NULL;
    component->environment = instanceEnvironment;
    component->log = logMessage;
    component->core = rc_instantiate(instanceName, fmi3_forward, component, loggingOn ? RC_LOG_ALL : 0u);
    if (component->core == NULL) { free(component); return NULL; }
    return component;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (instance == NULL) return;
    rc_free(CORE3(instance));
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    FMI3_ALLOWED(instance, RC_INSTANTIATED, "fmi3EnterInitializationMode");
    CORE3(instance)->time = startTime;
    CORE3(instance)->mode = RC_INITIALIZATION;
    return fmi3OK;
}

/* Without event mode straight into Step Mode; a refused parameter leaves the instance in
 * Initialization Mode, where it can be set again. */
fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    RcInstance *core;
    FMI3_ALLOWED(instance, RC_INITIALIZATION, "fmi3ExitInitializationMode");
    core = CORE3(instance);
    if (rc_ensure_model(core) != RC_OK) return fmi3Error;
    core->mode = RC_STEP;
    return fmi3OK;
}

/* Event Mode to Step Mode: this FMU has no Event Mode (hasEventMode = false), so never a legal call. */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    FMI3_ALLOWED(instance, 0, "fmi3EnterStepMode");
    return fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    FMI3_ALLOWED(instance, RC_STEP, "fmi3Terminate");
    CORE3(instance)->mode = RC_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    Fmi3Component *component = (Fmi3Component *)instance;
    RcInstance *old, *fresh;
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3Reset");
    old = component->core;
    fresh = rc_instantiate(old->name, old->logger, old->logger_environment, old->log_mask);
    if (fresh == NULL) return fmi3Error;
    rc_free(old);
    component->core = fresh;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3GetFloat64");
    RcInstance *c = CORE3(instance);
    size_t i, k = 0;
    int j;
    for (i = 0; i < nValueReferences; i++) {
        const Rc3Variable *v = fmi3_variable(c, valueReferences[i], -1, "Float64");
        const double *y = NULL;
        if (v == NULL || v->group == G_BOOL || v->group == G_STRING) {
            if (v != NULL) rc_log(c, RC_ERROR, "%s: %u is not a Float64 variable", c->name, valueReferences[i]);
            return fmi3Error;
        }
        if (k + (size_t)v->count > nValues) {
            rc_log(c, RC_ERROR, "%s: fmi3GetFloat64: %zu values are too few", c->name, nValues);
            return fmi3Error;
        }
        if (v->group == G_OUTPUT && (y = rc_outputs(c)) == NULL) return fmi3Error;
        for (j = 0; j < v->count; j++) {
            const int index = FMI3_INDEX[v->offset + j];
            switch (v->group) {
            case G_REAL: values[k++] = c->real[index]; break;
            case G_INPUT: values[k++] = RC_U(c)[index]; break;
            case G_RATE: values[k++] = RC_RATE(c)[index]; break;
            case G_RATE2: values[k++] = RC_RATE2(c)[index]; break;
            case G_OUTPUT: values[k++] = y[index]; break;
            default: values[k++] = c->time; break;
            }
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    FMI3_ALLOWED(instance, WRITE_STATES, "fmi3SetFloat64");
    RcInstance *c = CORE3(instance);
    size_t i, k = 0;
    int j;
    for (i = 0; i < nValueReferences; i++) {
        const Rc3Variable *v = fmi3_variable(c, valueReferences[i], -1, "Float64");
        if (v == NULL) return fmi3Error;
        if (v->group == G_OUTPUT || v->group == G_TIME || v->group == G_BOOL || v->group == G_STRING) {
            rc_log(c, RC_ERROR, "%s: %u is not a Float64 parameter or input", c->name, valueReferences[i]);
            return fmi3Error;
        }
        if (k + (size_t)v->count > nValues) {
            rc_log(c, RC_ERROR, "%s: fmi3SetFloat64: %zu values are too few", c->name, nValues);
            return fmi3Error;
        }
        for (j = 0; j < v->count; j++) {
            const int index = FMI3_INDEX[v->offset + j];
            const double value = values[k++];
            if (v->group == G_REAL) {
                if (rc_set_real(c, (unsigned)(VR_REAL_PARAMETERS + index), value) != RC_OK) return fmi3Error;
            } else if (v->group == G_INPUT) {
                RC_U(c)[index] = value;
                c->output_valid = 0;
            } else if (v->group == G_RATE) {
                RC_RATE(c)[index] = value;
            } else {
                RC_RATE2(c)[index] = value;
            }
        }
    }
    return fmi3OK;
}

/* Get (into `out`) or set (from `in`) scalar parameters of `group`, G_BOOL or G_STRING: the one loop
 * behind fmi3GetBoolean, fmi3GetString, fmi3SetBoolean and fmi3SetString. */
static fmi3Status fmi3_parameters(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, size_t nValues, int group, void *out, const void *in) {
    RcInstance *c = CORE3(instance);
    size_t i;
    if (nValues < nValueReferences) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        const Rc3Variable *v = fmi3_variable(c, valueReferences[i], group, group == G_BOOL ? "Boolean" : "String");
        int index;
        if (v == NULL || (out == NULL && in == NULL)) return fmi3Error;  /* no values buffer given */
        index = FMI3_INDEX[v->offset];
        if (out != NULL && group == G_BOOL) {
            ((fmi3Boolean *)out)[i] = c->boolean[index] ? fmi3True : fmi3False;
        } else if (out != NULL) {
            ((fmi3String *)out)[i] = c->string[index];
        } else if (group == G_BOOL) {
            if (rc_set_boolean(c, (unsigned)(VR_BOOL_PARAMETERS + index), ((const fmi3Boolean *)in)[i]) != RC_OK)
                return fmi3Error;
        } else if (rc_set_string(c, (unsigned)(VR_STRING_PARAMETERS + index), ((const fmi3String *)in)[i]) != RC_OK) {
            return fmi3Error;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3GetBoolean");
    return fmi3_parameters(instance, valueReferences, nValueReferences, nValues, G_BOOL, values, NULL);
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3GetString");
    return fmi3_parameters(instance, valueReferences, nValueReferences, nValues, G_STRING, values, NULL);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    FMI3_ALLOWED(instance, WRITE_STATES, "fmi3SetBoolean");
    return fmi3_parameters(instance, valueReferences, nValueReferences, nValues, G_BOOL, NULL, values);
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    FMI3_ALLOWED(instance, WRITE_STATES, "fmi3SetString");
    return fmi3_parameters(instance, valueReferences, nValueReferences, nValues, G_STRING, NULL, values);
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3GetFMUState");
    RcSnapshot *s = rc_snapshot(CORE3(instance), (RcSnapshot *)*state);
    if (s == NULL) return fmi3Error;
    *state = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3SetFMUState");
    if (state == NULL) return fmi3Error;
    return fmi3_status(rc_restore(CORE3(instance), (const RcSnapshot *)state));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    (void)instance;
    if (state == NULL) return fmi3OK;
    rc_free_snapshot((RcSnapshot *)*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3SerializedFMUStateSize");
    (void)instance;
    *size = rc_serialized_size((const RcSnapshot *)state);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte serializedState[],
                                 size_t size) {
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3SerializeFMUState");
    if (size < rc_serialized_size((const RcSnapshot *)state)) {
        rc_log(CORE3(instance), RC_ERROR, "%s: serialisation buffer too small", CORE3(instance)->name);
        return fmi3Error;
    }
    rc_serialize((const RcSnapshot *)state, (char *)serializedState);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *state) {
    char why[256];
    FMI3_ALLOWED(instance, RC_ANY_STATE, "fmi3DeserializeFMUState");
    RcSnapshot *s = rc_deserialize((const char *)serializedState, size, why, sizeof why);
    if (s == NULL) {
        rc_log(CORE3(instance), RC_ERROR, "%s: cannot read the serialised FMU state: %s", CORE3(instance)->name, why);
        return fmi3Error;
    }
    *state = s;
    return fmi3OK;
}

/* The core's (FMI 2 style) scalar references of the elements of FMI 3 variables of `group`. */
static int fmi3_expand(RcInstance *c, const fmi3ValueReference vrs[], size_t n, int group, unsigned base,
                       unsigned *out, size_t capacity, size_t *count) {
    size_t i;
    int j;
    *count = 0;
    for (i = 0; i < n; i++) {
        const Rc3Variable *v = fmi3_variable(c, vrs[i], group, group == G_INPUT ? "input" : "output");
        if (v == NULL) return -1;
        for (j = 0; j < v->count; j++) {
            if (*count >= capacity) return -1;
            out[(*count)++] = base + (unsigned)FMI3_INDEX[v->offset + j];
        }
    }
    return 0;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    FMI3_ALLOWED(instance, READ_STATES, "fmi3GetDirectionalDerivative");
    RcInstance *c = CORE3(instance);
    unsigned outputs[RC_SLOTS(N_OUTPUTS)], inputs[RC_SLOTS(N_INPUTS)];
    size_t n_outputs, n_inputs;
    if (fmi3_expand(c, unknowns, nUnknowns, G_OUTPUT, VR_OUTPUTS, outputs, RC_SLOTS(N_OUTPUTS), &n_outputs) != 0
        || fmi3_expand(c, knowns, nKnowns, G_INPUT, VR_INPUTS, inputs, RC_SLOTS(N_INPUTS), &n_inputs) != 0)
        return fmi3Error;
    if (n_inputs != nSeed || n_outputs != nSensitivity) {
        rc_log(c, RC_ERROR, "%s: fmi3GetDirectionalDerivative: %zu seeds for %zu inputs, %zu sensitivities for %zu "
               "outputs", c->name, nSeed, n_inputs, nSensitivity, n_outputs);
        return fmi3Error;
    }
    return fmi3_status(rc_directional_derivative(c, outputs, n_outputs, inputs, n_inputs, seed, sensitivity));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    FMI3_ALLOWED(instance, RC_STEP, "fmi3DoStep");
    RcInstance *c = CORE3(instance);
    RcStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    status = rc_do_step(c, currentCommunicationPoint, communicationStepSize, "fmi3DoStep");
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->time;
    return fmi3_status(status);
}
