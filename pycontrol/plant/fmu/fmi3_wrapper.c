/*
 * FMI 3.0 wrapper (Model Exchange + Co-Simulation) around CasADi-generated model code.
 *
 * This file is hand-written and model-independent. The build (pycontrol/fmu/build.py)
 * generates, from the Modelica source through pymoca and CasADi:
 *   model_info.h       sizes, value references, parameter names/defaults/bounds
 *   model_functions.c  model_ode(x,u,p)->xdot, model_out(x,u,p)->y,
 *                      model_init(p)->x0, model_jac(x,u,p)->d[xdot;y]/d[x;u] (dense)
 *
 * Input semantics: the inputs u are held constant between the instants at which the
 * importer sets them (sample and hold). Co-Simulation integrates each step under the
 * held inputs with an embedded adaptive Dormand-Prince 5(4) method that switches to a
 * Rosenbrock method while the problem is stiff (see "embedded integrator" below); its
 * tolerance is the one given to fmi3EnterInitializationMode (else the default
 * experiment's).
 *
 * Bad input is refused with fmi3Error and a logged message naming the variable:
 * non-finite inputs, parameters or states; parameters outside their declared range
 * (checked when initialization ends and on every later change of a tunable one).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model_info.h"

/* CasADi-generated functions (casadi_real == double, casadi_int == long long int). */
typedef long long int casadi_int;
extern int model_ode(const double** arg, double** res, casadi_int* iw, double* w, int mem);
extern int model_out(const double** arg, double** res, casadi_int* iw, double* w, int mem);
extern int model_init(const double** arg, double** res, casadi_int* iw, double* w, int mem);
extern int model_jac(const double** arg, double** res, casadi_int* iw, double* w, int mem);

typedef enum {
    MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_EVENT, MODE_CONTINUOUS_TIME,
    MODE_STEP, MODE_TERMINATED
} Mode;

typedef enum { KIND_ME, KIND_CS } Kind;

/* Everything that makes up the FMU state; copied whole by Get/SetFMUState. */
typedef struct {
    double time;
    double x[NX];
    double u[NU];
    double p[NP];
    double h_last; /* last accepted internal step of the embedded integrator [s] */
    int stiff;     /* 1 while the embedded integrator uses its Rosenbrock method */
    int stiff_count, nonstiff_count;
} State;

typedef struct {
    Kind kind;
    Mode mode;
    char* name;
    int logging_on;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    State s;
    double tolerance;
    double y[NY];
    double xdot[NX];
    int y_valid, xdot_valid;
    /* CasADi work memory */
    const double* arg[SZ_ARG];
    double* res[SZ_RES];
    casadi_int iw[SZ_IW > 0 ? SZ_IW : 1];
    double w[SZ_W > 0 ? SZ_W : 1];
} Instance;

