"""Static isolator design with Ipopt (paper Section 2.2 made systematic).

    min   K(x_op)                                  stiffness at the loaded operating point
    s.t.  F(x_op) = F_op                           x_op is an NLP variable
          F(limit) >= F_req                        bearing capacity (default 28 kN at 3 mm)
          K(x_j) >= K_min,  x_j on a grid over [-limit, limit], and K(x_op) >= K_min
          L <= L_max                               installation limit (a bound on L)
          [optional] L sqrt(1 - l_hat^2) >= limit  NSEs stay compressed over the range
          [optional] x_op <= limit                 static deflection within the limit

F and K are the generated isolator law (SX, exact first and second derivatives; Ipopt with the
exact Hessian). Every optimum is re-checked independently (:func:`evaluate_static`: the
closed-form law in NumPy on a dense grid) and set beside Table 4's cases under the same
constraints; the solve is restarted from every compared case that is feasible, so the optimum
is never worse than those.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime.core import metrics
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.isolator import (
    force,
    isolator_functions,
    np_force,
    np_stiffness,
    operating_point,
    stiffness,
)
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize.design import (
    NLP_SCALE,
    USER,
    VARIABLES,
    Design,
    default_design,
    fmt_free,
    group_values,
    point_name,
    user_value,
)
from fstdyn.runtime.optimize.ipopt import ipopt_options, IterationPrinter, violation
from fstdyn.runtime.optimize.load import design_load


# ============================================================================== static design
@dataclass
class StaticProblem:
    """The static isolator design NLP (SI units)."""
    design: Design = field(default_factory=default_design)
    F_op: float | None = None            # N; None: design_load() of F_op_case on F_op_spec
    F_op_case: str = "case4"
    F_op_spec: ModelSpec | None = None   # model of the design-load static solve (default: full)
    F_req: float = 28.0e3                # N, required bearing capacity F(limit)
    limit: float = 3.0 * MM              # m, dynamic displacement limit of the slab
    K_min: float = 1.0 * KN_PER_MM       # N/m, least stiffness over [-limit, limit]
    L_max: float = 10.0 * MM             # m, installation limit on the NSE free length
    grid: int = 61                       # points of the K >= K_min grid over [-limit, limit]
    nse_compressed: bool = False         # also L sqrt(1 - l_hat^2) >= limit
    op_within_limit: bool = False        # also x_op <= limit
    compare: tuple[str, ...] = ("case1", "case2", "case3", "case4", "case5")
    multistart: bool = True              # restart from each feasible compared case in bounds
    max_iter: int = 200
    tol: float = 1e-10
    check_points: int = 20001            # dense re-evaluation grid
    ipopt_options: dict = field(default_factory=dict)   # [solver.ipopt]: Ipopt's own options

    def check(self) -> "StaticProblem":
        for name, v, allowed in (("F_req", self.F_req, "> 0 kN"), ("limit", self.limit, "> 0 mm"),
                                 ("K_min", self.K_min, "> 0 kN/mm"), ("L_max", self.L_max, "> 0 mm")):
            if not (math.isfinite(v) and v > 0):
                raise InputError(name, v, allowed)
        if self.F_op is not None and not (math.isfinite(self.F_op) and self.F_op > 0):
            raise InputError("F_op", self.F_op / 1e3, "> 0 kN")
        if not (isinstance(self.grid, int) and self.grid >= 3):
            raise InputError("grid", self.grid, "an integer >= 3")
        if "L" in self.design.fixed and self.design.fixed["L"] > self.L_max * (1 + 1e-12):
            raise InputError("L_mm (fixed)", self.design.fixed["L"] / MM,
                             f"<= L_max = {self.L_max / MM:g} mm (installation limit)")
        if "L" in self.design.free and self.design.free["L"][0] > self.L_max * (1 + 1e-12):
            raise InputError("L_mm min", self.design.free["L"][0] / MM,
                             f"<= L_max = {self.L_max / MM:g} mm (installation limit)")
        stroke = self.largest_stroke()
        if self.limit > stroke * (1 + 1e-12):
            raise InputError("[constraints] limit_mm", self.limit / MM, f"<= {stroke / MM:.4g} mm, the largest "
                             "stroke over which the NSEs of any design within the bounds stay "
                             "compressed, L sqrt(1 - l_hat^2) with the largest L and the least "
                             "l_hat allowed (beyond it the law describes a spring in tension)")
        return self

    def largest_stroke(self) -> float:
        """The largest L sqrt(1 - l_hat^2) (m) of the designs within the bounds (L <= L_max):
        how far the slab may move before every design's negative-stiffness elements reach
        their free length; infinite when every design is a linear spring (alpha = 0)."""
        d = self.design
        if d.fixed.get("alpha", None) == 0.0:
            return math.inf
        L = min(self.L_max, d.free["L"][1] if "L" in d.free else d.fixed["L"])
        l_hat = d.free["l_hat"][0] if "l_hat" in d.free else d.fixed["l_hat"]
        return L * math.sqrt(max(0.0, 1.0 - l_hat * l_hat))

    def grid_points(self) -> np.ndarray:
        n = self.grid | 1                                # odd: x = 0 is a grid point
        return np.linspace(-self.limit, self.limit, n)


@dataclass
class Check:
    """One constraint re-evaluated: value and limit in user units, margin > 0 means satisfied."""
    name: str
    value: float
    limit: float
    sense: str          # ">=", "<=", "=="
    unit: str
    ok: bool
    note: str = ""

    def line(self) -> str:
        return (f"{self.name}: {self.value:.6g} {self.sense} {self.limit:.6g} {self.unit}"
                f"  {'ok' if self.ok else 'VIOLATED'}" + (f" ({self.note})" if self.note else ""))


@dataclass
class StaticEvaluation:
    """A design evaluated under a StaticProblem's constraints, independently of the NLP."""
    name: str
    values: dict
    x_op: float | None            # m
    objective: float | None       # N/m, K(x_op)
    F_limit: float                # N
    K_min_dense: float            # N/m over [-x_hi, x_hi]
    x_K_min: float
    checks: list[Check]
    in_design_space: bool
    generated_vs_closed_form: float   # max relative difference of F and K on the dense grid

    @property
    def feasible(self) -> bool:
        return all(c.ok for c in self.checks) and self.x_op is not None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["feasible"] = self.feasible
        d["values_user"] = {USER[n][0]: user_value(n, v) for n, v in self.values.items()}
        return d


