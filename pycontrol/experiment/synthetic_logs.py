"""Logs like a real arm's, made from the plant FMU: what the identification from logs is
tested and benchmarked on when no arm is at hand.

The arm is driven by the nominal inverse along each motion (the plant FMU with the given
parameters, its torque limits included), and its angles are written as an encoder gives
them: rounded to the encoder's step, plus white noise. The commands are written as they
were held. No velocity, acceleration or torque column is written: a real arm's log often
has none, and output error needs none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pycontrol.learning.logs import DEFAULT_COLUMNS
from pycontrol.model.dynamics import NominalModel

#: The columns written, in the logs' default convention (docs/logs.md).
HEADER = ",".join(DEFAULT_COLUMNS[role] for role in ("t", "u1", "u2", "q1", "q2"))


def simulated_logs(folder: str | Path, motions: list, *, model: NominalModel, plant: dict[str, float], fmu,
                   noise: float, encoder: float = 1e-6, seed: int = 0, shift: int = 0,
                   header: str = HEADER, stem: str = "log") -> list[Path]:
    """Drive the plant FMU along ``motions`` and write one log per motion.

    Parameters
    ----------
    folder : str or Path
        Where the logs go (``<stem>0.csv``, ``<stem>1.csv``, ...); created if missing.
    motions : list of Trajectory
        The objective trajectories driven, one log each.
    model : NominalModel
        The model of the nominal inverse that commands the arm.
    plant : dict
        The plant FMU's parameters (name -> value), ``tau_max1`` and ``tau_max2`` included.
    fmu : Fmu
        The plant FMU.
    noise : float
        [rad] standard deviation of the white noise added to the angles.
    encoder : float
        [rad] the encoder's step the angles are rounded to before the noise (0: none).
    seed : int
        Seed of the noise.
    shift : int
        Delay the angles by this many samples against the commands (a planted fault,
        for tests that must fail on it).
    header : str
        The CSV header line (five columns: time, the two commands, the two angles).
    stem : str
        File name stem.

    Returns
    -------
    list of Path
        The logs written, in the order of ``motions``.
    """
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.control.drive import drive

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for i, motion in enumerate(motions):
        run = drive(NominalInverse(model), motion, fmu=fmu, params=plant).result
        q = run.q if encoder <= 0 else np.round(run.q / encoder) * encoder
        q = q + rng.normal(scale=noise, size=q.shape)
        if shift:
            q = np.concatenate([np.repeat(q[:1], shift, axis=0), q[:-shift]])
        path = folder / f"{stem}{i}.csv"
        np.savetxt(path, np.column_stack([run.t, run.u, q]), delimiter=",", comments="", fmt="%.10g", header=header)
        paths.append(path)
    return paths
