"""Ipopt plumbing shared by the static and dynamic design problems: options, the per-iteration
printer, the constraint violation.
"""
from __future__ import annotations

import sys

import casadi as ca
import numpy as np


# ============================================================================== Ipopt plumbing
class IterationPrinter(ca.Callback):
    """Ipopt's per-iteration hook (CasADi `iteration_callback`): calls report(k, x, f, g), and
    stops the solve (Ipopt: User_Requested_Stop) once stop() is true, e.g. after a Ctrl-C."""

    def __init__(self, name: str, nx: int, ng: int, np_: int, report, stop=None):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.report = report
        self.stop = stop or (lambda: False)
        self.k = 0
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.dense(1)
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity.dense(self.np_) if self.np_ else ca.Sparsity(0, 0)

    def eval(self, arg):
        d = dict(zip([ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())], arg))
        try:
            self.report(self.k, np.array(d["x"]).ravel(), float(d["f"]),
                        np.array(d["g"]).ravel())
        except Exception as exc:                      # never let printing stop the solver
            print(f"(iteration report failed: {exc})", file=sys.stderr)
        self.k += 1
        return [1 if self.stop() else 0]


def ipopt_options(max_iter: int, tol: float, extra: dict | None = None,
                   callback=None) -> dict:
    # show_eval_warnings off: a trial point where the model gives NaN (Ipopt backtracks from
    # it) printed CasADi's "NaN detected" lines mid-progress; a failed solve says so in its status
    o = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
         "show_eval_warnings": False,
         "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
         "ipopt.honor_original_bounds": "yes"}
    if callback is not None:
        o["iteration_callback"] = callback
    for k, v in (extra or {}).items():
        o[k if "." in k or k in ("iteration_callback",) else f"ipopt.{k}"] = v
    return o


def violation(g, lbg, ubg) -> float:
    g, lbg, ubg = (np.asarray(a, float).ravel() for a in (g, lbg, ubg))
    if g.size == 0:
        return 0.0
    return float(np.max(np.concatenate([[0.0], lbg - g, g - ubg])))
