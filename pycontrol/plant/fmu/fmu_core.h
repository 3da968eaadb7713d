/*
 * The interface between the FMI front ends (fmi2_wrapper.c, fmi3_wrapper.c) and a core,
 * as the Modelica Association's Reference FMUs are built: one core per model, one thin
 * front end per FMI version, one archive per version. Two cores implement it:
 *
 *   model_core.c       the plant (pycontrol/plant/fmu): an ODE from the Modelica source,
 *                      Model Exchange and Co-Simulation with an embedded integrator
 *   controller_core.c  the feedforward controller (pycontrol/export): its command along a
 *                      tabulated trajectory, Co-Simulation only
 *
 * fmu_common.c holds what every core shares: logging, the call-sequence state machine's
 * checks (each front-end function names the modes it is allowed in; a call in any other
 * mode is refused with an error status and a logged message), argument checks, and the
 * FMU-state functions. The front ends see an instance through its Common part only.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <stddef.h>
#include <stdint.h>

/* Same values as fmi2Status and fmi3Status (OK, Warning, Discard, Error, Fatal). */
typedef enum { STATUS_OK = 0, STATUS_WARNING = 1, STATUS_DISCARD = 2, STATUS_ERROR = 3, STATUS_FATAL = 4 } Status;

/* The modes of the FMI state machines the models need (bit flags, for allowed-mode masks).
   MODE_STEP is FMI 3's step mode and FMI 2's "step complete"; MODE_ERROR is entered when a
   failure leaves the instance's values undefined (an integration or evaluation failure).
   A refused call that changed nothing (a bad value, a call out of sequence) leaves the
   instance in the mode it was in. */
typedef enum {
    MODE_INSTANTIATED = 1 << 0,
    MODE_INITIALIZATION = 1 << 1,
    MODE_EVENT = 1 << 2,
    MODE_CONTINUOUS_TIME = 1 << 3,
    MODE_STEP = 1 << 4,
    MODE_TERMINATED = 1 << 5,
    MODE_ERROR = 1 << 6
} Mode;
#define ANY_MODE 0x7fu
/* The modes after initialization in which values can be read. */
#define READABLE_MODES (MODE_INITIALIZATION | MODE_EVENT | MODE_CONTINUOUS_TIME | MODE_STEP | MODE_TERMINATED | MODE_ERROR)

typedef enum { KIND_ME, KIND_CS } Kind;

typedef uint32_t ValueReference;

/* A core's instance; each core defines it, beginning with a Common. */
typedef struct Instance Instance;

/* The front end's logger: called with the formatted message. */
typedef void (*Emit)(const Instance* c, Status status, const char* category, const char* message);

/* What every instance begins with: all that fmu_common.c and the front ends use. */
typedef struct {
    Kind kind;
    Mode mode;
    char* name;
    int logging_on;
    Emit emit;              /* front end's adapter to its version's logger */
    void* env;              /* the importer's environment pointer */
    void (*callback)(void); /* the importer's logger, called by emit (cast back there) */
} Common;
#define COMMON(c) ((Common*)(c))

/* ==== fmu_common.c: shared by every core ==================================================== */

/* ---- logging and the state machine ---- */
Status core_error(Instance* c, const char* fmt, ...);
void core_log(Instance* c, Status status, const char* category, const char* fmt, ...);
/* 1 when c is an instance in one of the modes `allowed` (core_allowed_kind: and of that
   kind); else 0, with a logged message naming the function and the mode (none when c is NULL). */
int core_allowed(Instance* c, const char* function, unsigned allowed);
int core_allowed_kind(Instance* c, const char* function, unsigned allowed, Kind kind);
/* 1 when an array argument of n elements is usable (non-NULL, unless n == 0; n not absurd). */
int core_array_ok(Instance* c, const char* function, const char* what, const void* array, size_t n);
/* 1 when a pointer argument the FMU writes to is not NULL. */
int core_pointer_ok(Instance* c, const char* function, const char* what, const void* pointer);
const char* core_mode_name(Mode mode);
/* A request for values the FMU does not provide (input or output derivatives): refused
   when the value references are not a usable array, OK for nvr == 0, else an error saying `why`. */
