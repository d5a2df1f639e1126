"""Figures of `fstdyn optimize` (PNG and PDF): stiffness and force curves of the optimum beside
Table 4 cases, the Ipopt history, and the VAL / supporting-force spectra of the full-model check.

Data-driven like plots_response: SI inputs, units converted at this edge (mm, kN, kN/mm, dB).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib.pyplot as plt
import numpy as np

from fstdyn.runtime.core.groups import (
    KN_PER_MM,
    MM,
)
from fstdyn.runtime.core.isolator import force, stiffness
from fstdyn.runtime.optimize.design import fmt_design
from fstdyn.runtime.report.figures import (
    band_axis,
    save_figure,
)


def stiffness_figure(designs: Mapping[str, dict], limit: float, stem, x_op: Mapping | None = None,
                     F_op: float | None = None, F_req: float | None = None,
                     K_min: float | None = None, title: str = "") -> list[Path]:
    """(a) K(x) in kN/mm and (b) F(x) in kN over the displacement range (and beyond any
    operating point), each design a curve; x_op marked, limit, F_op, F_req and K_min drawn."""
    x_op = dict(x_op or {})
    x_hi = max([limit] + [abs(v) for v in x_op.values() if v is not None]) * 1.15
    xs = np.linspace(-x_hi, x_hi, 1201)
    fig, (axK, axF) = plt.subplots(1, 2, figsize=(12, 5.8), constrained_layout=True)
    for name, v in designs.items():
        K = stiffness(v, xs) / KN_PER_MM
        F = force(v, xs) / 1e3
        lw = 2.4 if name in ("optimum", "last iterate") else 1.4
        line, = axK.plot(xs / MM, K, lw=lw, label=f"{name}: {fmt_design(v)}")
        axF.plot(xs / MM, F, lw=lw, color=line.get_color(), label=f"{name}")
        xo = x_op.get(name)
        if xo is not None:
            axK.plot([xo / MM], [stiffness(v, xo)[0] / KN_PER_MM], "o", color=line.get_color(),
                     ms=7, mfc="white")
            axF.plot([xo / MM], [force(v, xo)[0] / 1e3], "o", color=line.get_color(), ms=7,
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
        axF.plot([limit / MM], [F_req / 1e3], "v", color="tab:red", ms=9,
                 label=f"F_req = {F_req / 1e3:g} kN at the limit")
    axK.set_ylabel("stiffness K (kN/mm)")
    axF.set_ylabel("supporting force F (kN)")
    axK.set_title("(a) stiffness–displacement", fontsize=10)
    axF.set_title("(b) force–displacement", fontsize=10)
    for ax in (axK, axF):
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1,
                  frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    return save_figure(fig, stem)


def history_figure(history: list[dict], stem, prob=None) -> list[Path]:
    """Objective and constraint values (dynamic: slab, rail in mm, wheel-load reduction) per
    Ipopt iteration."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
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
        a2.legend(fontsize=8)
    else:
        a2.semilogy(k, [max(h["violation"], 1e-16) for h in history], "o-")
        a2.set_ylabel("constraint violation")
    a2.set_xlabel("Ipopt iteration")
    a2.grid(True, alpha=0.3)
    return save_figure(fig, stem)


def spectra_figure(runs: Mapping[str, dict], stem, bands=(8.0, 10.0, 12.5)) -> list[Path]:
    """(a) slab VAL and (b) the observed slab's total supporting force per 1/3-octave band,
    each run (full-model re-simulations) a curve; the objective bands shaded."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    nominal = None
    for name, r in runs.items():
        f = np.asarray(r["bands_hz"], float)
        nominal = f
        lw = 2.4 if name in ("optimum", "last iterate") else 1.4
        a1.plot(f, np.asarray(r["VAL_dB"], float), "o-", ms=3, lw=lw, label=name)
        force = r.get("slab_support_force_band_N")
        if force is not None:
            a2.plot(f, np.asarray(force, float) / 1e3, "o-", ms=3, lw=lw, label=name)
    for ax in (a1, a2):
        if nominal is not None:
            band_axis(ax, nominal)
        for b in bands:
            ax.axvspan(b / 10 ** 0.05, b * 10 ** 0.05, color="0.9", zorder=0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    a1.set_ylabel("slab VAL at the mid-point (dB re 10⁻⁶ m/s²)")
    a2.set_ylabel("observed slab's supporting force, band RMS (kN)")
    a2.set_yscale("log")
    a1.set_title("(a) slab vibration acceleration level", fontsize=10)
    a2.set_title("(b) supporting force", fontsize=10)
    fig.suptitle("Full default model, same seed: optimum beside Table 4 cases "
                 "(objective bands shaded)", fontsize=11)
    return save_figure(fig, stem)
