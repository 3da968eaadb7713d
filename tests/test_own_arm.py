"""Your own arm in Modelica (docs/own-arm.md): the shipped variant package
``scenarios/data/tool_arm/ContourArm`` (a 0.3 kg tool at the tip, parameter ``m_tip``) as
the one source of the plant FMU and the controllers, built, run, checked and exported;
packages that break the FMU contract refused with the file and what is wrong.

Oracles: the point mass's torques written by hand (Lagrange: ``J^T m a_tip``), fmpy's FMU
validator, the exact model's floor (the nominal inverse of the plant's own equations),
the plant's reference simulation (check-plant), and fmpy's SSP runner against the run's
CSV (the one-step offset of tests/test_export.py)."""

import json
import math
import shutil
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from pycontrol.cli import main
from pycontrol.resources import modelica_dir, scenario_dir

SCENARIO = "tool_circle"
PACKAGE = scenario_dir() / "data" / "tool_arm" / "ContourArm"
#: the exact model's floor on Table 1's 10 s circle [mm] (the issue's bound)
FLOOR_MM = 1e-5

pytestmark = pytest.mark.xdist_group("own arm")  # one worker builds the variant's FMUs once


def test_the_derived_model_of_the_tool_package_adds_a_point_mass_at_the_tip():
    """The tool package's inverse minus the shipped one's, at random states, is the torque
    of a point mass m_tip at the tip of link 2 (arm length l1, l2), written by hand."""
    from pycontrol.model.dynamics import NominalModel

    tool, shipped = NominalModel(modelica=str(PACKAGE)), NominalModel()
    m, l1, l2 = tool.parameters["m_tip"], tool.parameters["l1"], tool.parameters["l2"]
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-2, 2, (40, 2)), rng.uniform(-1, 1, (40, 2)), rng.uniform(-5, 5, (40, 2))
    extra = tool.inverse(q, qd, qdd)["torque"] - shipped.inverse(q, qd, qdd)["torque"]
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    by_hand = np.column_stack([
        m * (l1 ** 2 + l2 ** 2 + 2 * l1 * l2 * c2) * qdd[:, 0] + m * (l2 ** 2 + l1 * l2 * c2) * qdd[:, 1]
        - m * l1 * l2 * s2 * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2),
        m * (l2 ** 2 + l1 * l2 * c2) * qdd[:, 0] + m * l2 ** 2 * qdd[:, 1] + m * l1 * l2 * s2 * qd[:, 0] ** 2])
    np.testing.assert_allclose(extra, by_hand, rtol=1e-9, atol=1e-12)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """``pycontrol build-fmu --modelica`` of the tool package, FMI 3.0 and 2.0."""
    folder = tmp_path_factory.mktemp("tool_fmus")
    out = {3: folder / "ToolArm.fmu", 2: folder / "ToolArm-fmi2.fmu"}
    for version, path in out.items():
        assert main(["build-fmu", "--modelica", str(PACKAGE), "--fmi-version", str(version), "--out", str(path)]) == 0
    return out


def test_build_fmu_modelica_builds_both_versions_recording_their_source(built):
    from pycontrol.plant.fmu.description import recorded_source
    from pycontrol.plant.package import ModelicaPackage

    package = ModelicaPackage.at(PACKAGE)
    for version, path in built.items():
        assert validate_fmu(str(path)) == [], path
        description = fmpy.read_model_description(str(path))
        assert description.fmiVersion == f"{version}.0"
        assert "m_tip" in {v.name for v in description.modelVariables if v.causality == "parameter"}
        recorded = recorded_source(zipfile.ZipFile(path).read("modelDescription.xml"))
        assert recorded == {"package": "ContourArm", "model": "ContourArm.ServoArm", "sha256": package.digest}
    assert package.digest != ModelicaPackage.shipped().digest


