"""Figures of studies (PNG and PDF, print layout of :mod:`fstdyn.runtime.report.figures`):
ensemble spectra with ± one standard deviation, case differences with 95 % confidence
intervals, and the design map of a sweep. No paper figure shows these, so they are named by
what they show: ``ensemble_spectra``, ``ensemble_changes``, ``design_map``.

Force changes are drawn as level changes in dB (the statistics are formed on log ratios,
:func:`fstdyn.runtime.study.stats.describe_ratio`) with the percentages on a second axis;
intervals from fewer than :data:`~fstdyn.runtime.study.stats.MIN_SEEDS` seeds are not drawn
and the panel says so. Works from the study's statistics
(:class:`fstdyn.runtime.study.ensemble.EnsembleResult`, the dict of
:func:`fstdyn.runtime.study.sweep.sweep_result`), so figures can be redrawn from the run files
without simulating again.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D

from fstdyn.runtime.core import metrics
from fstdyn.runtime.core.model import artefact_key
from fstdyn.runtime.report.figures import (
    DOUBLE_COLUMN_IN,
    SINGLE_COLUMN_IN,
    band_axis,
    figure_legend,
    line_style,
    new_figure,
    percent_axis,
    save_figure,
    styled,
)
from fstdyn.runtime.study.stats import MIN_SEEDS
from fstdyn.runtime.study.tables import spec_summary, unit_of

SAFETY = (("max_slab_slab_mm", metrics.SAFETY_LIMITS[0], "slab 3 mm"),
          ("max_rail_slab_mm", metrics.SAFETY_LIMITS[1], "rail 4 mm"),
          ("wheel_load_reduction", metrics.SAFETY_LIMITS[2], "wheel-load reduction 0.65"))

#: A design map fills contours only from at least this many successful points with at least
#: 3 distinct values of each swept parameter (a 3 x 3 grid): a Delaunay triangulation of fewer
#: points interpolates over triangles as large as the map and draws structure that is not
#: there. Below it the points are drawn with their values.
MIN_MAP_POINTS = 9

#: Axis labels of the swept parameters and of common plotted columns, in words with units.
LABELS = {
    "Kv_kN_per_mm": "PSE stiffness Kv (kN/mm)",
    "alpha": "stiffness ratio α (–)",
    "L_mm": "NSE original length L (mm)",
    "l_hat": "NSE length ratio l̂ (–)",
    "Cv": "isolator damping Cv (N·s/m)",
    "speed_kmh": "train speed (km/h)",
    "class": "FRA track class (–)",
    "VAL_peak_dB": "peak slab VAL, 5–20 Hz (dB re 10⁻⁶ m/s²)",
    "dVAL_peak_dB": "ΔVAL, peak band against peak band (dB)",
    "max_slab_slab_mm": "max slab displacement, observed slab (mm)",
    "max_rail_slab_mm": "max rail displacement, observed slab (mm)",
    "max_slab_mid_mm": "max slab displacement, mid-point (mm)",
    "wheel_load_reduction": "wheel-load reduction ratio (–)",
    "resonance_band_hz": "resonance band, VAL peak in 5–20 Hz (Hz)",
    "dF_iso_peak_pct": "isolator force change, peak band against peak band (%)",
}


def column_label(col: str) -> str:
    """An axis label in words with the unit for a swept parameter or a metric column, e.g.
    ``column_label("Kv_kN_per_mm") == "PSE stiffness Kv (kN/mm)"``; other columns by name and
    unit (``dVAL_10Hz_dB`` → ``ΔVAL at 10 Hz (dB)``)."""
    if col in LABELS:
        return LABELS[col]
    parts = col.split("_")
    names = {"dVAL": "ΔVAL", "dF": "force change", "VAL": "VAL", "F": "band force"}
    head = names.get(parts[0], parts[0])
    if parts[0] == "dF" and len(parts) > 1:
        head = f"{'isolator' if parts[1] == 'iso' else 'slab'} force change"
        parts = parts[1:]
    where = next((p for p in parts[1:] if p.endswith("Hz")), None)
    unit = unit_of(col) or "–"
    return f"{head}{f' at {where[:-2]} Hz' if where else ''} ({unit})"


def _arr(v) -> np.ndarray:
    return np.array([math.nan if x is None else float(x) for x in v], float)


def _seeds(seeds) -> str:
    seeds = list(seeds)
    return (f"{seeds[0]}…{seeds[-1]} ({len(seeds)} seeds)" if len(seeds) > 1
            else f"{seeds[0]}" if seeds else "")


def _model(case_cfg: dict | None) -> str:
    if not case_cfg or "spec" not in case_cfg:
        return ""
    return f"{spec_summary(case_cfg['spec'])} (model key {case_cfg.get('model_key', '?')})"


def ensemble_meta(res) -> dict:
    """What a figure of an ensemble records: the study folder's key, the seeds, the model."""
    cfg = (res.configuration.get("cases") or {}).get(res.baseline)
    return {"setup": f"ensemble of {', '.join(res.cases)}",
            "key": res.folder.name if res.folder is not None else "",
            "seed": _seeds(res.seeds), "model": _model(cfg)}


