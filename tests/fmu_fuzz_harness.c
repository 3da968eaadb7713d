/*
 * Random FMI call sequences with random values, through an FMU's own C sources (a core +
 * one front end: the plant's model core, or the controller's core), for
 * tests/test_fmu_fuzz.py. Built with -DFMI_VERSION=2 or 3 (and -DINFO_HEADER=
 * "controller_info.h" for the controller; default the plant's "model_info.h"), under
 * AddressSanitizer, UndefinedBehaviorSanitizer and LeakSanitizer: any invalid access,
 * undefined behaviour or leak ends the run with a sanitizer report and a non-zero exit.
 *
 *   fmu_fuzz SEED SEQUENCES CALLS    run; prints one line of figures
 *   fmu_fuzz canary-leak             leaks one block (the test checks LeakSanitizer sees it)
 *   fmu_fuzz canary-overflow         reads past a heap block (checks AddressSanitizer does)
 *
 * A sequence instantiates (Model Exchange or Co-Simulation; sometimes with a wrong token,
 * which must give NULL), takes the proper way into initialization and beyond with
 * probability 0.7 (each step of it with random, often bad, values), then makes CALLS calls
 * drawn at random from all FMI functions the front end has, with arguments drawn from
 * pools of good and bad values (NaN, +-inf, +-1e300, denormals, negative sizes passed as
 * size_t, wrong sizes, unknown value references, NULL arrays of length 0, corrupt and
 * foreign FMU states), and frees the instance. Checked here, beyond the sanitizers:
 * every status is one of the FMI statuses, and every error status comes with a logged
 * error message (when the instance has a logger).
 *
 * A finite step of 1e300 s is drawn only when a stopTime is defined (the FMU refuses
 * steps past it): without one it is a legitimate request that the embedded integrator
 * works on until its cap of 1e6 internal steps (seconds), left out for run time.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if FMI_VERSION == 3
#include "fmi3Functions.h"
typedef fmi3Instance Inst;
typedef fmi3ValueReference VRef;
typedef fmi3FMUState FmuState;
#define OK_STATUS fmi3OK
#define ERROR_STATUS fmi3Error
#elif FMI_VERSION == 2
#include "fmi2Functions.h"
typedef fmi2Component Inst;
typedef fmi2ValueReference VRef;
typedef fmi2FMUstate FmuState;
#define OK_STATUS fmi2OK
#define ERROR_STATUS fmi2Error
#else
#error FMI_VERSION must be 2 or 3
#endif
#ifndef INFO_HEADER
#define INFO_HEADER "model_info.h"
#endif
#include INFO_HEADER

/* ---- random numbers (xorshift64*) ---- */
static uint64_t rng_state;
static uint64_t rnd(void) {
    rng_state ^= rng_state >> 12; rng_state ^= rng_state << 25; rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}
static int pick(int n) { return n > 0 ? (int)(rnd() % (uint64_t)n) : 0; } /* 0 .. n-1; 0 when n = 0 */
static int chance(double p) { return (double)(rnd() >> 11) / 9007199254740992.0 < p; }
static double uniform(double a, double b) { return a + (b - a) * ((double)(rnd() >> 11) / 9007199254740992.0); }

static double any_value(void) {
    static const double pool[] = {0.0, -0.0, 1e-3, -1e-3, 0.3, -0.7, 1.0, -1.0, 2.19, 8.0, 1e300, -1e300,
                                  5e-324, 1e-300, 1e30};
    switch (pick(6)) {
    case 0: return NAN;
    case 1: return chance(0.5) ? INFINITY : -INFINITY;
    case 2: case 3: return pool[pick(sizeof pool / sizeof pool[0])];
    default: return uniform(-2, 2);
    }
}
static double good_value(void) { return chance(0.8) ? uniform(-0.5, 0.5) : any_value(); }
static VRef any_vr(void) {
    if (chance(0.1)) return (VRef)(VR_END + pick(1000));
    if (chance(0.02)) return (VRef)0xffffffffu;
    return (VRef)pick(VR_END);
}
#define BUF 64
/* A size for an array of BUF elements: mostly fitting, sometimes a negative int as size_t. */
static size_t any_size(size_t right) {
    switch (pick(8)) {
    case 0: return (size_t)-1 - (size_t)pick(8); /* -1 .. -8 */
    case 1: return 0;
    case 2: return (size_t)pick(BUF);
    default: return right;
    }
}
static double any_step(int stop_defined) {
    static const double pool[] = {1e-3, 1e-3, 2.5e-4, 0.05, 1e-18, 5e-324, 0.0, -1e-3, NAN, INFINITY};
    if (stop_defined && chance(0.1)) return 1e300;
    return pool[pick(sizeof pool / sizeof pool[0])];
}

