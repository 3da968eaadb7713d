"""Property-based: random scenario documents give either a valid Scenario or a clean
ScenarioError whose every line names the source; never another exception (issue 5)."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pycontrol.experiment.scenario import Scenario, ScenarioError, parse

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=10)
positive = st.floats(1e-4, 1.0)
point = st.lists(st.floats(-0.5, 0.5), min_size=2, max_size=2)
path_table = st.one_of(
    st.fixed_dictionaries({"kind": st.just("circle"), "centre": point, "radius": positive}),
    st.fixed_dictionaries({"kind": st.just("training_curve"), "centre": point, "radius": positive,
                           "harmonic": st.integers(0, 30)}),
    st.fixed_dictionaries({"kind": st.just("polyline"), "points": st.lists(point, min_size=0, max_size=5),
                           "corner": st.fixed_dictionaries({"eps_max": positive})}),
)
documents = st.fixed_dictionaries(
    {"path": path_table,
     "timing": st.fixed_dictionaries({"law": st.sampled_from(["fixed_period", "paper", "optimal", "raw", "x"]),
                                      "period": positive})},
    optional={"limits": st.fixed_dictionaries({}, optional={"tau_max": st.lists(positive, max_size=3),
                                                            "v_s": st.floats()}),
              "plant": st.dictionaries(st.sampled_from(["m1", "m2", "D1", "mu1", "Kp1", "tau_max1", "x"]),
                                       st.floats(-2, 10), max_size=3),
              "controllers": st.fixed_dictionaries({"compare": st.lists(
                  st.sampled_from(["taught", "mtd", "nominal", "gnn_fc", "bogus"]), max_size=3)})})


def _mutate(doc, data):
    """Replace one random leaf or add one random key: the fuzz beyond the well-formed."""
    if data.draw(st.booleans()):
        return doc
    table = data.draw(st.sampled_from([k for k, v in doc.items() if isinstance(v, dict)] or [None]))
    target = doc if table is None else doc[table]
    key = data.draw(st.one_of(st.sampled_from(sorted(target) or ["k"]), st.text(max_size=6)))
    target[key] = data.draw(values)
    return doc


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=documents, data=st.data())
def test_random_documents_give_a_scenario_or_a_clean_error(doc, data):
    doc = _mutate(doc, data)
    try:
        scenario = parse(doc, source="fuzz.toml")
    except ScenarioError as exc:
        assert exc.problems
        assert all(p.startswith("fuzz.toml: ") for p in exc.problems)
        return
    assert isinstance(scenario, Scenario)
    assert scenario.path.kind in ("circle", "training_curve", "polyline", "csv")
    assert all(math.isfinite(v) for v in scenario.plant.values())


run_documents = st.fixed_dictionaries({
    "path": st.one_of(
        st.fixed_dictionaries({"kind": st.just("circle"), "centre": st.lists(st.floats(0.1, 0.45), min_size=2,
                                                                              max_size=2),
                               "radius": st.floats(0.002, 0.05)}),
        st.fixed_dictionaries({"kind": st.just("polyline"),
                               "points": st.lists(st.lists(st.floats(0.05, 0.4), min_size=2, max_size=2),
                                                  min_size=2, max_size=4),
                               "corner": st.fixed_dictionaries({"eps_max": st.floats(1e-4, 5e-3)})})),
    "timing": st.one_of(st.fixed_dictionaries({"law": st.just("fixed_period"), "period": st.floats(0.3, 2.0)}),
                        st.fixed_dictionaries({"law": st.sampled_from(["optimal", "raw"])})),
    "limits": st.fixed_dictionaries({"tau_max": st.lists(st.floats(0.05, 3.0), min_size=2, max_size=2),
                                     "v_s": st.floats(0.01, 0.3)}),
    "controllers": st.fixed_dictionaries({"compare": st.lists(st.sampled_from(["taught", "mtd", "nominal"]),
                                                              min_size=1, max_size=2, unique=True)}),
})


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=run_documents)
def test_random_runnable_documents_run_or_fail_cleanly(doc, tmp_path_factory):
    """A document that validates either runs to a complete summary or raises one of the
    toolkit's own errors (limits that admit no motion, a path out of reach ...)."""
    from pycontrol.errors import ContourError
    from pycontrol.experiment.runner import run_scenario

    try:
        scenario = parse(doc, source="fuzz.toml")
    except ScenarioError:
        return
    try:
        result = run_scenario(scenario)
    except ContourError as exc:
        assert str(exc)
        return
    summary = result.summary()
    assert set(summary["controllers"]) == set(scenario.controllers.compare)
    result.write(tmp_path_factory.mktemp("fuzz"))
