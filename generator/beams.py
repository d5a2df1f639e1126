"""Ritz mode shapes of the rail and the slabs (paper Section 3.2, Eqs. 9–16).

Rail (Eqs. 9–12): simply supported Euler beam of length l_r (m), mass per length m_r (kg/m),
bending stiffness E_r I_r (N m^2), mass-normalised sine modes Y_k (1/sqrt(kg)).
Slab (Eqs. 13–16): free–free Euler beam of length L_s (m), mass M_s (kg), bending stiffness
E_s I_s (N m^2), local coordinate xi in [0, L_s] (m), shapes X_n (-) normalised so that
int_0^L_s X_n^2 dxi = L_s; Eq. 15 then has modal mass M_s and modal stiffness E_s I_s beta_n^4 L_s.

The shapes are derived in SymPy (boundary conditions, characteristic equation, modal
integrals); the numeric evaluators below are what the model assembler uses. Slab mode order:
column 0 bounce X_1 = 1, column 1 pitch X_2, columns 2.. bending modes n = 1, 2, ...

Stiffnesses and masses may be CasADi symbols in the evaluators that take them (they are
parametric); lengths, mode counts and positions are structural and must be numbers.
"""
from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import casadi as ca
import mpmath as mp
import numpy as np
import sympy as sp

# Symbols named as in the paper. Kept in a namespace so that the numeric functions below can
# use the paper's names (l_r, m_r, x, L_s) for their arguments without shadowing.
sym = SimpleNamespace(
    k=sp.Symbol("k", integer=True, positive=True),   # rail mode number
    j=sp.Symbol("j", integer=True, positive=True),   # second rail mode number
    x=sp.Symbol("x", real=True),                     # rail coordinate (m)
    l_r=sp.Symbol("l_r", positive=True),             # rail length (m)
    m_r=sp.Symbol("m_r", positive=True),             # rail mass per length (kg/m)
    E_r=sp.Symbol("E_r", positive=True),             # rail Young's modulus (Pa)
    I_r=sp.Symbol("I_r", positive=True),             # rail second moment of area (m^4)
    xi=sp.Symbol("xi", real=True),                   # slab local coordinate (m)
    L_s=sp.Symbol("L_s", positive=True),             # slab length (m)
    beta=sp.Symbol("beta", positive=True),           # slab wavenumber beta_n (1/m)
    C=sp.Symbol("C_n", real=True),                   # free–free shape constant (-)
    z=sp.Symbol("z", positive=True),                 # beta_n L_s (-)
)


# --------------------------------------------------------------------------- rail, Eq. 12

def rail_shape_expr() -> sp.Expr:
    """Y_k(x) of Eq. 12 (1/sqrt(kg)) in sym.k, sym.x, sym.l_r, sym.m_r."""
    s = sym
    return sp.sqrt(2 / (s.m_r * s.l_r)) * sp.sin(s.k * sp.pi * s.x / s.l_r)


@lru_cache(maxsize=None)
def rail_modal_terms() -> dict[str, sp.Expr]:
    """Ritz integrals of the rail over [0, l_r], by sympy integrate for integer j, k.

    Returns a dict of expressions:
      mass      int m_r Y_k^2 dx            (-), = 1 (mass normalisation)
      stiffness int E_r I_r Y_k''^2 dx      (1/s^2), = Eq. 11's coefficient
      mass_jk, stiffness_jk                 the same with Y_j Y_k (Piecewise: 0 for j != k)
      eq11      E_r I_r / m_r (k pi / l_r)^4 as printed in Eq. 11
    """
    s = sym
    Yk = rail_shape_expr()
    Yj = Yk.subs(s.k, s.j)
    span = (s.x, 0, s.l_r)
    d2 = lambda Y: sp.diff(Y, s.x, 2)  # noqa: E731
    return {
        "mass": sp.simplify(sp.integrate(s.m_r * Yk**2, span)),
        "stiffness": sp.simplify(sp.integrate(s.E_r * s.I_r * d2(Yk)**2, span)),
        "mass_jk": sp.simplify(sp.integrate(s.m_r * Yj * Yk, span)),
        "stiffness_jk": sp.simplify(sp.integrate(s.E_r * s.I_r * d2(Yj) * d2(Yk), span)),
        "eq11": s.E_r * s.I_r / s.m_r * (s.k * sp.pi / s.l_r)**4,
    }


