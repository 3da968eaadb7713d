"""The training envelope of a learned controller, and its coverage of a motion.

A network learned from teaching patterns knows the arm only where the patterns were. The
envelope records where that is, input by input: for each joint j and network input t
(``q, qd, qdd, i, f``), the patterns' range ``[lo, hi]`` is cut into ``cells`` equal
cells, and a cell is *supported* when a pattern falls into it or the motion passes
through it between two consecutive patterns (the patterns are samples of continuous
motions: where the Coulomb friction input jumps at a velocity reversal, a few samples
span the jump, and every value in between was visited).
A sample of a motion is **inside** when, for both joints and every input, it lies in a
supported cell; otherwise its **distance** is how far it lies from the nearest supported
cell, in units of that input's half-range ``(hi - lo) / 2`` (0.1: a tenth of the training
range beyond it). Per input, not in the joint input space: the learned corrections are
sums of one-input terms (:mod:`pycontrol.learning.residual`), so what matters is that
every input value was seen.

:meth:`Envelope.coverage` gives the fraction of a motion inside and how far the rest lie;
:meth:`Envelope.distance` is what the gated network fades with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pycontrol.errors import ContourError

#: What each network input is, in words a user can place (messages and reports; the
#: inputs of eq. 16, ``pycontrol.learning.network.FEATURES``).
FEATURE_WORDS = {"q": "angle", "qd": "velocity", "qdd": "acceleration",
                 "i": "interference torque (the model's coupling of the links)", "f": "friction torque (the model's)"}

#: Default number of cells per input.
DEFAULT_CELLS = 32


class EnvelopeError(ContourError):
    """An envelope cannot be made from the data given, or is malformed."""


@dataclass(frozen=True)
class Coverage:
    """How much of a motion lies inside an envelope.

    Attributes
    ----------
    inside : fraction of the samples inside (0 .. 1).
    distance_max : the largest distance of a sample outside, in half-ranges (0 if none).
    distance_p95 : the 95th percentile of the distance over all samples.
    worst : where the largest distance is, in words, e.g. ``"the acceleration of joint 2"``
        (None if none outside).
    samples : how many samples were checked.
    """

    inside: float
    distance_max: float
    distance_p95: float
    worst: str | None
    samples: int

    def to_dict(self) -> dict:
        return {"inside": self.inside, "distance_max": self.distance_max, "distance_p95": self.distance_p95,
                "worst": self.worst, "samples": self.samples}

    def text(self) -> str:
        if self.inside >= 1.0:
            return "100 % inside the training envelope"
        return (f"{100 * self.inside:.1f} % inside the training envelope; the rest up to "
                f"{self.distance_max:.2g} training ranges outside ({self.worst})")


@dataclass(frozen=True)
class Envelope:
    """Per joint and input, the training range and its supported cells.

    Attributes
    ----------
    inputs : the input names (columns of ``z``).
    lo, hi : (2, n) the patterns' range per joint and input.
    support : (2, n, cells) bool, cells holding at least :data:`MIN_COUNT` patterns.
    """

    inputs: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    support: np.ndarray

    def __post_init__(self):
        lo, hi = np.array(self.lo, float), np.array(self.hi, float)
        support = np.array(self.support, bool)
        n = len(self.inputs)
        if lo.shape != (2, n) or hi.shape != (2, n) or support.ndim != 3 or support.shape[:2] != (2, n):
            raise EnvelopeError(f"envelope arrays must be (2, {n}), (2, {n}), (2, {n}, cells); got "
                                f"{lo.shape}, {hi.shape}, {support.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise EnvelopeError("envelope ranges must be finite with hi > lo")
        for name, value in (("inputs", tuple(self.inputs)), ("lo", lo), ("hi", hi), ("support", support)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def of(cls, z, inputs, *, t=None, valid=None, cells: int = DEFAULT_CELLS) -> "Envelope":
        """The envelope of network inputs ``z`` (N, 2, n).

        Parameters
        ----------
        z : (N, 2, n) the patterns' network inputs.
        inputs : their names.
        t : (N,) [s] the patterns' times: consecutive patterns closer than 1.5 times the
            median spacing are one motion, and the cells between them are visited. None:
            only the patterns' own cells.
        valid : (N, 2) the samples each joint's fit uses (default all).
        cells : cells per input.
        """
        z = np.asarray(z, float)
        if z.ndim != 3 or z.shape[1] != 2 or z.shape[2] != len(inputs):
            raise EnvelopeError(f"z must be (N, 2, {len(inputs)}), got {z.shape}")
        valid = np.ones(z.shape[:2], bool) if valid is None else np.asarray(valid, bool)
        joined = np.zeros(max(len(z) - 1, 0), bool)
        if t is not None and len(z) > 1:
            step = np.diff(np.asarray(t, float))
            joined = (step > 0) & (step <= 1.5 * np.median(step[step > 0])) if np.any(step > 0) else joined
        lo, hi = np.empty((2, z.shape[2])), np.empty((2, z.shape[2]))
        support = np.zeros((2, z.shape[2], cells), bool)
        for j in range(2):
            zj = z[valid[:, j], j, :]
            if len(zj) < 2:
                raise EnvelopeError(f"joint {j + 1}: {len(zj)} valid pattern(s), an envelope needs 2")
            lo[j], hi[j] = zj.min(axis=0), zj.max(axis=0)
            flat = hi[j] <= lo[j]
            if np.any(flat):
                names = [inputs[k] for k in np.flatnonzero(flat)]
                raise EnvelopeError(f"joint {j + 1}: input(s) {names} take a single value over the patterns")
            cell = np.clip(((z[:, j, :] - lo[j]) / (hi[j] - lo[j]) * cells).astype(int), 0, cells - 1)
            pairs = np.flatnonzero(joined & valid[:-1, j] & valid[1:, j])
            for k in range(z.shape[2]):
                support[j, k, cell[valid[:, j], k]] = True
                a, b = np.minimum(cell[pairs, k], cell[pairs + 1, k]), np.maximum(cell[pairs, k], cell[pairs + 1, k])
                for first, last in zip(a[b > a + 1], b[b > a + 1]):  # cells a motion passed between samples
                    support[j, k, first:last + 1] = True
        return cls(tuple(inputs), lo, hi, support)

    @property
    def cells(self) -> int:
        return self.support.shape[2]

    def centre(self) -> np.ndarray:
        """(2, n) the middle of each range."""
        return (self.lo + self.hi) / 2

    def half_range(self) -> np.ndarray:
        """(2, n) half of each range."""
        return (self.hi - self.lo) / 2

    def scaled(self, z) -> np.ndarray:
        """``z`` (N, 2, n) in scaled units: the training range maps to [-1, 1]."""
        return (np.asarray(z, float) - self.centre()) / self.half_range()

    def distance(self, z) -> np.ndarray:
        """(N, 2, n) distance of each input from its nearest supported cell, in half-ranges."""
        x = self.scaled(z)
        width = 2.0 / self.cells
        left = -1.0 + width * np.arange(self.cells)  # each cell is [left, left + width]
        out = np.empty(x.shape)
        for j in range(2):
            for t in range(x.shape[2]):
                starts = left[self.support[j, t]]
                if starts.size == 0:
                    out[:, j, t] = np.inf
                    continue
                below = np.maximum(starts[None, :] - x[:, j, t, None], 0.0)
                above = np.maximum(x[:, j, t, None] - (starts[None, :] + width), 0.0)
                out[:, j, t] = np.min(below + above, axis=1)
        return out

    def coverage(self, z) -> Coverage:
        """How much of the motion with network inputs ``z`` (N, 2, n) lies inside."""
        d = self.distance(z)
        per_sample = d.max(axis=(1, 2))
        inside = float(np.mean(per_sample == 0.0))
        worst = None
        if np.any(per_sample > 0):
            k, j, t = np.unravel_index(np.argmax(d), d.shape)
            worst = f"the {FEATURE_WORDS.get(self.inputs[t], self.inputs[t])} of joint {j + 1}"
        return Coverage(inside=inside, distance_max=float(per_sample.max()),
                        distance_p95=float(np.percentile(per_sample, 95)), worst=worst, samples=int(len(d)))

    def to_dict(self) -> dict:
        """JSON-ready (the support as 0/1 strings per input, one character per cell)."""
        return {"inputs": list(self.inputs), "lo": self.lo.tolist(), "hi": self.hi.tolist(),
                "support": [["".join("1" if s else "0" for s in row) for row in joint] for joint in self.support]}

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "envelope") -> "Envelope":
        try:
            support = np.array([[[c == "1" for c in row] for row in joint] for joint in data["support"]], bool)
            return cls(tuple(data["inputs"]), np.asarray(data["lo"], float), np.asarray(data["hi"], float), support)
        except EnvelopeError as exc:
            raise EnvelopeError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise EnvelopeError(f"{where}: malformed envelope: {exc!r}") from None
