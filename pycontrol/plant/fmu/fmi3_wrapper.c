/*
 * FMI 3.0 front end (Model Exchange + Co-Simulation) of a core (fmu_core.h: the plant's
 * model_core.c, the controller's controller_core.c).
 *
 * Hand-written and model-independent: each function checks the call sequence against
 * the modes FMI 3.0 allows it in (the masks below; a call in another mode returns
 * fmi3Error with a logged message), translates FMI 3.0's types and calls to the core,
 * and returns the core's status.
 * The functions whose logic FMI 2.0 shares are in fmu_front_end.h, included below.
 */
#include <math.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

/* Allowed modes per function (FMI 3.0 state machine, restricted to the modes this model uses:
   no configuration, clocks or event mode in Co-Simulation). */
#define MASK_SET (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP)
#define MASK_GET READABLE_MODES
#define MASK_DERIVATIVES (MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP | MODE_TERMINATED)
#define MASK_ME_VALUES (MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_TERMINATED | MODE_ERROR)
#define MASK_TERMINATE (MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP)
#define MASK_ENTER_EVENT_MODE MODE_CONTINUOUS_TIME

#define S(status) ((fmi3Status)(status))
#define C ((Instance*)instance)
#define REQUIRE(function, mask) if (!core_allowed(C, #function, (mask))) return fmi3Error
#define REQUIRE_KIND(function, mask, kind) if (!core_allowed_kind(C, #function, (mask), (kind))) return fmi3Error

/* The functions FMI 3.0 shares with FMI 2.0 (fmu_front_end.h). */
#define FMI(name) fmi3##name
#include "fmu_front_end.h"

static void emit(const Instance* c, Status status, const char* category, const char* message) {
    const Common* common = COMMON(c);
    if (common->callback) ((fmi3LogMessageCallback)common->callback)(common->env, (fmi3Status)status, category, message);
}

/* ---- common functions ---------------------------------------------------------------- */

const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath; (void)visible;
    return core_instantiate(KIND_ME, instanceName, instantiationToken, loggingOn, emit, env,
                            (void (*)(void))logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage) logMessage(env, fmi3Error, "logStatusError",
                                   "event mode is not supported in Co-Simulation (the model has no events)");
        return NULL;
    }
    return core_instantiate(KIND_CS, instanceName, instantiationToken, loggingOn, emit, env,
                            (void (*)(void))logMessage);
}

/* refused: the model has no clocks, the arguments are not used */
fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", "scheduled execution is not supported");
    return NULL;
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    REQUIRE(fmi3EnterInitializationMode, MODE_INSTANTIATED);
    if (core_setup(C, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime) != STATUS_OK)
        return fmi3Error;
    return S(core_enter_initialization(C));
}

