"""Compiled row kernels (pycontrol.kernels) give what CasADi's virtual machine gives, bit
for bit: several outputs, structural zeros in an output, a row count that is not a
multiple of the block, parameters as the last input."""

import casadi as ca
import numpy as np

from pycontrol.kernels import BLOCK, evaluate_rows


def test_rows_match_the_virtual_machine_with_sparse_outputs_and_a_partial_block():
    x, y, p = ca.SX.sym("x", 2), ca.SX.sym("y", 3), ca.SX.sym("p", 2)
    out1 = ca.vertcat(p[0] * ca.sin(x[0]) + y[2], ca.SX(0), ca.exp(-x[1] ** 2) * p[1])  # a structural zero
    out2 = ca.vertcat(ca.SX(0), ca.SX(0), x[0] * y[0] - x[1] * y[1], ca.SX(0))
    f = ca.Function("kernel_test_sparse", [x, y, p], [out1, out2])
    rng = np.random.default_rng(7)
    n = BLOCK + 37
    xs, ys, theta = rng.normal(size=(n, 2)), rng.normal(size=(n, 3)), np.array([1.5, -0.25])
    rows = evaluate_rows(f, [xs, ys], theta)
    vm = [np.asarray(v).T for v in f(xs.T, ys.T, theta)]
    assert [r.shape for r in rows] == [(n, 3), (n, 4)]
    for r, v in zip(rows, vm):
        np.testing.assert_array_equal(r, v)
