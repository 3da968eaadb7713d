/*
 * The core of the controller FMU (pycontrol/export/controller_fmu.py), behind the same FMI
 * 2.0 and FMI 3.0 front ends as the plant (fmu_core.h), with the same state machine,
 * logging and FMU-state handling (fmu_common.c). Hand-written and independent of the
 * controller and the scenario, which come in generated:
 *
 *   controller_info.h       the instantiation token, the hold period, the table sizes, the
 *                           value references (time 0, u1 1, u2 2), CasADi's work sizes
 *   controller_functions.c  controller_u(q, qd, qdd) -> u: the controller's CasADi form
 *                           (pycontrol.control.controllers.Controller.symbolic) as C
 *   controller_table.c      the hold quadrature: per hold k its nodes NODE_START[k] ..
 *                           NODE_START[k+1]-1, each with a weight and the objective
 *                           trajectory's q, qd, qdd there
 *
 * Co-Simulation only; no inputs, no parameters; outputs u1, u2 [rad], the command held over
 * each hold [t_k, t_k+1), t_k = k HOLD_PERIOD:
 *
 *     u[k] = sum over the nodes m of hold k of NODE_WEIGHT[m] * controller_u(NODE_Q[m], ...)
 *
 * summed in node order from 0, as pycontrol.control.hold.HoldQuadrature.apply does.
 * At time t the outputs are the command of the hold t lies in (a communication point within
 * HOLD_TOLERANCE periods before t_k counts as t_k: masters accumulate their clocks); after
 * the last hold the last command goes on. Times before 0 are refused (the trajectory
 * starts at 0). A failing generated function (non-zero status) or a non-finite command puts
 * the instance in the error mode.
 */
#include "fmu_core.h"
#include "controller_info.h"

#include <math.h>
#include <string.h>

extern int controller_u(const double** arg, double** res, long long int* iw, double* w, int mem);

#define STATE_MAGIC 0x43544c31u /* "CTL1" */

/* Everything that makes up the FMU state. */
typedef struct {
    uint32_t magic;
    double time;
} State;

struct Instance {
    Common common;
    State s;
    int stop_time_defined;
    double stop_time;
    long hold;   /* the hold whose command u holds, -1 for none */
    double u[2];
    /* CasADi work memory */
    const double* arg[SZ_ARG];
    double* res[SZ_RES];
    long long int iw[SZ_IW > 0 ? SZ_IW : 1];
    double w[SZ_W > 0 ? SZ_W : 1];
};

static const char* const OUTPUT_NAMES[NY] = {"u1", "u2"};

/* The hold time t lies in, 0 .. N_HOLDS - 1 (t finite and >= 0). */
static long hold_of(double t) {
    double k = floor(t / HOLD_PERIOD + HOLD_TOLERANCE);
    if (!(k > 0)) return 0;
    if (k > (double)(N_HOLDS - 1)) return N_HOLDS - 1;
    return (long)k;
}

/* The command of the hold c->s.time lies in, into c->u. */
static Status command(Instance* c) {
    const long k = hold_of(c->s.time);
    double acc[2] = {0.0, 0.0}, v[2];
    long m;
    int j, status;
    if (k == c->hold) return STATUS_OK;
    for (m = NODE_START[k]; m < NODE_START[k + 1]; m++) {
        c->arg[0] = NODE_Q[m]; c->arg[1] = NODE_QD[m]; c->arg[2] = NODE_QDD[m];
        c->res[0] = v;
        status = controller_u(c->arg, c->res, c->iw, c->w, 0);
        if (status != 0) {
            COMMON(c)->mode = MODE_ERROR;
            return core_error(c, "the generated function controller_u failed (status %d) at t = %.17g s", status,
                              c->s.time);
        }
        for (j = 0; j < 2; j++) acc[j] += NODE_WEIGHT[m] * v[j];
    }
    for (j = 0; j < 2; j++)
        if (!isfinite(acc[j])) {
            COMMON(c)->mode = MODE_ERROR;
            return core_error(c, "the command %s = %g of the hold from t = %.17g s is not finite", OUTPUT_NAMES[j],
                              acc[j], k * HOLD_PERIOD);
        }
    memcpy(c->u, acc, sizeof acc);
    c->hold = k;
    return STATUS_OK;
}

/* ---- instance life -------------------------------------------------------------------- */

static void start_values(Instance* c) {
    memset(&c->s, 0, sizeof c->s);
    c->s.magic = STATE_MAGIC;
    c->stop_time_defined = 0;
    c->stop_time = 0;
    c->hold = -1;
    COMMON(c)->mode = MODE_INSTANTIATED;
}

Instance* core_instantiate(Kind kind, const char* name, const char* token, int logging_on, Emit emit,
                           void* env, void (*callback)(void)) {
    Instance* c = core_new(sizeof(Instance), kind, name, token, INSTANTIATION_TOKEN, logging_on, emit, env,
                           callback);
    if (c == NULL) return NULL;
    if (kind != KIND_CS) {
        core_error(c, "this FMU is Co-Simulation only: it has no Model Exchange interface");
        core_free(c);
        return NULL;
    }
    start_values(c);
    return c;
}

Status core_reset(Instance* c) {
    start_values(c);
    return STATUS_OK;
}

/* ---- initialization ------------------------------------------------------------------- */

