/*
 * The FMI functions whose logic FMI 2.0 and FMI 3.0 share, written once for both front
 * ends (fmi2_wrapper.c, fmi3_wrapper.c): debug logging, freeing, the end of initialization,
 * termination and reset, the FMU-state functions, and Model Exchange's mode changes, time,
 * states, derivatives, nominals and event indicators. Each front end includes this file
 * once, after its version's header, having defined the names said below; what is left in the
 * front ends is each version's own API: instantiation, variable access, stepping, the
 * functions one version has and the other has not.
 *
 * The front end defines FMI(name), its version's name of FMI 3.0's fmi3<name> (fmi2##name
 * or fmi3##name), and MASK_ENTER_EVENT_MODE (the modes fmiXEnterEventMode is allowed in),
 * MASK_TERMINATE and MASK_ME_VALUES; FMI 2.0's front end maps the names it spells otherwise
 * (fmi2FMUstate for fmi2FMUState, fmi2GetDerivatives for fmi2GetContinuousStateDerivatives...).
 */
#ifndef FMU_FRONT_END_H
#define FMU_FRONT_END_H

#include "fmu_core.h"

/* A function's name as a string, after its macros are expanded (FMI(SetTime) -> "fmi2SetTime"). */
#define FE_NAME(function) FE_STRING(function)
#define FE_STRING(function) #function
#define FE_INSTANCE ((Instance*)instance)
#define FE_REQUIRE(function, mask) if (!core_allowed(FE_INSTANCE, FE_NAME(function), (mask))) return FMI(Error)
#define FE_REQUIRE_ME(function, mask) \
    if (!core_allowed_kind(FE_INSTANCE, FE_NAME(function), (mask), KIND_ME)) return FMI(Error)

/* What the derivative functions the FMUs do not provide answer (core_refuse_values). */
#define NO_OUTPUT_DERIVATIVES "output derivatives are not provided (maxOutputDerivativeOrder = 0)"
#define NO_INPUT_DERIVATIVES \
    "the inputs are held between communication points: input derivatives are not used (canInterpolateInputs = false)"

/* ---- common functions ---------------------------------------------------------------- */

FMI(Status) FMI(SetDebugLogging)(FMI(Instance) instance, FMI(Boolean) loggingOn, size_t nCategories,
                                const FMI(String) categories[]) {
    FE_REQUIRE(FMI(SetDebugLogging), ANY_MODE);
    if (!core_array_ok(FE_INSTANCE, FE_NAME(FMI(SetDebugLogging)), "categories", categories, nCategories))
        return FMI(Error);
    COMMON(FE_INSTANCE)->logging_on = loggingOn != FMI(False);
    return FMI(OK);
}

void FMI(FreeInstance)(FMI(Instance) instance) { core_free(FE_INSTANCE); }

/* A function of the instance alone that the core carries out in the modes `mask` allows. */
#define FE_FORWARD(function, mask, core_function)                \
    FMI(Status) function(FMI(Instance) instance) {                 \
        FE_REQUIRE(function, mask);                              \
        return (FMI(Status))core_function(FE_INSTANCE);           \
    }
FE_FORWARD(FMI(ExitInitializationMode), MODE_INITIALIZATION, core_exit_initialization)
FE_FORWARD(FMI(Terminate), MASK_TERMINATE, core_terminate)
FE_FORWARD(FMI(Reset), ANY_MODE, core_reset)

/* ---- FMU state ---------------------------------------------------------------------- */

FMI(Status) FMI(GetFMUState)(FMI(Instance) instance, FMI(FMUState)* state) {
    FE_REQUIRE(FMI(GetFMUState), ANY_MODE);
    return (FMI(Status))core_get_state(FE_INSTANCE, state);
}

FMI(Status) FMI(SetFMUState)(FMI(Instance) instance, FMI(FMUState) state) {
    FE_REQUIRE(FMI(SetFMUState), ANY_MODE);
    return (FMI(Status))core_set_state(FE_INSTANCE, state);
}

FMI(Status) FMI(FreeFMUState)(FMI(Instance) instance, FMI(FMUState)* state) {
    FE_REQUIRE(FMI(FreeFMUState), ANY_MODE);
    return (FMI(Status))core_free_state(FE_INSTANCE, state);
}

