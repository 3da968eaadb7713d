"""The one function that drives a feedforward controller on the plant FMU.

:func:`drive` turns a controller's command into held samples
(:meth:`pycontrol.control.controllers.Controller.command`) and simulates the plant under
them, the plant starting on the trajectory: ``q(0) = q_d(0)``, ``qd(0) = qd_d(0)``
through the FMU parameters ``q1_0 q2_0 qd1_0 qd2_0``, the same for every controller. The
scenario runner, teaching on the plant (:mod:`pycontrol.control.teaching`) and the checks
of realizable trajectories on the plant all use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pycontrol.control.controllers import DEFAULT_DT, DEFAULT_HOLD, Command, Controller, ControllerError

INITIAL_STATE = ("q1_0", "q2_0", "qd1_0", "qd2_0")


@dataclass
class Run:
    """A controller driven through the plant.

    Attributes
    ----------
    command : the held commands, ``u[k]`` over ``[t_k, t_k + dt)`` (past the motion's end,
        for ``settle``, the last command goes on).
    desired : the trajectory sampled at the hold instants (``t, q, qd, qdd, p``).
    result : the plant's response at the hold instants (:class:`pycontrol.plant.PlantResult`).
    fine : the plant sampled ``substeps`` times per hold (``t_k + i dt / substeps``), or
        None when ``substeps == 1``.
    substeps : samples per hold in ``fine``.
    params : the FMU parameters used (plant case plus initial state).
    """

    command: Command
    desired: object
    result: object
    fine: object
    substeps: int
    params: dict

    @property
    def midpoints(self):
        """The plant at the middle of every hold (``t_k + dt/2``, under ``u[k]``); needs an
        even ``substeps``."""
        if self.fine is None or self.substeps % 2:
            raise ControllerError(f"midpoints need an even number of substeps, this run has {self.substeps}")
        return self.fine.select(slice(self.substeps // 2, None, self.substeps))


def torque_limits(fmu, params: dict | None = None) -> np.ndarray:
    """The plant's torque limits (2,) [N.m]: the FMU's defaults unless ``params`` sets them."""
    params = params or {}
    return np.array([float(params.get(k, fmu.parameters[k])) for k in ("tau_max1", "tau_max2")])


def drive(controller: Controller, trajectory, *, params: dict | None = None, dt: float = DEFAULT_DT,
          hold: str = DEFAULT_HOLD, fmu=None, interface: str = "CoSimulation", substeps: int = 1,
          settle: float = 0.0, engine: str = "c") -> Run:
    """Command the plant FMU with ``controller`` along ``trajectory``.

    Parameters
    ----------
    controller : any :class:`~pycontrol.control.controllers.Controller`.
    trajectory : the objective trajectory (see :meth:`Controller.command`).
    params : FMU parameters of the actual plant (friction, masses, ...); the initial state
        is set from the trajectory (:attr:`pycontrol.motion.trajectory.Trajectory.initial_state`)
        and must not be given.
    dt, hold : hold period [s] and hold rule, see :meth:`Controller.command`.
    fmu : an open :class:`pycontrol.plant.Fmu` or a path (default FMU).
    interface : FMU interface, Co-Simulation by default (same accuracy, ~15x faster).
    substeps : also sample the plant ``substeps`` times inside every hold (each command held
        over as many sub-steps, which changes nothing in the motion): the teaching patterns
        are taken at the midpoints (``substeps=2``), the torque checks of realizable
        trajectories look inside the holds.
    settle : go on holding the last command this long past the motion's end [s].
    engine : the loop over the holds, ``"c"`` (compiled) or ``"fmpy"`` (the Python loop, the
        reference): the same results to the bit (see [`fmu_driver`][pycontrol.plant.fmu_driver]).
    """
    from pycontrol import plant

    params = dict(params or {})
    given = sorted(set(params) & set(INITIAL_STATE))
    if given:
        raise ControllerError(f"params must not set the initial state {given}: drive() starts on the trajectory")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise ControllerError(f"substeps = {substeps!r}: must be an integer >= 1")
    if not (math.isfinite(settle) and settle >= 0):
        raise ControllerError(f"settle = {settle!r}: must be a finite number >= 0 [s]")
    command = controller.command(trajectory, dt=dt, hold=hold)
    extra = math.ceil(settle / dt - 1e-9)
    if extra:
        t_hold = np.concatenate([command.t, command.t[-1] + dt * np.arange(1, extra + 1)])
        command = Command(t=t_hold, u=np.vstack([command.u, np.repeat(command.u[-1:], extra, axis=0)]),
                          controller=command.controller, hold=command.hold)
    full = {**params, **trajectory.initial_state}
    if substeps == 1:
        result, fine = plant.simulate(command.u, t=command.t, params=full, interface=interface, fmu=fmu,
                                      engine=engine), None
    else:
        t_fine = (command.t[:, None] + dt * np.arange(substeps)[None] / substeps).ravel()[:1 - substeps]
        fine = plant.simulate(np.repeat(command.u, substeps, axis=0)[:1 - substeps], t=t_fine, params=full,
                              interface=interface, fmu=fmu, engine=engine)
        result = fine.select(slice(0, None, substeps))
    return Run(command=command, desired=trajectory(command.t, order=2), result=result, fine=fine,
               substeps=substeps, params=full)
