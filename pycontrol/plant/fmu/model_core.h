/*
 * The plant's core (model_core.c) behind the FMI 2.0 and FMI 3.0 front ends
 * (fmi2_wrapper.c, fmi3_wrapper.c), through the interface of fmu_core.h: the instance and
 * its FMU state, the evaluation of the CasADi-generated functions (every status code
 * checked), parameter and value checks, the embedded Dormand-Prince/Rosenbrock integrator
 * of Co-Simulation under held inputs. The front ends translate their version's types and
 * calls to it; fmu_common.c holds logging and the state machine's checks.
 *
 * The build (pycontrol/plant/fmu/build.py) generates, from the Modelica source:
 *   model_info.h       sizes, value references, names, parameter defaults and bounds
 *   model_functions.c  model_ode(x,u,p)->xdot, model_out(x,u,p)->y,
 *                      model_init(p)->x0, model_jac(x,u,p)->d[xdot;y]/d[x;u] (dense)
 */
#ifndef MODEL_CORE_H
#define MODEL_CORE_H

#include "fmu_core.h"
#include "model_info.h"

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

struct Instance {
    Common common;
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

#endif
