/*
 * The model-independent core shared by the FMI 2.0 and FMI 3.0 front ends
 * (fmi2_wrapper.c, fmi3_wrapper.c), as the Modelica Association's Reference FMUs are
 * built: one model core, one thin front end per FMI version, one archive per version.
 *
 * The core holds everything that does not depend on the FMI version: the instance and
 * its FMU state, the call-sequence state machine (each front-end function names the
 * modes it is allowed in; a call in any other mode is refused with an error status and
 * a logged message), the evaluation of the CasADi-generated functions (every status
 * code checked), parameter and value checks, the embedded Dormand-Prince/Rosenbrock
 * integrator of Co-Simulation under held inputs, and logging. The front ends translate
 * their version's types and calls to it.
 *
 * The build (pycontrol/plant/fmu/build.py) generates, from the Modelica source:
 *   model_info.h       sizes, value references, names, parameter defaults and bounds
 *   model_functions.c  model_ode(x,u,p)->xdot, model_out(x,u,p)->y,
 *                      model_init(p)->x0, model_jac(x,u,p)->d[xdot;y]/d[x;u] (dense)
 */
#ifndef MODEL_CORE_H
#define MODEL_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "model_info.h"

/* Same values as fmi2Status and fmi3Status (OK, Warning, Discard, Error, Fatal). */
typedef enum { STATUS_OK = 0, STATUS_WARNING = 1, STATUS_DISCARD = 2, STATUS_ERROR = 3, STATUS_FATAL = 4 } Status;

/* The modes of the FMI state machines the model needs (bit flags, for allowed-mode masks).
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

/* Everything that makes up the FMU state; copied whole by Get/SetFMUState. */
typedef struct {
    uint32_t magic;  /* STATE_MAGIC: tells a state of this model from other bytes */
    double time;
    double x[NX];
    double u[NU];
    double p[NP];
    double h_last;   /* last accepted internal step of the embedded integrator [s] */
    int stiff;       /* 1 while the embedded integrator uses its Rosenbrock method */
    int stiff_count, nonstiff_count;
} State;

typedef struct Instance Instance;

/* The front end's logger: called with the formatted message. */
typedef void (*Emit)(const Instance* c, Status status, const char* category, const char* message);

struct Instance {
    Kind kind;
    Mode mode;
    char* name;
    int logging_on;
    Emit emit;              /* front end's adapter to its version's logger */
    void* env;              /* the importer's environment pointer */
    void (*callback)(void); /* the importer's logger, called by emit (cast back there) */
    State s;
    double tolerance;
    int stop_time_defined;
    double stop_time;
    double y[NY];
    double xdot[NX];
    int y_valid, xdot_valid;
    /* CasADi work memory */
    const double* arg[SZ_ARG];
    double* res[SZ_RES];
    long long int iw[SZ_IW > 0 ? SZ_IW : 1];
    double w[SZ_W > 0 ? SZ_W : 1];
};

/* ---- instance life ---- */
Instance* core_instantiate(Kind kind, const char* name, const char* token, int logging_on, Emit emit,
                           void* env, void (*callback)(void));
void core_free(Instance* c);
Status core_reset(Instance* c);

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

/* ---- initialization ---- */
Status core_setup(Instance* c, int tolerance_defined, double tolerance, double start_time,
                  int stop_time_defined, double stop_time);
Status core_enter_initialization(Instance* c);
Status core_exit_initialization(Instance* c);
Status core_terminate(Instance* c);

/* ---- variables ---- */
Status core_get_real(Instance* c, const ValueReference vr[], size_t nvr, double values[]);
Status core_set_real(Instance* c, const ValueReference vr[], size_t nvr, const double values[]);
/* Accesses to a type the model has no variable of: OK for nvr == 0, else an error naming vr[0]. */
Status core_no_variables(Instance* c, const char* function, const ValueReference vr[], size_t nvr);

/* ---- Model Exchange ---- */
Status core_set_time(Instance* c, double time);
Status core_set_states(Instance* c, const double x[], size_t nx);
Status core_get_states(Instance* c, double x[], size_t nx);
Status core_get_derivatives(Instance* c, double xdot[], size_t nx);
Status core_get_nominals(Instance* c, double nominals[], size_t nx);

/* ---- Co-Simulation ---- */
Status core_do_step(Instance* c, double current_time, double step);

/* ---- partial derivatives ---- */
int core_unknown_row(ValueReference vr); /* row of d[xdot; y]/d[x; u], or -1 */
int core_known_col(ValueReference vr);   /* its column, or -1 */
Status core_derivative_product(Instance* c, const ValueReference unknowns[], size_t n_unknowns,
                               const ValueReference knowns[], size_t n_knowns, const double seed[],
                               double sensitivity[], int adjoint);

/* ---- FMU state ---- */
Status core_get_state(Instance* c, void** state);
Status core_set_state(Instance* c, const void* state);
Status core_free_state(Instance* c, void** state);
size_t core_state_size(void);
Status core_serialize_state(Instance* c, const void* state, unsigned char* bytes, size_t size);
Status core_deserialize_state(Instance* c, const unsigned char* bytes, size_t size, void** state);

#endif
