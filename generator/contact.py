"""Wheel–rail contact laws in SymPy: the force p (N, compressive) from the compression dz (m).

dz = Z_w − Z_r(x_w) − eta(x_w), displacements and the irregularity eta positive downward.
"""
from __future__ import annotations

import sympy as sp

dz = sp.Symbol("dz", real=True)
G_H = sp.Symbol("G_H", positive=True)     # Hertz constant (m / N^(2/3)), 4.57e-8 R^-0.149
k_H = sp.Symbol("k_H", positive=True)     # linearised contact stiffness (N/m), tests only


def hertz() -> sp.Expr:
    """p = (dz / G)^(3/2) in contact, 0 when the wheel leaves the rail (Hertz)."""
    return (sp.Max(dz, 0) / G_H) ** sp.Rational(3, 2)


def linear() -> sp.Expr:
    """p = k_H dz in contact, 0 out of contact: a linear stand-in for verification."""
    return k_H * sp.Max(dz, 0)


LAWS = {"hertz": (hertz, G_H), "linear": (linear, k_H)}
