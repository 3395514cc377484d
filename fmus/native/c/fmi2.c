/* railcosim native FMUs: the FMI 2.0 co-simulation API over core.c.
 *
 * Capabilities (modelDescription.xml, written by fmus/native/build.py): variable step sizes,
 * input derivatives of order 1 and 2 (canInterpolateInputs, fmi2SetRealInputDerivatives: the
 * input varies as u + tau u' + tau^2/2 u'' over the step and the state is advanced exactly for
 * it; the derivatives apply to the next step only and a step without them holds the inputs at the
 * values set, see rc_do_step), directional derivatives of the outputs with respect to the inputs, FMU state get, set
 * and serialisation. No Python, no execution tool.
 *
 * Every function checks the instance's state first (core.h: RcState) against the states FMI 2.0's
 * co-simulation state machine allows it in (the masks below, as the Reference FMUs keep them) and
 * refuses any other call with fmi2Error and "Illegal call sequence", changing nothing.
 */
#include "fmi2Functions.h"

typedef struct {
    RcInstance *core;
    fmi2CallbackFunctions functions;
} Fmi2Component;

/* The states each function is allowed in (FMI 2.0, section 4.2.4; there is no stepInProgress: no
 * asynchronous steps, and a discarded step leaves the instance in stepComplete, as in the Reference FMUs). */
#define READ_STATES (RC_INITIALIZATION | RC_STEP | RC_TERMINATED)
#define WRITE_STATES (RC_INSTANTIATED | RC_INITIALIZATION | RC_STEP)

/* Refuse the call (fmi2Error, a logged message) unless the instance is in one of `states`. */
#define FMI2_ALLOWED(c, states, function) \
    do { \
        if ((c) == NULL) return fmi2Error; \
        if (!rc_allowed(CORE(c), (states), (function))) return fmi2Error; \
    } while (0)

/* A message before there is an instance (fmi2Instantiate refusing), sent only with loggingOn. */
static void fmi2_early(const fmi2CallbackFunctions *functions, fmi2Boolean loggingOn, fmi2String name,
                       const char *format, const char *a, const char *b) {
    if (functions->logger == NULL || !loggingOn) return;
    functions->logger(functions->componentEnvironment, name, fmi2Error, LOG_CATEGORIES[RC_LOG_STATUS_ERROR],
                      format, name ? name : "", a, b);
}

static void fmi2_forward(void *environment, const char *instance, RcStatus status, const char *category,
                         const char *message) {
    const fmi2CallbackFunctions *f = (const fmi2CallbackFunctions *)environment;
    static const fmi2Status map[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal};
    if (f->logger == NULL) return;
    /* the message is passed as an argument, never as the format (it may contain '%') */
    f->logger(f->componentEnvironment, instance, map[status], category, "%s", message);
}

static fmi2Status fmi2_status(RcStatus status) {
    static const fmi2Status map[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal};
    return map[status];
}

