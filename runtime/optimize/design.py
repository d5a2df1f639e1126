"""The design space of the isolator optimisation: free variables, bounds, user units.

A :class:`Design` frees any subset of the isolator parameters Kv, alpha, L, l_hat within
bounds and fixes the others; values are SI inside, kN/mm and mm only at the edges.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fstdyn.runtime.core import groups
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.isolator import PARAMETERS
from fstdyn.runtime.errors import FstdynError, InputError

VARIABLES = PARAMETERS
#: user-facing name and unit of each design variable (SI value / factor = user value)
USER = {"Kv": ("Kv_kN_per_mm", KN_PER_MM, "kN/mm"), "alpha": ("alpha", 1.0, "-"),
        "L": ("L_mm", MM, "mm"), "l_hat": ("l_hat", 1.0, "-")}
#: NLP scaling: the optimiser sees value / NLP_SCALE (all O(1))
NLP_SCALE = {"Kv": 1.0e7, "alpha": 1.0, "L": 1.0e-2, "l_hat": 1.0}
#: default bounds (SI) of a free variable
DEFAULT_BOUNDS = {"Kv": (5.0 * KN_PER_MM, 30.0 * KN_PER_MM), "alpha": (0.0, 2.0),
                  "L": (5.0 * MM, 20.0 * MM), "l_hat": (0.3, 0.95)}


class OptimizeError(FstdynError, RuntimeError):
    """An optimisation that cannot start or whose result cannot be used (exit status 1)."""


def user_value(name: str, si: float) -> float:
    return si / USER[name][1]


def point_name(converged: bool) -> str:
    """What to call the design an Ipopt run returns: 'optimum' only when Ipopt converged (to
    its tolerance or its acceptable level); otherwise 'last iterate' (an iteration limit, a
    restoration failure, ...: the point where it stopped, not a minimum)."""
    return "optimum" if converged else "last iterate"


def stop_note(ipopt: dict, max_iter: int | None = None) -> str:
    """One line on why a run that did not converge stopped ('' when it converged)."""
    if ipopt.get("success"):
        return ""
    status = str(ipopt.get("return_status", "unknown"))
    limit = (f" (max_iter = {max_iter})" if max_iter is not None and
             status == "Maximum_Iterations_Exceeded" else "")
    return (f"not converged: Ipopt stopped with {status}{limit} after "
            f"{ipopt.get('iter_count', '?')} iterations; the design reported is its last iterate, "
            f"not an optimum")


def fmt_free(names, values: dict) -> str:
    """The free variables of an iterate with their units: 'Kv 18.501 kN/mm, alpha 1.0306'
    (SI values in, user units out)."""
    return ", ".join(f"{n} {user_value(n, values[n]):.5g}" + ("" if USER[n][2] == "-" else f" {USER[n][2]}")
                     for n in names)


def fmt_design(values: dict) -> str:
    """'Kv 15 kN/mm, alpha 0.8, L 10 mm, l_hat 0.6' (linear springs: 'steel spring 10 kN/mm')."""
    if values.get("alpha", 0.0) == 0.0:
        return f"steel spring Kv {values['Kv'] / KN_PER_MM:.4g} kN/mm"
    return (f"Kv {values['Kv'] / KN_PER_MM:.4g} kN/mm, alpha {values['alpha']:.4g}, "
            f"L {values['L'] / MM:.4g} mm, l_hat {values['l_hat']:.4g}")


# ============================================================================== design space
@dataclass
class Design:
    """Which isolator parameters are free (SI bounds) and the values of the others (SI)."""
    free: dict[str, tuple[float, float]]
    fixed: dict[str, float]
    start: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        for n in self.free:
            if n not in VARIABLES:
                raise InputError("design variable", n, f"one of {', '.join(VARIABLES)}")
        for n in VARIABLES:
            if (n in self.free) == (n in self.fixed):
                raise InputError(f"design variable {n}", "both free and fixed" if n in self.free
                                 else "neither free nor fixed", "free (bounds) or fixed (a value)")
        for n, (lo, hi) in self.free.items():
            u, f, unit = USER[n]
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InputError(u, [lo / f, hi / f], f"[min, max] with min <= max ({unit})")
            self._physical(n, lo, "min")
            self._physical(n, hi, "max")
            s = self.start.get(n, 0.5 * (lo + hi))
            if not (lo <= s <= hi):
                raise InputError(f"{u} start", s / f, f"within [{lo / f:g}, {hi / f:g}] {unit}")
            self.start[n] = float(s)
        for n, v in self.fixed.items():
            self._physical(n, v, "value")

    @staticmethod
    def _physical(n: str, v: float, what: str) -> None:
        u, f, unit = USER[n]
        ok = {"Kv": v > 0, "alpha": v >= 0, "L": v > 0, "l_hat": 0 < v < 1}[n]
        if not (math.isfinite(v) and ok):
            allowed = {"Kv": "> 0 kN/mm", "alpha": ">= 0", "L": "> 0 mm", "l_hat": "0 < l_hat < 1"}[n]
            raise InputError(f"{u} ({what})", v / f, allowed)

    @property
    def names(self) -> tuple[str, ...]:
        """Free variables, in the order (Kv, alpha, L, l_hat)."""
        return tuple(n for n in VARIABLES if n in self.free)

    def values(self, free_si) -> dict[str, float]:
        v = dict(self.fixed)
        v.update({n: float(x) for n, x in zip(self.names, free_si)})
        return {n: v[n] for n in VARIABLES}

    def scaled(self, values: dict) -> np.ndarray:
        return np.array([values[n] / NLP_SCALE[n] for n in self.names], float)

    def unscaled(self, w) -> dict[str, float]:
        w = np.asarray(w, float).ravel()
        return self.values([wi * NLP_SCALE[n] for wi, n in zip(w, self.names)])

    def bounds_scaled(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([self.free[n][0] / NLP_SCALE[n] for n in self.names])
        hi = np.array([self.free[n][1] / NLP_SCALE[n] for n in self.names])
        return lo, hi

    def contains(self, values: dict, rtol: float = 1e-9) -> bool:
        """Whether a design lies in this design space (free within bounds, fixed equal)."""
        for n in VARIABLES:
            v = values[n]
            if n in self.free:
                lo, hi = self.free[n]
                tol = rtol * max(abs(lo), abs(hi), 1e-300)
                if not (lo - tol <= v <= hi + tol):
                    return False
            elif abs(v - self.fixed[n]) > rtol * max(abs(self.fixed[n]), 1e-300):
                # alpha = 0 makes L and l_hat irrelevant: a steel spring fits any geometry
                if not (n in ("L", "l_hat") and values["alpha"] == 0.0):
                    return False
        return True

    def to_dict(self) -> dict:
        return {"free": {USER[n][0]: [lo / USER[n][1], hi / USER[n][1]]
                         for n, (lo, hi) in self.free.items()},
                "fixed": {USER[n][0]: v / USER[n][1] for n, v in self.fixed.items()},
                "start": {USER[n][0]: v / USER[n][1] for n, v in self.start.items()}}


def group_values(name: str) -> dict[str, float]:
    """(Kv, alpha, L, l_hat) of a shipped group, SI."""
    return dict(zip(VARIABLES, groups.shipped().get(name).params))


def default_design(base: str = "case4", free=VARIABLES) -> Design:
    """Variables `free` within DEFAULT_BOUNDS, the others at `base`'s values, start at `base`."""
    b = group_values(base)
    fr = {n: DEFAULT_BOUNDS[n] for n in free}
    start = {n: min(max(b[n], fr[n][0]), fr[n][1]) for n in fr}
    return Design(free=fr, fixed={n: b[n] for n in VARIABLES if n not in fr}, start=start)
