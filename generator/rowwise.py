"""Products with constant sparse matrices, row by row: a gather, a multiply, a row sum.

CasADi's sparse matrix-vector product (casadi_mtimes) walks the matrix column by column and
scatters each product into a work vector through its row index: an indirect write per
nonzero, and the largest part of the model's right-hand side after the dense products. The
matrices of the track coupling have few nonzeros per row and nearly the same number in every
row (Q and Q^T of the slab-periodic factorisation, G0, the Newton matrix's G0n), so they are
stored row by row instead (the ELLPACK format): for M (n × m) with at most w nonzeros per row,

    coef[i, j] = M[i, cols[i, j]],   (M v)_i = sum_j coef[i, j] v[cols[i, j]],

rows with fewer nonzeros padded with coefficient 0 at column m, which reads an appended 0.
In CasADi that is a gather of v (a copy through a constant index table), an elementwise
product with coef and a dense row sum: loops that gcc vectorises, and graphs whose exact
derivatives and sparsity patterns are those of M v (the padding reads a constant).

A gather's index table is repeated in every direction a CasADi Jacobian propagates through
it, which bloats the serialised Jacobians; `as_call` keeps such pieces in functions of their
own, whose derivatives the Jacobian calls instead.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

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


def as_call(name: str, build: Callable[..., ca.MX], *args: ca.MX) -> ca.MX:
    """build(*args) as a call of a function `name` of its own (not inlined into the caller's
    graph), for pieces with gathers (see the module's docstring)."""
    syms = [ca.MX.sym(f"in{i}", a.sparsity()) for i, a in enumerate(args)]
    return ca.Function(name, syms, [build(*syms)])(*args)


def matvec(coef: ca.MX, rw: RowWise, v: ca.MX, name: str = "rowwise") -> ca.MX:
    """M v for the matrix rw represents, with its coefficients as the (n_rows × width) MX coef
    (a model input, bound to rw.coef when compiled) and v a column of rw.n_cols entries; a
    call of the function `name` (as_call)."""
    n, width = rw.coef.shape
    if width == 1 and np.array_equal(rw.cols[:, 0], np.arange(n)):
        return coef * v                                        # diagonal

    def build(vs, cs):
        gathered = ca.vertcat(vs, ca.MX.zeros(1, 1))[rw.cols.ravel(order="F").tolist()]
        products = cs * ca.reshape(gathered, n, width)
        return ca.sum2(products) if width > 1 else products
    return as_call(name, build, v, coef)
