/* The held-command loops of pycontrol.plant.fmu_driver in C: the same FMI calls, with the
 * same arguments, in the same order as the Python loops they replace, so the results are
 * the same to the bit; only the interpreter's cost per call is gone.
 *
 * Python loads the FMU and the SUNDIALS libraries (fmpy), instantiates and initializes
 * the FMU, creates the CVODE solver, and passes the functions' addresses in a
 * pc_drive record (its layout is mirrored by the ctypes structure in fmu_driver.py).
 * Every function returns the number of holds completed: n on success; on a failed call
 * the hold k where it failed, with which call and its status (or CVODE's flag) in the
 * record.
 */
#include <stddef.h>
#include <stdint.h>

typedef uint32_t vr_t;   /* fmi3ValueReference, and fmi2ValueReference on every platform we build */

/* FMI 3.0 and 2.0 signatures of the calls used (status: 0 OK, 1 warning, >1 failure) */
typedef int (*set3_t)(void *, const vr_t *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const vr_t *, size_t, double *, size_t);
typedef int (*set2_t)(void *, const vr_t *, size_t, const double *);
typedef int (*get2_t)(void *, const vr_t *, size_t, double *);
typedef int (*step3_t)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*time_t_)(void *, double);
typedef int (*states_t)(void *, double *, size_t);        /* get states / derivatives */
typedef int (*set_states_t)(void *, const double *, size_t);
typedef int (*dd3_t)(void *, const vr_t *, size_t, const vr_t *, size_t, const double *, size_t, double *, size_t);
typedef int (*dd2_t)(void *, const vr_t *, size_t, const vr_t *, size_t, const double *, double *);
/* SUNDIALS (sunrealtype double, N_Vector and SUNMatrix pointers) */
typedef int (*reinit_t)(void *, double, void *);
typedef int (*stop_t)(void *, double);
typedef int (*cvode_t)(void *, double, void *, double *, int);
typedef double *(*nv_data_t)(void *);
typedef double *(*dense_data_t)(void *);

enum { CALL_SET = 1, CALL_GET, CALL_STEP, CALL_TIME, CALL_STATES, CALL_CVODE_REINIT, CALL_CVODE_STOP, CALL_CVODE };
#define CV_NORMAL 1
#define MAX_STATES 64

typedef struct {
    int fmi3;                         /* 1: FMI 3.0 calls, 0: FMI 2.0 */
    int failed_call;                  /* out: CALL_* of the failed call, 0 if none */
    int status;                       /* out: its status or flag */
    void *instance;
    void *set_real, *get_real, *do_step;
    void *set_time, *set_states, *get_states, *get_derivatives, *get_directional;
    const vr_t *u_refs;
    size_t n_u;
    const vr_t *y_refs;
    size_t n_y;
    const vr_t *state_refs, *derivative_refs;
    size_t n_x;
    void *cvode_mem, *y;              /* the solver and its state vector */
    void *cvode_reinit, *cvode_set_stop_time, *cvode, *nv_data, *dense_data;
} pc_drive;

static int set_inputs(pc_drive *d, const double *u)
{
    return d->fmi3 ? ((set3_t)d->set_real)(d->instance, d->u_refs, d->n_u, u, d->n_u)
                   : ((set2_t)d->set_real)(d->instance, d->u_refs, d->n_u, u);
}

static int get_outputs(pc_drive *d, double *y)
{
    return d->fmi3 ? ((get3_t)d->get_real)(d->instance, d->y_refs, d->n_y, y, d->n_y)
                   : ((get2_t)d->get_real)(d->instance, d->y_refs, d->n_y, y);
}

static size_t fail(pc_drive *d, size_t k, int call, int status)
{
    d->failed_call = call;
    d->status = status;
    return k;
}

/* Co-Simulation: per hold, set u[k], read the outputs into rows[k], one doStep to t[k+1]. */
size_t pc_drive_cs(pc_drive *d, const double *t, const double *u, size_t n, double *rows)
{
    _Bool event = 0, terminate = 0, early = 0;
    double last = 0.0;
    int s;
    d->failed_call = 0;
    for (size_t k = 0; k < n; k++) {
        if ((s = set_inputs(d, u + k * d->n_u)) > 1) return fail(d, k, CALL_SET, s);
        if ((s = get_outputs(d, rows + k * d->n_y)) > 1) return fail(d, k, CALL_GET, s);
        if (k + 1 < n) {
            double h = t[k + 1] - t[k];
            s = d->fmi3 ? ((step3_t)d->do_step)(d->instance, t[k], h, 1, &event, &terminate, &early, &last)
                        : ((step2_t)d->do_step)(d->instance, t[k], h, 1);
            if (s > 1) return fail(d, k, CALL_STEP, s);
        }
    }
    return n;
}

