/*
 * The core of the plant FMU behind the FMI 2.0 and FMI 3.0 front ends (see model_core.h
 * and fmu_core.h). Hand-written and independent of the model, which comes in through
 * model_info.h and the CasADi-generated model_functions.c.
 *
 * Input semantics: the inputs u are held constant between the instants at which the
 * importer sets them (sample and hold). Co-Simulation integrates each step under the
 * held inputs with an embedded adaptive Dormand-Prince 5(4) method that switches to a
 * Rosenbrock method while the problem is stiff (see "embedded integrator" below); its
 * tolerance is the one given at initialization (else the default experiment's).
 *
 * Bad input is refused with an error status and a logged message naming the variable:
 * non-finite inputs, parameters or states; parameters outside their declared range
 * (checked when initialization ends and on every later change of a tunable one);
 * non-finite derivatives or outputs (Model Exchange: states set out of the model's range);
 * a call in the wrong mode, NULL arrays, absurd sizes (a negative size passed as size_t).
 * A failing generated function (non-zero status) puts the instance in the error mode.
 */
#include "model_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* CasADi-generated functions (casadi_real == double, casadi_int == long long int). */
extern int model_ode(const double** arg, double** res, long long int* iw, double* w, int mem);
extern int model_out(const double** arg, double** res, long long int* iw, double* w, int mem);
extern int model_init(const double** arg, double** res, long long int* iw, double* w, int mem);
extern int model_jac(const double** arg, double** res, long long int* iw, double* w, int mem);

#define STATE_MAGIC 0x53414d31u /* "SAM1" */

static void invalidate(Instance* c) { c->y_valid = 0; c->xdot_valid = 0; }

/* ---- model evaluation: every generated function's status checked ----------------------- */

static Status failed(Instance* c, const char* function, int status) {
    c->common.mode = MODE_ERROR;
    return core_error(c, "the generated function %s failed (status %d) at t = %.17g s", function, status,
                      c->s.time);
}

static Status eval_ode(Instance* c, const double* x, double* xdot) {
    int status;
    c->arg[0] = x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
    c->res[0] = xdot;
    status = model_ode(c->arg, c->res, c->iw, c->w, 0);
    return status == 0 ? STATUS_OK : failed(c, "model_ode", status);
}

/* Dense Jacobian d[xdot; y]/d[x; u], column-major, (NX+NY) x (NX+NU). */
static Status jacobian(Instance* c, double* jac) {
    int status;
    c->arg[0] = c->s.x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
    c->res[0] = jac;
    status = model_jac(c->arg, c->res, c->iw, c->w, 0);
    return status == 0 ? STATUS_OK : failed(c, "model_jac", status);
}

static Status initial_states(Instance* c) {
    int status;
    c->arg[0] = c->s.p;
    c->res[0] = c->s.x;
    status = model_init(c->arg, c->res, c->iw, c->w, 0);
    invalidate(c);
    return status == 0 ? STATUS_OK : failed(c, "model_init", status);
}

static void describe_point(const Instance* c, char* buf, size_t size) {
    size_t used = 0;
    int i;
    for (i = 0; i < NX && used < size; i++)
        used += (size_t)snprintf(buf + used, size - used, "%s%s = %g", i ? ", " : "", STATE_NAMES[i], c->s.x[i]);
    for (i = 0; i < NU && used < size; i++)
        used += (size_t)snprintf(buf + used, size - used, ", %s = %g", INPUT_NAMES[i], c->s.u[i]);
}

/* 1 when the n values are finite; else 0, with an error naming the first that is not
   (`before` name `after`: "output q1", "derivative der(q1)") and the point. */
static int all_finite(Instance* c, const double* v, int n, const char* const names[], const char* before,
                      const char* after) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) {
            char point[512];
            describe_point(c, point, sizeof point);
            core_error(c, "%s%s%s = %g is not finite at t = %g s (%s): states or inputs out of the model's range",
                       before, names[i], after, v[i], c->s.time, point);
            return 0;
        }
    return 1;
}

/* The derivatives at the current state; refused (NULL) when not finite. */
static const double* derivatives(Instance* c) {
    if (c->xdot_valid) return c->xdot;
    if (eval_ode(c, c->s.x, c->xdot) != STATUS_OK) return NULL;
    if (!all_finite(c, c->xdot, NX, STATE_NAMES, "derivative der(", ")")) return NULL;
    c->xdot_valid = 1;
    return c->xdot;
}