static void logf_(Instance* c, fmi3Status status, const char* category, const char* fmt, ...) {
    char buf[1024];
    va_list ap;
    if (c == NULL || c->log == NULL) return;
    /* errors and warnings are always reported; the rest only with logging on */
    if (status == fmi3OK && !c->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    c->log(c->env, status, category, buf);
}

#define ERROR(c, ...) (logf_((c), fmi3Error, "logStatusError", __VA_ARGS__), fmi3Error)

static void invalidate(Instance* c) { c->y_valid = 0; c->xdot_valid = 0; }

/* ---- model evaluation -------------------------------------------------------------- */

static void eval_ode(Instance* c, const double* x, double* xdot) {
    c->arg[0] = x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
    c->res[0] = xdot;
    model_ode(c->arg, c->res, c->iw, c->w, 0);
}

static const double* derivatives(Instance* c) {
    if (!c->xdot_valid) { eval_ode(c, c->s.x, c->xdot); c->xdot_valid = 1; }
    return c->xdot;
}

static const double* outputs(Instance* c) {
    if (!c->y_valid) {
        c->arg[0] = c->s.x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
        c->res[0] = c->y;
        model_out(c->arg, c->res, c->iw, c->w, 0);
        c->y_valid = 1;
    }
    return c->y;
}

static void initial_states(Instance* c) {
    c->arg[0] = c->s.p;
    c->res[0] = c->s.x;
    model_init(c->arg, c->res, c->iw, c->w, 0);
    invalidate(c);
}

/* Dense Jacobian d[xdot; y]/d[x; u], column-major, (NX+NY) x (NX+NU). */
static void jacobian(Instance* c, double* jac) {
    c->arg[0] = c->s.x; c->arg[1] = c->s.u; c->arg[2] = c->s.p;
    c->res[0] = jac;
    model_jac(c->arg, c->res, c->iw, c->w, 0);
}

/* ---- parameter checks --------------------------------------------------------------- */

static fmi3Status check_parameter(Instance* c, int i, double v) {
    if (!isfinite(v))
        return ERROR(c, "parameter %s = %g is not finite (%s)", PARAM_NAMES[i], v, PARAM_DESCRIPTIONS[i]);
    if (PARAM_POSITIVE[i] && !(v > 0))
        return ERROR(c, "parameter %s = %g must be > 0 (%s)", PARAM_NAMES[i], v, PARAM_DESCRIPTIONS[i]);
    if (v < PARAM_MIN[i])
        return ERROR(c, "parameter %s = %g is below its minimum %g (%s)", PARAM_NAMES[i], v,
                     PARAM_MIN[i], PARAM_DESCRIPTIONS[i]);
    return fmi3OK;
}

static fmi3Status check_all_parameters(Instance* c) {
    fmi3Status status = fmi3OK;
    int i;
    for (i = 0; i < NP; i++)
        if (check_parameter(c, i, c->s.p[i]) != fmi3OK) status = fmi3Error;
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
   Returns the error norm; *hlamb is the stiffness estimate h*|k7 - k6| / |xn - x6|. */
static double dp_step(Instance* c, double h, double k[7][NX], double* xn, double* hlamb) {
    double xs[NX], x6[NX], e[NX], num = 0, den = 0;
    int i, j, st;
    for (st = 1; st < 7; st++) {
        for (i = 0; i < NX; i++) {
            double acc = c->s.x[i];
            for (j = 0; j < st; j++) acc += h * DP_A[st][j] * k[j][i];
            xs[i] = acc;
        }
        if (st == 5) memcpy(x6, xs, sizeof x6);
        eval_ode(c, xs, k[st]);
    }
    memcpy(xn, xs, sizeof xs); /* stage 7 point is the 5th-order solution (FSAL) */
    for (i = 0; i < NX; i++) {
        e[i] = 0;
        for (st = 0; st < 7; st++) e[i] += h * DP_E[st] * k[st][i];
        num += (k[6][i] - k[5][i]) * (k[6][i] - k[5][i]);
        den += (xn[i] - x6[i]) * (xn[i] - x6[i]);
    }
    *hlamb = den > 0 ? h * sqrt(num / den) : 0;
    return error_norm(c, e, c->s.x, xn);
}

/* LU factorization with partial pivoting of the NX x NX row-major matrix a; 0 if singular. */
static int lu_factor(double a[NX][NX], int piv[NX]) {
    int i, j, k;
    for (k = 0; k < NX; k++) {
        int p = k;
        for (i = k + 1; i < NX; i++) if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0) return 0;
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
   Returns the error norm (negative if W = I - h d J is singular); *hjac = h*||J||_inf. */
static double rosenbrock_step(Instance* c, double h, const double* f0, double* xn, double* f_new, double* hjac) {
    const double d = 1.0 / (2.0 + sqrt(2.0)), e32 = 6.0 + sqrt(2.0);
    double jac[(NX + NY) * (NX + NU)], w[NX][NX], k1[NX], k2[NX], k3[NX], f1[NX], xs[NX], e[NX];
    double norm = 0;
    int piv[NX], i, j;
    jacobian(c, jac);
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
    if (!lu_factor(w, piv)) return -1;
    memcpy(k1, f0, sizeof k1);
    lu_solve(w, piv, k1);
    for (i = 0; i < NX; i++) xs[i] = c->s.x[i] + 0.5 * h * k1[i];
    eval_ode(c, xs, f1);
    for (i = 0; i < NX; i++) k2[i] = f1[i] - k1[i];
    lu_solve(w, piv, k2);
    for (i = 0; i < NX; i++) { k2[i] += k1[i]; xn[i] = c->s.x[i] + h * k2[i]; }
    eval_ode(c, xn, f_new);
    for (i = 0; i < NX; i++) k3[i] = f_new[i] - e32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]);
    lu_solve(w, piv, k3);
    for (i = 0; i < NX; i++) e[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]);
    return error_norm(c, e, c->s.x, xn);
}