def test_check_plant_passes_against_its_own_source_and_names_it(built, capsys):
    assert main(["check-plant", "--fmu", str(built[3]), "--modelica", str(PACKAGE), "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert f"{PACKAGE}" in out and "the FMU's own source" in out and "plant: ok" in out
    assert main(["check-plant", "--fmu", str(built[3]), "--duration", "0.5"]) == 1  # against the shipped package
    out = capsys.readouterr().out
    assert "ContourArm (shipped)" in out and "built from another source" in out and "FAILED" in out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``pycontrol run`` of the tool scenario, and of the same with the shipped controllers'
    model (its [nominal] table dropped); the summaries and what validate printed."""
    folder = tmp_path_factory.mktemp("tool_runs")
    text = (scenario_dir() / f"{SCENARIO}.toml").read_text()
    shipped_nominal = folder / "tool_shipped_nominal.toml"
    shipped_nominal.write_text(text.replace('[nominal]\nmodelica = "data/tool_arm/ContourArm"\n', "")
                               .replace('"data/tool_arm/ContourArm"', json.dumps(str(PACKAGE))))
    assert "\n[nominal]" not in shipped_nominal.read_text()
    out = {}
    for name, source in ((SCENARIO, SCENARIO), ("shipped_nominal", str(shipped_nominal))):
        assert main(["run", source, "--out", str(folder / name)]) == 0
        summary = next((folder / name).glob("*/summary.json"))
        out[name] = json.loads(summary.read_text()), summary.parent
    return out


def test_a_scenario_from_one_package_reaches_the_exact_floor_and_records_its_sources(runs):
    from pycontrol.plant.package import ModelicaPackage

    summary, folder = runs[SCENARIO]
    error = summary["controllers"]["nominal"]["e_rms_cart_mm"]
    print(f"tool arm, plant and nominal from its package: nominal E_rms {error:.3g} mm")
    assert error <= FLOOR_MM
    digest = ModelicaPackage.at(PACKAGE).digest
    assert summary["plant"]["sha256"] == summary["nominal"]["sha256"] == digest
    assert summary["plant"]["parameters"]["m_tip"] == 0.3 and summary["nominal"]["parameters"]["m_tip"] == 0.3
    assert summary["notes"] == []
    page = (folder / "index.html").read_text()
    assert digest[:12] in page and "m_tip" in page


def test_the_shipped_controllers_model_misses_the_tool_and_says_so(runs, capsys):
    (ours, _), (shipped, folder) = runs[SCENARIO], runs["shipped_nominal"]
    exact, missed = (s["controllers"]["nominal"]["e_rms_cart_mm"] for s in (ours, shipped))
    print(f"tool arm with the shipped controllers' model: nominal E_rms {missed:.3g} mm (its own: {exact:.3g} mm)")
    assert missed > 100 * exact
    assert len(shipped["notes"]) == 1 and "plant.m_tip" in shipped["notes"][0]
    assert "ContourArm (shipped)" in shipped["notes"][0]
    assert shipped["nominal"]["shipped"] and "m_tip" not in shipped["nominal"]["parameters"]
    assert main(["validate", str(folder.parent.parent / "tool_shipped_nominal.toml")]) == 0
    err = capsys.readouterr().err
    assert err.count("plant.m_tip") == 1 and "the controllers do not see it" in err  # said once
    assert "m_tip" in (folder / "index.html").read_text()


def test_nominal_parameters_are_checked_against_the_nominal_package(tmp_path, capsys):
    text = (scenario_dir() / f"{SCENARIO}.toml").read_text().replace(
        '"data/tool_arm/ContourArm"', json.dumps(str(PACKAGE)))
    ok = tmp_path / "ok.toml"
    ok.write_text(text.replace('[nominal]\n', '[nominal]\nparameters = { m_tip = 0.25 }\n'))
    assert main(["validate", str(ok)]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('[nominal]\nmodelica = ' + json.dumps(str(PACKAGE)) + '\n',
                                '[nominal]\nparameters = { m_tip = 0.25 }\n'))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("nominal.parameters.m_tip: unknown parameter") == 1, err


def test_export_takes_every_fmu_from_the_plant_package(runs, tmp_path):
    """Both plant FMUs and the SSP's plant come from the tool package; fmpy's SSP runner runs
    the system and follows the run's CSV but for the first step's hold (tests/test_export.py
    measured 8.5e-5 rad on the shipped arm; below 1e-9 rad after 1 s)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    from pycontrol.plant.fmu.description import recorded_source
    from pycontrol.plant.package import ModelicaPackage

    out = tmp_path / "export"
    assert main(["export", SCENARIO, "--controller", "nominal", "--out", str(out)]) == 0
    digest = ModelicaPackage.at(PACKAGE).digest
    for name in ("ServoArm.fmu", "ServoArm-fmi2.fmu"):
        assert recorded_source(zipfile.ZipFile(out / name).read("modelDescription.xml"))["sha256"] == digest
    with zipfile.ZipFile(out / "system.ssp") as ssp:
        assert ssp.read("resources/ServoArm-fmi2.fmu") == (out / "ServoArm-fmi2.fmu").read_bytes()
    binding = read_ssd(str(out / "system.ssp")).system.parameterBindings[0].parameterValues[0]
    result = simulate_ssp(str(out / "system.ssp"), stop_time=10.0, step_size=1e-3, parameter_set=binding)
    _, folder = runs[SCENARIO]
    q_run = _csv_columns(folder / "nominal.csv", ("q1", "q2"))
    n = q_run.shape[0] - 1  # row k of the runner: after the step from t_k
    q = np.column_stack([result["plant.q1"], result["plant.q2"]])[:n]
    error = np.abs(q - q_run[1:n + 1]).max(axis=1)
    print(f"tool arm, fmpy SSP runner: max|q - run| {error.max():.2e} rad, after 1 s {error[1000:].max():.2e} rad")
    assert error.max() <= 2e-4 and error[1000:].max() <= 1e-9


def test_an_fmu_of_another_source_is_exported_alone_and_says_what_it_leaves_out(built, tmp_path, capsys):
    """The tool arm's FMU given with --fmu to a scenario whose plant is the shipped package:
    its FMI 2.0 plant cannot be built from the file, so it and system.ssp are left out,
    said on the console and in export.json; nothing of the shipped source is mixed in."""
    out = tmp_path / "export"
    assert main(["export", "table1_case1", "--controller", "nominal", "--fmu", str(built[3]), "--out", str(out),
                 "-q"]) == 0
    said = capsys.readouterr()
    assert (out / "ServoArm.fmu").read_bytes() == built[3].read_bytes()
    assert not (out / "ServoArm-fmi2.fmu").exists() and not (out / "system.ssp").exists()
    record = json.loads((out / "export.json").read_text())
    assert {"plant_fmi2", "system"} <= set(record["left_out"]), record
    assert "left out system.ssp" in said.out and "no system.ssp" in said.out


def _csv_columns(path, names) -> np.ndarray:
    """The columns ``names`` of a run's CSV (headers ``name[unit]``), (N, len(names))."""
    head = path.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    index = {h.split("[")[0]: i for i, h in enumerate(head)}
    return data[:, [index[n] for n in names]]


def _broken(tmp_path, edit) -> str:
    """A copy of the shipped package with ``edit(text of ServoArm.mo)`` applied."""
    package = tmp_path / "ContourArm"
    shutil.copytree(modelica_dir() / "ContourArm", package)
    top = package / "ServoArm.mo"
    top.write_text(edit(top.read_text()))
    return str(package)


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace('output Real q1(quantity="Angle"', 'output Real q_1(quantity="Angle"')
     .replace("q1 = arm.q1;", "q_1 = arm.q1;").replace("sin(q1)", "sin(q_1)").replace("cos(q1)", "cos(q_1)")
     .replace("sin(q1 + q2)", "sin(q_1 + q2)").replace("cos(q1 + q2)", "cos(q_1 + q2)"),
     "ServoArm.mo: ContourArm.ServoArm has no output 'q1' [rad] (did you mean 'q_1'?); the FMU contract needs it"),
    (lambda t: t.replace('  parameter Types.Mass m2(min=0) = 2.19 "Mass of link 2 (> 0)";\n', ""),
     "ServoArm.mo, line 50: pymoca could not flatten ContourArm.ServoArm: Unable to resolve m2"),
    (lambda t: t.replace("  axis1.u = u1;", "  axis1.u = u1 +;"), "ServoArm.mo, line 54: cannot parse"),
    (lambda t: t.replace('output Real x(quantity="Length", unit="m")', 'output Real x(quantity="Length", unit="mm")'),
     "output 'x' has unit 'mm'; the FMU contract needs 'm'"),
], ids=["output renamed", "parameter removed", "syntax error", "wrong unit"])
def test_a_package_that_breaks_the_contract_is_refused_with_the_file(tmp_path, capsys, edit, expected):
    package = _broken(tmp_path, edit)
    assert main(["build-fmu", "--modelica", package, "--out", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err, err
    scenario = tmp_path / "s.toml"
    scenario.write_text('[path]\nkind = "circle"\ncentre = [0.28, 0.12]\nradius = 0.02\n'
                        '[timing]\nlaw = "fixed_period"\nperiod = 10.0\n'
                        '[plant]\nmodelica = "ContourArm"\n[controllers]\ncompare = ["nominal"]\n')
    assert main(["validate", str(scenario)]) == 2
    err = capsys.readouterr().err
    assert f"{scenario}: plant.modelica: " in err and expected in err and "Traceback" not in err, err
    assert not (tmp_path / "x.fmu").exists()


def test_a_folder_that_is_not_a_package_is_refused_by_name(tmp_path, capsys):
    assert main(["build-fmu", "--modelica", str(tmp_path), "--out", str(tmp_path / "x.fmu")]) == 2
    assert f"not a Modelica package: {tmp_path} has no package.mo" in capsys.readouterr().err
    assert main(["info", str(PACKAGE)]) == 0
    out = capsys.readouterr().out
    assert "m_tip" in out and "kg" in out and ">= 0" in out and "FMU contract  kept" in out


def test_a_packages_parameters_are_read_again_when_a_file_changes(tmp_path):
    """The cached parameter declarations follow the package's files: the oracle is the
    edited source itself (m2's declared value, 2.19 in the shipped file, set to 2.5)."""
    from pycontrol.cache import Cache, using
    from pycontrol.plant.package import ModelicaPackage
    from pycontrol.plant.parameters import package_parameter_info

    folder = tmp_path / "ContourArm"
    shutil.copytree(modelica_dir() / "ContourArm", folder)
    top = folder / "ServoArm.mo"
    shipped = '  parameter Types.Mass m2(min=0) = 2.19 "Mass of link 2 (> 0)";'
    assert shipped in top.read_text()
    with using(Cache(tmp_path / "cache")):
        first = package_parameter_info(ModelicaPackage.at(folder))
        assert package_parameter_info(ModelicaPackage.at(folder)) == first  # from the cache
        top.write_text(top.read_text().replace(shipped, shipped.replace("2.19", "2.5")))
        edited = package_parameter_info(ModelicaPackage.at(folder))
    assert first["m2"].start == 2.19 and edited["m2"].start == 2.5
    assert first["m2"].max == math.inf and first["m2"].min == 0.0
    assert {k: v for k, v in edited.items() if k != "m2"} == {k: v for k, v in first.items() if k != "m2"}
