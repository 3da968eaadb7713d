"""How the Coulomb smoothing ``v_fric`` (sgn(qd) -> tanh(qd / v_fric)) changes the results,
and that both FMU solvers cope with the stiffness mu / (v_fric M) it brings at small v_fric.

Two big-friction cases (D = 8, mu = 0.32, the paper's Table 1 case 2): the sine commands
of the plant validation (the joints reverse, briefly crossing zero speed) and a small step
the servo cannot fully follow against Coulomb friction (the joints stick, |qd| stays inside
the smoothing band, where tanh makes them creep at a speed ~ v_fric). The limit
v_fric -> 0 is represented by v_fric = 1e-7 rad/s.

Measured (CS; ME agrees within 1e-9): max |q(v_fric) - q(1e-7)| [rad]

=========  ========  ========  ========  ========
v_fric     1e-2      1e-3      1e-4      1e-5
sine       5.0e-5    1.4e-5    2.5e-6    3.4e-7
stick      8.2e-4    5.3e-4    1.2e-4    1.7e-5
=========  ========  ========  ========  ========

The default 1e-3 rad/s is thus worth ~1e-5 rad on reversals and ~5e-4 rad after a second of
stiction; convergence approaches first order in v_fric.
"""

import numpy as np
import pytest

from pycontrol.plant import simulate
from pycontrol.plant.validation import sine_commands

BIG = {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}
V_FRIC = [1e-2, 1e-3, 1e-4, 1e-5]
V_LIMIT = 1e-7


def _stick_commands():
    t = np.arange(0, 1.0005, 1e-3)
    return t, np.where(t[:, None] < 0.1, 0.0, np.array([1e-3, -8e-4])[None, :])


CASES = {"sine": sine_commands(2.0), "stick": _stick_commands()}


@pytest.fixture(scope="module")
def runs(fmu):
    """PlantResult per (case, v_fric, interface)."""
    out = {}
    for case, (t, u) in CASES.items():
        for v in V_FRIC + [V_LIMIT]:
            for interface in ("CoSimulation", "ModelExchange"):
                if interface == "ModelExchange" and v not in (1e-3, V_LIMIT):
                    continue
                out[case, v, interface] = simulate(u, t=t, params={**BIG, "v_fric": v}, interface=interface,
                                                   fmu=fmu)
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_results_converge_as_v_fric_goes_to_zero(runs, case):
    limit = runs[case, V_LIMIT, "CoSimulation"].q
    errors = [np.abs(runs[case, v, "CoSimulation"].q - limit).max() for v in V_FRIC]
    print(f"v_fric convergence [{case}]: " + ", ".join(f"{v:g}: {e:.2e}" for v, e in zip(V_FRIC, errors)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 1.2), ratios       # every decade of v_fric brings results closer, ...
    assert np.all(ratios[1:] > 4), ratios     # ... by 4x or more below the default 1e-3 ...
    assert ratios[-1] > 6 and np.all(np.diff(ratios) > 0), ratios  # ... approaching first order
    assert errors[-1] < (1e-6 if case == "sine" else 3e-5), errors
    assert errors[1] > 1e-5  # the default 1e-3 is measurably not the sgn limit


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("v", [1e-3, V_LIMIT])
def test_both_solvers_cope_with_small_v_fric(runs, case, v):
    """CVODE (BDF, the ME driver) and the embedded Dormand-Prince/Rosenbrock integrator (CS)
    agree at the default and at v_fric = 1e-7 rad/s, where the friction slope at rest is
    mu / v_fric = 3.2e6 N.m.s/rad (stiffness ~5e7 1/s on joint 2)."""
    diff = np.abs(runs[case, v, "CoSimulation"].q - runs[case, v, "ModelExchange"].q).max()
    assert diff < 5e-9, diff


def test_stiction_holds_the_joints_short_of_the_command(runs):
    """Near the sgn limit a joint comes to rest wherever its servo torque is within +-mu:
    joint 2 (Kt Kv Kp = 229 N.m/rad) never starts for a 0.8 mrad step (0.18 N.m < mu =
    0.32 N.m); joint 1 (390 N.m/rad) moves, stops short of its 1 mrad command, and its final
    torque is within the Coulomb level. With v_fric = 1e-3, tanh lets joint 2 creep."""
    r = runs["stick", V_LIMIT, "CoSimulation"]
    assert np.abs(r.qd[-1]).max() < 1e-6
    assert np.abs(r.tau[-1]).max() <= 0.32 * (1 + 1e-6)
    assert abs(r.q[-1, 1]) < 1e-7
    assert 1e-4 < r.q[-1, 0] < 1e-3 - 5e-4
    assert abs(runs["stick", 1e-3, "CoSimulation"].q[-1, 1]) > 1e-4


def test_reference_simulation_fails_cleanly_where_idas_gives_up():
    """IDAS (the CasADi reference) cannot start at rest with v_fric = 1e-7 and big friction:
    a PlantError that says why, not a CasADi traceback."""
    from pycontrol.errors import PlantError
    from pycontrol.plant import reference_simulate

    t, u = CASES["sine"]
    with pytest.raises(PlantError, match=r"reference integrator \(CasADi IDAS.*failed.*v_fric"):
        reference_simulate(u, t=t, params={**BIG, "v_fric": V_LIMIT})
