"""The shipped mismatch set on the plant (issue 10): the gated residual network ``gnn``
against its oracle, the nominal inverse run on the same plant and contour.

* Never worse: ``gnn <= 1.05 x nominal + floor``, where ``floor`` is the scenario's own
  exact-model floor, measured here: the nominal inverse on a plant set to the controller's
  model exactly (the model's parameters, no Stribeck term, the scenario's torque limits),
  so only the 1 ms hold, the integration and the Coulomb smoothing remain (measured
  8e-7 .. 6e-5 mm over the set, far below the ~1 um where nominal is smallest). The 5 %
  is the relative margin of the project's goal (README, bench/learning.py).
* Far better inside its coverage: ``gnn <= nominal / 10`` (the goal's factor) where the
  test motion lies >= 90 % inside ``gnn``'s training envelope. Which scenarios those are is
  the scenario files' own design (their descriptions say "inside the trained region"),
  independent of the envelope code: the coverage must agree with it.
* Far better outside it too: ``gnn <= nominal / 30`` on the others (issue 18's goal: the
  identified physics holds where the local correction has no data), counted.

``bench/learning.py`` prints the whole table with the paper's GNN-FC and ILC beside it."""

import pytest

from pycontrol.experiment import builders
from pycontrol.experiment.runner import run_scenario
from pycontrol.experiment.scenario import load
from pycontrol.resources import shipped_scenarios
from tools import shared_training, shipped_run

MISMATCH = sorted(n for n in shipped_scenarios() if n.startswith("mismatch"))
#: Test motions inside the region plan by design (their descriptions: "inside the trained region").
INSIDE_BY_DESIGN = {"mismatch_a_circle", "mismatch_a_square", "mismatch_b_square", "mismatch_c_circle"}
FACTOR, GAIN, OFF_GAIN, IN_COVERAGE = 1.05, 10.0, 30.0, 0.9


def test_the_set_and_where_the_10x_check_applies():
    """9 scenarios; the 10 x check applies to the 4 designed inside the trained region, the
    30 x check to the 5 others, at least 3 of them wholly outside (issue 18)."""
    assert len(MISMATCH) == 9, MISMATCH
    for name in MISMATCH:
        description = load(name).description
        assert ("inside the trained region" in description) == (name in INSIDE_BY_DESIGN), (name, description)
    print(f"10 x check applies to {len(INSIDE_BY_DESIGN)} of {len(MISMATCH)}: {sorted(INSIDE_BY_DESIGN)}")
    assert len(INSIDE_BY_DESIGN) == 4


def exact_floor_mm(scenario, name, fmu) -> float:
    """E_rms [mm] of the nominal inverse on a plant that is the controller's model."""
    model = builders.controller_model(scenario, fmu.parameters)
    plant = {**model.parameters, **{k: v for k, v in scenario.plant.parameters.items() if k in ("tau_max1", "tau_max2")}}
    exact = scenario.model_copy(update={"plant": type(scenario.plant).model_validate(plant), "training": None, "controllers": scenario.controllers.model_copy(
        update={"compare": ["nominal"]})})
    run = run_scenario(exact, base_dir=shipped_scenarios()[name].parent, fmu=fmu)
    assert not run.controllers["nominal"].saturated, name
    return run.e_rms_cart_mm("nominal")


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, id=n, marks=shared_training(n)) for n in MISMATCH])
def test_gnn_is_never_worse_than_the_nominal_inverse_and_far_better_inside_its_coverage(name, fmu, shipped_runs):
    """The scenario as shipped, run by `pycontrol run` (the runner test checks the same
    outputs: one run on the worker both are grouped on), its nominal inverse and gnn."""
    scenario = load(name, fmu=fmu)
    floor = exact_floor_mm(scenario, name, fmu)
    ran = shipped_run(shipped_runs, shipped_scenarios()[name])["controllers"]
    nominal, gnn = ran["nominal"]["e_rms_cart_mm"], ran["gnn"]["e_rms_cart_mm"]
    inside = ran["gnn"]["coverage"]["inside"]
    print(f"{name}: nominal {nominal:.3g} mm, gnn {gnn:.3g} mm ({nominal / gnn:.3g} x), {100 * inside:.0f} % inside, "
          f"exact-model floor {floor:.2g} mm")
    assert floor <= 1e-4 and floor <= 0.01 * nominal  # the floor is small beside what is compared
    assert not ran["nominal"]["saturated"]
    assert gnn <= FACTOR * nominal + floor
    assert (inside >= IN_COVERAGE) == (name in INSIDE_BY_DESIGN), (name, inside)
    if name in INSIDE_BY_DESIGN:
        assert gnn <= nominal / GAIN
    else:
        print(f"{name}: off coverage ({100 * inside:.0f} % inside): the 30 x check")
        assert gnn <= nominal / OFF_GAIN
