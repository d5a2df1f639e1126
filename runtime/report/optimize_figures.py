"""Figures of `fstdyn optimize` (PNG and PDF): stiffness and force curves of the optimum beside
Table 4 cases, the Ipopt history, and the VAL / supporting-force spectra of the full-model check.

Data-driven like :mod:`fstdyn.runtime.report.figures` and in its print layout (double column,
one legend below the panels, a caption line): SI inputs, units converted at this edge (mm,
kN, kN/mm, dB).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from fstdyn.runtime.core.groups import (
    KN_PER_MM,
    MM,
)
from fstdyn.runtime.core.isolator import force, stiffness
from fstdyn.runtime.optimize.design import fmt_design
from fstdyn.runtime.report.figures import (
    DOUBLE_COLUMN_IN,
    band_axis,
    figure_legend,
    new_figure,
    save_figure,
    styled,
)


@styled
def stiffness_figure(designs: Mapping[str, dict], limit: float, stem, x_op: Mapping | None = None,
                     F_op: float | None = None, F_req: float | None = None,
                     K_min: float | None = None, title: str = "") -> list[Path]:
    """(a) K(x) in kN/mm and (b) F(x) in kN over the displacement range (and beyond any
    operating point), each design a curve; x_op marked, limit, F_op, F_req and K_min drawn."""
    x_op = dict(x_op or {})
    x_hi = max([limit] + [abs(v) for v in x_op.values() if v is not None]) * 1.15
    xs = np.linspace(-x_hi, x_hi, 1201)
    fig, axes = new_figure(1, 2, DOUBLE_COLUMN_IN, 3.3 + 0.07 * len(designs))
    axK, axF = axes[0]
    for name, v in designs.items():
        K = stiffness(v, xs) / KN_PER_MM
        F = force(v, xs) / 1e3
        lw = 1.8 if name in ("optimum", "last iterate") else 1.0
        line, = axK.plot(xs / MM, K, lw=lw, label=f"{name}: {fmt_design(v)}")
        axF.plot(xs / MM, F, lw=lw, color=line.get_color())
        xo = x_op.get(name)
        if xo is not None:
            axK.plot([xo / MM], [stiffness(v, xo)[0] / KN_PER_MM], "o", color=line.get_color(),
                     ms=4, mfc="white")
            axF.plot([xo / MM], [force(v, xo)[0] / 1e3], "o", color=line.get_color(), ms=4,
                     mfc="white")
    for ax in (axK, axF):
        for s in (-1, 1):
            ax.axvline(s * limit / MM, color="0.35", lw=1.0, ls=":",
                       label=f"±{limit / MM:g} mm limit" if s > 0 else None)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xlabel("displacement x (mm), positive downward")
        ax.grid(True, alpha=0.3)
    if K_min is not None:
        axK.axhline(K_min / KN_PER_MM, color="tab:red", lw=1.0, ls="--",
                    label=f"K_min = {K_min / KN_PER_MM:g} kN/mm")
    if F_op is not None:
        axF.axhline(F_op / 1e3, color="tab:purple", lw=1.0, ls="--",
                    label=f"F_op = {F_op / 1e3:.2f} kN (o: x_op)")
    if F_req is not None:
        axF.plot([limit / MM], [F_req / 1e3], "v", color="tab:red", ms=5,
                 label=f"F_req = {F_req / 1e3:g} kN at the limit")
    axK.set_ylabel("stiffness K (kN/mm)")
    axF.set_ylabel("supporting force F (kN)")
    axK.set_title("(a) stiffness–displacement")
    axF.set_title("(b) force–displacement")
    figure_legend(fig, axes, ncols=2)
    if title:
        fig.suptitle(title)
    return save_figure(fig, stem, {"title": title or "stiffness", "setup": "isolator design"})


@styled
def history_figure(history: list[dict], stem, prob=None) -> list[Path]:
    """Objective and constraint values (dynamic: slab, rail in mm, wheel-load reduction) per
    Ipopt iteration."""
    fig, axes = new_figure(1, 2, DOUBLE_COLUMN_IN, 3.0)
    a1, a2 = axes[0]
    k = [h["iter"] for h in history]
    key = "objective_dB" if history and "objective_dB" in history[0] else "objective_kN_mm"
    a1.plot(k, [h[key] for h in history], "o-")
    a1.set_xlabel("Ipopt iteration")
    a1.set_ylabel("objective (dB)" if key == "objective_dB" else "K(x_op) (kN/mm)")
    a1.grid(True, alpha=0.3)
    if history and "g" in history[0]:
        g = np.array([h["g"] for h in history])
        for j, lab in enumerate(("max slab / limit", "max rail / limit", "wheel-load red. / limit")):
            a2.plot(k, g[:, j], "o-", label=lab)
        a2.axhline(1.0, color="tab:red", ls="--", lw=1)
        a2.set_ylabel("KS maximum / limit (–)")
    else:
        a2.semilogy(k, [max(h["violation"], 1e-16) for h in history], "o-")
        a2.set_ylabel("constraint violation")
    a2.set_xlabel("Ipopt iteration")
    a2.grid(True, alpha=0.3)
    figure_legend(fig, axes)
    return save_figure(fig, stem, {"title": "Ipopt history", "setup": "isolator design"})


@styled
def spectra_figure(runs: Mapping[str, dict], stem, bands=(8.0, 10.0, 12.5)) -> list[Path]:
    """(a) slab VAL and (b) the observed slab's total supporting force per 1/3-octave band,
    each run (full-model re-simulations) a curve; the objective bands shaded."""
    fig, axes = new_figure(1, 2, DOUBLE_COLUMN_IN, 3.4)
    a1, a2 = axes[0]
    nominal = None
    for name, r in runs.items():
        f = np.asarray(r["bands_hz"], float)
        nominal = f
        lw = 1.8 if name in ("optimum", "last iterate") else 1.0
        a1.plot(f, np.asarray(r["VAL_dB"], float), "o-", ms=2.5, lw=lw, label=name)
        force = r.get("slab_support_force_band_N")
        if force is not None:
            a2.plot(f, np.asarray(force, float) / 1e3, "o-", ms=2.5, lw=lw)
    for ax in (a1, a2):
        if nominal is not None:
            band_axis(ax, nominal)
        for i, b in enumerate(bands):
            ax.axvspan(b / 10 ** 0.05, b * 10 ** 0.05, color="0.9", zorder=0,
                       label="objective bands" if i == 0 and ax is a1 else None)
        ax.grid(True, alpha=0.3)
    a1.set_ylabel("slab VAL at the mid-point (dB re 10⁻⁶ m/s²)")
    a2.set_ylabel("slab supporting force, band RMS (kN)")
    a2.set_yscale("log")
    a1.set_title("(a) slab vibration acceleration level")
    a2.set_title("(b) supporting force")
    title = "Full default model, same seed: optimum beside Table 4 cases"
    fig.suptitle(title)
    figure_legend(fig, axes)
    return save_figure(fig, stem, {"title": title, "setup": "full-model check of the optimum"})