/* ---- logger: counts error messages ---- */
static long n_error_messages, n_messages;
#if FMI_VERSION == 3
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env; (void)category;
    n_messages++;
    if (status >= fmi3Error) n_error_messages++;
    if (message == NULL || message[0] == '\0') { fprintf(stderr, "empty log message\n"); exit(3); }
}
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env; (void)name; (void)category;
    n_messages++;
    if (status >= fmi2Error) n_error_messages++;
    if (message == NULL || message[0] == '\0') { fprintf(stderr, "empty log message\n"); exit(3); }
}
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
#endif

/* ---- figures ---- */
static long n_calls, n_status[6], n_silent_errors, n_sequences, n_refused_instantiations, n_steps_ok, n_steps;
static int has_logger;

static void count(int status, long errors_before) {
    n_calls++;
    if (status < 0 || status > 4) { fprintf(stderr, "status %d is not an FMI status\n", status); exit(3); }
    n_status[status]++;
    if (status >= ERROR_STATUS && has_logger && n_error_messages == errors_before) n_silent_errors++;
}
#define CALL(expr) do { long before_ = n_error_messages; count((int)(expr), before_); } while (0)

/* ---- FMU states held by the harness (all freed before the instance) ---- */
#define MAX_STATES 8
static FmuState states[MAX_STATES];
static int n_states;
static unsigned char serialized[4096];
static size_t serialized_size;

static Inst instantiate(int me) {
    const char* token = chance(0.03) ? "{not-this-model}" : INSTANTIATION_TOKEN;
    const char* name = chance(0.05) ? NULL : "fuzz";
    Inst c;
#if FMI_VERSION == 3
    fmi3LogMessageCallback log = chance(0.1) ? NULL : logger;
    has_logger = log != NULL;
    if (me) c = fmi3InstantiateModelExchange(name, token, NULL, fmi3False, chance(0.3), NULL, log);
    else c = fmi3InstantiateCoSimulation(name, token, NULL, fmi3False, chance(0.3), chance(0.05), fmi3False, NULL,
                                         0, NULL, log, NULL);
#else
    has_logger = 1;
    c = fmi2Instantiate(name, me ? fmi2ModelExchange : fmi2CoSimulation, token, NULL, &callbacks, fmi2False,
                        chance(0.3));
#endif
    if (c == NULL) n_refused_instantiations++;
    return c;
}

static void enter_initialization(Inst c, int* stop_defined) {
    int tol_defined = chance(0.7), stop = chance(0.8);
    double tol = chance(0.8) ? 1e-8 : any_value(), start = chance(0.9) ? 0.0 : any_value();
    double stop_time = chance(0.9) ? uniform(0.01, 1.0) : any_value();
    *stop_defined = stop;
#if FMI_VERSION == 3
    CALL(fmi3EnterInitializationMode(c, tol_defined, tol, start, stop, stop_time));
#else
    CALL(fmi2SetupExperiment(c, tol_defined, tol, start, stop, stop_time));
    CALL(fmi2EnterInitializationMode(c));
#endif
}

/* Value references: all valid in half the calls, so that a size the FMU fails to refuse
   makes it read past the array (which the sanitizers report) instead of stopping early at
   an unknown reference. */
static void fill_vrs(VRef* vr, int clean) {
    size_t i;
    for (i = 0; i < BUF; i++) vr[i] = clean ? (VRef)pick(VR_END) : any_vr();
}