/* ---- variables ----------------------------------------------------------------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    REQUIRE(fmi3GetFloat64, MASK_GET);
    if (nvr != nValues) return S(core_error(C, "fmi3GetFloat64: %zu value references but %zu values", nvr, nValues));
    return S(core_get_real(C, vr, nvr, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    REQUIRE(fmi3SetFloat64, MASK_SET);
    if (nvr != nValues) return S(core_error(C, "fmi3SetFloat64: %zu value references but %zu values", nvr, nValues));
    return S(core_set_real(C, vr, nvr, values));
}

/* The model has Float64 variables only: any other type's access names a bad reference. */
#define NO_VARIABLES_OF_TYPE(fun, T, mask)                                                      \
    fmi3Status fun(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, T values[], \
                   size_t nValues) {                                                            \
        (void)values; (void)nValues;                                                            \
        REQUIRE(fun, mask);                                                                     \
        return S(core_no_variables(C, #fun, vr, nvr));                                          \
    }
/* the getter and the setter of type fmi3<T> */
#define NO_VARIABLES(T) \
    NO_VARIABLES_OF_TYPE(fmi3Get##T, fmi3##T, MASK_GET) NO_VARIABLES_OF_TYPE(fmi3Set##T, const fmi3##T, MASK_SET)
NO_VARIABLES(Float32)
NO_VARIABLES(Int8)
NO_VARIABLES(UInt8)
NO_VARIABLES(Int16)
NO_VARIABLES(UInt16)
NO_VARIABLES(Int32)
NO_VARIABLES(UInt32)
NO_VARIABLES(Int64)
NO_VARIABLES(UInt64)
NO_VARIABLES(Boolean)
NO_VARIABLES(String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    REQUIRE(fmi3GetBinary, MASK_GET);
    return S(core_no_variables(C, "fmi3GetBinary", vr, nvr));
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    REQUIRE(fmi3SetBinary, MASK_SET);
    return S(core_no_variables(C, "fmi3SetBinary", vr, nvr));
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)values;
    REQUIRE(fmi3GetClock, MASK_GET);
    return S(core_no_variables(C, "fmi3GetClock", vr, nvr));
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)values;
    REQUIRE(fmi3SetClock, MASK_SET);
    return S(core_no_variables(C, "fmi3SetClock", vr, nvr));
}

/* ---- dependencies and derivatives ---------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t* n) {
    REQUIRE(fmi3GetNumberOfVariableDependencies, ANY_MODE);
    if (!core_pointer_ok(C, "fmi3GetNumberOfVariableDependencies", "nDependencies", n)) return fmi3Error;
    return S(core_dependencies(C, vr, NULL, 0, n));
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    const char* fn = "fmi3GetVariableDependencies";
    size_t k, count;
    REQUIRE(fmi3GetVariableDependencies, ANY_MODE);
    if (!core_array_ok(C, fn, "elementIndicesOfDependent", elementIndicesOfDependent, nDependencies)
        || !core_array_ok(C, fn, "independents", independents, nDependencies)
        || !core_array_ok(C, fn, "elementIndicesOfIndependents", elementIndicesOfIndependents, nDependencies)
        || !core_array_ok(C, fn, "dependencyKinds", dependencyKinds, nDependencies))
        return fmi3Error;
    if (core_dependencies(C, dependent, independents, nDependencies, &count) != STATUS_OK) return fmi3Error;
    for (k = 0; k < count && k < nDependencies; k++) {
        elementIndicesOfDependent[k] = 0;
        elementIndicesOfIndependents[k] = 0;
        dependencyKinds[k] = fmi3Dependent;
    }
    return fmi3OK;
}

/* The checks of both derivative functions, then the product: the Jacobian of the unknowns
   by the knowns times seed (adjoint 0), or its transpose times seed (adjoint 1). */
static fmi3Status derivative_product(fmi3Instance instance, const char* function, const fmi3ValueReference unknowns[],
                                     size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                     const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                     size_t nSensitivity, int adjoint) {
    if (!core_allowed(C, function, MASK_DERIVATIVES)) return fmi3Error;
    if (nSeed != (adjoint ? nUnknowns : nKnowns) || nSensitivity != (adjoint ? nKnowns : nUnknowns))
        return S(core_error(C, "%s: sizes do not match", function));
    return S(core_derivative_product(C, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, adjoint));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    return derivative_product(instance, "fmi3GetDirectionalDerivative", unknowns, nUnknowns, knowns, nKnowns, seed,
                              nSeed, sensitivity, nSensitivity, 0);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    return derivative_product(instance, "fmi3GetAdjointDerivative", unknowns, nUnknowns, knowns, nKnowns, seed,
                              nSeed, sensitivity, nSensitivity, 1);
}

/* ---- configuration and clocks: the model has none -------------------------------------- */

#define NO_CLOCKS(function) \
    REQUIRE(function, ANY_MODE); \
    return S(core_error(C, #function ": the model has no clocks"))
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    REQUIRE(fmi3EnterConfigurationMode, ANY_MODE);
    return S(core_error(C, "fmi3EnterConfigurationMode: the model has no structural parameters"));
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    REQUIRE(fmi3ExitConfigurationMode, ANY_MODE);
    return S(core_error(C, "fmi3ExitConfigurationMode: the model has no structural parameters"));
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)v; (void)q; NO_CLOCKS(fmi3GetIntervalDecimal); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)c; (void)r; (void)q; NO_CLOCKS(fmi3GetIntervalFraction); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) { (void)vr; (void)n; (void)s; NO_CLOCKS(fmi3GetShiftDecimal); }
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; NO_CLOCKS(fmi3GetShiftFraction); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[]) { (void)vr; (void)n; (void)v; NO_CLOCKS(fmi3SetIntervalDecimal); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; NO_CLOCKS(fmi3SetIntervalFraction); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) { (void)vr; (void)n; (void)s; NO_CLOCKS(fmi3SetShiftDecimal); }
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; NO_CLOCKS(fmi3SetShiftFraction); }
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference vr, fmi3Float64 t) { (void)vr; (void)t; NO_CLOCKS(fmi3ActivateModelPartition); }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    REQUIRE(fmi3EvaluateDiscreteStates, MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP);
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime) {
    const char* fn = "fmi3UpdateDiscreteStates";
    REQUIRE(fmi3UpdateDiscreteStates, MODE_EVENT);
    if (!core_pointer_ok(C, fn, "discreteStatesNeedUpdate", discreteStatesNeedUpdate)
        || !core_pointer_ok(C, fn, "terminateSimulation", terminateSimulation)
        || !core_pointer_ok(C, fn, "nominalsOfContinuousStatesChanged", nominalsOfContinuousStatesChanged)
        || !core_pointer_ok(C, fn, "valuesOfContinuousStatesChanged", valuesOfContinuousStatesChanged)
        || !core_pointer_ok(C, fn, "nextEventTimeDefined", nextEventTimeDefined)
        || !core_pointer_ok(C, fn, "nextEventTime", nextEventTime))
        return fmi3Error;
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0;
    return fmi3OK;
}

