"""SymPy → CasADi: the one seam where derived expressions become CasADi graphs."""
from __future__ import annotations

import casadi as ca
import sympy as sp

# SymPy function names → CasADi implementations (SX and MX both accept these).
_CASADI_MODULE = {
    "sqrt": ca.sqrt, "sin": ca.sin, "cos": ca.cos, "sinh": ca.sinh, "cosh": ca.cosh,
    "exp": ca.exp, "log": ca.log, "Abs": ca.fabs, "Max": ca.fmax, "Min": ca.fmin,
    "tanh": ca.tanh, "atan": ca.atan,
}


def to_casadi(args: list[sp.Symbol], expr: sp.Expr):
    """Return a Python callable that evaluates `expr` on CasADi symbols given for `args`."""
    return sp.lambdify(args, expr, modules=[_CASADI_MODULE, "math"], cse=True)