static void set_reals(Inst c) {
    VRef vr[BUF];
    double v[BUF];
    size_t i, n = (size_t)pick(6);
    fill_vrs(vr, chance(0.5));
    for (i = 0; i < BUF; i++) v[i] = good_value();
#if FMI_VERSION == 3
    CALL(fmi3SetFloat64(c, n ? vr : (chance(0.5) ? NULL : vr), any_size(n), v, chance(0.9) ? n : any_size(n)));
#else
    CALL(fmi2SetReal(c, n ? vr : (chance(0.5) ? NULL : vr), any_size(n), v));
#endif
}

static void get_reals(Inst c) {
    VRef vr[BUF];
    double v[BUF];
    size_t n = (size_t)pick(BUF);
    fill_vrs(vr, chance(0.5));
#if FMI_VERSION == 3
    CALL(fmi3GetFloat64(c, vr, any_size(n), v, chance(0.9) ? n : any_size(n)));
#else
    CALL(fmi2GetReal(c, vr, any_size(n), v));
#endif
}

static void states_and_derivatives(Inst c, int op) {
    double x[BUF], dx[BUF];
    size_t i, n = chance(0.8) ? NX : any_size(NX);
    for (i = 0; i < BUF; i++) x[i] = chance(0.9) ? uniform(-2, 2) : any_value();
#if FMI_VERSION == 3
    switch (op) {
    case 0: CALL(fmi3SetContinuousStates(c, x, n)); break;
    case 1: CALL(fmi3GetContinuousStates(c, x, n)); break;
    case 2: CALL(fmi3GetContinuousStateDerivatives(c, dx, n)); break;
    case 3: CALL(fmi3GetNominalsOfContinuousStates(c, dx, n)); break;
    case 4: CALL(fmi3GetEventIndicators(c, chance(0.5) ? NULL : dx, chance(0.8) ? 0 : any_size(0))); break;
    default: CALL(fmi3SetTime(c, chance(0.8) ? uniform(0, 1) : any_value())); break;
    }
#else
    switch (op) {
    case 0: CALL(fmi2SetContinuousStates(c, x, n)); break;
    case 1: CALL(fmi2GetContinuousStates(c, x, n)); break;
    case 2: CALL(fmi2GetDerivatives(c, dx, n)); break;
    case 3: CALL(fmi2GetNominalsOfContinuousStates(c, dx, n)); break;
    case 4: CALL(fmi2GetEventIndicators(c, chance(0.5) ? NULL : dx, chance(0.8) ? 0 : any_size(0))); break;
    default: CALL(fmi2SetTime(c, chance(0.8) ? uniform(0, 1) : any_value())); break;
    }
#endif
}

static void derivative(Inst c) {
    VRef unknowns[BUF], knowns[BUF];
    double seed[BUF], sens[BUF];
    size_t i, nu = (size_t)pick(16), nk = (size_t)pick(8);
    int clean = chance(0.5);
    for (i = 0; i < BUF; i++) {
        unknowns[i] = !clean && chance(0.1) ? any_vr() : (VRef)(chance(0.5) ? VR_Y0 + pick(NY) : VR_DX0 + pick(NX));
        knowns[i] = !clean && chance(0.1) ? any_vr() : (VRef)(chance(0.5) ? VR_X0 + pick(NX) : VR_U0 + pick(NU));
        seed[i] = good_value();
    }
#if FMI_VERSION == 3
    if (chance(0.5))
        CALL(fmi3GetDirectionalDerivative(c, unknowns, any_size(nu), knowns, any_size(nk), seed,
                                          chance(0.9) ? nk : any_size(nk), sens, chance(0.9) ? nu : any_size(nu)));
    else
        CALL(fmi3GetAdjointDerivative(c, unknowns, any_size(nu), knowns, any_size(nk), seed,
                                      chance(0.9) ? nu : any_size(nu), sens, chance(0.9) ? nk : any_size(nk)));
#else
    CALL(fmi2GetDirectionalDerivative(c, unknowns, any_size(nu), knowns, any_size(nk), seed, sens));
#endif
}

