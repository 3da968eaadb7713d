"""Replay a co-simulation master's stepping through pycontrol's FMU session, for the tests
that compare third-party masters (fmi-sim, fmpy's SSP runner, libcosim) with the plant.

Masters differ from ``pycontrol.plant.simulate`` in two ways only: which command the plant
holds over each step (their hold rule) and the communication points' rounding (their
clock). Replaying their clock with their hold rule through the same FMU must reproduce
them to rounding; the hold rule alone, on pycontrol's grid, shows what the clock costs.
"""

import numpy as np


def replay(fmu, u, times, step: float, params) -> np.ndarray:
    """q (N, 2) from the FMU's Co-Simulation stepped as a master steps it: ``u[k]`` set,
    then ``doStep(times[k], step)``; ``q[k]`` is read before that step (at ``times[k]``).

    Parameters
    ----------
    fmu : an open ``pycontrol.plant.Fmu`` (either FMI version).
    u : (N, 2) [rad], the command the master holds over step k.
    times : (N,) [s], the master's communication points as it passes them to the FMU.
    step : [s], the constant step size the master passes.
    params : FMU parameter overrides.
    """
    q = np.empty((len(times), 2))
    with fmu.instance("CoSimulation", params, start_time=times[0], u0=u[0]) as s:
        for k in range(len(times)):
            s.set(["u1", "u2"], u[k])
            q[k] = s.get(["q1", "q2"])
            if k + 1 < len(times):
                s.fmu.doStep(times[k], step)
    return q
