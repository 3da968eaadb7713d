"""pycontrol: high-precision contour control of a two-link servo arm.

Layers, in the direction data flows (see the README's layout section):
``plant`` (the arm: Modelica source, FMU, simulation), ``model`` (the controller's nominal
model), ``motion`` (paths and time laws: realizable objective trajectories), ``learning``
(the Gaussian network and its fits), ``control`` (feedforward controllers, driving the
plant, teaching), ``experiment`` (scenarios, the controller registry, the cached training
stage, the runner, reports, Table 1), ``cli``.

``pycontrol.run(scenario)`` runs one scenario (a file, a shipped scenario's name, or a
:class:`~pycontrol.experiment.scenario.Scenario`).
"""

from __future__ import annotations

__version__ = "0.2.0"
__all__ = ["run", "__version__"]


def run(scenario, out=None, *, fmu=None, cache="default", log=None):
    """Run one scenario and return its :class:`~pycontrol.experiment.runner.ScenarioResult`.

    Parameters
    ----------
    scenario : a scenario file path, the name of a shipped scenario (``pycontrol
        scenarios`` lists them, e.g. ``"table1_case1"``), or a validated
        :class:`~pycontrol.experiment.scenario.Scenario` (its files relative to the
        current folder).
    out : folder to write the outputs into (``summary.json``, CSV, plots, networks), or
        None to write nothing.
    fmu : plant FMU path (default: the FMU of the shipped Modelica source, built once).
    cache : ``"default"`` (``$PYCONTROL_CACHE`` or ``~/.cache/pycontrol``), a folder, a
        :class:`pycontrol.cache.Cache`, or None (train every network anew, store nothing).
    log : callable taking progress lines, or None.

    Raises
    ------
    pycontrol.experiment.scenario.ScenarioError
        The scenario is invalid (every problem listed), or its test motion leaves a
        network's input range (:mod:`pycontrol.experiment.ranges`) and
        ``controllers.out_of_range`` is ``"error"``; both found before anything runs.
    """
    from pathlib import Path

    from pycontrol.cache import Cache
    from pycontrol.experiment.ranges import range_findings
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import Scenario, ScenarioError, load
    from pycontrol.plant import parameter_info
    from pycontrol.resources import scenario_file

    if isinstance(scenario, Scenario):
        loaded, base_dir = scenario, Path(".")
    else:
        loaded, base_dir = load(scenario, fmu=fmu), scenario_file(scenario).parent
    findings = range_findings(loaded, base_dir=base_dir, fmu_parameters=parameter_info(fmu))
    errors = [f.line(str(loaded.name)) for f in findings if f.level == "error"]
    if errors:
        raise ScenarioError(errors)
    if cache == "default":
        cache = Cache()
    elif cache is not None and not isinstance(cache, Cache):
        cache = Cache(cache)
    result = run_scenario(loaded, base_dir=base_dir, fmu=fmu, cache=cache, log=log)
    if out is not None:
        result.write(Path(out))
    return result