def rail_sines(n_modes: int, l_r: float, x) -> np.ndarray:
    """sin(k pi x / l_r) for k = 1..n_modes at rail positions x (m); shape (len(x), n_modes), (-).

    The shape of Eq. 12 without its normalisation (the model keeps c_r = sqrt(2 / (m_r l_r))
    apart, as m_r is a runtime parameter)."""
    x = np.atleast_1d(np.asarray(x, dtype=float))
    return np.sin(np.outer(x, rail_wavenumbers(n_modes, l_r)))


def rail_shapes(n_modes: int, l_r: float, m_r: float, x) -> np.ndarray:
    """Y_k(x) for k = 1..n_modes at rail positions x (m); shape (len(x), n_modes), 1/sqrt(kg).

    m_r enters only as the factor 1/sqrt(m_r): for a symbolic m_r, call with m_r = 1 and scale.
    """
    return np.sqrt(2.0 / (m_r * l_r)) * rail_sines(n_modes, l_r, x)


def rail_wavenumbers(n_modes: int, l_r: float) -> np.ndarray:
    """k pi / l_r for k = 1..n_modes (1/m): Y_k(x) ~ sin(k pi x / l_r)."""
    return np.arange(1, n_modes + 1, dtype=float) * np.pi / l_r


def rail_omega2(n_modes: int, E_r, I_r, m_r, l_r: float):
    """Squared natural frequencies (k pi / l_r)^4 E_r I_r / m_r, k = 1..n_modes (rad^2/s^2).

    E_r, I_r, m_r may be CasADi symbols (then a CasADi column is returned).
    """
    return _times(rail_wavenumbers(n_modes, l_r)**4, E_r * I_r / m_r)


def _times(coef: np.ndarray, factor):
    """coef * factor; a CasADi column for a CasADi factor (no numpy ufunc on CasADi values)."""
    if isinstance(factor, (ca.SX, ca.MX, ca.DM)):
        return ca.DM(coef) * factor
    return coef * factor


def fastener_positions(n_fasteners: int, d_f: float, x0: float = 0.0) -> np.ndarray:
    """Fastener positions x_i = x0 + (i + 1/2) d_f, i = 0..n_fasteners-1 (m).

    With n_fasteners d_f = l_r and x0 = 0 the sine modes are discretely orthogonal at the
    fasteners (DST-II), which makes the rail–fastener block of the model diagonal.
    """
    return x0 + (np.arange(n_fasteners) + 0.5) * d_f


def track_fastener_positions(n_slabs: int, L_s: float, local) -> np.ndarray:
    """Rail positions of every fastener (m): slab s's local positions `local` (m from its left
    end) shifted by s L_s, slab after slab; shape (n_slabs len(local),)."""
    local = np.asarray(local, dtype=float)
    return (np.arange(n_slabs)[:, None] * L_s + local[None, :]).ravel()


# ------------------------------------------------------------------ slab, Eqs. 15–16

def slab_bending_expr() -> sp.Expr:
    """Free–free bending shape of Eq. 16 in sym.xi, sym.beta, sym.C (not yet fixed)."""
    s = sym
    b = s.beta * s.xi
    return sp.cosh(b) + sp.cos(b) - s.C * (sp.sinh(b) + sp.sin(b))