/* The outputs at the current state; refused (NULL) when not finite. */
static const double* outputs(Instance* c) {
    int status;
    if (c->y_valid) return c->y;
    c->arg[0] = c->s.x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
    c->res[0] = c->y;
    status = model_out(c->arg, c->res, c->iw, c->w, 0);
    if (status != 0) { failed(c, "model_out", status); return NULL; }
    if (!all_finite(c, c->y, NY, OUTPUT_NAMES, "output ", "")) return NULL;
    c->y_valid = 1;
    return c->y;
}

/* ---- parameter checks ----------------------------------------------------------------- */

static Status check_parameter(Instance* c, int i, double v) {
    if (!isfinite(v))
        return core_error(c, "parameter %s = %g is not finite (%s)", PARAM_NAMES[i], v, PARAM_DESCRIPTIONS[i]);
    if (PARAM_POSITIVE[i] && !(v > 0))
        return core_error(c, "parameter %s = %g must be > 0 (%s)", PARAM_NAMES[i], v, PARAM_DESCRIPTIONS[i]);
    if (v < PARAM_MIN[i])
        return core_error(c, "parameter %s = %g is below its minimum %g (%s)", PARAM_NAMES[i], v,
                          PARAM_MIN[i], PARAM_DESCRIPTIONS[i]);
    return STATUS_OK;
}

static Status check_all_parameters(Instance* c, const double* p) {
    Status status = STATUS_OK;
    int i;
    for (i = 0; i < NP; i++)
        if (check_parameter(c, i, p[i]) != STATUS_OK) status = STATUS_ERROR;
    return status;
}

/* ---- embedded integrator, inputs held ------------------------------------------------
 *
 * Dormand-Prince 5(4) with Hairer's stiffness detection (DOPRI5: h*lambda estimated from
 * the last two stages). When 15 accepted steps were stability-limited (h*lambda > 3.25),
 * the integrator switches to the L-stable Rosenbrock 2(3) method of MATLAB's ode23s
 * (Shampine & Reichelt 1997) with the model's exact Jacobian; it switches back after 15
 * Rosenbrock steps whose step size would be stable for Dormand-Prince (h*||J||_inf < 3).
 * Stiffness comes from the Coulomb smoothing (slope mu/v_fric at rest): a joint held in
 * stiction with a small v_fric made the explicit method crawl at h ~ 2 v_fric M/mu.
 * Error control, both methods: RMS over the states of err_i / (tol + tol*|x_i|) <= 1.
 */

static const double DP_A[7][6] = {
    {0},
    {1.0/5},
    {3.0/40, 9.0/40},
    {44.0/45, -56.0/15, 32.0/9},
    {19372.0/6561, -25360.0/2187, 64448.0/6561, -212.0/729},
    {9017.0/3168, -355.0/33, 46732.0/5247, 49.0/176, -5103.0/18656},
    {35.0/384, 0, 500.0/1113, 125.0/192, -2187.0/6784, 11.0/84}};
/* 5th-order weights are DP_A[6]; error = 5th - 4th order */
static const double DP_E[7] = {71.0/57600, 0, -71.0/16695, 71.0/1920, -17253.0/339200, 22.0/525, -1.0/40};

static double error_norm(const Instance* c, const double* e, const double* xa, const double* xb) {
    double sum = 0;
    int i;
    for (i = 0; i < NX; i++) {
        double sc = c->tolerance + c->tolerance * fmax(fabs(xa[i]), fabs(xb[i]));
        sum += (e[i] / sc) * (e[i] / sc);
    }
    return sqrt(sum / NX);
}

/* One Dormand-Prince step of size h from c->s.x; k[0] = f(x) on entry, k[6] = f(xn) on exit.
   *err is the error norm, *hlamb the stiffness estimate h*|k7 - k6| / |xn - x6|. */
