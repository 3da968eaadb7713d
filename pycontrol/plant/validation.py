"""Validation of the plant FMU against the Modelica model's own reference simulation.

The same held sine commands go through the FMU's Model Exchange interface (the project's
CVODE driver), its Co-Simulation interface (the embedded integrator, one step per hold)
and the CasADi reference (IDAS at rtol 1e-12); the report gives max |q error| [rad] per
path and parameter set, and max |q_CS - q_ME| (Co-Simulation measured against Model
Exchange). ``pycontrol check-plant`` prints it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Parameter sets the FMU is validated on: the paper's, big friction, changed masses.
PARAMETER_SETS = {
    "paper": {},
    "big friction (D=8, mu=0.32)": {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32},
    "changed masses (m1=3.5, m2=1.5)": {"m1": 3.5, "m2": 1.5},
}
#: Acceptance bound on max |q_fmu - q_reference| [rad] (issue 2).
Q_TOLERANCE = 2e-7


def sine_commands(duration: float = 2.0, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (N,) [s] and sine joint commands (N, 2) [rad] held over dt."""
    t = np.arange(0.0, duration + dt / 2, dt)
    u = np.column_stack([0.10 * np.sin(2 * np.pi * 0.5 * t),
                         0.08 * np.sin(2 * np.pi * 0.7 * t + 0.3)])
    return t, u


@dataclass
class PlantCheck:
    """Max |q error| [rad] against the reference, per (parameter set, simulator), and
    max |q_CS - q_ME| [rad] per parameter set."""

    errors: dict[tuple[str, str], float] = field(default_factory=dict)
    cs_vs_me: dict[str, float] = field(default_factory=dict)
    tolerance: float = Q_TOLERANCE
    #: the line saying which source the FMU was compared with (and whether it is its own)
    source: str = ""
    #: False when the FMU records another source than the one compared with
    own_source: bool = True

    @property
    def ok(self) -> bool:
        return self.own_source and all(e <= self.tolerance for e in (*self.errors.values(), *self.cs_vs_me.values()))

    def text(self) -> str:
        sims = sorted({s for _, s in self.errors})
        sets = list(dict.fromkeys(p for p, _ in self.errors))
        width = max(len(p) for p in sets)
        lines = ([self.source] if self.source else []) + [
                 f"max |q - q_reference| [rad] and max |q_CS - q_ME| [rad], bound {self.tolerance:g}",
                 " " * width + "  " + "  ".join(f"{s:>16}" for s in sims) + f"  {'CS - ME':>16}"]
        for p in sets:
            lines.append(f"{p:<{width}}  " + "  ".join(f"{self.errors[p, s]:16.3e}" for s in sims)
                         + f"  {self.cs_vs_me.get(p, float('nan')):16.3e}")
        lines.append("plant: " + ("ok" if self.ok else "FAILED"))
        return "\n".join(lines)


def source_line(recorded: dict | None, package) -> tuple[str, bool]:
    """What the check compares with, and whether it is the FMU's own source (the
    package's digest against the one the FMU records; an FMU that records none is compared
    as it is)."""
    against = f"reference: the Modelica package {package.label()} ({package.class_name}, sha256 {package.digest[:12]})"
    if recorded is None:
        return f"{against}; the FMU records no source (built elsewhere)", True
    if recorded.get("sha256") == package.digest:
        return f"{against}, the FMU's own source", True
    return (f"{against}; the FMU was built from another source ({recorded.get('model')}, sha256 "
            f"{str(recorded.get('sha256'))[:12]}): give its package with --modelica"), False


def check_plant(*, fmu=None, duration: float = 2.0, modelica=None) -> PlantCheck:
    """Run every parameter set through ME, CS and the reference of a Modelica package; see
    [PlantCheck][pycontrol.plant.validation.PlantCheck].

    Parameters
    ----------
    fmu : Fmu or str or Path or None
        The FMU (None: the shipped package's).
    duration : float
        Length of the sine commands [s].
    modelica : ModelicaPackage or str or Path or None
        The package the reference simulates (or its folder); None: the shipped one.
    """
    from pycontrol.plant import Fmu, reference_simulate, simulate
    from pycontrol.plant.package import ModelicaPackage

    package = modelica if isinstance(modelica, ModelicaPackage) else ModelicaPackage.at(modelica, where="--modelica")
    t, u = sine_commands(duration)
    report = PlantCheck()
    with Fmu(fmu) as f:
        report.source, report.own_source = source_line(f.source, package)
        for name, params in PARAMETER_SETS.items():
            ref = reference_simulate(u, t=t, params=params, modelica=None if package.is_shipped else package)
            q = {}
            for interface in ("ModelExchange", "CoSimulation"):
                q[interface] = simulate(u, t=t, params=params, interface=interface, fmu=f).q
                report.errors[name, interface] = float(np.abs(q[interface] - ref.q).max())
            report.cs_vs_me[name] = float(np.abs(q["CoSimulation"] - q["ModelExchange"]).max())
    return report