@styled
def ensemble_figures(res, folder) -> list[Path]:
    """ensemble_spectra (VAL and supporting-force band spectra, mean ± 1 std per case) and,
    with more than one case, ensemble_changes (ΔVAL and force change per band with 95 %
    intervals, and at 8, 10, 12.5 Hz and peak band against peak band)."""
    folder = Path(folder)
    meta = ensemble_meta(res)
    f = np.asarray(res.bands[res.cases[0]]["nominal_hz"], float)
    n = len(res.seeds)
    fig, axes = new_figure(1, 2, DOUBLE_COLUMN_IN, 3.4)
    for ax, key, factor, label in ((axes[0, 0], "VAL_dB", 1.0, "VAL (dB re 10⁻⁶ m/s²)"),
                                   (axes[0, 1], "isolator_force_band_N", 1e-3,
                                    "mid isolator force, band RMS (kN, log scale)")):
        for i, c in enumerate(res.cases):
            m = _arr(res.bands[c][key]["mean"]) * factor
            s = np.nan_to_num(_arr(res.bands[c][key]["std"]) * factor)
            st = line_style(i)
            ax.plot(f, m, marker="o", ms=2.5, label=c, **st)
            lo = m - s if factor == 1.0 else np.maximum(m - s, m / 10)   # log axis: > 0
            ax.fill_between(f, lo, m + s, color=st["color"], alpha=0.2, lw=0)
        band_axis(ax, f)
        if factor != 1.0:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_title(f"(a) slab VAL, mid-point: mean ± 1 std, {n} seeds")
    axes[0, 1].set_title(f"(b) supporting force: mean ± 1 std, {n} seeds")
    figure_legend(fig, axes)
    title = f"Ensemble spectra, {', '.join(res.cases)}"
    fig.suptitle(title)
    paths = save_figure(fig, folder / "ensemble_spectra", {"title": title, **meta})
    others = [c for c in res.cases if c != res.baseline]
    if not others:
        return paths
    return paths + _changes_figure(res, others, f, folder, meta)


def _interval_note(n_min: int) -> str:
    return (f"no intervals: {n_min} seeds < {MIN_SEEDS}" if n_min < MIN_SEEDS
            else "mean and 95 % interval")