static Status dp_step(Instance* c, double h, double k[7][NX], double* xn, double* hlamb, double* err) {
    double xs[NX], x6[NX], e[NX], num = 0, den = 0;
    int i, j, st;
    for (st = 1; st < 7; st++) {
        for (i = 0; i < NX; i++) {
            double acc = c->s.x[i];
            for (j = 0; j < st; j++) acc += h * DP_A[st][j] * k[j][i];
            xs[i] = acc;
        }
        if (st == 5) memcpy(x6, xs, sizeof x6);
        if (eval_ode(c, xs, k[st]) != STATUS_OK) return STATUS_ERROR;
    }
    memcpy(xn, xs, sizeof xs); /* stage 7 point is the 5th-order solution (FSAL) */
    for (i = 0; i < NX; i++) {
        e[i] = 0;
        for (st = 0; st < 7; st++) e[i] += h * DP_E[st] * k[st][i];
        num += (k[6][i] - k[5][i]) * (k[6][i] - k[5][i]);
        den += (xn[i] - x6[i]) * (xn[i] - x6[i]);
    }
    *hlamb = den > 0 ? h * sqrt(num / den) : 0;
    *err = error_norm(c, e, c->s.x, xn);
    return STATUS_OK;
}

/* LU factorization with partial pivoting of the NX x NX row-major matrix a; 0 if singular. */
static int lu_factor(double a[NX][NX], int piv[NX]) {
    int i, j, k;
    for (k = 0; k < NX; k++) {
        int p = k;
        for (i = k + 1; i < NX; i++) if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0 || !isfinite(a[p][k])) return 0;
        piv[k] = p;
        if (p != k) for (j = 0; j < NX; j++) { double t = a[k][j]; a[k][j] = a[p][j]; a[p][j] = t; }
        for (i = k + 1; i < NX; i++) {
            a[i][k] /= a[k][k];
            for (j = k + 1; j < NX; j++) a[i][j] -= a[i][k] * a[k][j];
        }
    }
    return 1;
}

static void lu_solve(double a[NX][NX], const int piv[NX], double* b) {
    int i, j;
    for (i = 0; i < NX; i++) { double t = b[piv[i]]; b[piv[i]] = b[i]; b[i] = t; }
    for (i = 0; i < NX; i++) for (j = 0; j < i; j++) b[i] -= a[i][j] * b[j];
    for (i = NX - 1; i >= 0; i--) {
        for (j = i + 1; j < NX; j++) b[i] -= a[i][j] * b[j];
        b[i] /= a[i][i];
    }
}

/* One ode23s step of size h from c->s.x; f0 = f(x) on entry, f_new = f(xn) on exit.
   *err is the error norm (negative if W = I - h d J is singular); *hjac = h*||J||_inf. */
static Status rosenbrock_step(Instance* c, double h, const double* f0, double* xn, double* f_new,
                              double* hjac, double* err) {
    const double d = 1.0 / (2.0 + sqrt(2.0)), e32 = 6.0 + sqrt(2.0);
    double jac[(NX + NY) * (NX + NU)], w[NX][NX], k1[NX], k2[NX], k3[NX], f1[NX], xs[NX], e[NX];
    double norm = 0;
    int piv[NX], i, j;
    if (jacobian(c, jac) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++) {
        double row = 0;
        for (j = 0; j < NX; j++) {
            const double jij = jac[j * (NX + NY) + i]; /* column-major */
            w[i][j] = (i == j) - h * d * jij;
            row += fabs(jij);
        }
        norm = fmax(norm, row);
    }
    *hjac = h * norm;
    if (!lu_factor(w, piv)) { *err = -1; return STATUS_OK; }
    memcpy(k1, f0, sizeof k1);
    lu_solve(w, piv, k1);
    for (i = 0; i < NX; i++) xs[i] = c->s.x[i] + 0.5 * h * k1[i];
    if (eval_ode(c, xs, f1) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++) k2[i] = f1[i] - k1[i];
    lu_solve(w, piv, k2);
    for (i = 0; i < NX; i++) { k2[i] += k1[i]; xn[i] = c->s.x[i] + h * k2[i]; }
    if (eval_ode(c, xn, f_new) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++) k3[i] = f_new[i] - e32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]);
    lu_solve(w, piv, k3);
    for (i = 0; i < NX; i++) e[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]);
    *err = error_norm(c, e, c->s.x, xn);
    return STATUS_OK;
}

