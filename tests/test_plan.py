"""Excitation design (pycontrol.learning.excitation, experiment/plans.py, `pycontrol plan`,
[training] design): the designed plan meets its constraints along the trajectories the
builders make of it, is better conditioned for the identification than the shipped region
plan, round-trips through the scenario loader; bad options are refused clearly.

A reduced design (few circles, one start, few phases) keeps it fast; the checks are
independent of the design's own formulation: torque from NominalModel.inverse, reach from
ArmKinematics, reversals counted along builders' trajectories, information from
identify.scaled_jacobian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pycontrol.experiment import builders, plans
from pycontrol.experiment.scenario import Limits, ScenarioError, load, parse
from pycontrol.learning import excitation, identify
from pycontrol.model.dynamics import NominalModel, default_parameters
from pycontrol.model.kinematics import ArmKinematics

#: the module's tests share one design (the ``designed`` fixture): one worker makes it
pytestmark = pytest.mark.xdist_group("plan design")

REGION = (0.29, 0.14, 0.08)
TAU_MAX = (2.0, 1.0)


@pytest.fixture(scope="module")
def model():
    return NominalModel(sign_smoothing=default_parameters()["v_fric"])


@pytest.fixture(scope="module")
def options():
    return excitation.DesignOptions(region=REGION, motions=3, starts=1, samples=48, tau_max=TAU_MAX, seed=0)


@pytest.fixture(scope="module")
def designed(model, options):
    return excitation.design(model, options)


@pytest.fixture(scope="module")
def plan_file(designed, tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "designed.toml"
    path.write_text(excitation.plan_toml(designed), encoding="utf-8")
    return path


def _trajectories(path, model):
    return plans.plan_trajectories(plans.read_plan(path), base_dir=path.parent, model=model,
                                   limits=Limits(tau_max=list(TAU_MAX)))


def _condition(model, trajectories, directions):
    q, qd, qdd = plans.plan_samples(trajectories, 100.0)
    _, jac = identify.scaled_jacobian(model, q, qd, qdd)
    s = np.linalg.svd(jac @ directions, compute_uv=False)
    return float(s[0] ** 2 / s[-1] ** 2), float(np.sum(np.log(s ** 2)))


def test_designed_plan_meets_its_constraints_along_the_built_trajectories(designed, plan_file, model, options):
    kin = ArmKinematics.of(model)
    half = REGION[2] / 2 + options.reach_beyond
    trajectories = _trajectories(plan_file, model)
    assert len(trajectories) == options.motions
    for traj in trajectories:
        s = traj.sample(1e-3)
        torque = np.abs(model.inverse(s.q, s.qd, s.qdd)["torque"]).max(axis=0)
        assert np.all(torque <= np.array(TAU_MAX)), torque
        kin.check_reachable(s.p)  # within the reach and the minimum elbow angle
        assert np.all(np.abs(s.p - np.array(REGION[:2])) <= half + 1e-9)
        assert np.hypot(*s.v.T).max() <= options.speed_max * (1 + 1e-6)
        for j in range(2):
            v = s.qd[:, j][s.qd[:, j] != 0]
            assert np.count_nonzero(np.sign(v[1:]) != np.sign(v[:-1])) >= 2, f"joint {j + 1} reversals"
    assert sum(t.duration for t in trajectories) <= options.duration + 1e-9
    assert 0 <= designed.beyond <= options.reach_beyond + 1e-9
    assert designed.seconds < 60
    assert excitation.check_plan(model, designed.motions, options) == []


def test_designed_plan_is_better_conditioned_than_the_shipped_region_plan(plan_file, model, designed):
    directions = excitation.determinable_directions(model)
    shipped = plans.shipped_region_plan()
    cond_designed, logdet_designed = _condition(model, _trajectories(plan_file, model), directions)
    cond_shipped, logdet_shipped = _condition(model, _trajectories(shipped, model), directions)
    assert cond_designed < cond_shipped
    assert logdet_designed > logdet_shipped
    # the design's own figures are those along the built trajectories
    assert designed.figures.condition == pytest.approx(cond_designed, rel=1e-6)


def test_plan_round_trips_through_the_scenario_loader(plan_file, designed, fmu_path):
    scenario_file = plan_file.parent / "uses_plan.toml"
    scenario_file.write_text(
        'path = { kind = "circle", centre = [0.29, 0.14], radius = 0.02 }\n'
        'timing = { law = "fixed_period", period = 10.0 }\n'
        'controllers = { compare = ["nominal", "gnn_fc"] }\n'
        f'[training]\nplan = "{plan_file.name}"\n', encoding="utf-8")
    scenario = load(scenario_file, fmu=fmu_path)
    motions = scenario.training.motions
    assert len(motions) == len(designed.motions)
    for spec, m in zip(motions, designed.motions):
        assert spec.path.kind == "circle" and spec.law == "fixed_period"
        assert tuple(spec.path.centre) == m.centre and spec.path.radius == m.radius
        assert spec.period == m.period and spec.path.direction == m.direction
        assert spec.path.start_angle == m.start_angle
    assert designed.record() == excitation.Design.from_record(designed.record()).record()


@pytest.mark.parametrize("changes, words", [
    ({"region": (0.29, 0.14, -0.01)}, "region size"),
    ({"region": (0.29, 0.14)}, "region"),
    ({"motions": 0}, "motions"),
    ({"tau_max": (2.0,)}, "tau_max"),
    ({"margin": 1.0}, "margin"),
    ({"reach_beyond": -0.01}, "reach_beyond"),
    ({"period": (5.0, 2.0)}, "period"),
    ({"motions": 4, "duration": 3.0}, "duration"),
])
def test_bad_options_are_refused_naming_the_option(changes, words):
    with pytest.raises(excitation.DesignError, match=words):
        excitation.DesignOptions(**{"region": REGION, **changes})


def test_a_region_out_of_reach_is_refused(model):
    with pytest.raises(excitation.DesignError, match="reach"):
        excitation.design(model, excitation.DesignOptions(region=(0.6, 0.0, 0.05), starts=1, samples=32))


def test_cli_refuses_bad_options(capsys):
    from pycontrol.cli import main

    assert main(["plan", "--region", "0.29,0.14", "--out", "x.toml", "--no-cache"]) == 2
    assert "--region '0.29,0.14': expected 3 comma-separated numbers" in capsys.readouterr().err
    assert main(["plan", "--region", "0.29,0.14,0.08", "--tau-max", "2,-1", "--out", "x.toml", "--no-cache"]) == 2
    assert "tau_max[1] = -1.0: must be > 0" in capsys.readouterr().err


def _scenario_doc(training: dict) -> dict:
    return {"path": {"kind": "circle", "centre": [0.29, 0.14], "radius": 0.02},
            "timing": {"law": "fixed_period", "period": 10.0}, "training": training}


def test_scenario_design_table_is_validated(fmu_path, tmp_path):
    (tmp_path / "p.toml").write_text('[training]\npath = { kind = "circle", centre = [0.29, 0.14], radius = 0.02 }\n')
    with pytest.raises(ScenarioError, match=r"training = .*give design or plan, not both"):
        parse(_scenario_doc({"plan": "p.toml", "design": {"region": [0.29, 0.14, 0.08]}}), base_dir=tmp_path,
              fmu=fmu_path)
    with pytest.raises(ScenarioError, match=r"training\.design\.region = .*must be > 0"):
        parse(_scenario_doc({"design": {"region": [0.29, 0.14, 0.0]}}), fmu=fmu_path)
    with pytest.raises(ScenarioError, match=r"training\.design\.motion: unknown key \(did you mean 'motions'\?\)"):
        parse(_scenario_doc({"design": {"region": [0.29, 0.14, 0.08], "motion": 2}}), fmu=fmu_path)
    scenario = parse(_scenario_doc({"design": {"region": [0.29, 0.14, 0.08], "motions": 2, "seed": 1}}),
                     fmu=fmu_path)
    assert scenario.training.design.motions == 2 and scenario.training.motions == []


def test_builders_resolve_a_design_once_cached_by_content(fmu_path, tmp_path, monkeypatch, model):
    from pycontrol.cache import Cache
    from pycontrol.experiment import designs

    cache = Cache(tmp_path / "cache")
    reduced = designs.design_options
    monkeypatch.setattr(designs, "design_options", lambda table, limits: reduced(table, limits, starts=1, samples=32))
    real = designs.cached_design
    calls = []

    def counted(options, model, *, cache=None, log=None):
        calls.append(options)
        return real(options, model, cache=cache_for_test, log=log)

    cache_for_test = cache
    monkeypatch.setattr(designs, "cached_design", counted)
    runs = []
    design = excitation.design
    monkeypatch.setattr(excitation, "design", lambda *a, **k: runs.append(1) or design(*a, **k))
    scenario = parse(_scenario_doc({"design": {"region": [0.29, 0.14, 0.08], "motions": 2}}), fmu=fmu_path)
    first = builders.training_motions(scenario, base_dir=tmp_path, model=model)
    second = builders.training_motions(scenario, base_dir=tmp_path, model=model)
    assert len(first) == 2 and len(calls) == 2 and len(runs) == 1  # designed once, then from the cache
    assert [r for _, r in first] == [r for _, r in second]
    assert all(r["path"]["kind"] == "circle" and r["law"]["law"] == "fixed_period" for _, r in first)
    assert all(math.isfinite(t.duration) for t, _ in first)
