"""Zhai's vertical 10-DOF car (Zhai & Sun 1994), derived symbolically from Lagrange's equations.

One car body (bounce ``Zc``, pitch ``beta_c``), two bogies (``Zt1, beta_t1``, ``Zt2, beta_t2``)
and four wheelsets (``Zw1 .. Zw4``), per rail (half car: all masses, inertias and suspension
values are half of the whole car's).

Conventions (docs/model.md, "Coordinates and signs"):

* SI units: m, rad, kg, kg m^2, N/m, N s/m, N, s.
* Vertical displacements ``Z`` are positive **downward**, measured from the unloaded state of the
  springs, so gravity is a load: ``V_gravity = -sum(m g Z)``.
* Pitch ``beta`` is positive when the **front** end goes down: a body point at longitudinal
  offset ``a`` (``a > 0`` towards the front, the direction of travel ``+x``) moves down by
  ``Z + a*beta`` (small angles).
* Bogie 1 is the front one (body offset ``+l_c``), bogie 2 the rear one (``-l_c``); wheelsets are
  ordered front to back at ``+l_c+l_t, +l_c-l_t, -l_c+l_t, -l_c-l_t`` from the body centre.
* Secondary suspension ``K_sz, C_sz``: one spring-damper between the body point at ``+-l_c`` and
  each bogie centre. Primary suspension ``K_pz, C_pz``: one spring-damper between the bogie point
  at ``+-l_t`` and each wheelset.
* The wheel-rail contact forces ``p_j`` (N, compressive positive) push wheelset ``j`` up, i.e.
  in ``-Z``; their virtual work is ``-sum(p_j dZw_j)``.

The equations of motion are ``M q'' + C q' + K q = f_g - B p`` with ``q`` in the order of
:data:`COORDINATE_NAMES` and ``p = (p_1, .., p_4)``. ``M, C, K`` are Hessians of the kinetic
energy ``T``, the Rayleigh dissipation ``D`` and the elastic energy ``V_el``; ``f_g`` and ``B``
are gradients of the gravity potential and of the contact forces' work.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp
from sympy.physics.mechanics import dynamicsymbols

COORDINATE_NAMES = ("Zc", "beta_c", "Zt1", "beta_t1", "Zt2", "beta_t2",
                    "Zw1", "Zw2", "Zw3", "Zw4")
"""Generalised coordinates, in matrix order (m for Z*, rad for beta*)."""

PARAMETER_NAMES = ("M_c", "J_c", "M_t", "J_t", "M_w", "K_pz", "C_pz", "K_sz", "C_sz",
                   "l_c", "l_t", "g")
"""Parameter symbol names (paper / Zhai notation), all per rail except lengths and g."""

UNITS = {
    "M_c": "kg", "J_c": "kg m^2", "M_t": "kg", "J_t": "kg m^2", "M_w": "kg",
    "K_pz": "N/m", "C_pz": "N s/m", "K_sz": "N/m", "C_sz": "N s/m",
    "l_c": "m", "l_t": "m", "g": "m/s^2",
}
"""Units of the parameters of :func:`type_a_per_rail`."""

# Table 2 of the paper, whole car (SI).
_TYPE_A_CAR = {"M_c": 50.88e3, "M_t": 2.72e3, "M_w": 1.90e3, "J_c": 2.5e6, "J_t": 3.6e3,
               "K_pz": 2.1e6, "C_pz": 4.9e4, "K_sz": 2.5e6, "C_sz": 2.0e5}


def type_a_per_rail() -> dict[str, float]:
    """Numeric defaults of the type A car per rail (SI, see :data:`UNITS`).

    Masses, pitch inertias and suspension values are half of Table 2's car values;
    ``l_c = 15.7/2`` m (half the bogie-centre distance), ``l_t = 2.5/2`` m (half wheelbase),
    ``g = 9.81`` m/s^2.
    """
    values = {name: value / 2.0 for name, value in _TYPE_A_CAR.items()}
    values.update(l_c=15.7 / 2.0, l_t=2.5 / 2.0, g=9.81)
    return values


def wheel_offsets(l_c, l_t):
    """Longitudinal offsets (m, front positive) of wheelsets 1..4 from the body centre."""
    return (l_c + l_t, l_c - l_t, -l_c + l_t, -l_c - l_t)


@dataclass(frozen=True, eq=False)
class Car:
    """Symbolic 10-DOF car: coordinates, parameters, energies and matrices.

    ``q`` are SymPy dynamic symbols (functions of ``t``) in :data:`COORDINATE_NAMES` order,
    ``qd`` their time derivatives, ``p`` the contact forces (N), ``params`` the parameter
    symbols by name. ``T`` (J) kinetic energy, ``V_el`` (J) spring energy, ``V_g`` (J) gravity
    potential, ``D`` (W) Rayleigh dissipation function. Matrices: ``M`` (kg, kg m^2), ``C``
    (N s/m, ...), ``K`` (N/m, ...), ``f_g`` (N, N m) gravity load, ``B`` (10x4, 1 or 0).
    """

    t: sp.Symbol
    q: tuple
    qd: tuple
    p: tuple
    params: dict
    T: sp.Expr
    V_el: sp.Expr
    V_g: sp.Expr
    D: sp.Expr
    W_p: sp.Expr
    M: sp.ImmutableMatrix
    C: sp.ImmutableMatrix
    K: sp.ImmutableMatrix
    f_g: sp.ImmutableMatrix
    B: sp.ImmutableMatrix


def _parameters() -> dict:
    return {name: sp.Symbol(name, positive=True) for name in PARAMETER_NAMES}


def _spring_compressions(q, s):
    """Compressions (m) of the 2 secondary and 4 primary springs (positive = compressed)."""
    zc, bc, zt1, bt1, zt2, bt2, *zw = q
    l_c, l_t = s["l_c"], s["l_t"]
    secondary = (zc + l_c * bc - zt1, zc - l_c * bc - zt2)
    primary = (zt1 + l_t * bt1 - zw[0], zt1 - l_t * bt1 - zw[1],
               zt2 + l_t * bt2 - zw[2], zt2 - l_t * bt2 - zw[3])
    return secondary, primary


def _energies(q, qd, p, s):
    """Return T, V_el, V_g, D and the contact forces' work W_p (SymPy expressions)."""
    zc, bc, zt1, bt1, zt2, bt2, *zw = q
    dzc, dbc, dzt1, dbt1, dzt2, dbt2, *dzw = qd
    T = sp.Rational(1, 2) * (s["M_c"] * dzc**2 + s["J_c"] * dbc**2
                             + s["M_t"] * (dzt1**2 + dzt2**2)
                             + s["J_t"] * (dbt1**2 + dbt2**2)
                             + s["M_w"] * sum(v**2 for v in dzw))
    sec, pri = _spring_compressions(q, s)
    dsec, dpri = _spring_compressions(qd, s)
    V_el = sp.Rational(1, 2) * (s["K_sz"] * sum(e**2 for e in sec)
                                + s["K_pz"] * sum(e**2 for e in pri))
    D = sp.Rational(1, 2) * (s["C_sz"] * sum(e**2 for e in dsec)
                             + s["C_pz"] * sum(e**2 for e in dpri))
    V_g = -s["g"] * (s["M_c"] * zc + s["M_t"] * (zt1 + zt2) + s["M_w"] * sum(zw))
    W_p = -sum(pj * z for pj, z in zip(p, zw))
    return T, V_el, V_g, D, W_p