/* Integrate c->s.x over [t, t + h_total] under the held inputs; a failure puts the
   instance in the error mode. */
static Status integrate(Instance* c, double h_total) {
    const double t_end = c->s.time + h_total;
    double k[7][NX], xn[NX];
    double h = c->s.h_last > 0 ? c->s.h_last : h_total;
    long steps = 0;

    if (eval_ode(c, c->s.x, k[0]) != STATUS_OK) return STATUS_ERROR;
    while (c->s.time < t_end) {
        double err, factor, measure;
        int last = 0;
        if (c->s.time + h >= t_end - 1e-12 * fabs(t_end)) { h = t_end - c->s.time; last = 1; }
        /* a tiny remainder (an importer's rounding of communication points) is one tiny step */
        if ((!last && h <= 1e-14 * (1 + fabs(c->s.time))) || ++steps > 1000000) {
            c->common.mode = MODE_ERROR;
            return core_error(c, "integrator step size underflow at t = %.17g s (h = %g s)", c->s.time, h);
        }
        if (c->s.stiff) {
            if (rosenbrock_step(c, h, k[0], xn, k[6], &measure, &err) != STATUS_OK) return STATUS_ERROR;
            if (err < 0) { h *= 0.25; continue; } /* W singular: retry smaller */
            factor = err == 0 ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -1.0 / 3.0)));
        } else {
            if (dp_step(c, h, k, xn, &measure, &err) != STATUS_OK) return STATUS_ERROR;
            factor = err == 0 ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -0.2)));
        }
        if (!isfinite(err)) {
            c->common.mode = MODE_ERROR;
            return core_error(c, "the state became non-finite at t = %.17g s", c->s.time);
        }
        if (err > 1.0) { h *= factor; continue; } /* rejected: retry smaller */
        c->s.time = last ? t_end : c->s.time + h;
        memcpy(c->s.x, xn, sizeof xn);
        memcpy(k[0], k[6], sizeof k[0]);
        /* switch methods on stiffness (counts carried in the FMU state) */
        if (!c->s.stiff) {
            if (measure > 3.25) {
                c->s.nonstiff_count = 0;
                if (++c->s.stiff_count >= 15) { c->s.stiff = 1; c->s.stiff_count = 0; }
            } else if (++c->s.nonstiff_count >= 6) {
                c->s.stiff_count = 0;
            }
        } else if (measure < 3.0) {
            if (++c->s.nonstiff_count >= 15) { c->s.stiff = 0; c->s.nonstiff_count = 0; }
        } else {
            c->s.nonstiff_count = 0;
        }
        /* remember the proposal for the next step; a step cut short to end on t_end (maybe
           tiny) proposes nothing, unless its error asks for a smaller step */
        if (!last) c->s.h_last = h * factor;
        else if (factor < 1 && h * factor < c->s.h_last) c->s.h_last = h * factor;
        h *= factor;
    }
    invalidate(c);
    return STATUS_OK;
}

/* ---- instance life -------------------------------------------------------------------- */

static void start_values(Instance* c) {
    memset(&c->s, 0, sizeof c->s);
    c->s.magic = STATE_MAGIC;
    memcpy(c->s.p, PARAM_DEFAULT, sizeof c->s.p);
    c->tolerance = DEFAULT_TOLERANCE;
    c->stop_time_defined = 0;
    c->stop_time = 0;
    c->common.mode = MODE_INSTANTIATED;
}

Instance* core_instantiate(Kind kind, const char* name, const char* token, int logging_on, Emit emit,
                           void* env, void (*callback)(void)) {
    Instance* c = core_new(sizeof(Instance), kind, name, token, INSTANTIATION_TOKEN, logging_on, emit, env,
                           callback);
    if (c == NULL) return NULL;
    start_values(c);
    if (initial_states(c) != STATUS_OK) { core_free(c); return NULL; }
    return c;
}

Status core_reset(Instance* c) {
    start_values(c);
    return initial_states(c);
}

/* ---- initialization ------------------------------------------------------------------- */