Status core_setup(Instance* c, int tolerance_defined, double tolerance, double start_time,
                  int stop_time_defined, double stop_time) {
    if (tolerance_defined && !(tolerance > 0 && tolerance < 1))
        return core_error(c, "tolerance = %g must be in (0, 1)", tolerance);
    if (!(isfinite(start_time) && start_time >= 0))
        return core_error(c, "startTime = %g s must be finite and >= 0 (the trajectory starts at 0 s)", start_time);
    if (stop_time_defined && !(isfinite(stop_time) && stop_time >= start_time))
        return core_error(c, "stopTime = %g must be finite and not before startTime = %g", stop_time, start_time);
    c->s.time = start_time;
    c->hold = -1;
    c->stop_time_defined = stop_time_defined;
    c->stop_time = stop_time;
    return STATUS_OK;
}

Status core_enter_initialization(Instance* c) {
    COMMON(c)->mode = MODE_INITIALIZATION;
    return STATUS_OK;
}

Status core_exit_initialization(Instance* c) {
    if (command(c) != STATUS_OK) return STATUS_ERROR;
    COMMON(c)->mode = MODE_STEP;
    return STATUS_OK;
}

Status core_terminate(Instance* c) {
    COMMON(c)->mode = MODE_TERMINATED;
    return STATUS_OK;
}

/* ---- variables ------------------------------------------------------------------------ */

double core_time(const Instance* c) { return c->s.time; }

Status core_get_real(Instance* c, const ValueReference vr[], size_t nvr, double values[]) {
    size_t i;
    if (!core_array_ok(c, "get", "the value references", vr, nvr)
        || !core_array_ok(c, "get", "the values", values, nvr))
        return STATUS_ERROR;
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VR_TIME) { values[i] = c->s.time; continue; }
        if (vr[i] >= VR_Y0 && vr[i] < VR_Y0 + NY) {
            if (command(c) != STATUS_OK) return STATUS_ERROR;
            values[i] = c->u[vr[i] - VR_Y0];
            continue;
        }
        return core_error(c, "unknown value reference %u", (unsigned)vr[i]);
    }
    return STATUS_OK;
}

Status core_set_real(Instance* c, const ValueReference vr[], size_t nvr, const double values[]) {
    if (!core_array_ok(c, "set", "the value references", vr, nvr)
        || !core_array_ok(c, "set", "the values", values, nvr))
        return STATUS_ERROR;
    if (nvr == 0) return STATUS_OK;
    if (vr[0] < VR_END)
        return core_error(c, "variable with value reference %u cannot be set (the controller has no inputs or "
                          "parameters)", (unsigned)vr[0]);
    return core_error(c, "unknown value reference %u", (unsigned)vr[0]);
}

/* ---- Model Exchange: none (instances are Co-Simulation, the front ends check) ---------- */

static Status no_model_exchange(Instance* c, const char* function) {
    return core_error(c, "%s: the controller has no continuous states (Co-Simulation only)", function);
}

size_t core_state_count(void) { return 0; }
Status core_set_time(Instance* c, double time) { (void)time; return no_model_exchange(c, "set time"); }
Status core_set_states(Instance* c, const double x[], size_t nx) {
    (void)x; (void)nx;
    return no_model_exchange(c, "set continuous states");
}
Status core_get_states(Instance* c, double x[], size_t nx) {
    (void)x; (void)nx;
    return no_model_exchange(c, "get continuous states");
}
Status core_get_derivatives(Instance* c, double xdot[], size_t nx) {
    (void)xdot; (void)nx;
    return no_model_exchange(c, "get derivatives");
}
Status core_get_nominals(Instance* c, double nominals[], size_t nx) {
    (void)nominals; (void)nx;
    return no_model_exchange(c, "get nominals of continuous states");
}

/* ---- Co-Simulation -------------------------------------------------------------------- */

Status core_do_step(Instance* c, double current_time, double step) {
    double t_end;
    if (core_check_step(c, c->s.time, c->stop_time_defined, c->stop_time, current_time, step, &t_end) != STATUS_OK)
        return STATUS_ERROR;
    c->s.time = t_end;
    return command(c);
}

/* ---- partial derivatives: none -------------------------------------------------------- */

Status core_dependencies(Instance* c, ValueReference vr, ValueReference independents[], size_t capacity,
                         size_t* count) {
    (void)independents; (void)capacity;
    if (!(vr >= VR_Y0 && vr < VR_Y0 + NY)) return core_error(c, "value reference %u is not an output", (unsigned)vr);
    *count = 0; /* feedforward: the outputs depend on time only */
    return STATUS_OK;
}

Status core_derivative_product(Instance* c, const ValueReference unknowns[], size_t n_unknowns,
                               const ValueReference knowns[], size_t n_knowns, const double seed[],
                               double sensitivity[], int adjoint) {
    (void)unknowns; (void)n_unknowns; (void)knowns; (void)n_knowns; (void)seed; (void)sensitivity;
    return core_error(c, "%s derivatives are not provided (the controller has no inputs or states)",
                      adjoint ? "adjoint" : "directional");
}

/* ---- FMU state ------------------------------------------------------------------------ */

Status core_check_state(Instance* c, const void* state) {
    const State* s = (const State*)state;
    if (s->magic != STATE_MAGIC) return core_error(c, "the FMU state is not one of this controller's");
    if (!(isfinite(s->time) && s->time >= 0)) return core_error(c, "the FMU state is corrupt (time %g s)", s->time);
    return STATUS_OK;
}

size_t core_state_size(void) { return sizeof(State); }
void* core_state(Instance* c) { return &c->s; }
void core_state_restored(Instance* c) { c->hold = -1; }