def evaluate_static(values: dict, prob: StaticProblem, F_op: float, name: str = "design",
                    rtol: float = 1e-6) -> StaticEvaluation:
    """Re-evaluate a design on a dense grid with the closed-form law in NumPy (and compare with
    the generated isolator functions there): x_op by bisection, F(limit), min K over
    [-max(limit, x_op), max(limit, x_op)], L <= L_max, bounds. `rtol`: relative tolerance of the
    checks (Ipopt's constraint tolerance is far below it)."""
    v = {n: float(values[n]) for n in VARIABLES}
    x_op = operating_point(v, F_op, closed_form=True)
    x_hi = max(prob.limit, x_op or 0.0)
    xs = np.linspace(-x_hi, x_hi, prob.check_points | 1)
    K = np_stiffness(xs, **v)
    Fd = np_force(xs, **v)
    gen = max(float(np.max(np.abs(force(v, xs) - Fd)) / max(np.max(np.abs(Fd)), 1e-300)),
              float(np.max(np.abs(stiffness(v, xs) - K)) / max(np.max(np.abs(K)), 1e-300)))
    i = int(np.argmin(K))
    K_min_dense = float(K[i])
    F_lim = float(np_force(prob.limit, **v))
    kN, kNmm = 1e3, KN_PER_MM
    checks = [
        Check("bearing capacity F(limit)", F_lim / kN, prob.F_req / kN, ">=", "kN",
              F_lim >= prob.F_req * (1 - rtol), f"limit {prob.limit / MM:g} mm"),
        Check("least stiffness over the range", K_min_dense / kNmm, prob.K_min / kNmm, ">=",
              "kN/mm", K_min_dense >= prob.K_min * (1 - rtol) - rtol * v["Kv"],
              f"at x = {xs[i] / MM:.3f} mm, dense grid of {xs.size} points over "
              f"±{x_hi / MM:.3g} mm"),
        Check("installation L <= L_max", v["L"] / MM, prob.L_max / MM, "<=", "mm",
              v["L"] <= prob.L_max * (1 + rtol) or v["alpha"] == 0.0,
              "no NSE (steel spring)" if v["alpha"] == 0.0 else ""),
    ]
    if x_op is None:
        checks.append(Check("operating point F(x_op) = F_op", float("nan"), F_op / kN, "==",
                            "kN", False, "F never reaches F_op"))
    else:
        res = float(np_force(x_op, **v)) - F_op
        checks.append(Check("operating point F(x_op) = F_op", (F_op + res) / kN, F_op / kN, "==",
                            "kN", abs(res) <= rtol * F_op, f"x_op = {x_op / MM:.4f} mm"))
    if prob.nse_compressed:
        free_len = v["L"] * math.sqrt(1 - v["l_hat"] ** 2)
        checks.append(Check("NSE compressed over the range", free_len / MM, prob.limit / MM, ">=",
                            "mm", free_len >= prob.limit * (1 - rtol) or v["alpha"] == 0.0))
    if prob.op_within_limit:
        checks.append(Check("static deflection x_op <= limit",
                            (x_op if x_op is not None else float("nan")) / MM, prob.limit / MM,
                            "<=", "mm", x_op is not None and x_op <= prob.limit * (1 + rtol)))
    return StaticEvaluation(name=name, values=v, x_op=x_op,
                            objective=float(np_stiffness(x_op, **v)) if x_op is not None else None,
                            F_limit=F_lim, K_min_dense=K_min_dense, x_K_min=float(xs[i]),
                            checks=checks, in_design_space=prob.design.contains(v),
                            generated_vs_closed_form=gen)


