"""The plant's simulation contract, shared by every simulator: the inputs, the sampled
result (:class:`PlantResult`), the check of a command grid.

Input semantics, defined once for every path: the commands ``u[k]`` are held constant
over ``[t[k], t[k+1])`` (sample and hold, as a digital servo receives them); the hold
period is the spacing of ``t``. Results are sampled at ``t``: the state at ``t[k]`` and
the feedthrough outputs (``qdd``, ``tau``) evaluated with the command in force from
``t[k]`` on, ``u[k]`` (right limits).

Three simulators honour that contract exactly (the first two for the FMI 3.0 and the
FMI 2.0 archive alike, see :mod:`pycontrol.plant.fmi_versions`):

* ``simulate(..., interface="ModelExchange")`` (:mod:`pycontrol.plant.fmu_driver`): the
  FMU's Model Exchange interface driven by CVODE (BDF, the FMU's directional derivatives
  as Jacobian), restarted at every hold boundary with a stop time there, so no step
  crosses a command change. (fmpy's own ME loop does not: it lets CVODE run past the
  points where inputs change.)
* ``simulate(..., interface="CoSimulation")``: the FMU's own embedded integrator, one
  ``fmi3DoStep`` (``fmi2DoStep``) per hold period.
* :func:`~pycontrol.plant.reference.reference_simulate`: the same Modelica model in its
  CasADi form, CasADi's IDAS with piecewise-constant controls, tight tolerance; no FMU
  involved.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pycontrol.errors import PlantError
from pycontrol.plant.table import write_number_csv

INPUTS = ("u1", "u2")
#: the sampled signals, in the column order of a simulator's rows (see :func:`from_rows`)
SIGNALS = ("q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2", "x", "y")



@dataclass
class PlantResult:
    """Sampled response of the arm.

    Attributes
    ----------
    t : (N,) [s]
    u : (N, 2) [rad], the command held over ``[t[k], t[k+1])``
    q, qd, qdd : (N, 2) [rad], [rad/s], [rad/s^2]
    tau : (N, 2) [N.m], motor torque after saturation
    x, y : (N,) [m], end-effector position (eq. 7)
    source : which simulator produced it
    """

    t: np.ndarray
    u: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    y: np.ndarray
    source: str = ""
    params: dict[str, float] = field(default_factory=dict)

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) end-effector points [m]."""
        return np.column_stack([self.x, self.y])

    def select(self, index) -> "PlantResult":
        """The samples at ``index`` (an index array or slice) as a new result."""
        return PlantResult(t=self.t[index], u=self.u[index], q=self.q[index], qd=self.qd[index],
                           qdd=self.qdd[index], tau=self.tau[index], x=self.x[index], y=self.y[index],
                           source=self.source, params=self.params)

    def to_csv(self, path: str | Path) -> Path:
        """Write all signals, one row per sample, SI units in the header."""
        path = Path(path)
        cols = {"t[s]": self.t, "u1[rad]": self.u[:, 0], "u2[rad]": self.u[:, 1],
                "q1[rad]": self.q[:, 0], "q2[rad]": self.q[:, 1],
                "qd1[rad/s]": self.qd[:, 0], "qd2[rad/s]": self.qd[:, 1],
                "qdd1[rad/s2]": self.qdd[:, 0], "qdd2[rad/s2]": self.qdd[:, 1],
                "tau1[N.m]": self.tau[:, 0], "tau2[N.m]": self.tau[:, 1],
                "x[m]": self.x, "y[m]": self.y}
        return write_number_csv(path, cols)

    def plot(self, ax=None):
        """Joint angles and torques over time (on the two axes ``ax``, or a new figure made
        without pyplot); returns the matplotlib figure (:func:`pycontrol.plant.plots.plot_result`)."""
        from pycontrol.plant.plots import plot_result

        return plot_result(self, ax)


def check_grid(u, t) -> tuple[np.ndarray, np.ndarray]:
    """``u`` (N, 2) and ``t`` (N,) as float arrays, or a :class:`PlantError` naming what is wrong."""
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise PlantError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise PlantError("t must be finite and strictly increasing")
    if u.shape != (t.size, 2):
        raise PlantError(f"u must have shape ({t.size}, 2) to match t, got {u.shape}")
    return u, t


def from_rows(t, u, rows: np.ndarray, source: str, params) -> PlantResult:
    """A :class:`PlantResult` from a simulator's rows (N, len(SIGNALS)), one per sample."""
    rows = np.asarray(rows)
    return PlantResult(t=t, u=u, q=rows[:, 0:2], qd=rows[:, 2:4], qdd=rows[:, 4:6],
                       tau=rows[:, 6:8], x=rows[:, 8], y=rows[:, 9], source=source,
                       params=dict(params or {}))