def _changes_figure(res, others, f, folder: Path, meta: dict) -> list[Path]:
    fig, axes = new_figure(2, 2, DOUBLE_COLUMN_IN, 6.0)
    for col, (prefix, unit, label) in enumerate((("dVAL", "dB", "ΔVAL (dB)"),
                                                  ("dF_iso", "pct",
                                                   "isolator force change (dB)"))):
        ratio = unit == "pct"
        ax = axes[0, col]
        n_min = min(res.bands[c][prefix]["n"] for c in others)
        for c in others:
            b = res.bands[c][prefix]
            st = line_style(res.cases.index(c))         # each case's colour as in the spectra
            m = _arr(b["mean_dB"] if ratio else b["mean"])
            ax.plot(f, m, marker="o", ms=2.5, label=f"{c} − {res.baseline}", **st)
            if b["n"] >= MIN_SEEDS:
                h = _arr(b["half_width_dB"] if ratio else b["half_width"])
                ax.fill_between(f, m - h, m + h, color=st["color"], alpha=0.2, lw=0)
        ax.axhline(0, color="0.4", lw=0.6)
        band_axis(ax, f)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.set_title(f"({'ab'[col]}) per band, same seeds\n{_interval_note(n_min)}")
        if ratio:
            percent_axis(ax)
        ax = axes[1, col]
        names = [f"{b:g} Hz" for b in metrics.REPORT_BANDS] + ["peak vs peak"]
        cols = [f"{prefix}_{b:g}Hz_{unit}" for b in metrics.REPORT_BANDS] + [f"{prefix}_peak_{unit}"]
        w = 0.8 / len(others)
        x = np.arange(len(cols))
        for k, c in enumerate(others):
            d = [res.stats[c][cc] for cc in cols]
            m = np.array([v["mean_dB" if ratio else "mean"] for v in d], float)
            h = np.array([v["half_width_dB" if ratio else "half_width"] for v in d], float)
            shown = np.array([v["n"] >= MIN_SEEDS for v in d])
            ax.bar(x + (k - (len(others) - 1) / 2) * w, m, w,
                   yerr=np.where(shown, h, np.nan) if shown.any() else None, capsize=3,
                   color=line_style(res.cases.index(c))["color"], label=f"{c} − {res.baseline}")
        ax.axhline(0, color="0.4", lw=0.6)
        ax.set_xticks(x)
        ax.set_xticklabels(names)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
        ax.set_title(f"({'cd'[col]}) same band and peak band\n{_interval_note(n_min)}")
        if ratio:
            percent_axis(ax)
    figure_legend(fig, axes)
    title = (f"Changes against {res.baseline} over {len(res.seeds)} seeds (force changes as "
             "log ratios: geometric means)")
    fig.suptitle(title)
    return save_figure(fig, folder / "ensemble_changes", {"title": title, **meta})


def sweep_meta(result: dict) -> dict:
    """What a design map records: the sweep folder's key, the seeds, the model."""
    sw = result.get("sweep")
    cfg = None
    if sw is not None:
        spec = sw.base.spec
        cfg = {"spec": spec.structural(), "model_key": artefact_key("model", spec)[:16]}
    folder = result.get("folder")
    return {"setup": f"sweep {sw.name}" if sw is not None else "sweep",
            "key": Path(folder).name if folder else "",
            "seed": _seeds(sw.seeds) if sw is not None else "", "model": _model(cfg)}


def _enough_for_contours(xs, ys) -> bool:
    return (len(xs) >= MIN_MAP_POINTS and len(np.unique(xs)) >= 3
            and len(np.unique(ys)) >= 3)


@styled
def design_map(result: dict, plot: dict, baseline: str | None, folder) -> list[Path]:
    """Colour map of plot["z"] (mean over seeds) over the swept plot["x"], plot["y"], the
    sample points marked, and the safety limits (max slab displacement 3 mm, rail 4 mm,
    wheel-load reduction 0.65) drawn as contours of the point means; contours only from
    :data:`MIN_MAP_POINTS` points (below: the points coloured, their values beside them);
    failed points (e.g. snap-through) marked ×. With one swept parameter: z against x with
    its 95 % intervals (from at least MIN_SEEDS seeds), points beyond a safety limit marked."""
    x, y, z = plot["x"], plot["y"], plot["z"]
    pts = result["points"]
    ok = [p for p in pts if p["n_ok"] > 0 and np.isfinite(p.get(z, math.nan))]
    bad = [p for p in pts if p["n_ok"] == 0]
    zlabel = column_label(z) + (f", vs {baseline}" if baseline and z.startswith("d") else "")
    fig, axes = new_figure(1, 1, SINGLE_COLUMN_IN, 4.2)
    ax = axes[0, 0]
    if y is None:
        note = _line_map(ax, ok, bad, x, z)
        ax.set_ylabel(zlabel)
    else:
        note = _area_map(fig, ax, ok, bad, x, y, z, zlabel)
        ax.set_ylabel(column_label(y))
    ax.set_xlabel(column_label(x))
    _pad_limits(ax, [p[x] for p in pts], None if y is None else [p[y] for p in pts])
    ax.grid(alpha=0.3)
    ax.set_title("Design map, mean over seeds" + (f"\n{note}" if note else ""))
    figure_legend(fig, axes, ncols=1)
    return save_figure(fig, Path(folder) / "design_map",
                       {"title": f"Design map of {z}", **sweep_meta(result)})