@dataclass
class StaticResult:
    problem: StaticProblem
    F_op: float
    F_op_source: dict
    optimum: StaticEvaluation
    ipopt: dict                       # return_status, success, iter_count, wall_s, starts
    comparison: list[StaticEvaluation]
    history: list[dict]               # per Ipopt iteration of the winning start
    grid_refinements: int = 0
    folder: Path | None = None        # where its files were written, and their names
    files: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.ipopt.get("success")) and self.optimum.feasible

    @property
    def ok(self) -> bool:
        """Ipopt converged and the optimum passes the dense re-evaluation (= success)."""
        return self.success

    def not_worse_than_feasible_cases(self, rtol: float = 1e-7) -> list[tuple[str, bool]]:
        """(case, optimum <= case objective) for each compared case that is feasible and inside
        the design space."""
        out = []
        for e in self.comparison:
            if e.feasible and e.in_design_space:
                out.append((e.name, self.optimum.objective <= e.objective * (1 + rtol)))
        return out

    def to_dict(self) -> dict:
        pr = self.problem
        return metrics.jsonable({
            "kind": "static", "F_op_N": self.F_op, "F_op_source": self.F_op_source,
            "problem": {"design": pr.design.to_dict(), "F_req_N": pr.F_req, "limit_m": pr.limit,
                        "K_min_N_m": pr.K_min, "L_max_m": pr.L_max, "grid": pr.grid,
                        "nse_compressed": pr.nse_compressed,
                        "op_within_limit": pr.op_within_limit},
            "optimum": self.optimum.to_dict(), "ipopt": self.ipopt,
            "comparison": [e.to_dict() for e in self.comparison],
            "not_worse_than_feasible_cases": self.not_worse_than_feasible_cases(),
            "history": self.history, "grid_refinements": self.grid_refinements,
            "success": self.success})