Status core_setup(Instance* c, int tolerance_defined, double tolerance, double start_time,
                  int stop_time_defined, double stop_time) {
    if (tolerance_defined && !(tolerance > 0 && tolerance < 1))
        return core_error(c, "tolerance = %g must be in (0, 1)", tolerance);
    if (!isfinite(start_time)) return core_error(c, "startTime = %g is not finite", start_time);
    if (stop_time_defined && !(isfinite(stop_time) && stop_time >= start_time))
        return core_error(c, "stopTime = %g must be finite and not before startTime = %g", stop_time, start_time);
    if (tolerance_defined) c->tolerance = tolerance;
    c->s.time = start_time;
    c->stop_time_defined = stop_time_defined;
    c->stop_time = stop_time;
    return STATUS_OK;
}

Status core_enter_initialization(Instance* c) {
    c->common.mode = MODE_INITIALIZATION;
    return initial_states(c);
}

Status core_exit_initialization(Instance* c) {
    int i;
    if (check_all_parameters(c, c->s.p) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NU; i++)
        if (!isfinite(c->s.u[i])) return core_error(c, "input %s is not finite", INPUT_NAMES[i]);
    if (initial_states(c) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++)
        if (!isfinite(c->s.x[i])) return core_error(c, "initial state %s is not finite", STATE_NAMES[i]);
    c->s.h_last = 0;
    c->s.stiff = c->s.stiff_count = c->s.nonstiff_count = 0;
    c->common.mode = c->common.kind == KIND_ME ? MODE_EVENT : MODE_STEP;
    return STATUS_OK;
}

Status core_terminate(Instance* c) {
    c->common.mode = MODE_TERMINATED;
    return STATUS_OK;
}

/* ---- value references ----------------------------------------------------------------- */

double core_time(const Instance* c) { return c->s.time; }

static Status get_one(Instance* c, ValueReference vr, double* value) {
    const double* v;
    if (vr == VR_TIME) { *value = c->s.time; return STATUS_OK; }
    if (vr >= VR_P0 && vr < VR_P0 + NP) { *value = c->s.p[vr - VR_P0]; return STATUS_OK; }
    if (vr >= VR_U0 && vr < VR_U0 + NU) { *value = c->s.u[vr - VR_U0]; return STATUS_OK; }
    if (vr >= VR_X0 && vr < VR_X0 + NX) { *value = c->s.x[vr - VR_X0]; return STATUS_OK; }
    if (vr >= VR_Y0 && vr < VR_Y0 + NY) {
        if ((v = outputs(c)) == NULL) return STATUS_ERROR;
        *value = v[vr - VR_Y0];
        return STATUS_OK;
    }
    if (vr >= VR_DX0 && vr < VR_DX0 + NX) {
        if ((v = derivatives(c)) == NULL) return STATUS_ERROR;
        *value = v[vr - VR_DX0];
        return STATUS_OK;
    }
    return core_error(c, "unknown value reference %u", (unsigned)vr);
}

static Status set_one(Instance* c, ValueReference vr, double value) {
    if (vr >= VR_U0 && vr < VR_U0 + NU) {
        if (!isfinite(value))
            return core_error(c, "input %s = %g is not finite at t = %g s", INPUT_NAMES[vr - VR_U0], value,
                              c->s.time);
        c->s.u[vr - VR_U0] = value;
        invalidate(c);
        return STATUS_OK;
    }
    if (vr >= VR_P0 && vr < VR_P0 + NP) {
        int i = (int)(vr - VR_P0);
        int initializing = c->common.mode == MODE_INSTANTIATED || c->common.mode == MODE_INITIALIZATION;
        if (!initializing) {
            if (PARAM_FIXED[i])
                return core_error(c, "parameter %s is fixed: it can only be set before initialization ends",
                                  PARAM_NAMES[i]);
            if (c->common.mode != MODE_EVENT && c->common.mode != MODE_STEP)
                return core_error(c, "tunable parameter %s can only be changed in event or step mode",
                                  PARAM_NAMES[i]);
            if (check_parameter(c, i, value) != STATUS_OK) return STATUS_ERROR;
        } else if (!isfinite(value)) {
            return core_error(c, "parameter %s = %g is not finite", PARAM_NAMES[i], value);
        }
        c->s.p[i] = value;
        invalidate(c);
        return STATUS_OK;
    }
    if (vr >= VR_X0 && vr < VR_X0 + NX)
        return core_error(c, "state %s is set through the continuous-state functions or the parameters %s",
                          STATE_NAMES[vr - VR_X0], "q1_0 q2_0 qd1_0 qd2_0");
    if (vr < VR_END) return core_error(c, "variable with value reference %u cannot be set", (unsigned)vr);
    return core_error(c, "unknown value reference %u", (unsigned)vr);
}