static void fmu_state(Inst c, int op) {
    size_t size = 0;
    switch (op) {
    case 0: /* get a new state, or overwrite one held */
        if (n_states < MAX_STATES && chance(0.7)) {
            states[n_states] = NULL;
#if FMI_VERSION == 3
            CALL(fmi3GetFMUState(c, &states[n_states]));
#else
            CALL(fmi2GetFMUstate(c, &states[n_states]));
#endif
            if (states[n_states]) n_states++;
        } else if (n_states) {
#if FMI_VERSION == 3
            CALL(fmi3GetFMUState(c, &states[pick(n_states)]));
#else
            CALL(fmi2GetFMUstate(c, &states[pick(n_states)]));
#endif
        }
        break;
    case 1: /* set a held state, or NULL */
#if FMI_VERSION == 3
        CALL(fmi3SetFMUState(c, n_states && chance(0.9) ? states[pick(n_states)] : NULL));
#else
        CALL(fmi2SetFMUstate(c, n_states && chance(0.9) ? states[pick(n_states)] : NULL));
#endif
        break;
    case 2: /* serialize a held state, with the right or a wrong size */
        if (!n_states) break;
#if FMI_VERSION == 3
        CALL(fmi3SerializedFMUStateSize(c, states[0], &size));
        if (size > sizeof serialized) { fprintf(stderr, "state of %zu bytes\n", size); exit(3); }
        CALL(fmi3SerializeFMUState(c, states[0], serialized, chance(0.8) ? size : any_size(size) % sizeof serialized));
#else
        CALL(fmi2SerializedFMUstateSize(c, states[0], &size));
        if (size > sizeof serialized) { fprintf(stderr, "state of %zu bytes\n", size); exit(3); }
        CALL(fmi2SerializeFMUstate(c, states[0], (fmi2Byte*)serialized,
                                   chance(0.8) ? size : any_size(size) % sizeof serialized));
#endif
        serialized_size = size;
        break;
    case 3: { /* deserialize the last bytes, or corrupt ones, into a new or held state */
        unsigned char bytes[sizeof serialized];
        size_t n = serialized_size ? serialized_size : 64, i;
        FmuState* target;
        int appended = 0;
        memcpy(bytes, serialized, sizeof bytes);
        if (chance(0.3)) for (i = 0; i < 8; i++) bytes[pick((int)n)] = (unsigned char)rnd();
        if (n_states < MAX_STATES && chance(0.5)) { states[n_states] = NULL; target = &states[n_states++]; appended = 1; }
        else if (n_states) target = &states[pick(n_states)];
        else break;
#if FMI_VERSION == 3
        CALL(fmi3DeserializeFMUState(c, bytes, chance(0.9) ? n : any_size(n) % sizeof bytes, target));
#else
        CALL(fmi2DeSerializeFMUstate(c, (const fmi2Byte*)bytes, chance(0.9) ? n : any_size(n) % sizeof bytes, target));
#endif
        if (appended && *target == NULL) n_states--; /* refused: nothing to hold */
        break;
    }
    default: /* free a held state */
        if (!n_states) break;
        {
            int i = pick(n_states);
#if FMI_VERSION == 3
            CALL(fmi3FreeFMUState(c, &states[i]));
#else
            CALL(fmi2FreeFMUstate(c, &states[i]));
#endif
            states[i] = states[--n_states];
        }
    }
}

static void free_states(Inst c) {
    while (n_states) {
        n_states--;
#if FMI_VERSION == 3
        CALL(fmi3FreeFMUState(c, &states[n_states]));
#else
        CALL(fmi2FreeFMUstate(c, &states[n_states]));
#endif
        if (states[n_states] != NULL) { fprintf(stderr, "freed state pointer not reset\n"); exit(3); }
    }
}