/* ---- Model Exchange ------------------------------------------------------------------- */

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* n) {
    REQUIRE(fmi3GetNumberOfEventIndicators, ANY_MODE);
    if (!core_pointer_ok(C, "fmi3GetNumberOfEventIndicators", "nEventIndicators", n)) return fmi3Error;
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* n) {
    REQUIRE(fmi3GetNumberOfContinuousStates, ANY_MODE);
    if (!core_pointer_ok(C, "fmi3GetNumberOfContinuousStates", "nContinuousStates", n)) return fmi3Error;
    *n = core_state_count();
    return fmi3OK;
}

/* ---- Co-Simulation -------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    /* only from event mode, which this FMU's Co-Simulation does not use: initialization
       already ends in step mode */
    REQUIRE_KIND(fmi3EnterStepMode, MODE_EVENT, KIND_CS);
    COMMON(C)->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)orders; (void)values; (void)nValues;
    REQUIRE_KIND(fmi3GetOutputDerivatives, MODE_STEP | MODE_TERMINATED | MODE_ERROR, KIND_CS);
    return S(core_refuse_values(C, "fmi3GetOutputDerivatives", vr, nvr, NO_OUTPUT_DERIVATIVES));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation,
                      fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime) {
    const char* fn = "fmi3DoStep";
    Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE_KIND(fmi3DoStep, MODE_STEP, KIND_CS);
    if (!core_pointer_ok(C, fn, "eventHandlingNeeded", eventHandlingNeeded)
        || !core_pointer_ok(C, fn, "terminateSimulation", terminateSimulation)
        || !core_pointer_ok(C, fn, "earlyReturn", earlyReturn)
        || !core_pointer_ok(C, fn, "lastSuccessfulTime", lastSuccessfulTime))
        return fmi3Error;
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    status = core_do_step(C, currentCommunicationPoint, communicationStepSize);
    *terminateSimulation = COMMON(C)->mode == MODE_ERROR;
    *lastSuccessfulTime = core_time(C);
    return S(status);
}