/* Integrate c->s.x over [t, t + h_total] under the held inputs. Returns fmi3OK or fmi3Error. */
static fmi3Status integrate(Instance* c, double h_total) {
    const double t_end = c->s.time + h_total;
    double k[7][NX], xn[NX];
    double h = c->s.h_last > 0 ? c->s.h_last : h_total;
    long steps = 0;

    eval_ode(c, c->s.x, k[0]);
    while (c->s.time < t_end) {
        double err, factor, measure;
        int last = 0;
        if (c->s.time + h >= t_end - 1e-12 * fabs(t_end)) { h = t_end - c->s.time; last = 1; }
        /* a tiny remainder (an importer's rounding of communication points) is one tiny step */
        if ((!last && h <= 1e-14 * (1 + fabs(c->s.time))) || ++steps > 1000000)
            return ERROR(c, "integrator step size underflow at t = %.17g s (h = %g s)", c->s.time, h);
        if (c->s.stiff) {
            err = rosenbrock_step(c, h, k[0], xn, k[6], &measure);
            if (err < 0) { h *= 0.25; continue; } /* W singular: retry smaller */
            factor = err == 0 ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -1.0 / 3.0)));
        } else {
            err = dp_step(c, h, k, xn, &measure);
            factor = err == 0 ? 5.0 : fmin(5.0, fmax(0.2, 0.9 * pow(err, -0.2)));
        }
        if (!isfinite(err))
            return ERROR(c, "the state became non-finite at t = %.17g s", c->s.time);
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
    return fmi3OK;
}

/* ---- value references -------------------------------------------------------------- */

static fmi3Status get_real(Instance* c, fmi3ValueReference vr, double* value) {
    if (vr == VR_TIME) { *value = c->s.time; return fmi3OK; }
    if (vr >= VR_P0 && vr < VR_P0 + NP) { *value = c->s.p[vr - VR_P0]; return fmi3OK; }
    if (vr >= VR_U0 && vr < VR_U0 + NU) { *value = c->s.u[vr - VR_U0]; return fmi3OK; }
    if (vr >= VR_Y0 && vr < VR_Y0 + NY) { *value = outputs(c)[vr - VR_Y0]; return fmi3OK; }
    if (vr >= VR_X0 && vr < VR_X0 + NX) { *value = c->s.x[vr - VR_X0]; return fmi3OK; }
    if (vr >= VR_DX0 && vr < VR_DX0 + NX) { *value = derivatives(c)[vr - VR_DX0]; return fmi3OK; }
    return ERROR(c, "unknown value reference %u", (unsigned)vr);
}

static fmi3Status set_real(Instance* c, fmi3ValueReference vr, double value) {
    if (vr >= VR_U0 && vr < VR_U0 + NU) {
        if (!isfinite(value))
            return ERROR(c, "input %s = %g is not finite at t = %g s", INPUT_NAMES[vr - VR_U0], value, c->s.time);
        c->s.u[vr - VR_U0] = value;
        invalidate(c);
        return fmi3OK;
    }
    if (vr >= VR_P0 && vr < VR_P0 + NP) {
        int i = (int)(vr - VR_P0);
        int initializing = c->mode == MODE_INSTANTIATED || c->mode == MODE_INITIALIZATION;
        if (!initializing) {
            if (PARAM_FIXED[i])
                return ERROR(c, "parameter %s is fixed: it can only be set before initialization ends", PARAM_NAMES[i]);
            if (c->mode != MODE_EVENT && c->mode != MODE_STEP)
                return ERROR(c, "tunable parameter %s can only be changed in event or step mode", PARAM_NAMES[i]);
            if (check_parameter(c, i, value) != fmi3OK) return fmi3Error;
        } else if (!isfinite(value)) {
            return ERROR(c, "parameter %s = %g is not finite", PARAM_NAMES[i], value);
        }
        c->s.p[i] = value;
        invalidate(c);
        return fmi3OK;
    }
    if (vr >= VR_X0 && vr < VR_X0 + NX)
        return ERROR(c, "state %s is set through fmi3SetContinuousStates or the parameters %s",
                     STATE_NAMES[vr - VR_X0], "q1_0 q2_0 qd1_0 qd2_0");
    if (vr < VR_END) return ERROR(c, "variable with value reference %u cannot be set", (unsigned)vr);
    return ERROR(c, "unknown value reference %u", (unsigned)vr);
}