@lru_cache(maxsize=None)
def free_free_characteristic() -> dict[str, sp.Expr]:
    """Derive C_n and the frequency equation from the free-end conditions X'' = X''' = 0.

    The form of Eq. 16 satisfies both at xi = 0 for any C; X''(L_s) = 0 fixes C, and
    X'''(L_s) = 0 then leaves cos z cosh z - 1 = 0 with z = beta L_s.
    Returns {"at_0": (X''(0), X'''(0)), "C": C(z), "characteristic": cos z cosh z - 1}.
    """
    s = sym
    X = slab_bending_expr()
    d2, d3 = sp.diff(X, s.xi, 2), sp.diff(X, s.xi, 3)
    at_0 = (sp.simplify(d2.subs(s.xi, 0)), sp.simplify(d3.subs(s.xi, 0)))
    at_L = d2.subs(s.xi, s.L_s)                 # linear in C: its root without sp.solve (0.9 s)
    C_sol = -at_L.subs(s.C, 0) / sp.diff(at_L, s.C)
    rest = sp.numer(sp.together(d3.subs(s.xi, s.L_s).subs(s.C, C_sol) / s.beta**3))
    to_z = {s.beta: s.z / s.L_s}
    char = sp.simplify(sp.simplify(rest).subs(to_z) / -2)
    return {"at_0": at_0, "C": sp.simplify(C_sol.subs(to_z)), "characteristic": char}


@lru_cache(maxsize=None)
def free_free_roots_mp(n_bending: int, digits: int = 30) -> tuple:
    """beta_n L_s for n = 1..n_bending as mpmath numbers, accurate to `digits` digits."""
    z = sym.z
    # Same roots as cos z cosh z = 1 (cosh > 0) but of unit scale: well conditioned at large z.
    f = sp.lambdify(z, sp.expand(free_free_characteristic()["characteristic"] / sp.cosh(z)),
                    "mpmath")
    with mp.workdps(digits + 10):
        roots = [mp.findroot(f, (n + mp.mpf(1) / 2) * mp.pi) for n in range(1, n_bending + 1)]
    return tuple(roots)


def free_free_roots(n_bending: int, digits: int = 30) -> list[float]:
    """beta_n L_s, the positive roots of cos z cosh z = 1 (4.7300, 7.8532, ...), as floats."""
    return [float(r) for r in free_free_roots_mp(n_bending, digits)]


def _C_mp(beta_L) -> tuple:
    """(C_n, 1 - C_n) at 40 digits; 1 - C without the cancellation of 1 - (cosh-cos)/(sinh-sin)."""
    with mp.workdps(40):
        z = mp.mpf(beta_L)
        den = mp.sinh(z) - mp.sin(z)
        return (mp.cosh(z) - mp.cos(z)) / den, (mp.cos(z) - mp.sin(z) - mp.exp(-z)) / den


def free_free_C(beta_L) -> float:
    """C_n = (cosh z - cos z) / (sinh z - sin z) at z = beta_n L_s (-), to full double precision."""
    return float(_C_mp(beta_L)[0])


def slab_shape_exprs(n_bending: int, digits: int = 30) -> list[sp.Expr]:
    """X_n(xi) of Eq. 16 in sym.xi, sym.L_s: [bounce, pitch, bending 1..n_bending].

    beta_n L_s and C_n enter as SymPy Floats with guard digits: cosh - C sinh loses about
    beta_n L_s / ln 10 digits to cancellation, so the shapes are good to `digits` digits
    when evaluated at the working precision guarded_digits(n_bending, digits).
    """
    s = sym
    shapes = [sp.Integer(1), sp.sqrt(3) * (1 - 2 * s.xi / s.L_s)]
    X = slab_bending_expr()
    prec = guarded_digits(n_bending, digits)
    for z in free_free_roots_mp(n_bending, prec):
        with mp.workdps(prec + 10):
            C = (mp.cosh(z) - mp.cos(z)) / (mp.sinh(z) - mp.sin(z))
        shapes.append(X.subs({s.beta: sp.Float(z, prec) / s.L_s, s.C: sp.Float(C, prec)}))
    return shapes


def guarded_digits(n_bending: int, digits: int) -> int:
    """digits plus what cosh(z) - C sinh(z) cancels at the highest root, z ~ (n + 1/2) pi."""
    return digits + int(np.ceil((n_bending + 0.5) * np.pi / np.log(10.0))) + 5