#define CORE(component) (((Fmi2Component *)(component))->core)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2SetDebugLogging");
    return fmi2_status(rc_set_debug_logging(CORE(c), loggingOn, nCategories, categories, "fmi2SetDebugLogging"));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Fmi2Component *component;
    (void)fmuResourceLocation; (void)visible;
    if (functions == NULL) return NULL;
    if (fmuType != fmi2CoSimulation) {
        fmi2_early(functions, loggingOn, instanceName, "%s: this FMU supports co-simulation only%s%s", "", "");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        fmi2_early(functions, loggingOn, instanceName, "%s: GUID %s does not match this binary's %s",
                   fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    component = (Fmi2Component *)calloc(1, sizeof(Fmi2Component));
    if (component == NULL) return NULL;
    component->functions = *functions;
    component->core = rc_instantiate(instanceName, fmi2_forward, &component->functions, loggingOn ? RC_LOG_ALL : 0u);
    if (component->core == NULL) { free(component); return NULL; }
    component->core->one_step_derivatives = 1;
    return component;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    rc_free(CORE(c));
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    FMI2_ALLOWED(c, RC_INSTANTIATED, "fmi2SetupExperiment");
    CORE(c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    FMI2_ALLOWED(c, RC_INSTANTIATED, "fmi2EnterInitializationMode");
    CORE(c)->mode = RC_INITIALIZATION;
    return fmi2OK;
}

/* A refused parameter leaves the instance in initialization mode, where it can be set again. */
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    RcInstance *core;
    FMI2_ALLOWED(c, RC_INITIALIZATION, "fmi2ExitInitializationMode");
    core = CORE(c);
    if (rc_ensure_model(core) != RC_OK) return fmi2Error;
    core->mode = RC_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    FMI2_ALLOWED(c, RC_STEP, "fmi2Terminate");
    CORE(c)->mode = RC_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    RcInstance *old, *fresh;
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2Reset");
    old = CORE(c);
    fresh = rc_instantiate(old->name, old->logger, old->logger_environment, old->log_mask);
    if (fresh == NULL) return fmi2Error;
    fresh->one_step_derivatives = 1;
    rc_free(old);
    CORE(c) = fresh;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetReal");
    for (i = 0; i < nvr; i++)
        if (rc_get_real(CORE(c), vr[i], &value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetInteger");
    (void)value;
    if (nvr == 0) return fmi2OK;
    rc_log(CORE(c), RC_ERROR, "%s: %u is not the value reference of an Integer variable", CORE(c)->name, vr[0]);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i;
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetBoolean");
    for (i = 0; i < nvr; i++) {
        int v;
        if (rc_get_boolean(CORE(c), vr[i], &v) != RC_OK) return fmi2Error;
        value[i] = v ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    size_t i;
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetString");
    for (i = 0; i < nvr; i++)
        if (rc_get_string(CORE(c), vr[i], &value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    FMI2_ALLOWED(c, WRITE_STATES, "fmi2SetReal");
    for (i = 0; i < nvr; i++)
        if (rc_set_real(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    FMI2_ALLOWED(c, WRITE_STATES, "fmi2SetInteger");
    (void)value;
    if (nvr == 0) return fmi2OK;
    rc_log(CORE(c), RC_ERROR, "%s: %u is not the value reference of an Integer variable", CORE(c)->name, vr[0]);
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    size_t i;
    FMI2_ALLOWED(c, WRITE_STATES, "fmi2SetBoolean");
    for (i = 0; i < nvr; i++)
        if (rc_set_boolean(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    size_t i;
    FMI2_ALLOWED(c, WRITE_STATES, "fmi2SetString");
    for (i = 0; i < nvr; i++)
        if (rc_set_string(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2GetFMUstate");
    RcSnapshot *s = rc_snapshot(CORE(c), (RcSnapshot *)*state);
    if (s == NULL) return fmi2Error;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2SetFMUstate");
    if (state == NULL) return fmi2Error;
    return fmi2_status(rc_restore(CORE(c), (const RcSnapshot *)state));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (state == NULL) return fmi2OK;
    rc_free_snapshot((RcSnapshot *)*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2SerializedFMUstateSize");
    (void)c;
    *size = rc_serialized_size((const RcSnapshot *)state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[], size_t size) {
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2SerializeFMUstate");
    if (size < rc_serialized_size((const RcSnapshot *)state)) {
        rc_log(CORE(c), RC_ERROR, "%s: serialisation buffer too small", CORE(c)->name);
        return fmi2Error;
    }
    rc_serialize((const RcSnapshot *)state, serialized);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size, fmi2FMUstate *state) {
    char why[256];
    FMI2_ALLOWED(c, RC_ANY_STATE, "fmi2DeSerializeFMUstate");
    RcSnapshot *s = rc_deserialize(serialized, size, why, sizeof why);
    if (s == NULL) {
        rc_log(CORE(c), RC_ERROR, "%s: cannot read the serialised FMU state: %s", CORE(c)->name, why);
        return fmi2Error;
    }
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetDirectionalDerivative");
    return fmi2_status(rc_directional_derivative(CORE(c), vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                 dvUnknown));
}

/* The derivatives at the current communication point, for the next fmi2DoStep only (core.c rc_do_step). */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    size_t i;
    FMI2_ALLOWED(c, WRITE_STATES, "fmi2SetRealInputDerivatives");
    for (i = 0; i < nvr; i++)
        if (rc_set_input_derivative(CORE(c), vr[i], order[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    FMI2_ALLOWED(c, READ_STATES, "fmi2GetRealOutputDerivatives");
    (void)vr; (void)nvr; (void)order; (void)value;
    rc_log(CORE(c), RC_ERROR, "%s: output derivatives are not provided (maxOutputDerivativeOrder = 0)",
           CORE(c)->name);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    FMI2_ALLOWED(c, RC_STEP, "fmi2DoStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    return fmi2_status(rc_do_step(CORE(c), currentCommunicationPoint, communicationStepSize, "fmi2DoStep"));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    FMI2_ALLOWED(c, 0, "fmi2CancelStep");  /* no step is ever in progress (canRunAsynchronuously = false) */
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    FMI2_ALLOWED(c, RC_STEP | RC_TERMINATED, "fmi2GetStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    FMI2_ALLOWED(c, RC_STEP | RC_TERMINATED, "fmi2GetRealStatus");
    if (s == fmi2LastSuccessfulTime) { *value = CORE(c)->time; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    FMI2_ALLOWED(c, RC_STEP | RC_TERMINATED, "fmi2GetIntegerStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s; (void)value;
    FMI2_ALLOWED(c, RC_STEP | RC_TERMINATED, "fmi2GetBooleanStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    FMI2_ALLOWED(c, RC_STEP | RC_TERMINATED, "fmi2GetStringStatus");
    return fmi2Discard;
}