Status core_get_real(Instance* c, const ValueReference vr[], size_t nvr, double values[]) {
    size_t i;
    if (!core_array_ok(c, "get", "the value references", vr, nvr)
        || !core_array_ok(c, "get", "the values", values, nvr))
        return STATUS_ERROR;
    for (i = 0; i < nvr; i++)
        if (get_one(c, vr[i], &values[i]) != STATUS_OK) return STATUS_ERROR;
    return STATUS_OK;
}

Status core_set_real(Instance* c, const ValueReference vr[], size_t nvr, const double values[]) {
    size_t i;
    if (!core_array_ok(c, "set", "the value references", vr, nvr)
        || !core_array_ok(c, "set", "the values", values, nvr))
        return STATUS_ERROR;
    for (i = 0; i < nvr; i++)
        if (set_one(c, vr[i], values[i]) != STATUS_OK) return STATUS_ERROR;
    return STATUS_OK;
}

/* ---- Model Exchange ------------------------------------------------------------------- */

size_t core_state_count(void) { return NX; }

Status core_set_time(Instance* c, double time) {
    if (!isfinite(time)) return core_error(c, "time = %g is not finite", time);
    c->s.time = time;
    return STATUS_OK;
}

static Status check_nx(Instance* c, const char* function, const void* array, size_t nx) {
    if (!core_array_ok(c, function, "the state array", array, nx)) return STATUS_ERROR;
    if (nx != NX) return core_error(c, "%s: %zu states given, the model has %d", function, nx, NX);
    return STATUS_OK;
}

Status core_set_states(Instance* c, const double x[], size_t nx) {
    size_t i;
    if (check_nx(c, "set continuous states", x, nx) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++)
        if (!isfinite(x[i]))
            return core_error(c, "state %s = %g is not finite at t = %g s", STATE_NAMES[i], x[i], c->s.time);
    memcpy(c->s.x, x, sizeof c->s.x);
    invalidate(c);
    return STATUS_OK;
}

Status core_get_states(Instance* c, double x[], size_t nx) {
    if (check_nx(c, "get continuous states", x, nx) != STATUS_OK) return STATUS_ERROR;
    memcpy(x, c->s.x, sizeof c->s.x);
    return STATUS_OK;
}

Status core_get_derivatives(Instance* c, double xdot[], size_t nx) {
    const double* v;
    if (check_nx(c, "get derivatives", xdot, nx) != STATUS_OK) return STATUS_ERROR;
    if ((v = derivatives(c)) == NULL) return STATUS_ERROR;
    memcpy(xdot, v, sizeof c->xdot);
    return STATUS_OK;
}

Status core_get_nominals(Instance* c, double nominals[], size_t nx) {
    size_t i;
    if (check_nx(c, "get nominals of continuous states", nominals, nx) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < NX; i++) nominals[i] = 1.0;
    return STATUS_OK;
}

/* ---- Co-Simulation -------------------------------------------------------------------- */

Status core_do_step(Instance* c, double current_time, double step) {
    double t_end;
    if (core_check_step(c, c->s.time, c->stop_time_defined, c->stop_time, current_time, step, &t_end) != STATUS_OK)
        return STATUS_ERROR;
    c->s.time = current_time;
    return integrate(c, step);
}

/* ---- partial derivatives -------------------------------------------------------------- */

/* Row of d[xdot; y]/d[x; u] of an unknown, or -1. */
static int unknown_row(ValueReference vr) {
    if (vr >= VR_DX0 && vr < VR_DX0 + NX) return (int)(vr - VR_DX0);
    if (vr >= VR_Y0 && vr < VR_Y0 + NY) return NX + (int)(vr - VR_Y0);
    return -1;
}

/* Column of d[xdot; y]/d[x; u] of a known, or -1. */
static int known_col(ValueReference vr) {
    if (vr >= VR_X0 && vr < VR_X0 + NX) return (int)(vr - VR_X0);
    if (vr >= VR_U0 && vr < VR_U0 + NU) return NX + (int)(vr - VR_U0);
    return -1;
}

