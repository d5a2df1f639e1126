"""Frequency-domain design screening: the isolator that lets the least force into the tunnel
invert (optimize/frequency.py's TransmittedForce, 1/3-octave bands 5-80 Hz at the loaded
operating point), from several starts, each solved by Ipopt with exact gradients.

Constraints of the screening (all exact, all at the loaded operating point):

* static deflection: the most loaded isolator's static displacement <= the slab limit (the
  time-domain check that follows adds the dynamic part and the rail and wheel-load limits);
* no snap-through: K(x) >= K_min on a grid over [-limit, limit];
* the NSE's usable stroke covers the limit, L sqrt(1 - l_hat^2) >= limit, for a QZS design.

The steel spring is the design space's edge alpha = 0; a steel-spring screening fixes alpha = 0
and frees Kv alone. Starts that end at the same design (within 1e-3 in the scaled variables)
count as one local minimum.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.statics import StaticError
from fstdyn.runtime.optimize.design import (NLP_SCALE, USER, Design, fmt_free, point_name,
                                            user_value)
from fstdyn.runtime.optimize.dynamic import static_guard
from fstdyn.runtime.optimize.frequency import DESIGN, TransmittedForce
from fstdyn.runtime.optimize.ipopt import ipopt_options, violation

#: Scaled starts (Kv / 1e7 N/m, alpha, l_hat): the steel spring of case 1, the QZS isolators
#: of cases 3, 4 and 5, then designs spread over the rest of the space that carry the train
#: (stiffer designs with alpha >= 1 and a small l_hat snap through under it: no start there).
STARTS = ((1.0, 0.0, 0.6), (1.5, 0.8, 0.6), (2.0, 1.1, 0.6), (1.0, 0.5, 0.6), (2.8, 0.5, 0.4),
          (2.5, 0.8, 0.8), (1.2, 0.3, 0.9))


class _Screen(ca.Callback):
    """[J dB, z_max / limit](w) and their Jacobian, from one TransmittedForce."""

    def __init__(self, obj: TransmittedForce, design: Design, limit: float, jac: bool = False,
                 name: str = "screen", opts: dict | None = None):
        ca.Callback.__init__(self)
        self.obj, self.design, self.limit, self.jac = obj, design, limit, jac
        self.nd = len(design.names)
        self.idx = [DESIGN.index(n) for n in design.names]
        self.scale = np.array([NLP_SCALE[n] for n in design.names])
        self.n_eval = [0]
        self.cache: list = [None, None, None]
        self.construct(name, opts or {"enable_fd": False})

    def get_n_in(self):
        return 2 if self.jac else 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.nd) if i == 0 else ca.Sparsity.dense(2)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(2, self.nd) if self.jac else ca.Sparsity.dense(2)

    def theta(self, w) -> np.ndarray:
        v = self.design.unscaled(np.array(w).ravel())
        return np.array([v[n] for n in DESIGN])

    def point(self, w) -> tuple[np.ndarray, np.ndarray]:
        """Values and Jacobian at w, computed together once (Ipopt asks for both at a point)."""
        w = np.array(w, float).ravel()
        if self.cache[0] is None or not np.array_equal(self.cache[0], w):
            th = self.theta(w)
            self.n_eval[0] += 1
            try:
                e = self.obj.evaluate(th, gradient=True)
                z, dz = self.obj.deflection(th)
            except StaticError:
                # no static equilibrium (the isolator snaps through under the load): NaN makes
                # Ipopt step back, and a start there is reported as not converged
                nan = np.full((2, self.nd), np.nan)
                self.cache[:] = [w, nan[:, 0].copy(), nan]
                return self.cache[1], self.cache[2]
            self.cache[:] = [w, np.array([e.value_dB, z / self.limit]),
                             np.vstack([e.gradient[self.idx] * self.scale,
                                        dz[self.idx] * self.scale / self.limit])]
        return self.cache[1], self.cache[2]

    def eval(self, arg):
        return [self.point(arg[0])[1 if self.jac else 0]]

    def has_jacobian(self):
        return not self.jac

    def get_jacobian(self, name, inames, onames, opts):
        self._j = _Screen(self.obj, self.design, self.limit, jac=True, name=name, opts=opts)
        self._j.n_eval, self._j.cache = self.n_eval, self.cache
        return self._j


@dataclass
class Start:
    """One start's run: where it began and ended (user units), J (dB), Ipopt's status."""
    start: dict
    end: dict
    values: dict                       # SI
    objective_dB: float
    deflection_mm: float
    status: str
    converged: bool
    iterations: int
    wall_s: float

    @property
    def point(self) -> str:
        return point_name(self.converged)


@dataclass
class Screening:
    """All starts, the distinct local minima among the converged ones, and the best."""
    limit: float                       # m
    starts: list[Start]
    minima: list[Start] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def best(self) -> Start | None:
        return min(self.minima, key=lambda s: s.objective_dB) if self.minima else None

    def to_dict(self) -> dict:
        def rec(s: Start) -> dict:
            return {**s.__dict__, "point": s.point}
        return {"limit_mm": self.limit / MM, "wall_s": self.wall_s,
                "starts": [rec(s) for s in self.starts], "minima": [rec(s) for s in self.minima],
                "best": rec(self.best) if self.best else None}


def _user(design: Design, values: dict) -> dict:
    return {USER[n][0]: user_value(n, values[n]) for n in design.names}


def _stroke(design: Design, w: ca.MX, limit: float):
    """L sqrt(1 - l_hat^2) / limit - 1 >= 0, when the design can be a QZS isolator."""
    if "alpha" not in design.names and design.fixed.get("alpha", 0.0) == 0.0:
        return None
    v = dict(design.fixed)
    for i, n in enumerate(design.names):
        v[n] = w[i] * NLP_SCALE[n]
    return v["L"] * ca.sqrt(1 - v["l_hat"] ** 2) / limit - 1


def screen(obj: TransmittedForce, design: Design, limit: float = 3.0 * MM,
           K_min: float = 1.0 * KN_PER_MM, starts=STARTS, n_starts: int = 5,
           max_iter: int = 60, tol: float = 1e-6, guard_grid: int = 31,
           log: Callable[[str], None] | None = None) -> Screening:
    """Minimise the transmitted force over `design` (free: any of Kv, alpha, l_hat; L fixed)
    from the first n_starts of `starts` (scaled (Kv/1e7, alpha, l_hat), clipped to the bounds),
    under the static deflection <= limit (m), K >= K_min (N/m) on [-limit, limit] and, for a
    QZS design, the NSE's stroke L sqrt(1 - l_hat^2) >= limit.

    >>> # s = screen(TransmittedForce(model, values), default_design("case4", DESIGN))
    >>> # s.best.end  -> {'Kv_kN_per_mm': ..., 'alpha': ..., 'l_hat': ...}
    """
    nd = len(design.names)
    w = ca.MX.sym("w", nd)
    cb = _Screen(obj, design, limit)
    out = cb(w)
    g = [out[1]]
    lbg, ubg = [-np.inf], [1.0]
    guard = static_guard(design, w, K_min, limit, guard_grid)
    if guard is not None:
        g.append(guard)
        lbg += [0.0] * guard.numel()
        ubg += [np.inf] * guard.numel()
    stroke = _stroke(design, w, limit)
    if stroke is not None:
        g.append(stroke)
        lbg.append(0.0)
        ubg.append(np.inf)
    g = ca.vertcat(*g)
    opts = ipopt_options(max_iter, tol, {"hessian_approximation": "limited-memory",
                                         "acceptable_tol": 1e-4, "acceptable_iter": 3})
    solver = ca.nlpsol("screen", "ipopt", {"x": w, "f": out[0], "g": g}, opts)
    lbx, ubx = design.bounds_scaled()
    idx = [DESIGN.index(n) for n in design.names]
    runs, t_all = [], time.perf_counter()
    for k, s in enumerate(starts[:n_starts]):
        w0 = np.clip(np.array(s, float)[idx], lbx, ubx)
        t0 = time.perf_counter()
        with case_run.interrupts_noted() as ctrl_c:    # Ipopt would take it for a failed start
            sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        if ctrl_c.seen:
            raise KeyboardInterrupt
        st = solver.stats()
        x = np.array(sol["x"]).ravel()
        v = design.unscaled(x)
        viol = violation(np.array(sol["g"]).ravel(), lbg, ubg)
        ok = bool(st.get("success")) and viol <= 1e-6 and np.isfinite(float(sol["f"]))
        r = Start(start=_user(design, design.unscaled(w0)), end=_user(design, v), values=v,
                  objective_dB=float(sol["f"]), deflection_mm=float(np.array(sol["g"])[0, 0])
                  * limit / MM, status=str(st.get("return_status")), converged=ok,
                  iterations=int(st.get("iter_count", 0)), wall_s=time.perf_counter() - t0)
        runs.append(r)
        if log:
            log(f"start {k + 1}/{n_starts}: {fmt_free(design.names, design.unscaled(w0))} -> "
                f"{fmt_free(design.names, v)}, J {r.objective_dB:.3f} dB, "
                f"deflection {r.deflection_mm:.3f} mm, {r.status} ({r.iterations} it, "
                f"{r.wall_s:.0f} s)")
    res = Screening(limit=limit, starts=runs, wall_s=time.perf_counter() - t_all)
    for r in sorted((r for r in runs if r.converged), key=lambda r: r.objective_dB):
        if all(_distinct(design, r.values, m.values) for m in res.minima):
            res.minima.append(r)
    return res


def _distinct(design: Design, a: dict, b: dict, tol: float = 1e-3) -> bool:
    """Whether two designs differ by more than tol in the scaled variables; two steel springs
    (alpha ~ 0) differ only by Kv, since l_hat then has no effect."""
    names = design.names
    if a["alpha"] < tol and b["alpha"] < tol:
        names = tuple(n for n in names if n == "Kv")
    return any(abs(a[n] - b[n]) / NLP_SCALE[n] > tol for n in names)
