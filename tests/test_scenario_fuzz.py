"""Property-based: random scenario documents give either a valid Scenario or a clean
ScenarioError whose every line names the source; never another exception (issue 5);
runnable documents valid by construction run, and planted defects raise their own error."""

import math
import re

import pytest

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pycontrol.experiment.scenario import Scenario, ScenarioError, parse
from pycontrol.motion.phase_plane import LimitError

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
    assert all(math.isfinite(v) for v in scenario.plant.parameters.values())


# Runnable documents. Each is drawn either valid by construction (the oracle: the arm's
# reach from the paper's links, l1 = 0.25 m and l2 = 0.215 m, with margins; torque limits
# far above the plant's Coulomb friction mu = 0.0008 N.m; polylines as regular polygons of
# >= 3 points, corners of >= 60 deg and sides >= 17 mm, far longer than 1 mm corner arcs)
# or with one planted defect whose error class and named key are known in advance.
L1, L2, MU = 0.25, 0.215, 0.0008  # the paper's links [m] and the plant's default Coulomb friction [N.m]
reachable_centre = st.tuples(st.floats(0.15, 0.38), st.floats(-0.5, 1.2)).map(
    lambda ra: [round(ra[0] * math.sin(ra[1]), 6), round(ra[0] * math.cos(ra[1]), 6)])  # 0.15..0.38 m from the base
good_limits = st.fixed_dictionaries({"tau_max": st.lists(st.floats(0.5, 3.0), min_size=2, max_size=2),
                                     "v_s": st.floats(0.02, 0.3)})
controllers = st.fixed_dictionaries({"compare": st.lists(st.sampled_from(["taught", "mtd", "nominal"]),
                                                         min_size=1, max_size=2, unique=True)})


@st.composite
def polygon(draw):
    """3 to 5 vertices of a regular polygon (circumradius 1-5 cm) about a reachable
    centre, open or closed: every vertex stays 0.1..0.43 m from the base."""
    centre, size = draw(reachable_centre), draw(st.floats(0.01, 0.05))
    count, turn = draw(st.integers(3, 5)), draw(st.floats(0, 2 * math.pi))
    points = [[centre[0] + size * math.cos(turn + 2 * math.pi * k / count),
               centre[1] + size * math.sin(turn + 2 * math.pi * k / count)] for k in range(count)]
    if draw(st.booleans()):
        points.append(points[0])
    return {"kind": "polyline", "points": points, "corner": {"eps_max": draw(st.floats(1e-4, 1e-3))}}


circle = st.builds(lambda c, r: {"kind": "circle", "centre": c, "radius": r}, reachable_centre, st.floats(0.002, 0.05))
circle_timing = st.one_of(st.fixed_dictionaries({"law": st.just("fixed_period"), "period": st.floats(0.3, 2.0)}),
                          st.fixed_dictionaries({"law": st.sampled_from(["optimal", "raw"])}))
valid_documents = st.one_of(
    st.fixed_dictionaries({"path": circle, "timing": circle_timing, "limits": good_limits, "controllers": controllers}),
    st.fixed_dictionaries({"path": polygon(), "timing": st.fixed_dictionaries({"law": st.sampled_from(["optimal", "paper", "raw"])}),
                           "limits": good_limits, "controllers": controllers}))


def _planted(kind, doc, data):
    """Plant one defect of ``kind`` in the valid ``doc``; return (doc, error class, regex
    the message must match: it names the key or the point)."""
    if kind == "out_of_reach":  # a circle reaching beyond l1 + l2
        distance = data.draw(st.floats(L1 + L2 + 0.01, 0.6))
        doc["path"] = {"kind": "circle", "centre": [0.0, distance], "radius": data.draw(st.floats(0.002, 0.05))}
        return doc, ScenarioError, r"fuzz\.toml: path: .*m from the base, beyond l1 \+ l2 = 0\.465 m: out of reach"
    if kind == "polyline_fixed_period":  # a time law for closed paths on an open polyline
        doc["path"], doc["timing"] = data.draw(polygon()), {"law": "fixed_period", "period": 1.0}
        return doc, ScenarioError, r"fuzz\.toml: timing\.law = 'fixed_period': only for closed paths"
    if kind == "repeated_point":
        doc["path"], doc["timing"] = data.draw(polygon()), {"law": "optimal"}
        at = data.draw(st.integers(0, len(doc["path"]["points"]) - 2))
        doc["path"]["points"].insert(at + 1, list(doc["path"]["points"][at]))
        return doc, ScenarioError, rf"fuzz\.toml: path: points {at} and {at + 1} repeat"
    if kind == "torque_below_friction":  # a limit law with tau_max_j below the Coulomb friction
        joint = data.draw(st.integers(0, 1))
        doc["limits"]["tau_max"][joint] = data.draw(st.floats(1e-5, 0.9 * MU))
        if doc["timing"]["law"] not in ("optimal", "paper"):
            doc["timing"] = {"law": "optimal"}
        return doc, LimitError, rf"tau_max{joint + 1} = .* does not exceed the Coulomb \(static\) friction mu{joint + 1}"
    if kind == "bad_speed":
        doc["limits"]["v_s"] = data.draw(st.sampled_from([0.0, -0.1, float("nan")]))
        return doc, ScenarioError, r"fuzz\.toml: limits\.v_s = "
    if kind == "unknown_controller":
        doc["controllers"]["compare"] = ["nominal", "bogus"]
        return doc, ScenarioError, r"fuzz\.toml: controllers\.compare"
    raise AssertionError(kind)


DEFECTS = ("out_of_reach", "polyline_fixed_period", "repeated_point", "torque_below_friction", "bad_speed",
           "unknown_controller")


def test_random_valid_runnable_documents_run_to_a_complete_summary(tmp_path_factory):
    """A document valid by construction runs to a complete summary with no error at all
    (the oracle above says it is runnable). At least 10 must have run: a run in which the
    examples error, or are skipped, cannot pass."""
    from pycontrol.experiment.runner import run_scenario

    ran = []

    @settings(max_examples=12, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(doc=valid_documents)
    def check(doc):
        result = run_scenario(parse(doc, source="fuzz.toml"))
        summary = result.summary()
        assert set(summary["controllers"]) == set(doc["controllers"]["compare"])
        assert all(math.isfinite(m["e_rms_cart_mm"]) for m in summary["controllers"].values())
        result.write(tmp_path_factory.mktemp("fuzz"))
        ran.append((doc["path"]["kind"], doc["timing"]["law"]))

    check()
    print(f"fuzz: {len(ran)} valid documents ran: {sorted(set(ran))}")
    assert len(ran) >= 10, ran


@pytest.mark.parametrize("kind", DEFECTS)
def test_random_documents_with_a_planted_defect_raise_its_own_error_naming_the_key(kind):
    """The planted defect raises its own error class (not merely some ContourError), and
    the message names the key (or the point) at fault; at least 5 examples per kind."""
    from pycontrol.experiment.runner import run_scenario

    raised = []

    @settings(max_examples=6, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(doc=valid_documents, data=st.data())
    def check(doc, data):
        doc, error, message = _planted(kind, doc, data)
        with pytest.raises(error) as caught:
            run_scenario(parse(doc, source="fuzz.toml"))
        assert type(caught.value) is error, (kind, type(caught.value), caught.value)
        text = "\n".join(caught.value.problems) if error is ScenarioError else str(caught.value)
        assert re.search(message, text), (kind, message, text)
        raised.append(text.splitlines()[0][:100])

    check()
    print(f"{kind}: {len(raised)} raised, e.g. {raised[0]}")
    assert len(raised) >= 5, raised