def _static_nlp(prob: StaticProblem, F_op: float, grid: np.ndarray):
    """(nlp dict, lbx, ubx, lbg, ubg, g names) in scaled units: kN, kN/mm, mm."""
    Fg, Kg, _ = isolator_functions()
    dsn = prob.design
    nd = len(dsn.names)
    w = ca.SX.sym("w", nd + 1)                        # scaled design variables, then x_op (mm)
    v = dict(dsn.fixed)
    for i, n in enumerate(dsn.names):
        v[n] = w[i] * NLP_SCALE[n]
    args = [v[n] for n in VARIABLES]
    x_op = w[nd] * MM
    F = lambda x: Fg(x, *args)
    K = lambda x: Kg(x, *args)
    f = K(x_op) / KN_PER_MM
    g, lbg, ubg, names = [], [], [], []

    def add(expr, lo, hi, name):
        g.append(expr)
        lbg.append(lo)
        ubg.append(hi)
        names.append(name)
    add((F(x_op) - F_op) / 1e3, 0.0, 0.0, "F(x_op) - F_op (kN)")
    add((F(prob.limit) - prob.F_req) / 1e3, 0.0, ca.inf, "F(limit) - F_req (kN)")
    for xj in grid:
        add((K(float(xj)) - prob.K_min) / KN_PER_MM, 0.0, ca.inf, f"K({xj / MM:+.3f} mm) - K_min")
    add((K(x_op) - prob.K_min) / KN_PER_MM, 0.0, ca.inf, "K(x_op) - K_min")
    if prob.nse_compressed:
        add((v["L"] * ca.sqrt(1 - v["l_hat"] ** 2) - prob.limit) / MM, 0.0, ca.inf,
            "L sqrt(1 - l_hat^2) - limit (mm)")
    lo, hi = dsn.bounds_scaled()
    if "L" in dsn.names:                               # installation limit as a bound on L
        j = dsn.names.index("L")
        hi[j] = min(hi[j], prob.L_max / NLP_SCALE["L"])
    x_hi = prob.limit / MM if prob.op_within_limit else 100.0     # x_op <= 100 mm otherwise
    lbx = np.concatenate([lo, [0.0]])
    ubx = np.concatenate([hi, [x_hi]])
    nlp = {"x": w, "f": f, "g": ca.vertcat(*g)}
    return nlp, lbx, ubx, np.array(lbg), np.array(ubg), names


def _start_point(prob: StaticProblem, values: dict, F_op: float) -> np.ndarray:
    x0 = operating_point(values, F_op)
    x0 = prob.limit if x0 is None else x0
    if prob.op_within_limit:
        x0 = min(x0, prob.limit)
    return np.concatenate([prob.design.scaled(values), [x0 / MM]])


