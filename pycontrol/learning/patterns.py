"""Teaching patterns: samples of the actual plant's inverse dynamics (paper III.3).

As the paper: drive the plant with a network (initially the untrained one) along the
training trajectory and record the plant's actual ``q, qd, qdd`` (FMU outputs) and the
applied command ``u``; the network inputs ``i, f`` are computed from the *actual* motion
with the nominal model (:func:`pycontrol.control.teaching.learn`). The FMU reports ``qdd``
under the command in force, so every pattern is an exact sample of the plant's inverse
dynamics. Patterns are taken in the middle of each hold (the plant is sampled at dt/2):
there the held command equals the continuous command to O(dt^2) under either hold rule
(:mod:`pycontrol.control.controllers`), whereas at the hold instants the actual
acceleration carries the hold's ripple (on the Table 1 circle as large as the circle's
own qdd), an offset along the qdd input that the network would have to extrapolate
across. Samples where a joint's torque is saturated are not inverse samples of that
joint and are dropped for it (:attr:`TeachingPatterns.valid`).

The fits that train a network on them are in :mod:`pycontrol.learning.training`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pycontrol.errors import ContourError



class TrainingError(ContourError):
    """Teaching patterns are unusable or a fit failed (diverged, too few patterns, NaN)."""


@dataclass(frozen=True)
class TeachingPatterns:
    """Input/output samples of the actual plant.

    Attributes
    ----------
    t : (N,) [s] sample times (for reference only).
    q, qd, qdd : (N, 2) actual motion [rad], [rad/s], [rad/s^2].
    u : (N, 2) [rad] the command applied at each sample.
    valid : (N, 2) bool, True where sample k is an inverse-dynamics sample of joint j;
        False where that joint's torque was saturated (the command then does not
        determine the motion). Default: all True.
    source : where they come from (free text).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    valid: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        arrays = {k: np.array(getattr(self, k), float) for k in ("t", "q", "qd", "qdd", "u")}
        n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
        if n < 0:
            raise TrainingError(f"teaching patterns: t must be 1-D, got shape {arrays['t'].shape}")
        problems = []
        for k in ("q", "qd", "qdd", "u"):
            if arrays[k].shape != (n, 2):
                problems.append(f"{k} must have shape ({n}, 2), got {arrays[k].shape}")
        valid = np.ones((n, 2), bool) if self.valid is None else np.array(self.valid, bool)
        if valid.shape != (n, 2):
            problems.append(f"valid must have shape ({n}, 2), got {valid.shape}")
        if problems:
            raise TrainingError("teaching patterns: " + "; ".join(problems))
        for k, a in arrays.items():
            bad = np.argwhere(~np.isfinite(a))
            if bad.size:
                raise TrainingError(f"teaching patterns ({self.source or 'unnamed'}): {k} has "
                                    f"{len(bad)} non-finite value(s), first at index {bad[0].tolist()}")
        for k, a in {**arrays, "valid": valid}.items():
            a.setflags(write=False)
            object.__setattr__(self, k, a)

    def __len__(self) -> int:
        return self.t.shape[0]

    @classmethod
    def from_plant(cls, result, *, tau_max=None, source: str = "") -> "TeachingPatterns":
        """Patterns from a :class:`pycontrol.plant.PlantResult` (actual motion, applied u).

        Parameters
        ----------
        tau_max : (2,) [N.m] the plant's torque limits; samples where a joint's torque is
            at its limit are marked invalid for that joint. None: keep every sample.
        """
        valid = None
        if tau_max is not None:
            valid = np.abs(result.tau) < np.asarray(tau_max, float) * (1 - 1e-9)
        return cls(t=result.t, q=result.q, qd=result.qd, qdd=result.qdd, u=result.u, valid=valid,
                   source=source or result.source)

    def every(self, step: int) -> "TeachingPatterns":
        """Every ``step``-th pattern (a thinned set: the same motion, fewer rows)."""
        return TeachingPatterns(*(getattr(self, k)[::step] for k in ("t", "q", "qd", "qdd", "u", "valid")),
                                source=f"{self.source} (every {step})" if step > 1 else self.source)

    def concatenate(self, other: "TeachingPatterns") -> "TeachingPatterns":
        """These patterns followed by ``other``'s."""
        return TeachingPatterns(*(np.concatenate([getattr(self, k), getattr(other, k)])
                                  for k in ("t", "q", "qd", "qdd", "u", "valid")),
                                source=f"{self.source} + {other.source}")
