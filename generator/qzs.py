"""The QZS isolator of Fig. 1, derived in SymPy (paper Section 2.1, Eqs. 1–8).

A vertical positive-stiffness element (PSE, stiffness Kv) in parallel with n inclined
negative-stiffness elements (NSEs, total stiffness nKh, free length L, length l when
horizontal at the equilibrium of Fig. 1c). x is the slab displacement from that equilibrium,
positive downward (m). The linear steel spring is the same law with alpha = 0.

Parameters used everywhere downstream: Kv (N/m), alpha = nKh/Kv (-), L (m), l_hat = l/L (-).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import sympy as sp

from .symbolic import to_casadi

x, x_hat = sp.symbols("x x_hat", real=True)
Kv, L, l, l_hat = sp.symbols("K_v L l l_hat", positive=True)
nKh, alpha = sp.symbols("nK_h alpha", nonnegative=True)
xdot, Cv = sp.symbols("xdot C_v", real=True)

PARAMETERS = ("Kv", "alpha", "L", "l_hat")
UNITS = {"x": "m", "Kv": "N/m", "alpha": "-", "L": "m", "l_hat": "-", "F": "N", "K": "N/m",
         "Cv": "N s/m", "xdot": "m/s"}


def force() -> sp.Expr:
    """F_QZS(x) of Eq. 4 (N): PSE force minus the vertical share of the NSEs' compression.

    Eq. 4's minus sign (not Eq. 1's plus) is the one consistent with Eq. 3's compressive
    force: the NSEs push the slab away from x = 0.
    """
    s = sp.sqrt(x**2 + l**2)
    F_v = Kv * x                      # Eq. 2
    F_i = nKh * (L - s)               # Eq. 3, compressive force of the NSEs
    return F_v - F_i * x / s          # Eq. 4, sin(theta) = x / s


def stiffness() -> sp.Expr:
    """K(x) = dF/dx (N/m), Eq. 5, obtained by differentiating Eq. 4."""
    return sp.diff(force(), x)


def stiffness_eq5() -> sp.Expr:
    """Eq. 5 as printed, kept to test the derivation against."""
    return Kv + nKh * (1 - L * l**2 / (x**2 + l**2) ** sp.Rational(3, 2))


def _to_dimensionless(expr: sp.Expr) -> sp.Expr:
    return expr.subs({x: x_hat * L, l: l_hat * L, nKh: alpha * Kv})


def force_hat() -> sp.Expr:
    """Dimensionless force F / (Kv L) as a function of x_hat, alpha, l_hat (Eqs. 6–7).

    Derived from Eq. 4; it equals x_hat + alpha x_hat (1 − 1/sqrt(x_hat² + l_hat²)).
    The printed Eq. 7 (with sqrt(l_hat² − x_hat²)) does not follow from Eq. 4.
    """
    return sp.simplify(_to_dimensionless(force()) / (Kv * L))


def stiffness_hat() -> sp.Expr:
    """Dimensionless stiffness K / Kv (Eq. 8), derived as d(force_hat)/d(x_hat)."""
    return sp.simplify(sp.diff(force_hat(), x_hat))


def force_eq7_printed() -> sp.Expr:
    """Eq. 7 as printed in the paper (inconsistent with Eq. 4; kept to show the difference)."""
    return x_hat + alpha * x_hat * (1 / sp.sqrt(l_hat**2 - x_hat**2) - 1)


def force_parametric() -> sp.Expr:
    """Eq. 4 in the runtime parameters (Kv, alpha, L, l_hat)."""
    return force().subs({nKh: alpha * Kv, l: l_hat * L})


def isolator_force() -> sp.Expr:
    """Eq. 14: force of one isolator on the slab (N, upward), with PSE damping Cv."""
    return force_parametric() + Cv * xdot


@dataclass(frozen=True)
class IsolatorFunctions:
    """CasADi functions of (x, Kv, alpha, L, l_hat): F (N), K = dF/dx by AD (N/m)."""
    F: ca.Function
    K: ca.Function
    dK: ca.Function


def casadi_functions() -> IsolatorFunctions:
    """Emit F from the SymPy expression; K and dK/dx from CasADi AD of that graph."""
    syms = [x, Kv, alpha, L, l_hat]
    xs = [ca.SX.sym(n) for n in ("x", *PARAMETERS)]
    F = to_casadi(syms, force_parametric())(*xs)
    K = ca.jacobian(F, xs[0])
    dK = ca.jacobian(K, xs[0])
    names = ["x", *PARAMETERS]
    return IsolatorFunctions(
        F=ca.Function("F_qzs", xs, [F], names, ["F"]),
        K=ca.Function("K_qzs", xs, [K], names, ["K"]),
        dK=ca.Function("dK_qzs", xs, [dK], names, ["dK"]),
    )


def equations_markdown() -> str:
    """The derived isolator equations, for a reader to check against the paper."""
    rows = [("Eq. 4, F_QZS(x)", force()), ("Eq. 5, K(x) = dF/dx", sp.simplify(stiffness())),
            ("Eq. 7 (derived from Eq. 4), F_hat", force_hat()),
            ("Eq. 8, K_hat = dF_hat/dx_hat", stiffness_hat()),
            ("Eq. 14, isolator force on the slab", isolator_force())]
    out = ["# QZS isolator (derived in SymPy)", ""]
    for title, expr in rows:
        out += [f"## {title}", "", f"$$ {sp.latex(expr)} $$", ""]
    return "\n".join(out)