def solve_static(prob: StaticProblem, progress: Callable[[str], None] | None = None,
                 log: Callable[[str], None] | None = None) -> StaticResult:
    """Solve the static design NLP (Ipopt, exact Hessian); re-check and compare the optimum.

    progress(line) receives one line per Ipopt iteration; log(line) stage messages.
    """
    prob.check()
    t_all = time.perf_counter()
    if prob.F_op is None:
        src = design_load(prob.F_op_case, prob.F_op_spec, log=log)
        F_op = src["F_op_N"]
        src = {"from": "coupled model static solve", **src}
    else:
        F_op = prob.F_op
        src = {"from": "user value"}
    dsn = prob.design
    names = dsn.names
    comp = [evaluate_static(group_values(c), prob, F_op, name=c) for c in prob.compare]
    starts = [("start", dict(dsn.values([dsn.start[n] for n in names])))]
    if prob.multistart:
        for e in comp:
            if e.feasible and e.in_design_space:
                starts.append((e.name, dict(e.values)))
    grid = prob.grid_points()
    refinements = 0
    best = None
    runs = []
    while True:
        nlp, lbx, ubx, lbg, ubg, gnames = _static_nlp(prob, F_op, grid)
        for label, vals in starts:
            history: list[dict] = []

            def report(k, x, f, g, _h=history, _label=label):
                vv = dsn.unscaled(x[:-1])
                viol = violation(g, lbg, ubg)
                _h.append({"iter": k, "objective_kN_mm": f, "x_op_mm": float(x[-1]),
                           "violation": viol,
                           "design": {USER[n][0]: user_value(n, vv[n]) for n in names}})
                if progress:      # shown within the bounds Ipopt relaxes by 1e-8 (alpha -1e-08)
                    d = fmt_free(names, dsn.unscaled(np.clip(x, lbx, ubx)[:-1]))
                    progress(f"[{_label}] iter {k:3d}  K(x_op) {f:10.6f} kN/mm  x_op "
                             f"{x[-1]:8.5f} mm  viol {viol:8.2e}  {d}")
            cb = IterationPrinter("static_iter", len(lbx), len(lbg), 0, report)
            solver = ca.nlpsol("static_design", "ipopt", nlp,
                               ipopt_options(prob.max_iter, prob.tol, prob.ipopt_options,
                                             callback=cb))
            t0 = time.perf_counter()
            sol = solver(x0=_start_point(prob, vals, F_op), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            wall = time.perf_counter() - t0
            st = solver.stats()
            x = np.array(sol["x"]).ravel()
            run = {"start": label, "return_status": st.get("return_status"),
                   "success": bool(st.get("success")), "iter_count": int(st.get("iter_count", 0)),
                   "objective_kN_mm": float(sol["f"]), "wall_s": wall,
                   "violation": violation(sol["g"], lbg, ubg), "x": x, "history": history}
            runs.append(run)
            if progress:
                progress(f"[{label}] {run['return_status']} after {run['iter_count']} "
                         f"iterations: K(x_op) = {run['objective_kN_mm']:.6f} kN/mm")
        ok = [r for r in runs if r["success"]] or runs
        best = min(ok, key=lambda r: r["objective_kN_mm"])
        opt_vals = dsn.unscaled(best["x"][:-1])
        ev = evaluate_static(opt_vals, prob, F_op, name=point_name(best["success"]))
        K_chk = ev.checks[1]
        if K_chk.ok or refinements >= 3:
            break
        # the dense check found K < K_min between grid points: add that point and solve again
        refinements += 1
        grid = np.sort(np.append(grid, [ev.x_K_min, -ev.x_K_min]))
        if log:
            log(f"grid refinement {refinements}: K < K_min at x = {ev.x_K_min / MM:.4f} mm "
                f"between grid points; solving again with it added")
        starts = [("refined", opt_vals)]
        runs = []
    ipopt = {"return_status": best["return_status"], "success": best["success"],
             "iter_count": best["iter_count"], "wall_s": time.perf_counter() - t_all,
             "start": best["start"], "x_op_nlp_mm": float(best["x"][-1]),
             "violation_nlp": best["violation"], "grid_points": int(len(grid)),
             "starts": [{k: r[k] for k in ("start", "return_status", "success", "iter_count",
                                           "objective_kN_mm", "wall_s")} for r in runs]}
    return StaticResult(problem=prob, F_op=F_op, F_op_source=src, optimum=ev, ipopt=ipopt,
                        comparison=comp, history=best["history"], grid_refinements=refinements)


def static_table(res: StaticResult) -> str:
    """The optimum beside the compared cases: design, x_op, K(x_op), F(limit), min K, checks."""
    pr = res.problem
    rows = [res.optimum] + list(res.comparison)
    head = ["design", "Kv kN/mm", "alpha", "L mm", "l_hat", "x_op mm", "K(x_op) kN/mm",
            f"F({pr.limit / MM:g} mm) kN", "min K kN/mm", "in space", "feasible"]
    lines = []
    for e in rows:
        v = e.values
        lin = v["alpha"] == 0.0
        bad = [c.name for c in e.checks if not c.ok]
        lines.append([e.name, f"{v['Kv'] / KN_PER_MM:.4f}", f"{v['alpha']:.4f}",
                      "—" if lin else f"{v['L'] / MM:.4f}", "—" if lin else f"{v['l_hat']:.4f}",
                      f"{e.x_op / MM:.4f}" if e.x_op is not None else "—",
                      f"{e.objective / KN_PER_MM:.4f}" if e.objective is not None else "—",
                      f"{e.F_limit / 1e3:.3f}", f"{e.K_min_dense / KN_PER_MM:.4f}",
                      "yes" if e.in_design_space else "no",
                      "yes" if e.feasible else "no: " + "; ".join(bad)])
    widths = [max(len(str(r[i])) for r in [head] + lines) for i in range(len(head))]
    fmt = lambda r: "  ".join(str(c).rjust(w) if i else str(c).ljust(w)
                              for i, (c, w) in enumerate(zip(r, widths)))
    out = [fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in lines]
    return "\n".join(out)
