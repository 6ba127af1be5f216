/* FMI 3.0 Model Exchange and Co-Simulation interface on top of model_core. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model_core.h"

typedef struct {
    Core core;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

static void logger3(void *envp, int status, const char *category, const char *message) {
    Instance *in = (Instance *)envp;
    if (in->log) in->log(in->env, (fmi3Status)status, category, message);
}

#define INST ((Instance *)instance)
#define CORE (&INST->core)
#define CHECK_NULL(ptr) do { if (!(ptr)) return fmi3Error; } while (0)
#define FAIL(...) do { core_log(CORE, CORE_ERROR, "logStatusError", __VA_ARGS__); CORE->mode = MODE_ERROR; return fmi3Error; } while (0)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t n, const fmi3String cat[]) {
    (void)n; (void)cat;
    CHECK_NULL(instance);
    CORE->logging_on = loggingOn;
    return fmi3OK;
}

static fmi3Instance instantiate(fmi3String name, fmi3String token, int is_cs, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    Instance *in;
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        if (log) log(env, fmi3Error, "logStatusError", "instantiationToken does not match this FMU's");
        return NULL;
    }
    in = (Instance *)calloc(1, sizeof(Instance));
    if (!in) return NULL;
    in->env = env;
    in->log = log;
    core_init(&in->core, name, is_cs, in, logger3, loggingOn);
    return in;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resourcePath,
                                          fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)resourcePath; (void)visible;
    return instantiate(name, token, 0, loggingOn, env, log);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resourcePath,
                                         fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference req[],
                                         size_t nreq, fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)eventModeUsed; (void)earlyReturnAllowed; (void)req; (void)nreq;
    (void)intermediateUpdate;
    return instantiate(name, token, 1, loggingOn, env, log);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resourcePath,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)name; (void)token; (void)resourcePath; (void)visible; (void)loggingOn; (void)clockUpdate; (void)lock; (void)unlock;
    if (log) log(env, fmi3Error, "logStatusError", "scheduled execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { if (instance) core_free(&((Instance *)instance)->core); free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)stopTimeDefined; (void)stopTime;
    CHECK_NULL(instance);
    if (toleranceDefined) {
        if (!(tolerance > 0)) FAIL("tolerance must be positive, got %g", tolerance);
        CORE->rtol = tolerance;
    }
    CORE->time = startTime;
    CORE->mode = MODE_INITIALIZATION;
    core_touch(CORE);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_NULL(instance);
    if (core_update(CORE) != CORE_OK) FAIL("initialization failed");
    CORE->mode = CORE->is_cs ? MODE_STEP : MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { CHECK_NULL(instance); CORE->mode = MODE_EVENT; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance instance) { CHECK_NULL(instance); CORE->mode = MODE_TERMINATED; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance instance) { CHECK_NULL(instance); core_reset(CORE); return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    CHECK_NULL(instance);
    if (nValues != nvr) FAIL("fmi3GetFloat64: %zu values for %zu value references (no arrays here)", nValues, nvr);
    return core_get(CORE, vr, nvr, values) == CORE_OK ? fmi3OK : fmi3Error;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    CHECK_NULL(instance);
    if (nValues != nvr) FAIL("fmi3SetFloat64: %zu values for %zu value references (no arrays here)", nValues, nvr);
    return core_set(CORE, vr, nvr, values) == CORE_OK ? fmi3OK : fmi3Error;
}

static fmi3Status no_such_type(fmi3Instance instance, size_t nvr, const char *type) {
    CHECK_NULL(instance);
    if (nvr == 0) return fmi3OK;
    core_log(CORE, CORE_ERROR, "logStatusError", "this FMU has no %s variables", type);
    return fmi3Error;
}

#define NO_GET(T, CT) \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CT values[], size_t nValues) { \
        (void)vr; (void)values; (void)nValues; return no_such_type(instance, nvr, #T); }
#define NO_SET(T, CT) \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const CT values[], size_t nValues) { \
        (void)vr; (void)values; (void)nValues; return no_such_type(instance, nvr, #T); }
NO_GET(Float32, fmi3Float32) NO_SET(Float32, fmi3Float32)
NO_GET(Int8, fmi3Int8) NO_SET(Int8, fmi3Int8)
NO_GET(UInt8, fmi3UInt8) NO_SET(UInt8, fmi3UInt8)
NO_GET(Int16, fmi3Int16) NO_SET(Int16, fmi3Int16)
NO_GET(UInt16, fmi3UInt16) NO_SET(UInt16, fmi3UInt16)
NO_GET(Int32, fmi3Int32) NO_SET(Int32, fmi3Int32)
NO_GET(UInt32, fmi3UInt32) NO_SET(UInt32, fmi3UInt32)
NO_GET(Int64, fmi3Int64) NO_SET(Int64, fmi3Int64)
NO_GET(UInt64, fmi3UInt64) NO_SET(UInt64, fmi3UInt64)
NO_GET(Boolean, fmi3Boolean) NO_SET(Boolean, fmi3Boolean)
NO_GET(String, fmi3String) NO_SET(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr; (void)sizes; (void)values; (void)nValues; return no_such_type(instance, nvr, "Binary");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)sizes; (void)values; (void)nValues; return no_such_type(instance, nvr, "Binary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr; (void)values; return no_such_type(instance, nvr, "Clock");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr; (void)values; return no_such_type(instance, nvr, "Clock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n; CHECK_NULL(instance);
    FAIL("variable dependencies are given in the modelDescription only");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t e1[],
                                       fmi3ValueReference independents[], size_t e2[],
                                       fmi3DependencyKind kinds[], size_t n) {
    (void)dependent; (void)e1; (void)independents; (void)e2; (void)kinds; (void)n; CHECK_NULL(instance);
    FAIL("variable dependencies are given in the modelDescription only");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s) {
    CHECK_NULL(instance); CHECK_NULL(s);
    if (!*s) *s = malloc(sizeof(Core));
    if (!*s) return fmi3Error;
    memcpy(*s, CORE, sizeof(Core));
    return fmi3OK;
}
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s) {
    Core keep;
    CHECK_NULL(instance); CHECK_NULL(s);
    keep = *CORE;
    memcpy(CORE, s, sizeof(Core));
    CORE->log_env = keep.log_env; CORE->logger = keep.logger; CORE->logging_on = keep.logging_on;
    core_touch(CORE);
    return fmi3OK;
}
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s) { (void)instance; if (s) { free(*s); *s = NULL; } return fmi3OK; }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *size) { (void)instance; (void)s; *size = sizeof(Core); return fmi3OK; }
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte out[], size_t size) {
    (void)instance;
    if (size < sizeof(Core)) return fmi3Error;
    memcpy(out, s, sizeof(Core));
    return fmi3OK;
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte in[], size_t size, fmi3FMUState *s) {
    (void)instance;
    if (size != sizeof(Core)) return fmi3Error;
    if (!*s) *s = malloc(sizeof(Core));
    if (!*s) return fmi3Error;
    memcpy(*s, in, sizeof(Core));
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    CHECK_NULL(instance);
    if (nSeed != nKnowns || nSensitivity != nUnknowns) FAIL("fmi3GetDirectionalDerivative: array sizes do not match");
    return core_directional_derivative(CORE, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity) == CORE_OK
               ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    CHECK_NULL(instance);
    FAIL("adjoint derivatives are not provided");
}

#define UNSUPPORTED(call) do { CHECK_NULL(instance); FAIL("%s is not supported by this FMU", call); } while (0)
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { UNSUPPORTED("fmi3ExitConfigurationMode"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 iv[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)iv; (void)q; UNSUPPORTED("clocks"); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)c; (void)r; (void)q; UNSUPPORTED("clocks"); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) { (void)vr; (void)n; (void)s; UNSUPPORTED("clocks"); }
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; UNSUPPORTED("clocks"); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 iv[]) { (void)vr; (void)n; (void)iv; UNSUPPORTED("clocks"); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; UNSUPPORTED("clocks"); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) { (void)vr; (void)n; (void)s; UNSUPPORTED("clocks"); }
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; UNSUPPORTED("clocks"); }
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 t) { (void)clockReference; (void)t; UNSUPPORTED("scheduled execution"); }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { CHECK_NULL(instance); return fmi3OK; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    CHECK_NULL(instance);
    if (needUpdate) *needUpdate = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (nominalsChanged) *nominalsChanged = fmi3False;
    if (valuesChanged) *valuesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { CHECK_NULL(instance); CORE->mode = MODE_CONTINUOUS; return fmi3OK; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSet, fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSet;
    CHECK_NULL(instance);
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) { CHECK_NULL(instance); CORE->time = time; core_touch(CORE); return fmi3OK; }

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    CHECK_NULL(instance);
    if (nx != N_X) FAIL("expected %d continuous states, got %zu", N_X, nx);
    memcpy(CORE->v + OFF_X, x, sizeof(double) * N_X);
    core_touch(CORE);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    CHECK_NULL(instance);
    if (nx != N_X) FAIL("expected %d derivatives, got %zu", N_X, nx);
    if (core_update(CORE) != CORE_OK) return fmi3Error;
    memcpy(dx, CORE->v + OFF_DX, sizeof(double) * N_X);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 ind[], size_t ni) { (void)ind; CHECK_NULL(instance); return ni == 0 ? fmi3OK : fmi3Error; }

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    CHECK_NULL(instance);
    if (nx != N_X) FAIL("expected %d continuous states, got %zu", N_X, nx);
    memcpy(x, CORE->v + OFF_X, sizeof(double) * N_X);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    CHECK_NULL(instance);
    if (nx != N_X) return fmi3Error;
    memcpy(nominals, STATE_NOMINALS, sizeof(double) * N_X);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) { CHECK_NULL(instance); *n = 0; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) { CHECK_NULL(instance); *n = N_X; return fmi3OK; }

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { CHECK_NULL(instance); CORE->mode = MODE_STEP; return fmi3OK; }

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)orders; (void)values; (void)nValues;
    CHECK_NULL(instance);
    if (nvr == 0) return fmi3OK;
    FAIL("output derivatives are not provided");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetPrior;
    CHECK_NULL(instance);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (CORE->mode != MODE_STEP) FAIL("fmi3DoStep called outside step mode");
    if (core_do_step(CORE, t, h) != CORE_OK) {
        if (lastSuccessfulTime) *lastSuccessfulTime = CORE->time;
        CORE->mode = MODE_ERROR;
        return fmi3Error;
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = CORE->time;
    return fmi3OK;
}