/* ---- common functions ---------------------------------------------------------------- */

const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories; (void)categories;
    ((Instance*)instance)->logging_on = loggingOn;
    return fmi3OK;
}

static Instance* instantiate(Kind kind, fmi3String instanceName, fmi3String token,
                             fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                             fmi3LogMessageCallback log) {
    Instance* c;
    if (token == NULL || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        if (log) log(env, fmi3Error, "logStatusError",
                     "instantiation token does not match this binary (" INSTANTIATION_TOKEN ")");
        return NULL;
    }
    c = (Instance*)calloc(1, sizeof(Instance));
    if (c == NULL) return NULL;
    c->name = (char*)malloc(strlen(instanceName ? instanceName : "") + 1);
    if (c->name == NULL) { free(c); return NULL; }
    strcpy(c->name, instanceName ? instanceName : "");
    c->kind = kind;
    c->mode = MODE_INSTANTIATED;
    c->logging_on = loggingOn;
    c->env = env;
    c->log = log;
    c->tolerance = DEFAULT_TOLERANCE;
    memcpy(c->s.p, PARAM_DEFAULT, sizeof c->s.p);
    initial_states(c);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath; (void)visible;
    return instantiate(KIND_ME, instanceName, instantiationToken, loggingOn, env, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage) logMessage(env, fmi3Error, "logStatusError",
                                   "event mode is not supported in Co-Simulation (the model has no events)");
        return NULL;
    }
    return instantiate(KIND_CS, instanceName, instantiationToken, loggingOn, env, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", "scheduled execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    if (c == NULL) return;
    free(c->name);
    free(c);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    Instance* c = (Instance*)instance;
    (void)stopTimeDefined; (void)stopTime;
    if (c->mode != MODE_INSTANTIATED) return ERROR(c, "fmi3EnterInitializationMode called twice");
    if (toleranceDefined) {
        if (!(tolerance > 0 && tolerance < 1))
            return ERROR(c, "tolerance = %g must be in (0, 1)", tolerance);
        c->tolerance = tolerance;
    }
    if (!isfinite(startTime)) return ERROR(c, "startTime = %g is not finite", startTime);
    c->s.time = startTime;
    c->mode = MODE_INITIALIZATION;
    initial_states(c);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    int i;
    if (c->mode != MODE_INITIALIZATION) return ERROR(c, "fmi3ExitInitializationMode outside initialization mode");
    if (check_all_parameters(c) != fmi3OK) return fmi3Error;
    for (i = 0; i < NU; i++)
        if (!isfinite(c->s.u[i])) return ERROR(c, "input %s is not finite", INPUT_NAMES[i]);
    initial_states(c);
    for (i = 0; i < NX; i++)
        if (!isfinite(c->s.x[i])) return ERROR(c, "initial state %s is not finite", STATE_NAMES[i]);
    c->s.h_last = 0;
    c->s.stiff = c->s.stiff_count = c->s.nonstiff_count = 0;
    c->mode = c->kind == KIND_ME ? MODE_EVENT : MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    if (c->kind != KIND_ME) return ERROR(c, "fmi3EnterEventMode: event mode is not used in Co-Simulation");
    c->mode = MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) { ((Instance*)instance)->mode = MODE_TERMINATED; return fmi3OK; }

fmi3Status fmi3Reset(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    memset(&c->s, 0, sizeof c->s);
    memcpy(c->s.p, PARAM_DEFAULT, sizeof c->s.p);
    c->tolerance = DEFAULT_TOLERANCE;
    c->mode = MODE_INSTANTIATED;
    initial_states(c);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Instance* c = (Instance*)instance;
    size_t i;
    if (nvr != nValues) return ERROR(c, "fmi3GetFloat64: %zu value references but %zu values", nvr, nValues);
    for (i = 0; i < nvr; i++)
        if (get_real(c, vr[i], &values[i]) != fmi3OK) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Instance* c = (Instance*)instance;
    size_t i;
    if (nvr != nValues) return ERROR(c, "fmi3SetFloat64: %zu value references but %zu values", nvr, nValues);
    for (i = 0; i < nvr; i++)
        if (set_real(c, vr[i], values[i]) != fmi3OK) return fmi3Error;
    return fmi3OK;
}