@lru_cache(maxsize=None)
def _bending_constants(n_bending: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z_n, C_n, 1 - C_n) as float arrays."""
    zs = free_free_roots_mp(n_bending)
    pairs = [_C_mp(z) for z in zs]
    return (np.array([float(z) for z in zs]), np.array([float(c) for c, _ in pairs]),
            np.array([float(d) for _, d in pairs]))


def slab_shapes(n_bending: int, L_s: float, xi) -> np.ndarray:
    """X_n(xi) (-) at local slab coordinates xi (m); shape (len(xi), 2 + n_bending).

    Columns: bounce, pitch, bending 1..n_bending. Stable at large beta_n L_s: the naive
    cosh - C sinh subtracts two numbers of size e^(beta L)/2, so it is evaluated as
    ((1 - C) e^y + (1 + C) e^-y) / 2 with 1 - C (of size e^-(beta L)) computed accurately.
    """
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    z, C, omC = _bending_constants(n_bending)
    y = np.outer(xi / L_s, z)
    hyper = 0.5 * (omC * np.exp(y) + (1.0 + C) * np.exp(-y))
    bend = hyper + np.cos(y) - C * np.sin(y)
    rigid = np.column_stack([np.ones_like(xi), np.sqrt(3.0) * (1.0 - 2.0 * xi / L_s)])
    return np.hstack([rigid, bend])


def slab_modal_stiffness(n_bending: int, E_s, I_s, L_s: float):
    """Generalised stiffness K_n = E_s I_s beta_n^4 L_s (N/m) for the modal mass M_s (Eq. 15).

    Length 2 + n_bending; zero for bounce and pitch. E_s, I_s may be CasADi symbols.
    """
    return _times(slab_bend4(n_bending), E_s * I_s / L_s**3)   # beta^4 L_s = (beta L_s)^4 / L_s^3


def slab_bend4(n_bending: int) -> np.ndarray:
    """(beta_n L_s)^4 per slab mode (-): 0 for bounce and pitch, then the free-free roots^4."""
    return np.concatenate([np.zeros(2), _bending_constants(n_bending)[0]**4])


def slab_omega2(n_bending: int, E_s, I_s, M_s, L_s: float):
    """Squared natural frequencies E_s I_s beta_n^4 L_s / M_s (rad^2/s^2), rigid modes 0."""
    return _times(slab_modal_stiffness(n_bending, 1.0, 1.0, L_s), E_s * I_s / M_s)


def slab_modal_integrals(n_bending: int, digits: int = 30, L_s=1, n_sub: int = 4,
                         n_nodes: int = 48) -> tuple:
    """int_0^L_s X_m X_n dxi and int_0^L_s X_m'' X_n'' dxi by high-precision quadrature.

    From the SymPy shapes (slab_shape_exprs), Gauss–Legendre on n_sub equal pieces with
    n_nodes each, at `digits` digits (the integrands are entire, so this converges far past
    30 digits for ten bending modes). Returns (M, K) as mpmath matrices of size 2 + n_bending,
    in m and 1/m^3. Expected: M = L_s I, K = diag(0, 0, beta_n^4 L_s).
    """
    s = sym
    exprs = [e.subs(s.L_s, sp.nsimplify(L_s)) for e in slab_shape_exprs(n_bending, digits)]
    f0 = [sp.lambdify(s.xi, e, "mpmath") for e in exprs]
    f2 = [sp.lambdify(s.xi, sp.diff(e, s.xi, 2), "mpmath") for e in exprs]
    n = len(exprs)
    with mp.workdps(guarded_digits(n_bending, digits)):
        t, w = mp.gauss_quadrature(n_nodes, "legendre")
        h = mp.mpf(L_s) / n_sub
        nodes = [h * (p + (ti + 1) / 2) for p in range(n_sub) for ti in t]
        weights = [h / 2 * wi for _ in range(n_sub) for wi in w]
        V0 = [[mp.mpf(f(q)) for q in nodes] for f in f0]
        V2 = [[mp.mpf(f(q)) for q in nodes] for f in f2]
        M, K = mp.zeros(n, n), mp.zeros(n, n)
        for a in range(n):
            for b in range(a, n):
                M[a, b] = M[b, a] = mp.fsum(wq * u * v for wq, u, v in zip(weights, V0[a], V0[b]))
                K[a, b] = K[b, a] = mp.fsum(wq * u * v for wq, u, v in zip(weights, V2[a], V2[b]))
    return M, K
