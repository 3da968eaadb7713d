"""The FMU's directional and adjoint derivatives (Model Exchange, through fmpy's
getDirectionalDerivative / getAdjointDerivative) against central finite differences of the
FMU's own derivatives and outputs, at states in and out of torque saturation and at
velocities near and far from the Coulomb smoothing band; FMI 3.0 and FMI 2.0 (which has
directional derivatives only)."""

import ctypes

import numpy as np
import pytest

from pycontrol.plant.fmi_versions import open_fmu

DERIVATIVES = ["der(arm.q1)", "der(arm.q2)", "der(arm.qd1)", "der(arm.qd2)"]
OUTPUTS = ["q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2", "x", "y"]


@pytest.fixture
def model(any_fmu):
    """An initialized Model Exchange instance in continuous-time mode, big friction."""
    inst = open_fmu(any_fmu.description, any_fmu._dir, "ModelExchange", lambda status, message: None,
                    instance_name="derivatives")
    fmu = any_fmu
    inst.setFloat64([fmu.vr[k] for k in ("D1", "D2", "mu1", "mu2")], [8.0, 8.0, 0.32, 0.32])
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    inst.enterContinuousTimeMode()
    yield inst
    inst.terminate()
    inst.freeInstance()


def _evaluate(inst, vr, x, u, unknowns):
    states = (ctypes.c_double * len(x))(*x)
    inst.setContinuousStates(states, len(x))
    inst.setFloat64([vr["u1"], vr["u2"]], list(u))
    return np.array(inst.getFloat64([vr[n] for n in unknowns]))


def _finite_difference_jacobian(inst, vr, x, u, unknowns, step=1e-7):
    """d unknowns / d [x; u], central differences, step relative to each known's size."""
    z = np.r_[x, u]
    cols = []
    for j in range(z.size):
        h = step * max(1.0, abs(z[j]))
        plus, minus = z.copy(), z.copy()
        plus[j] += h
        minus[j] -= h
        cols.append((_evaluate(inst, vr, plus[:4], plus[4:], unknowns)
                     - _evaluate(inst, vr, minus[:4], minus[4:], unknowns)) / (2 * h))
    return np.column_stack(cols)


POINTS = {
    # q1, q2, qd1, qd2, u1, u2
    "linear, moving": ([0.3, -0.7, 0.4, -0.6], [0.318, -0.726]),  # |tau| < tau_max
    "both saturated": ([0.3, -0.7, 0.4, -0.6], [0.5, -1.0]),
    "slow, in the Coulomb band": ([1.1, 0.4, 2e-4, -5e-4], [1.1001, 0.3999]),
}


@pytest.mark.parametrize("point", list(POINTS))
def test_directional_and_adjoint_derivatives_match_finite_differences(any_fmu, model, point):
    fmu = any_fmu
    x, u = POINTS[point]
    vr = fmu.vr
    unknowns = DERIVATIVES + OUTPUTS
    knowns = ["arm.q1", "arm.q2", "arm.qd1", "arm.qd2", "u1", "u2"]
    assert set(knowns[:4]) == set(fmu.states)
    fd = _finite_difference_jacobian(model, vr, x, u, unknowns)
    _evaluate(model, vr, x, u, unknowns)  # back at the point itself
    uvr, kvr = [vr[n] for n in unknowns], [vr[n] for n in knowns]
    rng = np.random.default_rng(7)
    scale = np.abs(fd).max(axis=1, keepdims=True) + 1e-12  # per-row size of the derivatives
    for _ in range(5):
        seed = rng.standard_normal(len(knowns))
        forward = np.array(model.getDirectionalDerivative(uvr, kvr, list(seed)))
        np.testing.assert_allclose(forward / scale[:, 0], fd @ seed / scale[:, 0], rtol=0, atol=1e-7)
        if fmu.description.fmiVersion == "2.0":
            continue  # FMI 2.0 has no adjoint derivatives
        adjoint_seed = rng.standard_normal(len(unknowns)) / scale[:, 0]
        # fmpy 0.3.32 sizes the adjoint result by the unknowns unless told (the FMU refuses that)
        backward = np.array(model.getAdjointDerivative(uvr, kvr, list(adjoint_seed), nSensitivity=len(kvr)))
        np.testing.assert_allclose(backward, fd.T @ adjoint_seed, rtol=1e-6,
                                   atol=1e-6 * np.abs(backward).max())
    # one column at a time is the whole Jacobian
    full = np.column_stack([model.getDirectionalDerivative(uvr, kvr, list(e)) for e in np.eye(len(knowns))])
    print(f"[{point}] max |J_fmu - J_fd| / row scale = {(np.abs(full - fd) / scale).max():.1e}")
    np.testing.assert_allclose(full / scale, fd / scale, rtol=0, atol=1e-7)  # measured 2e-9
    if point == "both saturated":  # saturated torque does not depend on the command
        np.testing.assert_array_equal(full[unknowns.index("tau1"), 4:], 0.0)
    if point == "slow, in the Coulomb band":  # friction slope mu / v_fric dominates d(qdd)/d(qd)
        assert abs(full[unknowns.index("der(arm.qd2)"), 3]) > 1e3


def test_dependencies_declared_match_the_jacobian_sparsity(any_fmu, model):
    fmu = any_fmu
    """ModelStructure's dependencies are exactly the non-zeros of the Jacobian at a generic
    point (der(q) depends on qd only, x and y on q only, qdd and tau on states and inputs)."""
    vr = fmu.vr
    knowns = ["arm.q1", "arm.q2", "arm.qd1", "arm.qd2", "u1", "u2"]
    x, u = POINTS["linear, moving"]
    _evaluate(model, vr, x, u, OUTPUTS)
    kvr = [vr[n] for n in knowns]
    declared = {o.variable.name: {d.name for d in (o.dependencies or [])}
                for o in fmu.description.outputs + fmu.description.derivatives}
    for name in DERIVATIVES + OUTPUTS:
        row = np.array([model.getDirectionalDerivative([vr[name]], kvr, list(e))[0] for e in np.eye(6)])
        assert {knowns[j] for j in np.flatnonzero(row)} == declared[name], name
    assert declared["x"] == {"arm.q1", "arm.q2"} and declared["der(arm.q1)"] == {"arm.qd1"}