/* The model has Float64 variables only: any other type's access names a bad reference. */
#define NO_VARIABLES_OF_TYPE(fun, T)                                                           \
    fmi3Status fun(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, T values[], \
                   size_t nValues) {                                                           \
        (void)values; (void)nValues;                                                           \
        if (nvr == 0) return fmi3OK;                                                           \
        return ERROR((Instance*)instance, #fun ": no variable of this type (value reference %u)", \
                     (unsigned)vr[0]);                                                         \
    }
NO_VARIABLES_OF_TYPE(fmi3GetFloat32, fmi3Float32)
NO_VARIABLES_OF_TYPE(fmi3GetInt8, fmi3Int8)
NO_VARIABLES_OF_TYPE(fmi3GetUInt8, fmi3UInt8)
NO_VARIABLES_OF_TYPE(fmi3GetInt16, fmi3Int16)
NO_VARIABLES_OF_TYPE(fmi3GetUInt16, fmi3UInt16)
NO_VARIABLES_OF_TYPE(fmi3GetInt32, fmi3Int32)
NO_VARIABLES_OF_TYPE(fmi3GetUInt32, fmi3UInt32)
NO_VARIABLES_OF_TYPE(fmi3GetInt64, fmi3Int64)
NO_VARIABLES_OF_TYPE(fmi3GetUInt64, fmi3UInt64)
NO_VARIABLES_OF_TYPE(fmi3GetBoolean, fmi3Boolean)
NO_VARIABLES_OF_TYPE(fmi3GetString, fmi3String)
NO_VARIABLES_OF_TYPE(fmi3SetFloat32, const fmi3Float32)
NO_VARIABLES_OF_TYPE(fmi3SetInt8, const fmi3Int8)
NO_VARIABLES_OF_TYPE(fmi3SetUInt8, const fmi3UInt8)
NO_VARIABLES_OF_TYPE(fmi3SetInt16, const fmi3Int16)
NO_VARIABLES_OF_TYPE(fmi3SetUInt16, const fmi3UInt16)
NO_VARIABLES_OF_TYPE(fmi3SetInt32, const fmi3Int32)
NO_VARIABLES_OF_TYPE(fmi3SetUInt32, const fmi3UInt32)
NO_VARIABLES_OF_TYPE(fmi3SetInt64, const fmi3Int64)
NO_VARIABLES_OF_TYPE(fmi3SetUInt64, const fmi3UInt64)
NO_VARIABLES_OF_TYPE(fmi3SetBoolean, const fmi3Boolean)
NO_VARIABLES_OF_TYPE(fmi3SetString, const fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    return fmi3GetUInt8(instance, vr, nvr, (fmi3UInt8*)values, nValues);
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    return fmi3SetUInt8(instance, vr, nvr, (const fmi3UInt8*)values, nValues);
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    return fmi3GetBoolean(instance, vr, nvr, values, nvr);
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    return fmi3SetBoolean(instance, vr, nvr, values, nvr);
}

/* ---- dependencies and derivatives ---------------------------------------------------- */

static int unknown_row(fmi3ValueReference vr) {
    if (vr >= VR_DX0 && vr < VR_DX0 + NX) return (int)(vr - VR_DX0);
    if (vr >= VR_Y0 && vr < VR_Y0 + NY) return NX + (int)(vr - VR_Y0);
    return -1;
}
static int known_col(fmi3ValueReference vr) {
    if (vr >= VR_X0 && vr < VR_X0 + NX) return (int)(vr - VR_X0);
    if (vr >= VR_U0 && vr < VR_U0 + NU) return NX + (int)(vr - VR_U0);
    return -1;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t* n) {
    int row = unknown_row(vr), col;
    if (row < 0) return ERROR((Instance*)instance, "value reference %u is not a derivative or output", (unsigned)vr);
    *n = 0;
    for (col = 0; col < NX + NU; col++) *n += JAC_PATTERN[row][col];
    return fmi3OK;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    int row = unknown_row(dependent), col;
    size_t k = 0;
    if (row < 0) return ERROR((Instance*)instance, "value reference %u is not a derivative or output", (unsigned)dependent);
    for (col = 0; col < NX + NU && k < nDependencies; col++) {
        if (!JAC_PATTERN[row][col]) continue;
        elementIndicesOfDependent[k] = 0;
        independents[k] = col < NX ? VR_X0 + col : VR_U0 + (col - NX);
        elementIndicesOfIndependents[k] = 0;
        dependencyKinds[k] = fmi3Dependent;
        k++;
    }
    return fmi3OK;
}

