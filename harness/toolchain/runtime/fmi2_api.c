/* FMI 2.0 Model Exchange and Co-Simulation interface on top of model_core. */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model_core.h"

typedef struct {
    Core core;
    fmi2CallbackFunctions cb;
} Instance;

static void logger2(void *env, int status, const char *category, const char *message) {
    /* the FMI 2 logger takes a printf format: pass the message with '%' escaped, so that
     * importers that cannot forward variadic arguments (ctypes callbacks) print it whole */
    Instance *in = (Instance *)env;
    char buf[2048];
    size_t i, k = 0;
    for (i = 0; message[i] && k + 2 < sizeof buf; i++) {
        if (message[i] == '%') buf[k++] = '%';
        buf[k++] = message[i];
    }
    buf[k] = 0;
    if (in->cb.logger)
        in->cb.logger(in->cb.componentEnvironment, in->core.instance_name, (fmi2Status)status, category, buf);
}

#define INST ((Instance *)c)
#define CORE (&INST->core)
#define CHECK_NULL(ptr) do { if (!(ptr)) return fmi2Error; } while (0)
#define FAIL(...) do { core_log(CORE, CORE_ERROR, "logStatusError", __VA_ARGS__); CORE->mode = MODE_ERROR; return fmi2Error; } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cat[]) {
    (void)n; (void)cat;
    CHECK_NULL(c);
    CORE->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance *in;
    (void)location; (void)visible;
    if (!functions) return NULL;
    if (!guid || strcmp(guid, INSTANTIATION_TOKEN) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                              "GUID %s does not match this FMU's %s", guid ? guid : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    in = (Instance *)calloc(1, sizeof(Instance));
    if (!in) return NULL;
    in->cb = *functions;
    core_init(&in->core, name, type == fmi2CoSimulation, in, logger2, loggingOn);
    return in;
}

void fmi2FreeInstance(fmi2Component c) { if (c) core_free(&((Instance *)c)->core); free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)stopTimeDefined; (void)stopTime;
    CHECK_NULL(c);
    if (toleranceDefined) {
        if (!(tolerance > 0)) FAIL("tolerance must be positive, got %g", tolerance);
        CORE->rtol = tolerance;
    }
    CORE->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_NULL(c);
    CORE->mode = MODE_INITIALIZATION;
    core_touch(CORE);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_NULL(c);
    if (core_update(CORE) != CORE_OK) FAIL("initialization failed");
    CORE->mode = CORE->is_cs ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { CHECK_NULL(c); CORE->mode = MODE_TERMINATED; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_NULL(c);
    core_reset(CORE);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    CHECK_NULL(c);
    if (nvr && (!vr || !value)) return fmi2Error;
    return core_get(CORE, vr, nvr, value) == CORE_OK ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    CHECK_NULL(c);
    if (nvr && (!vr || !value)) return fmi2Error;
    return core_set(CORE, vr, nvr, value) == CORE_OK ? fmi2OK : fmi2Error;
}

static fmi2Status no_such_type(fmi2Component c, size_t nvr, const char *type) {
    CHECK_NULL(c);
    if (nvr == 0) return fmi2OK;
    core_log(CORE, CORE_ERROR, "logStatusError", "this FMU has no %s variables", type);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "Integer"); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "Boolean"); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "String"); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "Integer"); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "Boolean"); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) { (void)vr; (void)v; return no_such_type(c, nvr, "String"); }

/* FMU state: a copy of the core (no pointers to the outside survive a copy) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    CHECK_NULL(c); CHECK_NULL(s);
    if (!*s) *s = malloc(sizeof(Core));
    if (!*s) return fmi2Error;
    memcpy(*s, CORE, sizeof(Core));
    return fmi2OK;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Core keep;
    CHECK_NULL(c); CHECK_NULL(s);
    keep = *CORE;
    memcpy(CORE, s, sizeof(Core));
    CORE->log_env = keep.log_env; CORE->logger = keep.logger; CORE->logging_on = keep.logging_on;
    core_touch(CORE);
    return fmi2OK;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; if (s) { free(*s); *s = NULL; } return fmi2OK; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) { (void)c; (void)s; *size = sizeof(Core); return fmi2OK; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size) {
    (void)c;
    if (size < sizeof(Core)) return fmi2Error;
    memcpy(out, s, sizeof(Core));
    return fmi2OK;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *s) {
    (void)c;
    if (size != sizeof(Core)) return fmi2Error;
    if (!*s) *s = malloc(sizeof(Core));
    if (!*s) return fmi2Error;
    memcpy(*s, in, sizeof(Core));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    CHECK_NULL(c);
    return core_directional_derivative(CORE, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown) == CORE_OK
               ? fmi2OK : fmi2Error;
}

/* ---- Model Exchange ---- */
fmi2Status fmi2EnterEventMode(fmi2Component c) { CHECK_NULL(c); CORE->mode = MODE_EVENT; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    CHECK_NULL(c); CHECK_NULL(info);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { CHECK_NULL(c); CORE->mode = MODE_CONTINUOUS; return fmi2OK; }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSet;
    CHECK_NULL(c);
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { CHECK_NULL(c); CORE->time = time; core_touch(CORE); return fmi2OK; }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK_NULL(c);
    if (nx != N_X) FAIL("expected %d continuous states, got %zu", N_X, nx);
    memcpy(CORE->v + OFF_X, x, sizeof(double) * N_X);
    core_touch(CORE);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    CHECK_NULL(c);
    if (nx != N_X) FAIL("expected %d derivatives, got %zu", N_X, nx);
    if (core_update(CORE) != CORE_OK) return fmi2Error;
    memcpy(dx, CORE->v + OFF_DX, sizeof(double) * N_X);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real ind[], size_t ni) { (void)ind; CHECK_NULL(c); return ni == 0 ? fmi2OK : fmi2Error; }

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK_NULL(c);
    if (nx != N_X) FAIL("expected %d continuous states, got %zu", N_X, nx);
    memcpy(x, CORE->v + OFF_X, sizeof(double) * N_X);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK_NULL(c);
    if (nx != N_X) return fmi2Error;
    memcpy(x_nominal, STATE_NOMINALS, sizeof(double) * N_X);
    return fmi2OK;
}

/* ---- Co-Simulation ---- */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    CHECK_NULL(c);
    if (nvr == 0) return fmi2OK;
    FAIL("input derivatives are not supported (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    CHECK_NULL(c);
    if (nvr == 0) return fmi2OK;
    FAIL("output derivatives are not supported (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    CHECK_NULL(c);
    if (CORE->mode != MODE_STEP) FAIL("fmi2DoStep called outside step mode");
    if (core_do_step(CORE, t, h) != CORE_OK) { CORE->mode = MODE_ERROR; return fmi2Error; }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { CHECK_NULL(c); return fmi2Error; }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; CHECK_NULL(c); *value = fmi2OK; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_NULL(c);
    if (s == fmi2LastSuccessfulTime) { *value = CORE->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) { (void)c; (void)s; (void)value; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_NULL(c);
    if (s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) { (void)c; (void)s; (void)value; return fmi2Discard; }
