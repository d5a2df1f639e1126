"""The QZS isolator law (paper Eqs. 1-8) from the generated artefact, and the static mechanics of
a parameter group over the displacement range.

F(x), K(x) = dF/dx and dK/dx of (x, Kv, alpha, L, l_hat) in SI come from the generated isolator
artefact, which the runtime gets only through core/model.py (`isolator_law`), never from SymPy.
Every result (evaluations, design loads, figures, the optimisers' NLPs) uses that one law.

`np_force`/`np_stiffness` are Eqs. 4-5 in closed form in NumPy, written independently of the
SymPy derivation: they serve only as a check of the generated law (optimize/static.py's
evaluate_static re-checks every optimum with them and reports the largest difference; the
tests), so that an error in the derivation or its emission cannot hide behind itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fstdyn.runtime.core.groups import KN_PER_MM, MM, REFERENCE_GROUP, Group, shipped
from fstdyn.runtime.core.model import isolator_law
from fstdyn.runtime.errors import InputError

# Default supported mass: the half slab of the default track (docs/model.md) over its isolators.
HALF_SLAB_WIDTH = 1.6        # m (half of Table 3's 3.2 m: one rail's share)
SLAB_THICKNESS = 0.5         # m
SLAB_LENGTH = 6.0            # m
SLAB_DENSITY = 2500.0        # kg/m^3
ISOLATORS_PER_HALF_SLAB = 5  # at 1.25 m spacing
DEFAULT_MASS = (HALF_SLAB_WIDTH * SLAB_THICKNESS * SLAB_LENGTH * SLAB_DENSITY
                / ISOLATORS_PER_HALF_SLAB)          # 2400 kg per isolator
DEFAULT_LIMIT = 3.0 * MM

#: The isolator law's parameters, in the order of the generated functions' arguments.
PARAMETERS = ("Kv", "alpha", "L", "l_hat")

SAMPLES = 2001               # odd: x = 0 and +-limit are samples


def isolator_functions() -> tuple[ca.Function, ca.Function, ca.Function]:
    """The generated (F_qzs, K_qzs, dK_qzs) of (x, Kv, alpha, L, l_hat), SX-based."""
    law = isolator_law()
    return law.F, law.K, law.dK


def law_parameters(g) -> tuple[float, float, float, float]:
    """(Kv, alpha, L, l_hat) in SI of a Group or of a mapping with those keys."""
    return tuple(g.params) if isinstance(g, Group) else tuple(float(g[n]) for n in PARAMETERS)


def _eval(fn, x, g) -> np.ndarray:
    x = np.atleast_1d(np.asarray(x, dtype=float))
    return np.asarray(fn(x[None, :], *law_parameters(g)), dtype=float).ravel()


def force(g, x) -> np.ndarray:
    """F(x) of Eq. 4 (N) at displacements x (m); g a Group or {Kv, alpha, L, l_hat} (SI)."""
    return _eval(isolator_law().F, x, g)


def stiffness(g, x) -> np.ndarray:
    """K(x) = dF/dx (N/m) at displacements x (m); g a Group or {Kv, alpha, L, l_hat} (SI)."""
    return _eval(isolator_law().K, x, g)


def stiffness_slope(g, x) -> np.ndarray:
    """dK/dx (N/m^2) at displacements x (m); g a Group or {Kv, alpha, L, l_hat} (SI)."""
    return _eval(isolator_law().dK, x, g)


def _scalar(fn, g: Group):
    return lambda x: float(fn(float(x), *g.params))


def _bisect(f, a: float, b: float, fa: float | None = None) -> float:
    """A root of f in [a, b] where f(a), f(b) have opposite signs, to machine precision."""
    fa = f(a) if fa is None else fa
    for _ in range(200):
        m = 0.5 * (a + b)
        if m <= min(a, b) or m >= max(a, b):
            break
        fm = f(m)
        if fm == 0.0:
            return m
        if (fm < 0) == (fa < 0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def sign_change_roots(f, xs: np.ndarray, ys: np.ndarray) -> list[float]:
    """Roots of f: exact zeros among the samples, and refined sign changes between them."""
    out = [float(x) for x, y in zip(xs, ys) if y == 0.0]
    s = np.sign(ys)
    for i in np.nonzero(s[:-1] * s[1:] < 0)[0]:
        out.append(_bisect(f, float(xs[i]), float(xs[i + 1]), float(ys[i])))
    return sorted(out)


@dataclass
class Evaluation:
    """Results for one group (SI inside; `row()` gives user units)."""
    group: Group
    limit: float                   # m
    mass: float                    # kg
    K0: float                      # N/m, at x = 0
    K_min: float
    x_K_min: float
    K_max: float
    x_K_max: float
    F_limit: float                 # N, at x = +limit (the bearing capacity)
    positive: bool                 # K > 0 on the whole range
    equilibria: list = field(default_factory=list)   # [(x, K)] with F(x) = 0
    f_min: float | None = None     # Hz
    f_max: float | None = None
    ratio_min: float | None = None  # f / f(case 1) = sqrt(K / K_case1)
    ratio_max: float | None = None
    reason: str = ""
    notes: list = field(default_factory=list)

    @property
    def usable(self) -> bool:
        return self.positive

    @property
    def status(self) -> str:
        return "usable" if self.usable else "UNUSABLE"

    @property
    def stable_rests(self) -> list[float]:
        return [x for x, k in self.equilibria if k > 0]


def reference_stiffness() -> float:
    """K of Table 4 case 1 (the 10 kN/mm steel spring) at x = 0, N/m."""
    return float(stiffness(shipped().get(REFERENCE_GROUP), 0.0)[0])


def evaluate(g: Group, limit: float = DEFAULT_LIMIT, mass: float = DEFAULT_MASS,
             K_ref: float | None = None, samples: int = SAMPLES) -> Evaluation:
    """Evaluate one group over |x| <= limit (m) for a supported mass (kg)."""
    if not (math.isfinite(limit) and limit > 0):
        raise InputError("limit", limit / MM, "limit > 0 mm")
    if not (math.isfinite(mass) and mass > 0):
        raise InputError("mass", mass, "mass > 0 kg")
    F_fn, K_fn, dK_fn = isolator_functions()
    xs = np.linspace(-limit, limit, samples | 1)
    xs[samples // 2] = 0.0
    Ks = stiffness(g, xs)
    dKs = stiffness_slope(g, xs)
    # Extrema of K: the ends, and the stationary points of K refined on dK/dx = 0.
    cand = [-limit, 0.0, limit, *sign_change_roots(_scalar(dK_fn, g), xs, dKs)]
    cand = np.array(sorted(set(cand)))
    Kc = stiffness(g, cand)
    allx, allK = np.concatenate([xs, cand]), np.concatenate([Ks, Kc])
    # K is even: of equal extrema report the one at the largest x (x >= 0, i.e. downward)
    i_min = int(np.lexsort((-allx, allK))[0])
    i_max = int(np.lexsort((-allx, -allK))[0])
    K0 = float(stiffness(g, 0.0)[0])
    F_limit = float(force(g, limit)[0])
    K_min, K_max = float(allK[i_min]), float(allK[i_max])
    positive = K_min > 0 and K0 > 0

    # Equilibria F = 0: every non-zero one of Eq. 4 lies inside |x| < L; search a bit wider.
    X = max(1.05 * g.L, 1.05 * limit)
    xe = np.linspace(-X, X, 4001)
    xe[2000] = 0.0
    eq = sign_change_roots(_scalar(F_fn, g), xe, force(g, xe))
    equilibria = [(x, float(stiffness(g, x)[0])) for x in eq]

    ev = Evaluation(group=g, limit=limit, mass=mass, K0=K0, K_min=K_min,
                    x_K_min=float(allx[i_min]), K_max=K_max, x_K_max=float(allx[i_max]),
                    F_limit=F_limit, positive=positive, equilibria=equilibria)
    if positive:
        K_ref = reference_stiffness() if K_ref is None else K_ref
        ev.f_min = math.sqrt(K_min / mass) / (2 * math.pi)
        ev.f_max = math.sqrt(K_max / mass) / (2 * math.pi)
        ev.ratio_min = math.sqrt(K_min / K_ref)
        ev.ratio_max = math.sqrt(K_max / K_ref)
    else:
        ev.reason = _reason(ev)
    if g.alpha > 0:
        x_free = g.L * math.sqrt(1.0 - g.l_hat**2)
        if x_free < limit:
            ev.notes.append(f"NSEs pass their free length at |x| = {x_free / MM:.2f} mm, inside "
                            f"the limit: beyond it they are in tension")
    return ev


def _reason(ev: Evaluation) -> str:
    kmm = ev.K0 / KN_PER_MM
    tol = 1e-12 * ev.group.Kv
    if ev.K0 < -tol:
        rests = [(x, k) for x, k in ev.equilibria if k > 0]
        if rests:
            xr = max(abs(x) for x, _ in rests)
            kr = min(k for _, k in rests) / KN_PER_MM
            where = (f"stable rests at x = ±{xr / MM:.2f} mm (F = 0, K = {kr:.2f} kN/mm), so the "
                     f"slab would snap away from its design position")
        else:
            where = "no stable rest found"
        return (f"negative stiffness at equilibrium, K(0) = {kmm:.2f} kN/mm: x = 0 is an unstable "
                f"equilibrium (bistable, snap-through); {where}")
    if ev.K0 <= tol:
        return f"zero stiffness at equilibrium, K(0) = {kmm:.3g} kN/mm: marginally stable"
    return (f"stiffness not positive on |x| <= {ev.limit / MM:g} mm: K = "
            f"{ev.K_min / KN_PER_MM:.2f} kN/mm at x = {ev.x_K_min / MM:.2f} mm")


# ============================================================== closed form: the independent check
def np_force(x, Kv, alpha, L, l_hat) -> np.ndarray:
    """Eq. 4 in closed form, NumPy (independent of the generated graph):
    F = Kv x - alpha Kv (L - s) x / s, s = sqrt(x^2 + (l_hat L)^2)."""
    x = np.asarray(x, float)
    s = np.sqrt(x * x + (l_hat * L) ** 2)
    return Kv * x - alpha * Kv * (L - s) * x / s


def np_stiffness(x, Kv, alpha, L, l_hat) -> np.ndarray:
    """K = dF/dx = Kv + alpha Kv (1 - L l^2 / s^3), NumPy closed form."""
    x = np.asarray(x, float)
    l = l_hat * L
    s = np.sqrt(x * x + l * l)
    return Kv + alpha * Kv * (1.0 - L * l * l / s ** 3)


def operating_point(v: dict, F_op: float, x_max: float = 0.2, closed_form: bool = False) -> float | None:
    """x > 0 with F(x) = F_op (m), by bracketing and bisection; None if F does not reach F_op
    for 0 < x <= x_max. F is the generated law, or with closed_form=True the NumPy closed form
    (the independent re-check of optimize/static.py)."""
    if closed_form:
        f = lambda x: float(np_force(x, **v)) - F_op
    else:
        F, args = isolator_law().F, law_parameters(v)
        f = lambda x: float(F(x, *args)) - F_op
    a, b = 0.0, 1e-4
    fa = f(a)
    while f(b) < 0:
        a, fa = b, f(b)
        b *= 1.5
        if b > x_max:
            return None
    for _ in range(200):
        m = 0.5 * (a + b)
        if m in (a, b):
            break
        if f(m) < 0:
            a = m
        else:
            b = m
    return 0.5 * (a + b)