Status core_dependencies(Instance* c, ValueReference vr, ValueReference independents[], size_t capacity,
                         size_t* count) {
    int row = unknown_row(vr), col;
    size_t k = 0;
    if (row < 0) return core_error(c, "value reference %u is not a derivative or output", (unsigned)vr);
    for (col = 0; col < NX + NU; col++) {
        if (!JAC_PATTERN[row][col]) continue;
        if (k < capacity) independents[k] = col < NX ? VR_X0 + col : VR_U0 + (col - NX);
        k++;
    }
    *count = k;
    return STATUS_OK;
}

Status core_derivative_product(Instance* c, const ValueReference unknowns[], size_t n_unknowns,
                               const ValueReference knowns[], size_t n_knowns, const double seed[],
                               double sensitivity[], int adjoint) {
    const char* fn = adjoint ? "adjoint derivative" : "directional derivative";
    double jac[(NX + NY) * (NX + NU)];
    size_t i, j;
    if (!core_array_ok(c, fn, "the unknowns", unknowns, n_unknowns)
        || !core_array_ok(c, fn, "the knowns", knowns, n_knowns)
        || !core_array_ok(c, fn, "the seed", seed, adjoint ? n_unknowns : n_knowns)
        || !core_array_ok(c, fn, "the sensitivity", sensitivity, adjoint ? n_knowns : n_unknowns))
        return STATUS_ERROR;
    for (i = 0; i < n_unknowns; i++)
        if (unknown_row(unknowns[i]) < 0)
            return core_error(c, "%s: value reference %u is not a derivative or output", fn, (unsigned)unknowns[i]);
    for (j = 0; j < n_knowns; j++)
        if (known_col(knowns[j]) < 0)
            return core_error(c, "%s: value reference %u is not a state or input", fn, (unsigned)knowns[j]);
    if (jacobian(c, jac) != STATUS_OK) return STATUS_ERROR;
    for (i = 0; i < (size_t)((NX + NY) * (NX + NU)); i++)
        if (!isfinite(jac[i])) {
            char point[512];
            describe_point(c, point, sizeof point);
            return core_error(c, "%s: the Jacobian is not finite at t = %g s (%s)", fn, c->s.time, point);
        }
    if (!adjoint) {
        for (i = 0; i < n_unknowns; i++) {
            double acc = 0;
            for (j = 0; j < n_knowns; j++)
                acc += jac[known_col(knowns[j]) * (NX + NY) + unknown_row(unknowns[i])] * seed[j];
            sensitivity[i] = acc;
        }
    } else {
        for (j = 0; j < n_knowns; j++) {
            double acc = 0;
            for (i = 0; i < n_unknowns; i++)
                acc += jac[known_col(knowns[j]) * (NX + NY) + unknown_row(unknowns[i])] * seed[i];
            sensitivity[j] = acc;
        }
    }
    return STATUS_OK;
}

/* ---- FMU state ------------------------------------------------------------------------ */

/* A state the instance can take: this model's, every value finite, parameters in range. */
Status core_check_state(Instance* c, const void* state) {
    const State* s = (const State*)state;
    int i;
    if (s->magic != STATE_MAGIC) return core_error(c, "the FMU state is not one of this model's");
    if (!isfinite(s->time) || !isfinite(s->h_last) || s->h_last < 0 || (s->stiff != 0 && s->stiff != 1)
        || s->stiff_count < 0 || s->nonstiff_count < 0)
        return core_error(c, "the FMU state is corrupt (time, integrator fields)");
    for (i = 0; i < NX; i++)
        if (!isfinite(s->x[i])) return core_error(c, "the FMU state's %s = %g is not finite", STATE_NAMES[i], s->x[i]);
    for (i = 0; i < NU; i++)
        if (!isfinite(s->u[i])) return core_error(c, "the FMU state's %s = %g is not finite", INPUT_NAMES[i], s->u[i]);
    return check_all_parameters(c, s->p);
}

size_t core_state_size(void) { return sizeof(State); }
void* core_state(Instance* c) { return &c->s; }
void core_state_restored(Instance* c) { invalidate(c); }
