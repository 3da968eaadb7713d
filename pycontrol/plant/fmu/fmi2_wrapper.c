/*
 * FMI 2.0 front end (Model Exchange + Co-Simulation) of a core (fmu_core.h: the plant's
 * model_core.c, the controller's controller_core.c).
 *
 * Hand-written and model-independent: each function checks the call sequence against
 * the states FMI 2.0 allows it in (FMI 2.0.4, sec. 3.2.3 and 4.2.4; the masks below; a
 * call in another state returns fmi2Error with a logged message), translates FMI 2.0's
 * types and calls to the core, and returns the core's status. Same variables, value
 * references, checks and held-input semantics as the FMI 3.0 front end; "step complete"
 * is the core's step mode (fmi2DoStep is synchronous: it never returns fmi2Pending).
 * Memory comes from calloc/free (as in the FMI 3.0 front end), not from the importer's
 * allocateMemory callback.
 * The functions whose logic FMI 3.0 shares are in fmu_front_end.h, included below.
 */
#include <math.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

typedef char value_reference_is_32_bit[sizeof(fmi2ValueReference) == sizeof(ValueReference) ? 1 : -1];

#define MASK_SET (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP)
#define MASK_GET READABLE_MODES
#define MASK_ME_VALUES (MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_TERMINATED | MODE_ERROR)
#define MASK_TERMINATE (MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP)
#define MASK_ENTER_EVENT_MODE (MODE_EVENT | MODE_CONTINUOUS_TIME)

#define S(status) ((fmi2Status)(status))
#define I ((Instance*)c)
#define REQUIRE(function, mask) if (!core_allowed(I, #function, (mask))) return fmi2Error
#define REQUIRE_KIND(function, mask, kind) if (!core_allowed_kind(I, #function, (mask), (kind))) return fmi2Error
#define VR(vr) ((const ValueReference*)(vr))

/* The functions FMI 2.0 shares with FMI 3.0 (fmu_front_end.h), which names them as FMI 3.0
   does: FMI 2.0's own names for the types and functions it spells otherwise. */
#define fmi2Instance fmi2Component
#define fmi2Float64 fmi2Real
#define fmi2FMUState fmi2FMUstate
#define fmi2GetFMUState fmi2GetFMUstate
#define fmi2SetFMUState fmi2SetFMUstate
#define fmi2FreeFMUState fmi2FreeFMUstate
#define fmi2SerializedFMUStateSize fmi2SerializedFMUstateSize
#define fmi2SerializeFMUState fmi2SerializeFMUstate
#define fmi2DeserializeFMUState fmi2DeSerializeFMUstate
#define fmi2GetContinuousStateDerivatives fmi2GetDerivatives
#define FMI(name) fmi2##name
#include "fmu_front_end.h"

/* FMI 2.0's logger takes a printf format: the message goes through it with '%' doubled. */
static void emit(const Instance* c, Status status, const char* category, const char* message) {
    const Common* common = COMMON(c);
    char escaped[2048];
    size_t i = 0;
    if (common->callback == NULL) return;
    for (; *message && i + 2 < sizeof escaped; message++) {
        if (*message == '%') escaped[i++] = '%';
        escaped[i++] = *message;
    }
    escaped[i] = '\0';
    ((fmi2CallbackLogger)common->callback)(common->env, common->name, (fmi2Status)status, category, escaped);
}