def _plain(expr, variables):
    """expr with `variables` (dynamic symbols or their derivatives) replaced by plain symbols,
    and those symbols: SymPy differentiates by a plain symbol about 20 times faster than by a
    Derivative object, and the energies are quadratic, so the matrices hold none of them."""
    plain = sp.symbols(f"v0:{len(variables)}", real=True)
    return expr.xreplace(dict(zip(variables, plain))), plain


def _hessian(expr, variables):
    e, v = _plain(expr, variables)
    return sp.ImmutableMatrix(len(v), len(v), lambda i, j: sp.diff(e, v[i], v[j]))


def _gradient(expr, variables):
    e, v = _plain(expr, variables)
    return sp.ImmutableMatrix([sp.diff(e, x) for x in v])


@lru_cache(maxsize=None)
def derive_car() -> Car:
    """Derive the car's energies and the matrices of ``M q'' + C q' + K q = f_g - B p``.

    ``M = d2T/dqd2``, ``K = d2V_el/dq2``, ``C = d2D/dqd2``, ``f_g = -dV_g/dq``,
    ``B = -d2W_p/(dq dp)`` (the contact forces' generalised force is ``dW_p/dq = -B p``).
    """
    t = dynamicsymbols._t
    q = tuple(dynamicsymbols(" ".join(COORDINATE_NAMES)))
    qd = tuple(qi.diff(t) for qi in q)
    p = tuple(sp.symbols("p1:5", real=True))
    s = _parameters()
    T, V_el, V_g, D, W_p = _energies(q, qd, p, s)
    W, zq = _plain(W_p, q)
    B = sp.ImmutableMatrix(10, 4, lambda i, j: -sp.diff(W, zq[i], p[j]))
    return Car(t=t, q=q, qd=qd, p=p, params=s, T=T, V_el=V_el, V_g=V_g, D=D, W_p=W_p,
               M=_hessian(T, qd), C=_hessian(D, qd), K=_hessian(V_el, q),
               f_g=-_gradient(V_g, q), B=B)


