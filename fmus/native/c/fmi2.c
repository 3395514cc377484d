/* railcosim native FMUs: the FMI 2.0 co-simulation API over core.c.
 *
 * Capabilities (modelDescription.xml, written by fmus/native/build.py): variable step sizes,
 * input derivatives of order 1 and 2 (canInterpolateInputs, fmi2SetRealInputDerivatives: the
 * input varies as u + tau u' + tau^2/2 u'' over the step and the state is advanced exactly for
 * it), directional derivatives of the outputs with respect to the inputs, FMU state get, set
 * and serialisation. No Python, no execution tool.
 */
#include "fmi2Functions.h"

typedef struct {
    RcInstance *core;
    fmi2CallbackFunctions functions;
} Fmi2Component;

static const char *fmi2_categories[] = {"logAll", "logWarning", "logError"};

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
    (void)nCategories; (void)categories;
    CORE(c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Fmi2Component *component;
    (void)fmuResourceLocation; (void)visible; (void)fmi2_categories;
    if (functions == NULL) return NULL;
    if (fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logError",
                              "%s: this FMU supports co-simulation only", instanceName ? instanceName : "");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logError",
                              "%s: GUID %s does not match this binary's %s", instanceName ? instanceName : "",
                              fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    component = (Fmi2Component *)calloc(1, sizeof(Fmi2Component));
    if (component == NULL) return NULL;
    component->functions = *functions;
    component->core = rc_instantiate(instanceName, fmi2_forward, &component->functions, loggingOn);
    if (component->core == NULL) { free(component); return NULL; }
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
    CORE(c)->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    RcInstance *core = CORE(c);
    if (rc_ensure_model(core) != RC_OK) return fmi2Error;
    core->initialized = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    RcInstance *old = CORE(c), *fresh;
    fresh = rc_instantiate(old->name, old->logger, old->logger_environment, old->logging_on);
    if (fresh == NULL) return fmi2Error;
    rc_free(old);
    CORE(c) = fresh;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_get_real(CORE(c), vr[i], &value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    if (nvr == 0) return fmi2OK;
    rc_log(CORE(c), RC_ERROR, "%s: %u is not the value reference of an Integer variable", CORE(c)->name, vr[0]);
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        int v;
        if (rc_get_boolean(CORE(c), vr[i], &v) != RC_OK) return fmi2Error;
        value[i] = v ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_get_string(CORE(c), vr[i], &value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_set_real(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    if (nvr == 0) return fmi2OK;
    rc_log(CORE(c), RC_ERROR, "%s: %u is not the value reference of an Integer variable", CORE(c)->name, vr[0]);
    return fmi2Error;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_set_boolean(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_set_string(CORE(c), vr[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    RcSnapshot *s = rc_snapshot(CORE(c), (RcSnapshot *)*state);
    if (s == NULL) return fmi2Error;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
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
    (void)c;
    *size = rc_serialized_size((const RcSnapshot *)state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[], size_t size) {
    if (size < rc_serialized_size((const RcSnapshot *)state)) {
        rc_log(CORE(c), RC_ERROR, "%s: serialisation buffer too small", CORE(c)->name);
        return fmi2Error;
    }
    rc_serialize((const RcSnapshot *)state, serialized);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size, fmi2FMUstate *state) {
    const char *why = "";
    RcSnapshot *s = rc_deserialize(serialized, size, &why);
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
    return fmi2_status(rc_directional_derivative(CORE(c), vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown,
                                                 dvUnknown));
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (rc_set_input_derivative(CORE(c), vr[i], order[i], value[i]) != RC_OK) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    rc_log(CORE(c), RC_ERROR, "%s: output derivatives are not provided (maxOutputDerivativeOrder = 0)",
           CORE(c)->name);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    return fmi2_status(rc_do_step(CORE(c), currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (s == fmi2LastSuccessfulTime) { *value = CORE(c)->time; return fmi2OK; }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}