FMI(Status) FMI(SerializedFMUStateSize)(FMI(Instance) instance, FMI(FMUState) state, size_t* size) {
    FE_REQUIRE(FMI(SerializedFMUStateSize), ANY_MODE);
    if (!core_pointer_ok(FE_INSTANCE, FE_NAME(FMI(SerializedFMUStateSize)), "the state", state)
        || !core_pointer_ok(FE_INSTANCE, FE_NAME(FMI(SerializedFMUStateSize)), "size", size))
        return FMI(Error);
    *size = core_state_size();
    return FMI(OK);
}

FMI(Status) FMI(SerializeFMUState)(FMI(Instance) instance, FMI(FMUState) state, FMI(Byte) serializedState[],
                                   size_t size) {
    FE_REQUIRE(FMI(SerializeFMUState), ANY_MODE);
    return (FMI(Status))core_serialize_state(FE_INSTANCE, state, (unsigned char*)serializedState, size);
}

FMI(Status) FMI(DeserializeFMUState)(FMI(Instance) instance, const FMI(Byte) serializedState[], size_t size,
                                     FMI(FMUState)* state) {
    FE_REQUIRE(FMI(DeserializeFMUState), ANY_MODE);
    return (FMI(Status))core_deserialize_state(FE_INSTANCE, (const unsigned char*)serializedState, size, state);
}

/* ---- Model Exchange ------------------------------------------------------------------- */

FMI(Status) FMI(EnterEventMode)(FMI(Instance) instance) {
    FE_REQUIRE_ME(FMI(EnterEventMode), MASK_ENTER_EVENT_MODE);
    COMMON(FE_INSTANCE)->mode = MODE_EVENT;
    return FMI(OK);
}

FMI(Status) FMI(EnterContinuousTimeMode)(FMI(Instance) instance) {
    FE_REQUIRE_ME(FMI(EnterContinuousTimeMode), MODE_EVENT);
    COMMON(FE_INSTANCE)->mode = MODE_CONTINUOUS_TIME;
    return FMI(OK);
}

FMI(Status) FMI(CompletedIntegratorStep)(FMI(Instance) instance, FMI(Boolean) noSetFMUStatePriorToCurrentPoint,
                                        FMI(Boolean)* enterEventMode, FMI(Boolean)* terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    FE_REQUIRE_ME(FMI(CompletedIntegratorStep), MODE_CONTINUOUS_TIME);
    if (!core_pointer_ok(FE_INSTANCE, FE_NAME(FMI(CompletedIntegratorStep)), "enterEventMode", enterEventMode)
        || !core_pointer_ok(FE_INSTANCE, FE_NAME(FMI(CompletedIntegratorStep)), "terminateSimulation",
                            terminateSimulation))
        return FMI(Error);
    *enterEventMode = FMI(False);
    *terminateSimulation = FMI(False);
    return FMI(OK);
}

FMI(Status) FMI(SetTime)(FMI(Instance) instance, FMI(Float64) time) {
    FE_REQUIRE_ME(FMI(SetTime), MODE_EVENT | MODE_CONTINUOUS_TIME);
    return (FMI(Status))core_set_time(FE_INSTANCE, time);
}

/* A Model Exchange function on an array of nx reals (the states, their derivatives or
   nominals) that the core carries out in the modes `mask` allows. */
#define FE_STATE_ARRAY(function, mask, core_function, T)                   \
    FMI(Status) function(FMI(Instance) instance, T values[], size_t nx) {    \
        FE_REQUIRE_ME(function, mask);                                     \
        return (FMI(Status))core_function(FE_INSTANCE, values, nx);         \
    }
FE_STATE_ARRAY(FMI(SetContinuousStates), MODE_CONTINUOUS_TIME, core_set_states, const FMI(Float64))
FE_STATE_ARRAY(FMI(GetContinuousStateDerivatives), MASK_ME_VALUES, core_get_derivatives, FMI(Float64))
FE_STATE_ARRAY(FMI(GetContinuousStates), MASK_ME_VALUES, core_get_states, FMI(Float64))
FE_STATE_ARRAY(FMI(GetNominalsOfContinuousStates), MASK_ME_VALUES, core_get_nominals, FMI(Float64))

FMI(Status) FMI(GetEventIndicators)(FMI(Instance) instance, FMI(Float64) eventIndicators[], size_t ni) {
    (void)eventIndicators;
    FE_REQUIRE_ME(FMI(GetEventIndicators), MASK_ME_VALUES);
    if (ni != 0)
        return (FMI(Status))core_error(FE_INSTANCE, "%s: %zu asked, the model has no event indicators",
                                      FE_NAME(FMI(GetEventIndicators)), ni);
    return FMI(OK);
}

#endif