def lagrange_equations(car: Car | None = None) -> sp.ImmutableMatrix:
    """Lagrange's equations, by hand, as residuals (= 0), one per coordinate.

    ``d/dt(dL/dqd_i) - dL/dq_i + dD/dqd_i - dW_p/dq_i`` with ``L = T - V_el - V_g``;
    the rows are forces (N) for ``Z*`` and moments (N m) for ``beta*``.
    """
    car = car or derive_car()
    L = car.T - car.V_el - car.V_g
    return sp.ImmutableMatrix([
        sp.diff(L, vd).diff(car.t) - sp.diff(L, qi) + sp.diff(car.D, vd) - sp.diff(car.W_p, qi)
        for qi, vd in zip(car.q, car.qd)])


def matrix_residual(car: Car | None = None) -> sp.ImmutableMatrix:
    """``M q'' + C q' + K q - f_g + B p`` in the car's symbols (= 0 on the motion)."""
    car = car or derive_car()
    q, qd = sp.Matrix(car.q), sp.Matrix(car.qd)
    qdd = qd.diff(car.t)
    return sp.ImmutableMatrix(car.M * qdd + car.C * qd + car.K * q - car.f_g
                              + car.B * sp.Matrix(car.p))


_MATRIX_NAMES = ("M", "C", "K", "f_g", "B")


@lru_cache(maxsize=None)
def _numeric_function():
    """NumPy function of the parameters (in PARAMETER_NAMES order) -> M, C, K, f_g, B."""
    car = derive_car()
    args = [car.params[name] for name in PARAMETER_NAMES]
    return sp.lambdify(args, [getattr(car, name) for name in _MATRIX_NAMES], "numpy")


def numeric_matrices(values: dict | None = None) -> dict[str, np.ndarray]:
    """``M, C, K, f_g (10,), B`` as NumPy arrays for parameter ``values`` (SI).

    ``values`` maps every name of :data:`PARAMETER_NAMES` to a number; default
    :func:`type_a_per_rail`.
    """
    values = type_a_per_rail() if values is None else values
    arrays = _numeric_function()(*(float(values[name]) for name in PARAMETER_NAMES))
    out = {name: np.array(a, dtype=float) for name, a in zip(_MATRIX_NAMES, arrays)}
    out["f_g"] = out["f_g"].ravel()
    return out


def static_deflection_fixed_wheels(values: dict | None = None) -> np.ndarray:
    """Static ``q`` (m, rad) of the car standing on rigid rails (``Zw = 0``)."""
    mats = numeric_matrices(values)
    K, f_g = mats["K"], mats["f_g"]
    q = np.zeros(10)
    q[:6] = np.linalg.solve(K[:6, :6], f_g[:6])
    return q


def static_wheel_loads(values: dict | None = None) -> np.ndarray:
    """Static contact forces ``p_1..p_4`` (N, compressive positive) on rigid rails.

    From the wheelset rows of ``K q = f_g - B p`` at the fixed-wheel static solution; they
    include the wheelsets' own weight. About 78.4 kN each for the type A car per rail.
    """
    mats = numeric_matrices(values)
    q = static_deflection_fixed_wheels(values)
    residual = mats["f_g"] - mats["K"] @ q          # = B p (zero in the car-body rows)
    return np.linalg.lstsq(mats["B"], residual, rcond=None)[0]
