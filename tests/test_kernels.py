"""Compiled row kernels (pycontrol.kernels) give what CasADi's virtual machine gives, bit
for bit: several outputs, structural zeros in an output, a row count that is not a
multiple of the block, parameters as the last input; a cached kernel loads without being
built again."""

import casadi as ca
import numpy as np
import pytest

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


def test_a_cached_row_kernel_loads_without_building_the_map_or_its_code(tmp_path, monkeypatch):
    """In a new process (the in-process memo cleared) a row kernel the cache holds is
    loaded by what it is made from: neither the map nor its C source is built, and the
    values are the virtual machine's; another function gets a kernel of its own."""
    from pycontrol import kernels
    from pycontrol.cache import Cache

    cache = Cache(tmp_path)
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    f = ca.Function("kernel_test_cached", [x, p], [p[0] * ca.cos(x[0]) - x[1] ** 3])
    xs, theta = np.random.default_rng(5).normal(size=(BLOCK + 5, 2)), np.array([0.75])
    first = evaluate_rows(f, [xs], theta, cache=cache)[0]
    monkeypatch.setattr(kernels, "_row_kernels", {})

    def refused(*args, **kwargs):
        raise AssertionError("built again")

    monkeypatch.setattr(ca.Function, "map", refused)
    monkeypatch.setattr(kernels, "_source", refused)
    again = evaluate_rows(f, [xs], theta, cache=cache)[0]
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(again, np.asarray(f(xs.T, theta)).T)
    g = ca.Function("kernel_test_cached", [x, p], [p[0] * ca.sin(x[0]) - x[1] ** 3])  # same name, other body
    with pytest.raises(AssertionError, match="built again"):
        evaluate_rows(g, [xs], theta, cache=cache)
