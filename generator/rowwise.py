"""Products with constant sparse matrices, row by row: a gather, a multiply, a row sum.

CasADi's sparse matrix-vector product (casadi_mtimes) walks the matrix column by column and
scatters each product into a work vector through its row index: an indirect write per
nonzero, and the largest part of the model's right-hand side after the dense products. The
matrices of the track coupling have few nonzeros per row and nearly the same number in every
row (Q and Q^T of the slab-periodic factorisation, the slab shapes at the isolators, the slab
block of the fastener stiffness, G0), so they are stored row by row instead (the ELLPACK
format): for M (n × m) with at most w nonzeros per row,

    coef[i, j] = M[i, cols[i, j]],   (M v)_i = sum_j coef[i, j] v[cols[i, j]],

rows with fewer nonzeros padded with coefficient 0 at column m, which reads an appended 0.
In CasADi that is a gather of v (a copy through a constant index table), an elementwise
product with coef and a dense row sum: loops that gcc vectorises, and graphs whose exact
derivatives and sparsity patterns are those of M v (the padding reads a constant).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class RowWise:
    """A constant matrix (n_rows × n_cols) by rows: coef (n_rows × width) at columns cols."""
    coef: np.ndarray           # n_rows × width, 0 in the padding
    cols: np.ndarray           # n_rows × width (int), n_cols in the padding
    n_cols: int

    @classmethod
    def of(cls, M: np.ndarray) -> "RowWise":
        """The row-wise form of M's nonzeros (exact zeros of M are dropped).

        >>> RowWise.of(np.array([[0.0, 2.0], [3.0, 4.0]])).dense()
        array([[0., 2.],
               [3., 4.]])"""
        M = np.asarray(M, dtype=float)
        n, m = M.shape
        nz = [np.flatnonzero(row) for row in M]
        width = max(1, max(len(c) for c in nz))
        cols = np.full((n, width), m, dtype=np.int64)
        coef = np.zeros((n, width))
        for i, c in enumerate(nz):
            cols[i, :len(c)] = c
            coef[i, :len(c)] = M[i, c]
        return cls(coef=coef, cols=cols, n_cols=m)

    def dense(self) -> np.ndarray:
        """The matrix this represents (for checks)."""
        out = np.zeros((self.coef.shape[0], self.n_cols + 1))
        rows = np.repeat(np.arange(self.coef.shape[0]), self.coef.shape[1])
        np.add.at(out, (rows, self.cols.ravel()), self.coef.ravel())
        return out[:, :self.n_cols]


def worth_it(M: np.ndarray) -> bool:
    """True if M is sparse enough to be multiplied row by row: at most half its entries nonzero
    (above that, the dense product kernel is the cheaper one)."""
    return bool(np.count_nonzero(M) <= 0.5 * M.size)


def matvec(coef: ca.MX, rw: RowWise, v: ca.MX, name: str = "rowwise") -> ca.MX:
    """M v for the matrix rw represents, with its coefficients as the (n_rows × width) MX coef
    (a model input, bound to rw.coef when compiled) and v a column of rw.n_cols entries.

    The product is a call of a function `name` (not inlined): a Jacobian of the model then
    calls that function's derivative, instead of repeating the gather's index table in every
    direction it propagates (the default model's ode_jac serialised to 98 MB so, against 50)."""
    n, width = rw.coef.shape
    if width == 1 and np.array_equal(rw.cols[:, 0], np.arange(n)):
        return coef * v                                        # diagonal
    vs, cs = ca.MX.sym("v", rw.n_cols), ca.MX.sym("coef", n, width)
    gathered = ca.vertcat(vs, ca.MX.zeros(1, 1))[rw.cols.ravel(order="F").tolist()]
    products = cs * ca.reshape(gathered, n, width)
    f = ca.Function(name, [vs, cs], [ca.sum2(products) if width > 1 else products])
    return f(v, coef)