static fmi3Status derivative_product(Instance* c, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                     const fmi3ValueReference knowns[], size_t nKnowns,
                                     const fmi3Float64 seed[], fmi3Float64 sensitivity[], int adjoint) {
    double jac[(NX + NY) * (NX + NU)];
    size_t i, j;
    for (i = 0; i < nUnknowns; i++)
        if (unknown_row(unknowns[i]) < 0)
            return ERROR(c, "value reference %u is not a derivative or output", (unsigned)unknowns[i]);
    for (j = 0; j < nKnowns; j++)
        if (known_col(knowns[j]) < 0)
            return ERROR(c, "value reference %u is not a state or input", (unsigned)knowns[j]);
    jacobian(c, jac);
    if (!adjoint) {
        for (i = 0; i < nUnknowns; i++) {
            double acc = 0;
            for (j = 0; j < nKnowns; j++)
                acc += jac[known_col(knowns[j]) * (NX + NY) + unknown_row(unknowns[i])] * seed[j];
            sensitivity[i] = acc;
        }
    } else {
        for (j = 0; j < nKnowns; j++) {
            double acc = 0;
            for (i = 0; i < nUnknowns; i++)
                acc += jac[known_col(knowns[j]) * (NX + NY) + unknown_row(unknowns[i])] * seed[i];
            sensitivity[j] = acc;
        }
    }
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity) {
    Instance* c = (Instance*)instance;
    if (nSeed != nKnowns || nSensitivity != nUnknowns)
        return ERROR(c, "fmi3GetDirectionalDerivative: sizes do not match");
    return derivative_product(c, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, 0);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                    const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                    size_t nSensitivity) {
    Instance* c = (Instance*)instance;
    if (nSeed != nUnknowns || nSensitivity != nKnowns)
        return ERROR(c, "fmi3GetAdjointDerivative: sizes do not match");
    return derivative_product(c, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity, 1);
}

/* ---- FMU state ---------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    Instance* c = (Instance*)instance;
    State* s = *FMUState ? (State*)*FMUState : (State*)malloc(sizeof(State));
    if (s == NULL) return ERROR(c, "out of memory");
    *s = c->s;
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    Instance* c = (Instance*)instance;
    if (FMUState == NULL) return ERROR(c, "fmi3SetFMUState: null state");
    c->s = *(State*)FMUState;
    invalidate(c);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)instance;
    if (FMUState) { free(*FMUState); *FMUState = NULL; }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size) {
    (void)instance; (void)FMUState;
    *size = sizeof(State);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    if (size != sizeof(State)) return ERROR((Instance*)instance, "serialized state has %zu bytes, not %zu", size, sizeof(State));
    memcpy(serializedState, FMUState, sizeof(State));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState* FMUState) {
    Instance* c = (Instance*)instance;
    if (size != sizeof(State)) return ERROR(c, "serialized state has %zu bytes, not %zu", size, sizeof(State));
    if (*FMUState == NULL) *FMUState = malloc(sizeof(State));
    if (*FMUState == NULL) return ERROR(c, "out of memory");
    memcpy(*FMUState, serializedState, sizeof(State));
    return fmi3OK;
}

/* ---- clocks and discrete states: the model has none ----------------------------------- */

