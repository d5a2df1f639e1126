"""Figures of studies (PNG and PDF): ensemble spectra with ± one standard deviation, case
differences with 95 % confidence intervals, and the design map of a sweep.

Works from the study's statistics (:class:`fstdyn.runtime.study.ensemble.EnsembleResult`, the dict of
:func:`fstdyn.runtime.study.sweep.sweep_result`), so figures can be redrawn from the run files
without simulating again.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from fstdyn.runtime.core import metrics
from fstdyn.runtime.report.figures import (
    band_axis,
    save_figure,
)

SAFETY = (("max_slab_slab_mm", metrics.SAFETY_LIMITS[0], "slab 3 mm"),
          ("max_rail_slab_mm", metrics.SAFETY_LIMITS[1], "rail 4 mm"),
          ("wheel_load_reduction", metrics.SAFETY_LIMITS[2], "wheel-load reduction 0.65"))


def _arr(v) -> np.ndarray:
    return np.array([math.nan if x is None else float(x) for x in v], float)


def ensemble_figures(res, folder) -> list[Path]:
    """ensemble_spectra (VAL and supporting-force band spectra, mean ± 1 std per case) and,
    with more than one case, ensemble_changes (ΔVAL and force change per band with 95 %
    intervals, and at 8, 10, 12.5 Hz and peak band against peak band)."""
    folder = Path(folder)
    f = np.asarray(res.bands[res.cases[0]]["nominal_hz"], float)
    n = len(res.seeds)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.6))
    for ax, key, factor, label in ((axes[0], "VAL_dB", 1.0, "VAL (dB re 10⁻⁶ m/s²)"),
                                   (axes[1], "isolator_force_band_N", 1e-3,
                                    "supporting force of the mid isolator, band RMS (kN)")):
        for c in res.cases:
            m = _arr(res.bands[c][key]["mean"]) * factor
            s = _arr(res.bands[c][key]["std"]) * factor
            line, = ax.plot(f, m, "o-", ms=3, lw=1.2, label=c)
            ax.fill_between(f, m - s, m + s, color=line.get_color(), alpha=0.2, lw=0)
        band_axis(ax, f)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(f"(a) slab VAL at the mid-point, mean ± 1 std over {n} seeds", fontsize=9)
    axes[1].set_title(f"(b) supporting force, mean ± 1 std over {n} seeds", fontsize=9)
    fig.tight_layout()
    paths = save_figure(fig, folder / "ensemble_spectra")
    others = [c for c in res.cases if c != res.baseline]
    if not others:
        return paths
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5))
    for col, (prefix, unit, label) in enumerate((("dVAL", "dB", "ΔVAL (dB)"),
                                                  ("dF_iso", "pct", "supporting-force change (%)"))):
        ax = axes[0, col]
        for c in others:
            b = res.bands[c][prefix]
            m, lo, hi = _arr(b["mean"]), _arr(b["ci_low"]), _arr(b["ci_high"])
            line, = ax.plot(f, m, "o-", ms=3, lw=1.2, label=f"{c} − {res.baseline}")
            ax.fill_between(f, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax.axhline(0, color="0.4", lw=0.8)
        band_axis(ax, f)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"({'ab'[col]}) {label} per band, mean and 95 % interval (same seeds)",
                     fontsize=9)
        ax = axes[1, col]
        names = [f"{b:g} Hz" for b in metrics.REPORT_BANDS] + ["peak vs peak"]
        cols = [f"{prefix}_{b:g}Hz_{unit}" for b in metrics.REPORT_BANDS] + [f"{prefix}_peak_{unit}"]
        w = 0.8 / len(others)
        x = np.arange(len(cols))
        for k, c in enumerate(others):
            d = [res.stats[c][cc] for cc in cols]
            m = np.array([v["mean"] for v in d])
            h = np.array([v["half_width"] for v in d])
            ax.bar(x + (k - (len(others) - 1) / 2) * w, m, w, yerr=np.nan_to_num(h), capsize=4,
                   label=f"{c} − {res.baseline}")
        ax.axhline(0, color="0.4", lw=0.8)
        ax.set_xticks(x)
        ax.set_xticklabels(names)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
        ax.set_title(f"({'cd'[col]}) same band and peak band, 95 % intervals", fontsize=9)
    fig.tight_layout()
    return paths + save_figure(fig, folder / "ensemble_changes")


def design_map(result: dict, plot: dict, baseline: str | None, folder) -> list[Path]:
    """Colour map of plot["z"] (mean over seeds) over the swept plot["x"], plot["y"], with the
    safety limits (max slab displacement 3 mm, rail 4 mm, wheel-load reduction 0.65) drawn as
    contours of the point means; failed points (e.g. snap-through) marked ×. With one swept
    parameter: z against x with its 95 % intervals, points beyond a safety limit marked."""
    x, y, z = plot["x"], plot["y"], plot["z"]
    pts = result["points"]
    ok = [p for p in pts if p["n_ok"] > 0 and np.isfinite(p.get(z, math.nan))]
    bad = [p for p in pts if p["n_ok"] == 0]
    zlabel = z + (f" (vs {baseline})" if baseline and z.startswith("d") else "")
    fig, ax = plt.subplots(figsize=(7.5, 5.6))
    if y is None:
        ok.sort(key=lambda p: p[x])
        xs = np.array([p[x] for p in ok])
        zs = np.array([p[z] for p in ok])
        hs = np.nan_to_num(np.array([p.get(f"{z}_half_width", math.nan) for p in ok]))
        ax.errorbar(xs, zs, yerr=hs, fmt="o-", capsize=4, label="mean, 95 % interval")
        unsafe = [i for i, p in enumerate(ok) if any(p.get(k, 0) > lim for k, lim, _ in SAFETY)]
        if unsafe:
            ax.plot(xs[unsafe], zs[unsafe], "s", mfc="none", mec="r", ms=11,
                    label="beyond a safety limit")
        for p in bad:
            ax.axvline(p[x], color="r", ls=":", lw=1)
        ax.set_xlabel(x)
        ax.set_ylabel(zlabel)
        ax.legend(fontsize=8)
    else:
        xs = np.array([p[x] for p in ok], float)
        ys = np.array([p[y] for p in ok], float)
        zs = np.array([p[z] for p in ok], float)
        drawn = False
        if len(ok) >= 3 and np.ptp(xs) > 0 and np.ptp(ys) > 0:
            try:
                import matplotlib.tri as mtri
                unit = mtri.Triangulation((xs - xs.min()) / np.ptp(xs),
                                          (ys - ys.min()) / np.ptp(ys))   # scale-free Delaunay
                tri = mtri.Triangulation(xs, ys, triangles=unit.triangles)
                cf = ax.tricontourf(tri, zs, levels=14, cmap="viridis")
                fig.colorbar(cf, ax=ax, label=zlabel)
                notes = []
                for (key, lim, label), colour in zip(SAFETY, ("r", "orange", "m")):
                    v = np.array([p.get(key, math.nan) for p in ok], float)
                    if np.all(np.isfinite(v)) and v.min() < lim < v.max():
                        cs = ax.tricontour(tri, v, levels=[lim], colors=colour, linewidths=2)
                        ax.clabel(cs, fmt={lim: label}, fontsize=8)
                    elif np.all(np.isfinite(v)):
                        notes.append(f"{label}: {'exceeded' if v.min() > lim else 'met'} "
                                     "at every point")
                if notes:
                    ax.text(0.01, 0.01, "\n".join(notes), transform=ax.transAxes, fontsize=8,
                            va="bottom", bbox={"fc": "w", "alpha": 0.8, "lw": 0})
                drawn = True
            except (ValueError, RuntimeError):
                drawn = False
        sc = ax.scatter(xs, ys, c=None if drawn else zs, color="k" if drawn else None, s=14,
                        cmap=None if drawn else "viridis", zorder=3)
        if not drawn and len(ok):
            fig.colorbar(sc, ax=ax, label=zlabel)
        unsafe = [p for p in ok if any(p.get(k, 0) > lim for k, lim, _ in SAFETY)]
        if unsafe:
            ax.scatter([p[x] for p in unsafe], [p[y] for p in unsafe], s=70, facecolors="none",
                       edgecolors="r", zorder=4, label="beyond a safety limit")
        if bad:
            ax.scatter([p[x] for p in bad], [p[y] for p in bad], marker="x", color="r", s=50,
                       zorder=4, label="failed (e.g. snap-through)")
        if unsafe or bad:
            ax.legend(fontsize=8, loc="best")
        ax.set_xlabel(x)
        ax.set_ylabel(y)
    ax.set_title(f"design map: {zlabel}, mean over seeds; safety limits as contours", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, Path(folder) / "design_map")
