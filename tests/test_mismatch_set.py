"""The shipped mismatch set on the plant (issue 10): against its own oracle, the nominal
inverse run on the same plant and contour, the gated residual network ``gnn`` is never
worse (<= 1.05 x its E_rms + 1e-4 mm) and, where the test motion lies inside its training
envelope, at least 10 x better. ``bench/learning.py`` prints the whole table with the
paper's GNN-FC and ILC beside it."""

import pytest

from pycontrol.experiment.runner import run_scenario
from pycontrol.experiment.scenario import load
from pycontrol.resources import shipped_scenarios

MISMATCH = sorted(n for n in shipped_scenarios() if n.startswith("mismatch"))


@pytest.mark.slow
@pytest.mark.parametrize("name", MISMATCH)
def test_gnn_is_never_worse_than_the_nominal_inverse_and_far_better_inside_its_coverage(name, fmu, cache):
    scenario = load(name, fmu=fmu)
    scenario = scenario.model_copy(update={"controllers": scenario.controllers.model_copy(
        update={"compare": ["nominal", "gnn"]})})
    result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, fmu=fmu, cache=cache)
    nominal, gnn = result.e_rms_cart_mm("nominal"), result.e_rms_cart_mm("gnn")
    inside = result.controllers["gnn"].coverage.inside
    print(f"{name}: nominal {nominal:.3g} mm, gnn {gnn:.3g} mm ({nominal / gnn:.3g} x), {100 * inside:.0f} % inside")
    assert not result.controllers["nominal"].saturated
    assert gnn <= 1.05 * nominal + 1e-4
    if inside >= 0.9:
        assert gnn <= nominal / 10