def _pad_limits(ax, xs, ys, share: float = 0.07) -> None:
    """Axis limits a `share` of the range beyond the sample points, so that the markers at
    the corners stay whole (contours stop at the points' hull)."""
    for values, setter in ((xs, ax.set_xlim), (ys, ax.set_ylim)):
        if values is None:
            continue
        v = np.asarray(values, float)
        lo, hi = float(np.min(v)), float(np.max(v))
        pad = share * (hi - lo) if hi > lo else 0.5 * (abs(lo) or 1.0)
        setter(lo - pad, hi + pad)


def _line_map(ax, ok, bad, x, z) -> str:
    ok = sorted(ok, key=lambda p: p[x])
    xs = np.array([p[x] for p in ok], float)
    zs = np.array([p[z] for p in ok], float)
    shown = np.array([p["n_ok"] >= MIN_SEEDS for p in ok], bool)
    lo = np.array([p.get(f"{z}_ci_low", math.nan) for p in ok], float)
    hi = np.array([p.get(f"{z}_ci_high", math.nan) for p in ok], float)
    err = np.where(shown & np.isfinite(lo) & np.isfinite(hi), [zs - lo, hi - zs], 0.0)
    ax.errorbar(xs, zs, yerr=np.maximum(err, 0.0), fmt="o-", ms=3, capsize=3,
                label="mean" + (", 95 % interval" if shown.any() else ""))
    unsafe = [i for i, p in enumerate(ok) if any(p.get(k, 0) > lim for k, lim, _ in SAFETY)]
    if unsafe:
        ax.plot(xs[unsafe], zs[unsafe], "s", mfc="none", mec="r", ms=8,
                label="beyond a safety limit")
    for i, p in enumerate(bad):
        ax.axvline(p[x], color="r", ls=":", lw=0.9,
                   label="failed (e.g. snap-through)" if i == 0 else None)
    return "" if shown.all() else f"no intervals: fewer than {MIN_SEEDS} seeds"


def _area_map(fig, ax, ok, bad, x, y, z, zlabel) -> str:
    xs = np.array([p[x] for p in ok], float)
    ys = np.array([p[y] for p in ok], float)
    zs = np.array([p[z] for p in ok], float)
    contoured = _enough_for_contours(xs, ys)
    if contoured:
        import matplotlib.tri as mtri
        unit = mtri.Triangulation((xs - xs.min()) / np.ptp(xs),
                                  (ys - ys.min()) / np.ptp(ys))      # scale-free Delaunay
        tri = mtri.Triangulation(xs, ys, triangles=unit.triangles)
        cf = ax.tricontourf(tri, zs, levels=12, cmap="viridis")
        fig.colorbar(cf, ax=ax, label=zlabel, location="top", shrink=0.9)
        for (key, lim, label), colour in zip(SAFETY, ("r", "orange", "m")):
            v = np.array([p.get(key, math.nan) for p in ok], float)
            if np.all(np.isfinite(v)) and v.min() < lim < v.max():
                ax.tricontour(tri, v, levels=[lim], colors=colour, linewidths=1.5)
                ax.add_line(Line2D([], [], color=colour, lw=1.5, label=f"limit: {label}"))
            elif np.all(np.isfinite(v)):
                state = "exceeded" if v.min() > lim else "met"
                ax.add_line(Line2D([], [], color="none", label=f"{label}: {state} at every point"))
        ax.scatter(xs, ys, color="k", s=8, zorder=3, label=f"sample points ({len(ok)})")
        note = "safety limits as contours"
    else:
        sc = ax.scatter(xs, ys, c=zs, cmap="viridis", s=30, zorder=3,
                        label=f"sample points ({len(ok)})")
        if len(ok):
            fig.colorbar(sc, ax=ax, label=zlabel, location="top", shrink=0.9)
        for xi, yi, zi in zip(xs, ys, zs):
            ax.annotate(f"{zi:.3g}", (xi, yi), xytext=(0, 5), textcoords="offset points",
                        ha="center", va="bottom", fontsize=6)
        note = f"no contours: {len(ok)} points < {MIN_MAP_POINTS}"
    unsafe = [p for p in ok if any(p.get(k, 0) > lim for k, lim, _ in SAFETY)]
    if unsafe:
        ax.scatter([p[x] for p in unsafe], [p[y] for p in unsafe], s=50, facecolors="none",
                   edgecolors="r", zorder=4, label="beyond a safety limit")
    if bad:
        ax.scatter([p[x] for p in bad], [p[y] for p in bad], marker="x", color="r", s=40,
                   zorder=4, label="failed (e.g. snap-through)")
    return note
