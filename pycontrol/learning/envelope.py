"""The training envelope of a learned controller, and its coverage of a motion.

A network learned from teaching patterns knows the arm only where the patterns were. The
envelope records where that is, input by input: for each joint j and network input t
(``q, qd, qdd, i, f``), the patterns' range ``[lo, hi]`` is cut into ``cells`` equal
cells, and a cell is *supported* when a pattern falls into it or the motion passes
through it between two consecutive patterns (the patterns are samples of continuous
motions: where the Coulomb friction input jumps at a velocity reversal, a few samples
span the jump, and every value in between was visited).
The joints' angles are also recorded together: the plane of ``(q1, q2)``, scaled as
above, is cut into ``plane_cells`` x ``plane_cells`` cells, supported where the patterns
(and the motion between them) went. What the arm does depends on its configuration, both
angles at once (the coupling of the links, and any torque the model lacks, such as
gravity on a tilted base): a pair of angles the patterns never visited together is
outside, even when each angle alone was seen.
A sample of a motion is **inside** when its pair of angles lies in a supported plane cell
and, for both joints and every other input, it lies in a supported cell; otherwise its
**distance** is how far it lies from the nearest supported cell, in units of that input's
half-range ``(hi - lo) / 2`` (0.1: a tenth of the training range beyond it), for the
angles the larger of the two distances in the plane.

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
#: Default number of cells per angle of the joint-angle plane (4 x 4 cells, each half a
#: half-range wide). Training motions are curves in the plane: on finer grids the
#: configurations between two curves count as unvisited although the correction, fitted
#: across them, holds there (with tests/test_learning.py's training curves, a circle
#: between them is wholly inside on 4 x 4 cells, partly outside on finer grids); a
#: configuration beyond them is outside on any grid.
DEFAULT_PLANE_CELLS = 4
#: The input whose two joints' values make the plane.
ANGLE = "q"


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
    inputs : tuple of str
        The input names (columns of ``z``).
    lo, hi : numpy.ndarray
        (2, n) the patterns' range per joint and input.
    support : numpy.ndarray
        (2, n, cells) bool, the cells a pattern (or the motion between two) visited.
    plane : numpy.ndarray or None
        (plane_cells, plane_cells) bool, the cells of the joint-angle plane visited, rows
        joint 1's angle, columns joint 2's (None: an envelope of a file written before the
        plane was recorded, or of inputs without the angle; then the angles count one by one).
    """

    inputs: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    support: np.ndarray
    plane: np.ndarray | None = None

    def __post_init__(self):
        lo, hi = np.array(self.lo, float), np.array(self.hi, float)
        support = np.array(self.support, bool)
        n = len(self.inputs)
        if lo.shape != (2, n) or hi.shape != (2, n) or support.ndim != 3 or support.shape[:2] != (2, n):
            raise EnvelopeError(f"envelope arrays must be (2, {n}), (2, {n}), (2, {n}, cells); got "
                                f"{lo.shape}, {hi.shape}, {support.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise EnvelopeError("envelope ranges must be finite with hi > lo")
        plane = None if self.plane is None else np.array(self.plane, bool)
        if plane is not None and (ANGLE not in self.inputs or plane.ndim != 2 or plane.shape[0] != plane.shape[1]
                                  or not plane.any()):
            raise EnvelopeError(f"the joint-angle plane must be a square of cells with one visited, over inputs "
                                f"holding {ANGLE!r}; got {plane.shape} over {tuple(self.inputs)}")
        for name, value in (("inputs", tuple(self.inputs)), ("lo", lo), ("hi", hi), ("support", support),
                            ("plane", plane)):
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def of(cls, z, inputs, *, t=None, valid=None, cells: int = DEFAULT_CELLS,
           plane_cells: int = DEFAULT_PLANE_CELLS) -> "Envelope":
        """The envelope of network inputs ``z`` (N, 2, n).

        Parameters
        ----------
        z : numpy.ndarray
            (N, 2, n) the patterns' network inputs.
        inputs : sequence of str
            Their names; with ``"q"`` among them the joint-angle plane is recorded.
        t : numpy.ndarray or None
            (N,) [s] the patterns' times: consecutive patterns closer than 1.5 times the
            median spacing are one motion, and the cells between them are visited. None:
            only the patterns' own cells.
        valid : numpy.ndarray or None
            (N, 2) the samples each joint's fit uses (default all); the plane takes the
            samples valid for both.
        cells : int
            Cells per input.
        plane_cells : int
            Cells per angle of the joint-angle plane.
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
        plane = None
        if ANGLE in inputs:
            angle = list(inputs).index(ANGLE)
            both = valid[:, 0] & valid[:, 1]
            # scaled to [0, plane_cells] over each angle's range (the ranges of each joint's valid samples)
            x = (z[:, :, angle] - lo[:, angle]) / (hi[:, angle] - lo[:, angle]) * plane_cells
            plane = np.zeros((plane_cells, plane_cells), bool)
            pairs = np.flatnonzero(joined & both[:-1] & both[1:])
            # the motion between joined samples, at steps of a quarter cell at most
            steps = np.ceil(4 * np.abs(x[pairs + 1] - x[pairs]).max(axis=1, initial=0.0)).astype(int) + 1
            counts = steps + 1  # points per pair: both ends and the steps between
            first = np.repeat(np.cumsum(counts) - counts, counts)
            fractions = (np.arange(counts.sum()) - first) / np.repeat(steps, counts)
            starts = np.repeat(pairs, counts)
            between = x[starts] + fractions[:, None] * (x[starts + 1] - x[starts])
            for points in (x[both], between):
                cell = np.clip(points.astype(int), 0, plane_cells - 1)
                plane[cell[:, 0], cell[:, 1]] = True
            if not plane.any():
                raise EnvelopeError("no pattern is valid for both joints: the joint-angle plane is empty")
        return cls(tuple(inputs), lo, hi, support, plane)

    @property
    def cells(self) -> int:
        return self.support.shape[2]

    @property
    def plane_cells(self) -> int:
        """Cells per angle of the joint-angle plane (0 without a plane)."""
        return 0 if self.plane is None else self.plane.shape[0]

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

    def plane_distance(self, z) -> np.ndarray:
        """(N,) distance of each sample's pair of angles from the nearest visited cell of
        the joint-angle plane, in half-ranges (the larger of the two angles' distances);
        zeros without a plane."""
        x = self.scaled(z)
        if self.plane is None:
            return np.zeros(x.shape[0])
        angle = self.inputs.index(ANGLE)
        width = 2.0 / self.plane_cells
        rows, cols = np.nonzero(self.plane)
        d = [np.maximum(-1.0 + width * c[None, :] - x[:, j, angle, None], 0.0)
             + np.maximum(x[:, j, angle, None] - (-1.0 + width * (c[None, :] + 1)), 0.0)
             for j, c in enumerate((rows, cols))]
        return np.min(np.maximum(d[0], d[1]), axis=1)

    def gate_distances(self, z) -> np.ndarray:
        """(N, m) the distances the gate of [`residual`][pycontrol.learning.residual] fades
        with: the joint-angle plane's, then each joint's other inputs' (with no plane, each
        joint's every input)."""
        return self._gate_distances(self.distance(z), self.plane_distance(z))

    def _gate_distances(self, d: np.ndarray, plane: np.ndarray) -> np.ndarray:
        if self.plane is None:
            return d.reshape(d.shape[0], -1)
        others = [t for t, name in enumerate(self.inputs) if name != ANGLE]
        return np.column_stack([plane, d[:, :, others].reshape(d.shape[0], -1)])

    def sample_distance(self, z) -> np.ndarray:
        """(N,) each sample's largest distance from the envelope, in half-ranges (0: inside)."""
        return self.gate_distances(z).max(axis=1)

    def coverage(self, z) -> Coverage:
        """How much of the motion with network inputs ``z`` (N, 2, n) lies inside."""
        d = self.distance(z)
        plane = self.plane_distance(z)
        per_sample = self._gate_distances(d, plane).max(axis=1)
        inside = float(np.mean(per_sample == 0.0))
        worst = None
        if np.any(per_sample > 0):
            if self.plane is not None:
                d = d.copy()
                d[:, :, self.inputs.index(ANGLE)] = 0.0  # the angles count in the plane
            k, j, t = np.unravel_index(np.argmax(d), d.shape)
            if plane.max() >= d.max():
                worst = "the pair of the joints' angles (a configuration the patterns did not visit)"
            else:
                worst = f"the {FEATURE_WORDS.get(self.inputs[t], self.inputs[t])} of joint {j + 1}"
        return Coverage(inside=inside, distance_max=float(per_sample.max()),
                        distance_p95=float(np.percentile(per_sample, 95)), worst=worst, samples=int(len(d)))

    def to_dict(self) -> dict:
        """JSON-ready (the support as 0/1 strings per input, one character per cell; the
        plane as one such string per row)."""
        out = {"inputs": list(self.inputs), "lo": self.lo.tolist(), "hi": self.hi.tolist(),
               "support": [["".join("1" if s else "0" for s in row) for row in joint] for joint in self.support]}
        if self.plane is not None:
            out["plane"] = ["".join("1" if s else "0" for s in row) for row in self.plane]
        return out

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "envelope") -> "Envelope":
        try:
            support = np.array([[[c == "1" for c in row] for row in joint] for joint in data["support"]], bool)
            plane = data.get("plane")
            plane = None if plane is None else np.array([[c == "1" for c in row] for row in plane], bool)
            return cls(tuple(data["inputs"]), np.asarray(data["lo"], float), np.asarray(data["hi"], float), support,
                       plane)
        except EnvelopeError as exc:
            raise EnvelopeError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise EnvelopeError(f"{where}: malformed envelope: {exc!r}") from None