#define NO_CLOCKS(c) ERROR((Instance*)(c), "the model has no clocks")
fmi3Status fmi3EnterConfigurationMode(fmi3Instance i) { return ERROR((Instance*)i, "the model has no structural parameters"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance i) { return ERROR((Instance*)i, "the model has no structural parameters"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance i, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)v; (void)q; return NO_CLOCKS(i); }
fmi3Status fmi3GetIntervalFraction(fmi3Instance i, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[], fmi3IntervalQualifier q[]) { (void)vr; (void)n; (void)c; (void)r; (void)q; return NO_CLOCKS(i); }
fmi3Status fmi3GetShiftDecimal(fmi3Instance i, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) { (void)vr; (void)n; (void)s; return NO_CLOCKS(i); }
fmi3Status fmi3GetShiftFraction(fmi3Instance i, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[], fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; return NO_CLOCKS(i); }
fmi3Status fmi3SetIntervalDecimal(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[]) { (void)vr; (void)n; (void)v; return NO_CLOCKS(i); }
fmi3Status fmi3SetIntervalFraction(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; return NO_CLOCKS(i); }
fmi3Status fmi3SetShiftDecimal(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) { (void)vr; (void)n; (void)s; return NO_CLOCKS(i); }
fmi3Status fmi3SetShiftFraction(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[], const fmi3UInt64 r[]) { (void)vr; (void)n; (void)c; (void)r; return NO_CLOCKS(i); }
fmi3Status fmi3ActivateModelPartition(fmi3Instance i, fmi3ValueReference vr, fmi3Float64 t) { (void)vr; (void)t; return NO_CLOCKS(i); }

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { (void)instance; return fmi3OK; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate,
                                    fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged,
                                    fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined,
                                    fmi3Float64* nextEventTime) {
    (void)instance;
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0;
    return fmi3OK;
}

/* ---- Model Exchange ------------------------------------------------------------------- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    if (c->kind != KIND_ME) return ERROR(c, "fmi3EnterContinuousTimeMode is for Model Exchange");
    c->mode = MODE_CONTINUOUS_TIME;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    (void)instance; (void)noSetFMUStatePriorToCurrentPoint;
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    Instance* c = (Instance*)instance;
    if (!isfinite(time)) return ERROR(c, "fmi3SetTime: time = %g is not finite", time);
    c->s.time = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    Instance* c = (Instance*)instance;
    size_t i;
    if (nx != NX) return ERROR(c, "fmi3SetContinuousStates: %zu states given, the model has %d", nx, NX);
    for (i = 0; i < NX; i++)
        if (!isfinite(x[i])) return ERROR(c, "state %s = %g is not finite at t = %g s", STATE_NAMES[i], x[i], c->s.time);
    memcpy(c->s.x, x, sizeof c->s.x);
    invalidate(c);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivs[], size_t nx) {
    Instance* c = (Instance*)instance;
    if (nx != NX) return ERROR(c, "fmi3GetContinuousStateDerivatives: %zu states asked, the model has %d", nx, NX);
    memcpy(derivs, derivatives(c), sizeof c->xdot);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t ni) {
    (void)eventIndicators;
    if (ni != 0) return ERROR((Instance*)instance, "the model has no event indicators");
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    Instance* c = (Instance*)instance;
    if (nx != NX) return ERROR(c, "fmi3GetContinuousStates: %zu states asked, the model has %d", nx, NX);
    memcpy(x, c->s.x, sizeof c->s.x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    Instance* c = (Instance*)instance;
    size_t i;
    if (nx != NX) return ERROR(c, "fmi3GetNominalsOfContinuousStates: %zu states asked, the model has %d", nx, NX);
    for (i = 0; i < NX; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* n) { (void)instance; *n = 0; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* n) { (void)instance; *n = NX; return fmi3OK; }

/* ---- Co-Simulation -------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    Instance* c = (Instance*)instance;
    if (c->kind != KIND_CS) return ERROR(c, "fmi3EnterStepMode is for Co-Simulation");
    c->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)orders; (void)values; (void)nValues;
    if (nvr == 0) return fmi3OK;
    return ERROR((Instance*)instance, "output derivatives are not provided (maxOutputDerivativeOrder = 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation,
                      fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime) {
    Instance* c = (Instance*)instance;
    fmi3Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = c->s.time;
    if (c->mode != MODE_STEP) return ERROR(c, "fmi3DoStep outside step mode");
    if (!(communicationStepSize > 0) || !isfinite(communicationStepSize))
        return ERROR(c, "fmi3DoStep: communicationStepSize = %g must be > 0", communicationStepSize);
    if (fabs(currentCommunicationPoint - c->s.time) > 1e-9 * (1 + fabs(c->s.time)))
        return ERROR(c, "fmi3DoStep: currentCommunicationPoint = %.17g s but the FMU is at %.17g s",
                     currentCommunicationPoint, c->s.time);
    c->s.time = currentCommunicationPoint;
    status = integrate(c, communicationStepSize);
    *lastSuccessfulTime = c->s.time;
    if (status != fmi3OK) *terminateSimulation = fmi3True;
    return status;
}
