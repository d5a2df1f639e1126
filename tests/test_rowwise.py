"""Products with constant sparse matrices row by row (generator/rowwise.py): the same values,
Jacobian values and Jacobian pattern as the matrix product, for uneven rows, empty rows and
the diagonal."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from fstdyn.generator.rowwise import RowWise, matvec, worth_it


def _sparse(rng, n, m, density):
    M = rng.standard_normal((n, m)) * (rng.random((n, m)) < density)
    M[3] = 0.0                                       # an empty row
    return M


@pytest.mark.parametrize("shape,density", [((40, 30), 0.1), ((25, 60), 0.3), ((12, 12), 0.02)])
def test_row_wise_product_is_the_matrix_product(shape, density):
    rng = np.random.default_rng(sum(shape))
    M = _sparse(rng, *shape, density)
    rw = RowWise.of(M)
    assert np.array_equal(rw.dense(), M)
    v = ca.MX.sym("v", shape[1])
    c = ca.MX.sym("c", *rw.coef.shape)
    y = matvec(c, rw, v)
    f = ca.Function("f", [v, c], [y, ca.jacobian(y, v)])
    vv = rng.standard_normal(shape[1])
    yv, J = f(vv, rw.coef)
    assert np.allclose(np.array(yv).ravel(), M @ vv, rtol=1e-14, atol=1e-14)
    assert J.sparsity() == ca.DM(ca.sparsify(ca.DM(M))).sparsity()
    assert np.array_equal(np.array(ca.densify(J)), M)


def test_diagonal_is_an_elementwise_product():
    d = np.arange(1.0, 6.0)
    rw = RowWise.of(np.diag(d))
    v = ca.MX.sym("v", 5)
    f = ca.Function("f", [v], [matvec(ca.DM(rw.coef), rw, v)])
    ops = {f.instruction_id(k) for k in range(f.n_instructions())}
    assert ca.OP_GETNONZEROS not in ops                # no gather for the diagonal
    assert np.array_equal(np.array(f(np.arange(5.0))).ravel(), d * np.arange(5.0))


def test_worth_it_only_for_sparse_matrices():
    assert worth_it(np.eye(4)) and not worth_it(np.ones((4, 4)))