Status core_refuse_values(Instance* c, const char* function, const ValueReference vr[], size_t nvr, const char* why);
/* Accesses to a type the model has no variable of: OK for nvr == 0, else an error naming vr[0]. */
Status core_no_variables(Instance* c, const char* function, const ValueReference vr[], size_t nvr);
/* A Co-Simulation step from current_time by step, for an instance at time `now` with an
   optional stopTime: STATUS_OK with its end in *t_end, or a logged refusal (step not finite
   and > 0, current_time not the instance's time, the end past stopTime). */
Status core_check_step(Instance* c, double now, int stop_time_defined, double stop_time, double current_time,
                       double step, double* t_end);

/* ---- instance life ---- */
/* A zeroed instance of `size` bytes (a core's struct Instance) with its Common filled, mode
   instantiated; NULL (logged) when the token is not `expected_token` or memory runs out. */
Instance* core_new(size_t size, Kind kind, const char* name, const char* token, const char* expected_token,
                   int logging_on, Emit emit, void* env, void (*callback)(void));
void core_free(Instance* c);

/* ---- FMU state: a copy of the core's state bytes (core_state, core_state_size) ---- */
Status core_get_state(Instance* c, void** state);
Status core_set_state(Instance* c, const void* state);
Status core_free_state(Instance* c, void** state);
Status core_serialize_state(Instance* c, const void* state, unsigned char* bytes, size_t size);
Status core_deserialize_state(Instance* c, const unsigned char* bytes, size_t size, void** state);

/* ==== each core ============================================================================ */

Instance* core_instantiate(Kind kind, const char* name, const char* token, int logging_on, Emit emit,
                           void* env, void (*callback)(void));
Status core_reset(Instance* c);

/* ---- initialization ---- */
Status core_setup(Instance* c, int tolerance_defined, double tolerance, double start_time,
                  int stop_time_defined, double stop_time);
Status core_enter_initialization(Instance* c);
Status core_exit_initialization(Instance* c);
Status core_terminate(Instance* c);

/* ---- variables ---- */
double core_time(const Instance* c);
Status core_get_real(Instance* c, const ValueReference vr[], size_t nvr, double values[]);
Status core_set_real(Instance* c, const ValueReference vr[], size_t nvr, const double values[]);

/* ---- Model Exchange ---- */
size_t core_state_count(void);
Status core_set_time(Instance* c, double time);
Status core_set_states(Instance* c, const double x[], size_t nx);
Status core_get_states(Instance* c, double x[], size_t nx);
Status core_get_derivatives(Instance* c, double xdot[], size_t nx);
Status core_get_nominals(Instance* c, double nominals[], size_t nx);

/* ---- Co-Simulation ---- */
Status core_do_step(Instance* c, double current_time, double step);

/* ---- partial derivatives ---- */
/* The variables the unknown vr (an output or derivative) depends on: their count in *count
   and, up to `capacity` of them, their value references in independents. */
Status core_dependencies(Instance* c, ValueReference vr, ValueReference independents[], size_t capacity,
                         size_t* count);
Status core_derivative_product(Instance* c, const ValueReference unknowns[], size_t n_unknowns,
                               const ValueReference knowns[], size_t n_knowns, const double seed[],
                               double sensitivity[], int adjoint);

/* ---- FMU state: the core's side ---- */
size_t core_state_size(void);
void* core_state(Instance* c);
/* STATUS_OK when the bytes are a state this instance can take (logged refusal otherwise). */
Status core_check_state(Instance* c, const void* state);
/* Called after a state was copied in: drop what was computed from the old one. */
void core_state_restored(Instance* c);

#endif