/* ---- common functions ---------------------------------------------------------------- */

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation; (void)visible;
    if (functions == NULL) return NULL; /* required: without it there is no logger to report to */
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "fmuType %d is neither fmi2ModelExchange nor fmi2CoSimulation", (int)fmuType);
        return NULL;
    }
    return core_instantiate(fmuType == fmi2ModelExchange ? KIND_ME : KIND_CS, instanceName, fmuGUID,
                            loggingOn != fmi2False, emit, functions->componentEnvironment,
                            (void (*)(void))functions->logger);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    REQUIRE(fmi2SetupExperiment, MODE_INSTANTIATED);
    return S(core_setup(I, toleranceDefined != fmi2False, tolerance, startTime, stopTimeDefined != fmi2False,
                        stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    REQUIRE(fmi2EnterInitializationMode, MODE_INSTANTIATED);
    return S(core_enter_initialization(I));
}

/* ---- variables ----------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    REQUIRE(fmi2GetReal, MASK_GET);
    return S(core_get_real(I, VR(vr), nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    REQUIRE(fmi2SetReal, MASK_SET);
    return S(core_set_real(I, VR(vr), nvr, value));
}

/* The model has Real variables only: any other type's access names a bad reference. */
#define NO_VARIABLES_OF_TYPE(fun, T, mask)                                                     \
    fmi2Status fun(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[]) {   \
        (void)value;                                                                           \
        REQUIRE(fun, mask);                                                                    \
        return S(core_no_variables(I, #fun, VR(vr), nvr));                                     \
    }
/* the getter and the setter of type fmi2<T> */
#define NO_VARIABLES(T) \
    NO_VARIABLES_OF_TYPE(fmi2Get##T, fmi2##T, MASK_GET) NO_VARIABLES_OF_TYPE(fmi2Set##T, const fmi2##T, MASK_SET)
NO_VARIABLES(Integer)
NO_VARIABLES(Boolean)
NO_VARIABLES(String)

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    REQUIRE(fmi2GetDirectionalDerivative, MASK_GET);
    return S(core_derivative_product(I, VR(vUnknown_ref), nUnknown, VR(vKnown_ref), nKnown, dvKnown, dvUnknown, 0));
}

/* ---- Model Exchange ------------------------------------------------------------------- */

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* eventInfo) {
    REQUIRE_KIND(fmi2NewDiscreteStates, MODE_EVENT, KIND_ME);
    if (!core_pointer_ok(I, "fmi2NewDiscreteStates", "eventInfo", eventInfo)) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0;
    return fmi2OK;
}

/* ---- Co-Simulation -------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)order; (void)value;
    REQUIRE_KIND(fmi2SetRealInputDerivatives, MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP, KIND_CS);
    return S(core_refuse_values(I, "fmi2SetRealInputDerivatives", VR(vr), nvr, NO_INPUT_DERIVATIVES));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)order; (void)value;
    REQUIRE_KIND(fmi2GetRealOutputDerivatives, MODE_STEP | MODE_TERMINATED | MODE_ERROR, KIND_CS);
    return S(core_refuse_values(I, "fmi2GetRealOutputDerivatives", VR(vr), nvr, NO_OUTPUT_DERIVATIVES));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    REQUIRE_KIND(fmi2DoStep, MODE_STEP, KIND_CS);
    return S(core_do_step(I, currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    REQUIRE_KIND(fmi2CancelStep, MODE_STEP, KIND_CS);
    return S(core_error(I, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending, there is no step to cancel"));
}

#define STATUS_FUNCTION(fun, T, body)                                                 \
    fmi2Status fun(fmi2Component c, const fmi2StatusKind s, T* value) {              \
        REQUIRE_KIND(fun, MODE_STEP | MODE_TERMINATED | MODE_ERROR, KIND_CS);        \
        if (!core_pointer_ok(I, #fun, "value", value)) return fmi2Error;             \
        body                                                                          \
        core_log(I, STATUS_DISCARD, "logStatusWarning", #fun ": status kind %d is not provided", (int)s); \
        return fmi2Discard;                                                           \
    }
STATUS_FUNCTION(fmi2GetStatus, fmi2Status, )
STATUS_FUNCTION(fmi2GetIntegerStatus, fmi2Integer, )
STATUS_FUNCTION(fmi2GetStringStatus, fmi2String, )
STATUS_FUNCTION(fmi2GetRealStatus, fmi2Real,
                if (s == fmi2LastSuccessfulTime) { *value = core_time(I); return fmi2OK; })
STATUS_FUNCTION(fmi2GetBooleanStatus, fmi2Boolean,
                if (s == fmi2Terminated) { *value = COMMON(I)->mode == MODE_ERROR; return fmi2OK; })
