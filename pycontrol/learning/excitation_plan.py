"""The excitation design's plan: its options, motions, figures and result
(:class:`DesignOptions`, :class:`CircleMotion`, :class:`Figures`, :class:`Design`, as
cached records), and the training plan file it is written as (:func:`plan_toml`, the
format of ``scenarios/data/region_plan.toml``).

The design itself, the information of sampled motions and the CasADi problem, is
:mod:`pycontrol.learning.excitation`, which re-exports these names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pycontrol.errors import ContourError

FORMAT = "pycontrol.excitation/1"


class DesignError(ContourError):
    """Bad design options, or no start of the design met its constraints."""


@dataclass(frozen=True)
class DesignOptions:
    """What an excitation design is asked for (see the module docstring); SI units.

    Attributes
    ----------
    region : (x, y, size) [m]: the workspace region, a square of side ``size`` around (x, y).
    motions : number of circles.
    reach_beyond : how far [m] the circles may leave the region.
    tau_max : motor torque limits [N.m]; ``margin`` the fraction kept free of them.
    speed_max : tool speed limit [m/s].
    duration : the plan's teaching time [s], an upper bound on the sum of the periods.
    period : (shortest, longest) lap time [s].
    radius_min : smallest circle [m].
    starts : random starts of the optimization; ``seed`` seeds them.
    samples : phases per circle in the optimization.
    rate : sampling rate [Hz] of the teaching patterns the information stands for.
    noise : assumed RMS of the weighted command residual (for the determined counts).
    time_limit : wall-clock budget [s] of the design: a further start begins only when one
        more, as long as the average start so far, still fits in it (the first always runs).
    """

    region: tuple[float, float, float]
    motions: int = 4
    reach_beyond: float = 0.03
    tau_max: tuple[float, float] = (2.0, 1.0)
    margin: float = 0.1
    speed_max: float = 0.2
    duration: float = 30.0
    period: tuple[float, float] = (1.0, 15.0)
    radius_min: float = 0.005
    starts: int = 4
    seed: int = 0
    samples: int = 128
    rate: float = 100.0
    noise: float = 1e-3
    time_limit: float = 60.0

    def __post_init__(self):
        problems = []

        def number(name, value, *, low=None, strict=True, high=None):
            try:
                value = float(value)
            except (TypeError, ValueError):
                problems.append(f"{name} = {value!r}: expected a number")
                return
            if not math.isfinite(value):
                problems.append(f"{name} = {value!r}: expected a finite number")
            elif low is not None and (value <= low if strict else value < low):
                problems.append(f"{name} = {value!r}: must be {'>' if strict else '>='} {low:g}")
            elif high is not None and value >= high:
                problems.append(f"{name} = {value!r}: must be < {high:g}")

        region = tuple(self.region) if isinstance(self.region, (list, tuple)) else (self.region,)
        if len(region) != 3:
            problems.append(f"region = {self.region!r}: expected (x, y, size) [m]")
        else:
            number("region x", region[0])
            number("region y", region[1])
            number("region size", region[2], low=0)
        for name in ("motions", "starts", "samples"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                problems.append(f"{name} = {value!r}: expected an integer >= 1")
        if isinstance(self.samples, int) and 1 <= self.samples < 16:
            problems.append(f"samples = {self.samples!r}: expected at least 16 phases per circle")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            problems.append(f"seed = {self.seed!r}: expected an integer >= 0")
        number("reach_beyond", self.reach_beyond, low=0, strict=False)
        number("margin", self.margin, low=0, strict=False, high=1)
        for name in ("speed_max", "duration", "radius_min", "rate", "noise", "time_limit"):
            number(name, getattr(self, name), low=0)
        for name, size in (("tau_max", 2), ("period", 2)):
            value = getattr(self, name)
            if not isinstance(value, (list, tuple)) or len(value) != size:
                problems.append(f"{name} = {value!r}: expected two numbers")
            else:
                for k, v in enumerate(value):
                    number(f"{name}[{k}]", v, low=0)
        if not problems and not self.period[0] <= self.period[1]:
            problems.append(f"period = {self.period!r}: expected (shortest, longest) with shortest <= longest")
        if not problems and self.motions * self.period[0] > self.duration:
            problems.append(f"duration = {self.duration!r}: {self.motions} motions of at least {self.period[0]:g} s "
                            f"do not fit in it")
        if problems:
            raise DesignError("excitation design: " + "; ".join(problems))
        object.__setattr__(self, "region", tuple(float(v) for v in region))
        object.__setattr__(self, "tau_max", tuple(float(v) for v in self.tau_max))
        object.__setattr__(self, "period", tuple(float(v) for v in self.period))

    def record(self) -> dict:
        """JSON-ready: every option (for cache keys and the plan's header)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class CircleMotion:
    """One designed motion: a circle lap timed by the fixed-period law."""

    centre: tuple[float, float]
    radius: float
    period: float
    direction: str = "ccw"
    start_angle: float = 0.0

    def table(self) -> dict:
        """The motion as a training-plan entry (``[[training.motions]]`` keys)."""
        return {"path": {"kind": "circle", "centre": list(self.centre), "radius": self.radius,
                         "direction": self.direction, "start_angle": self.start_angle},
                "period": self.period}


@dataclass(frozen=True)
class Figures:
    """A plan's identifiability over the determinable directions.

    logdet : log det of the restricted information matrix ``V^T F V``.
    condition : its condition number ``lambda_max / lambda_min`` (the square of the
        scaled Jacobian's, identify's ``condition``).
    rank : how many directions of ``V`` the plan determines (at the assumed ``noise``).
    coefficients : the model coefficients (:func:`identify.coefficients`) it determines.
    total : how many coefficients there are.
    samples : teaching patterns (rows per joint) the figures are computed from.
    """

    logdet: float
    condition: float
    rank: int
    coefficients: tuple[str, ...]
    total: int
    samples: int

    def line(self) -> str:
        return (f"log det {self.logdet:.4g}, condition number {self.condition:.4g}, "
                f"{len(self.coefficients)} of {self.total} model coefficients determined "
                f"({self.rank} directions; {self.samples} samples)")

    def record(self) -> dict:
        return {"logdet": self.logdet, "condition": self.condition, "rank": self.rank,
                "coefficients": list(self.coefficients), "total": self.total, "samples": self.samples}


@dataclass(frozen=True)
class Design:
    """The result of :func:`design`.

    motions : the circles; figures : the plan's :class:`Figures` along its trajectories
    sampled at ``options.rate``; beyond : how far [m] the plan leaves the region (0 inside);
    seconds : wall-clock time of the design; starts : per start, its objective (None: failed)
    and Ipopt's status; options : what was asked.
    """

    motions: tuple[CircleMotion, ...]
    figures: Figures
    beyond: float
    seconds: float
    options: DesignOptions
    starts: tuple = ()
    model: dict = field(default_factory=dict)

    def record(self) -> dict:
        """JSON-ready (for the cache): :func:`from_record` rebuilds it."""
        return {"format": FORMAT, "motions": [m.__dict__ | {"centre": list(m.centre)} for m in self.motions],
                "figures": self.figures.record(), "beyond": self.beyond, "seconds": self.seconds,
                "options": self.options.record(), "starts": [list(s) for s in self.starts], "model": self.model}

    @classmethod
    def from_record(cls, data: dict) -> "Design":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise DesignError(f"not an excitation design ({FORMAT})")
        options = DesignOptions(**data["options"])
        motions = tuple(CircleMotion(**{**m, "centre": tuple(m["centre"])}) for m in data["motions"])
        fig = data["figures"]
        figures = Figures(**{**fig, "coefficients": tuple(fig["coefficients"])})
        return cls(motions=motions, figures=figures, beyond=data["beyond"], seconds=data["seconds"],
                   options=options, starts=tuple(tuple(s) for s in data["starts"]), model=data.get("model", {}))



# --- the plan file ---------------------------------------------------------------------------

def _number(v: float) -> str:
    text = repr(float(v))
    return text if ("." in text or "e" in text or "inf" in text or "nan" in text) else text + ".0"


def _inline(value) -> str:
    """A TOML inline value of the plan's structure: tables, lists, strings, numbers."""
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_inline(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        if any(c in value for c in '"\\\n'):
            raise DesignError(f"plan_toml: string {value!r} needs escaping")
        return f'"{value}"'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return _number(value)


def plan_toml(result: Design, *, comparison: list[str] | None = None) -> str:
    """The design as a training plan file: a comment header (what it was designed for, its
    identifiability) and one ``[training]`` table with its motions (the format of
    ``scenarios/data/region_plan.toml``; no TOML writer is a dependency, so this formats
    exactly this structure). ``comparison``: further comment lines."""
    o = result.options
    x, y, size = o.region
    lines = [f"# A training plan designed for identification (pycontrol.learning.excitation): {len(result.motions)} "
             f"circles, each one lap",
             f"# timed by the fixed-period law, maximizing log det of the identification's scaled information",
             f"# matrix over the directions circles can determine, for the region around ({x:g}, {y:g}) m, "
             f"{size * 100:g} x {size * 100:g} cm",
             f"# (reach_beyond {o.reach_beyond:g} m; the plan goes {result.beyond * 1000:.1f} mm beyond it), "
             f"tau_max {list(o.tau_max)} N.m with margin {o.margin:g},",
             f"# tool speed <= {o.speed_max:g} m/s, {sum(m.period for m in result.motions):.4g} s of teaching "
             f"(<= {o.duration:g} s), seed {o.seed}, {len(result.starts)} starts.",
             f"# Identifiability at {o.rate:g} Hz (noise {o.noise:g}): {result.figures.line()}."]
    lines += [f"# {c}" for c in comparison or []]
    lines += ["# Scenarios name it with training.plan; their own [training] keys override these.",
              "[training]", "motions = ["]
    lines += [f"  {_inline(m.table())}," for m in result.motions]
    lines.append("]")
    return "\n".join(lines) + "\n"