/* CVODE's right-hand side and Jacobian (user data: the pc_drive record). */
int pc_rhs(double t, void *y, void *ydot, void *user)
{
    pc_drive *d = user;
    if (((time_t_)d->set_time)(d->instance, t) > 1) return -1;
    if (((set_states_t)d->set_states)(d->instance, ((nv_data_t)d->nv_data)(y), d->n_x) > 1) return -1;
    if (((states_t)d->get_derivatives)(d->instance, ((nv_data_t)d->nv_data)(ydot), d->n_x) > 1) return -1;
    return 0;
}

int pc_jac(double t, void *y, void *fy, void *jac, void *user, void *t1, void *t2, void *t3)
{
    pc_drive *d = user;
    size_t nx = d->n_x;
    double seed[MAX_STATES], sens[MAX_STATES];
    double *data = ((dense_data_t)d->dense_data)(jac);
    (void)fy; (void)t1; (void)t2; (void)t3;
    if (nx > MAX_STATES) return -1;
    if (((time_t_)d->set_time)(d->instance, t) > 1) return -1;
    if (((set_states_t)d->set_states)(d->instance, ((nv_data_t)d->nv_data)(y), nx) > 1) return -1;
    for (size_t col = 0; col < nx; col++) {
        for (size_t i = 0; i < nx; i++) seed[i] = i == col ? 1.0 : 0.0;
        int s = d->fmi3 ? ((dd3_t)d->get_directional)(d->instance, d->derivative_refs, nx, d->state_refs, nx,
                                                         seed, nx, sens, nx)
                        : ((dd2_t)d->get_directional)(d->instance, d->derivative_refs, nx, d->state_refs, nx,
                                                         seed, sens);
        if (s > 1) return -1;
        for (size_t row = 0; row < nx; row++) data[col * nx + row] = sens[row];  /* column-major */
    }
    return 0;
}

/* Model Exchange: per hold, set u[k] and the time, read the outputs, then CVODE from the
 * FMU's states, re-initialized at t[k] and stopped exactly at t[k+1]. */
size_t pc_drive_me(pc_drive *d, const double *t, const double *u, size_t n, double *rows)
{
    double *x = ((nv_data_t)d->nv_data)(d->y);
    double reached;
    int s;
    d->failed_call = 0;
    for (size_t k = 0; k < n; k++) {
        if ((s = set_inputs(d, u + k * d->n_u)) > 1) return fail(d, k, CALL_SET, s);
        if ((s = ((time_t_)d->set_time)(d->instance, t[k])) > 1) return fail(d, k, CALL_TIME, s);
        if ((s = get_outputs(d, rows + k * d->n_y)) > 1) return fail(d, k, CALL_GET, s);
        if (k + 1 < n) {
            if ((s = ((states_t)d->get_states)(d->instance, x, d->n_x)) > 1) return fail(d, k, CALL_STATES, s);
            if ((s = ((reinit_t)d->cvode_reinit)(d->cvode_mem, t[k], d->y)) != 0)
                return fail(d, k, CALL_CVODE_REINIT, s);
            if ((s = ((stop_t)d->cvode_set_stop_time)(d->cvode_mem, t[k + 1])) != 0)
                return fail(d, k, CALL_CVODE_STOP, s);
            if ((s = ((cvode_t)d->cvode)(d->cvode_mem, t[k + 1], d->y, &reached, CV_NORMAL)) < 0)
                return fail(d, k, CALL_CVODE, s);
            if ((s = ((time_t_)d->set_time)(d->instance, t[k + 1])) > 1) return fail(d, k, CALL_TIME, s);
            if ((s = ((set_states_t)d->set_states)(d->instance, x, d->n_x)) > 1) return fail(d, k, CALL_STATES, s);
        }
    }
    return n;
}
