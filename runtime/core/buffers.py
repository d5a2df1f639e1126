"""Calling a CasADi function through its zero-copy buffer.

A CasADi call from Python converts every argument and result between NumPy and DM; for the
functions called many thousand times per run (the outputs at every sample, Zhai's
accelerations at every step, an integrator returning n_x × n_out numbers) that conversion costs
more than the call. :class:`BufferCall` binds one NumPy array to each input and output once;
a call then only fills the inputs in place and triggers the function.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import casadi as ca
import numpy as np


class BufferCall:
    """`f` with NumPy arrays bound to its inputs and outputs.

    Parameters
    ----------
    f : casadi.Function
    inputs : sequence or mapping of numpy.ndarray, optional
        Arrays to bind to the inputs, by position or by input name (float64, contiguous, as many
        elements as the input has nonzeros); the others get zero arrays of their own
        (:attr:`args`).

    Examples
    --------
    >>> x = ca.MX.sym("x", 2); f = ca.Function("f", [x], [2 * x])
    >>> call = BufferCall(f, [np.array([1.0, 2.0])]); call(); call.res[0]
    array([2., 4.])
    """

    def __init__(self, f: ca.Function, inputs: Sequence | Mapping | None = None):
        self.f = f
        self.buf, self.trigger = f.buffer()
        names = f.name_in()
        given = dict(inputs) if isinstance(inputs, Mapping) else \
            {names[i]: a for i, a in enumerate(inputs or ())}
        self.args: dict[str, np.ndarray] = {}
        for i, name in enumerate(names):
            a = given.get(name)
            if a is None:
                a = np.zeros(f.nnz_in(i))
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != f.nnz_in(i):
                raise ValueError(f"input {name!r} of {f.name()}: a contiguous float64 array of "
                                 f"{f.nnz_in(i)} elements")
            self.args[name] = a
            self.buf.set_arg(i, memoryview(a))
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))
        self.names_out = f.name_out()

    def __call__(self) -> list[np.ndarray]:
        """Evaluate with the inputs as they are now; the outputs (:attr:`res`, overwritten by
        the next call)."""
        self.trigger()
        return self.res

    def out(self, name: str) -> np.ndarray:
        """The output array of that name (a view, valid until the next call)."""
        return self.res[self.names_out.index(name)]

    def stats(self) -> dict:
        """The function's statistics of the last call (an integrator's step counts, ...)."""
        return self.buf.stats()