/* One call drawn from everything the front end has. */
static void random_call(Inst c, double* time, int* stop_defined) {
    VRef vr[BUF];
    size_t i, n;
    for (i = 0; i < BUF; i++) vr[i] = any_vr();
    switch (pick(24)) {
    case 0: enter_initialization(c, stop_defined); break;
#if FMI_VERSION == 3
    case 1: CALL(fmi3ExitInitializationMode(c)); break;
    case 2: CALL(fmi3EnterEventMode(c)); break;
    case 3: CALL(fmi3EnterContinuousTimeMode(c)); break;
    case 4: CALL(fmi3EnterStepMode(c)); break;
    case 5: CALL(fmi3Terminate(c)); break;
    case 6: if (chance(0.3)) { CALL(fmi3Reset(c)); *time = 0; } break;
    case 7: {
        fmi3Boolean b[4]; fmi3Float64 next;
        CALL(fmi3UpdateDiscreteStates(c, &b[0], &b[1], &b[2], &b[3], &b[0], &next));
        break;
    }
    case 8: {
        fmi3Boolean enter, term;
        CALL(fmi3CompletedIntegratorStep(c, fmi3True, &enter, &term));
        break;
    }
    case 9: {
        fmi3Int32 iv[BUF]; fmi3Boolean bv[BUF];
        n = any_size((size_t)pick(3));
        if (chance(0.5)) CALL(fmi3GetInt32(c, vr, n, iv, n)); else CALL(fmi3SetBoolean(c, vr, n, bv, n));
        break;
    }
    case 10: {
        size_t nd = 0, ie[BUF], ii[BUF]; VRef ind[BUF]; fmi3DependencyKind kinds[BUF];
        VRef dep = chance(0.8) ? (VRef)(VR_Y0 + pick(NY)) : any_vr();
        CALL(fmi3GetNumberOfVariableDependencies(c, dep, &nd));
        CALL(fmi3GetVariableDependencies(c, dep, ie, ind, ii, kinds, chance(0.8) ? (nd < BUF ? nd : BUF) : any_size(0)));
        break;
    }
    case 11: {
        size_t nx;
        CALL(fmi3GetNumberOfContinuousStates(c, &nx));
        CALL(fmi3GetNumberOfEventIndicators(c, &nx));
        break;
    }
    case 12: {
        fmi3Int32 orders[BUF] = {1}; double v[BUF];
        n = chance(0.5) ? 0 : any_size(1);
        CALL(fmi3GetOutputDerivatives(c, n ? vr : NULL, n, orders, v, n));
        break;
    }
    case 13: CALL(chance(0.5) ? fmi3EnterConfigurationMode(c) : fmi3ExitConfigurationMode(c)); break;
    case 14: {
        const char* categories[] = {"logStatusError", "logStatusWarning"};
        CALL(fmi3SetDebugLogging(c, chance(0.5), chance(0.5) ? 2 : 0, chance(0.5) ? categories : NULL));
        break;
    }
#else
    case 1: CALL(fmi2ExitInitializationMode(c)); break;
    case 2: CALL(fmi2EnterEventMode(c)); break;
    case 3: CALL(fmi2EnterContinuousTimeMode(c)); break;
    case 4: CALL(fmi2CancelStep(c)); break;
    case 5: CALL(fmi2Terminate(c)); break;
    case 6: if (chance(0.3)) { CALL(fmi2Reset(c)); *time = 0; } break;
    case 7: { fmi2EventInfo info; CALL(fmi2NewDiscreteStates(c, &info)); break; }
    case 8: {
        fmi2Boolean enter, term;
        CALL(fmi2CompletedIntegratorStep(c, fmi2True, &enter, &term));
        break;
    }
    case 9: {
        fmi2Integer iv[BUF]; fmi2Boolean bv[BUF];
        n = any_size((size_t)pick(3));
        if (chance(0.5)) CALL(fmi2GetInteger(c, vr, n, iv)); else CALL(fmi2SetBoolean(c, vr, n, bv));
        break;
    }
    case 10: {
        fmi2Real r; fmi2Boolean b; fmi2Status s;
        CALL(fmi2GetRealStatus(c, (fmi2StatusKind)pick(4), &r));
        CALL(fmi2GetBooleanStatus(c, (fmi2StatusKind)pick(4), &b));
        CALL(fmi2GetStatus(c, (fmi2StatusKind)pick(4), &s));
        break;
    }
    case 11: {
        fmi2Integer orders[BUF] = {1}; double v[BUF];
        n = chance(0.5) ? 0 : any_size(1);
        CALL(fmi2SetRealInputDerivatives(c, n ? vr : NULL, n, orders, v));
        break;
    }
    case 12: {
        fmi2Integer orders[BUF] = {1}; double v[BUF];
        n = chance(0.5) ? 0 : any_size(1);
        CALL(fmi2GetRealOutputDerivatives(c, n ? vr : NULL, n, orders, v));
        break;
    }
    case 13: CALL(fmi2SetDebugLogging(c, chance(0.5), 0, NULL)); break;
    case 14: {
        const fmi2String categories[] = {"logStatusError"};
        CALL(fmi2SetDebugLogging(c, chance(0.5), 1, categories));
        break;
    }
#endif
    case 15: case 16: set_reals(c); break;
    case 17: get_reals(c); break;
    case 18: states_and_derivatives(c, pick(6)); break;
    case 19: derivative(c); break;
    case 20: fmu_state(c, pick(5)); break;
    default: { /* a step from where the FMU is, or from elsewhere */
        double h = any_step(*stop_defined), t = chance(0.9) ? *time : any_value();
        int status;
        long before = n_error_messages;
#if FMI_VERSION == 3
        fmi3Boolean event, terminate, early; fmi3Float64 last;
        status = (int)fmi3DoStep(c, t, h, fmi3True, &event, &terminate, &early, &last);
#else
        status = (int)fmi2DoStep(c, t, h, fmi2True);
#endif
        count(status, before);
        n_steps++;
        if (status == OK_STATUS) { *time = t + h; n_steps_ok++; }
    }
    }
}

