"""`fstdyn.qzs`: the quasi-zero-stiffness isolator law (paper Eqs. 1-8) and its static mechanics.

The isolator is a positive-stiffness element (vertical stiffness Kv) with two pre-compressed
negative-stiffness elements (horizontal stiffness Kh = alpha Kv, length L, compressed length
l = l_hat L). x is the slab's displacement from the no-vehicle equilibrium, positive downward,
in m; F is the vehicle-induced force in N; K = dF/dx in N/m. alpha = 0 is a linear steel spring.
The functions evaluate the generated law (the same functions the track model uses).

Examples
--------
>>> import fstdyn
>>> fstdyn.qzs.force(0.003, Kv=15e6, alpha=0.8, L=0.01, l_hat=0.6)          # doctest: +SKIP
array([...])
>>> ev = fstdyn.qzs.evaluate("case4"); ev.usable, ev.K0 / 1e6                # doctest: +SKIP
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from fstdyn.runtime.core import groups
from fstdyn.runtime.core import isolator as core_isolator
from fstdyn.runtime.core.groups import MM
from fstdyn.runtime.core.isolator import DEFAULT_MASS, Evaluation
from fstdyn.runtime.errors import InputError

from .cases import Case

__all__ = ["force", "stiffness", "evaluate", "Evaluation", "DEFAULT_MASS"]


def _group(Kv: float, alpha: float, L: float, l_hat: float) -> groups.Group:
    for name, v, unit in (("Kv", Kv, "N/m"), ("L", L, "m")):      # named as the caller gave them
        real = isinstance(v, numbers.Real) and not isinstance(v, bool)
        if not (real and math.isfinite(v) and v > 0):
            raise InputError(name, v, f"{name} > 0 {unit} (a finite number, SI)")
    return groups.make_group("law", Kv / groups.KN_PER_MM, alpha, L / MM, l_hat,
                             source="Python API")


def force(x, *, Kv: float, alpha: float, L: float, l_hat: float) -> np.ndarray:
    """The isolator force F(x), N, at displacements x (m; scalar or array).

    Kv in N/m, alpha (-), L in m, 0 < l_hat < 1 (-).

    >>> fstdyn.qzs.force([0.0, 0.003], Kv=10e6, alpha=0.0, L=0.01, l_hat=0.6)   # doctest: +SKIP
    array([    0., 30000.])
    """
    return core_isolator.force(_group(Kv, alpha, L, l_hat), x)


def stiffness(x, *, Kv: float, alpha: float, L: float, l_hat: float) -> np.ndarray:
    """The isolator stiffness K(x) = dF/dx, N/m, at displacements x (m); parameters as for
    :func:`force`."""
    return core_isolator.stiffness(_group(Kv, alpha, L, l_hat), x)


def evaluate(design: "Case | str", *, limit_mm: float = 3.0,
             mass_kg: float = DEFAULT_MASS) -> Evaluation:
    """The static mechanics of an isolator design over |x| <= limit_mm: stiffness at rest and
    its range (N/m), bearing capacity F(+limit) (N), whether K > 0 everywhere (usable), the
    natural-frequency range (Hz) of the supported mass `mass_kg` (default: one isolator's share
    of the half slab, 2400 kg) and its ratio to Table 4 case 1 — what `fstdyn qzs` prints.

    `design` is a :class:`fstdyn.Case` or a shipped group name (``"case4"``, ``"T1-3"``).

    >>> fstdyn.qzs.evaluate("case4").usable                                       # doctest: +SKIP
    True
    """
    if isinstance(design, Case):
        iso = design.isolator
        g = groups.make_group(design.name, iso["Kv_kN_per_mm"], iso["alpha"], iso["L_mm"],
                              iso["l_hat"], source="Python API")
    else:
        g = groups.shipped().get(str(design))
    return core_isolator.evaluate(g, limit=limit_mm * MM, mass=mass_kg)