static void sequence(int calls) {
    int me = chance(0.5), stop_defined = 0, k;
    double time = 0;
    Inst c = instantiate(me);
    n_sequences++;
    if (c == NULL) return;
    if (chance(0.7)) { /* the proper way in, with random values */
        for (k = pick(4); k > 0; k--) set_reals(c);
        enter_initialization(c, &stop_defined);
        if (chance(0.5)) set_reals(c);
#if FMI_VERSION == 3
        CALL(fmi3ExitInitializationMode(c));
        if (me) CALL(fmi3EnterContinuousTimeMode(c));
#else
        CALL(fmi2ExitInitializationMode(c));
        if (me) CALL(fmi2EnterContinuousTimeMode(c));
#endif
    }
    for (k = 0; k < calls; k++) random_call(c, &time, &stop_defined);
    free_states(c);
#if FMI_VERSION == 3
    fmi3FreeInstance(c);
#else
    fmi2FreeInstance(c);
#endif
}

int main(int argc, char** argv) {
    long sequences, calls, i;
    if (argc == 2 && strcmp(argv[1], "canary-leak") == 0) {
        void* p = malloc(24);
        printf("leaking %p\n", p);
        p = NULL;
        return 0;
    }
    if (argc == 2 && strcmp(argv[1], "canary-overflow") == 0) {
        volatile char* p = (volatile char*)calloc(8, 1);
        char c = p[8];
        free((void*)p);
        return c;
    }
    if (argc != 4) { fprintf(stderr, "usage: %s SEED SEQUENCES CALLS\n", argv[0]); return 2; }
    rng_state = strtoull(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ULL + 1;
    sequences = atol(argv[2]);
    calls = atol(argv[3]);
    for (i = 0; i < sequences; i++) sequence((int)calls);
#if FMI_VERSION == 3
    fmi3FreeInstance(NULL); /* allowed: does nothing */
#else
    fmi2FreeInstance(NULL);
#endif
    printf("FMI %d: sequences %ld (refused instantiations %ld) calls %ld statuses OK %ld Warning %ld Discard %ld "
           "Error %ld Fatal %ld; steps %ld (taken %ld); messages %ld (errors %ld); errors without a logged "
           "message %ld\n", FMI_VERSION, n_sequences, n_refused_instantiations, n_calls, n_status[0], n_status[1],
           n_status[2], n_status[3], n_status[4], n_steps, n_steps_ok, n_messages, n_error_messages, n_silent_errors);
    return n_silent_errors == 0 ? 0 : 1;
}
