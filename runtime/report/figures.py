"""Figures of the dynamic response (paper Figs. 8–17 style), PNG and PDF.

Data-driven: every function takes mappings case name → arrays in SI units (s, m, N, m/s²,
dB), a title and an output stem (path without suffix, e.g. ``results/run/fig10_slab_acc``),
writes ``stem.png`` and ``stem.pdf`` and returns the two paths. Units are converted at this
edge only: displacements to mm, forces to kN; every axis names its unit.

- :func:`plot_time_histories`: several cases overlaid, one quantity against time
  (Figs. 8, 9, 10a, 11a, 12, 13a, 14a, 15–17 (a)).
- :func:`plot_band_spectra`: 1/3-octave spectra overlaid, log frequency axis with the
  nominal band labels: VAL in dB (Figs. 10b, 13b, 16b) or band RMS supporting force in kN
  (Figs. 11b, 14b, 17b).
- :func:`plot_panels`: any row of such panels in one figure, e.g. (a) time history and
  (b) spectrum, or (a) rail and (b) slab displacement;
  :func:`plot_time_and_spectrum` is the common (a)+(b) case.
- :func:`plot_band_changes`: grouped bars of ΔVAL (dB) or supporting-force change (%) per band
  for several cases against one reference (from :func:`fstdyn.runtime.core.metrics.compare_bands`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from fstdyn.runtime.errors import InputError

#: quantity → (factor from SI, axis label with unit)
QUANTITIES = {
    "displacement": (1e3, "vertical displacement (mm), positive downward"),
    "rail_displacement": (1e3, "rail displacement (mm), positive downward"),
    "slab_displacement": (1e3, "slab displacement (mm), positive downward"),
    "force": (1e-3, "force (kN)"),
    "wheel_rail_force": (1e-3, "wheel–rail force (kN)"),
    "supporting_force": (1e-3, "supporting force (kN)"),
    "acceleration": (1.0, "vertical acceleration (m/s²)"),
    "wheel_load_reduction": (1.0, "wheel-load reduction ratio (–)"),
    "val": (1.0, "VAL (dB re 10⁻⁶ m/s²)"),
    "vlz": (1.0, "Z-weighted level (dB re 10⁻⁶ m/s²)"),
    "force_band": (1e-3, "supporting force, band RMS (kN)"),
}
CHANGE_LABELS = {"val": "ΔVAL (dB)", "force": "supporting-force change (%)"}


def _quantity(quantity) -> tuple[float, str]:
    """(factor, label) of a named quantity, or a (factor, label) pair given directly."""
    if isinstance(quantity, str):
        try:
            return QUANTITIES[quantity]
        except KeyError:
            raise ValueError(f"unknown quantity {quantity!r}; known: {sorted(QUANTITIES)} "
                             "or a (factor, label) pair") from None
    factor, label = quantity
    return float(factor), str(label)


def _xy(data) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) from a pair or a mapping with keys t/x/f/nominal_hz and y/values/change."""
    if isinstance(data, Mapping):
        xk = next((k for k in ("t", "x", "f", "nominal_hz") if k in data), None)
        yk = next((k for k in ("y", "values", "levels", "change") if k in data), None)
        if xk is None or yk is None:
            raise ValueError(f"cannot find x/y arrays among keys {sorted(data)}")
        x, y = data[xk], data[yk]
    else:
        x, y = data
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of one length, got {x.shape} and {y.shape}")
    return x, y


def save_figure(fig, stem) -> list[Path]:
    """Write `fig` as stem.png (150 dpi) and stem.pdf, close it, return the paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = stem.with_name(stem.name + "." + ext)
        fig.savefig(p, dpi=150 if ext == "png" else None)
        paths.append(p)
    plt.close(fig)
    return paths


def band_axis(ax, nominal: np.ndarray) -> None:
    ax.set_xscale("log")
    ax.set_xticks(nominal)
    ax.set_xticklabels([f"{f:g}" for f in nominal], rotation=90, fontsize=7)
    ax.minorticks_off()
    ax.set_xlim(nominal[0] / 1.12, nominal[-1] * 1.12)
    ax.set_xlabel("1/3-octave band centre frequency (Hz)")


def _draw_time(ax, cases, quantity, limit=None, xlabel="time (s)") -> None:
    factor, label = _quantity(quantity)
    for name, data in cases.items():
        t, y = _xy(data)
        ax.plot(t, y * factor, lw=0.9, label=name)
    if isinstance(limit, (tuple, list)):          # one-sided limits: the given levels only
        for i, lv in enumerate(limit):
            ax.axhline(lv * factor, color="0.35", ls=":", lw=1.0,
                       label=f"limit {lv * factor:g}" if i == 0 else None)
    elif limit is not None:
        for s in (-1, 1):
            ax.axhline(s * limit * factor, color="0.35", ls=":", lw=1.0,
                       label=f"limit ±{limit * factor:g}" if s > 0 else None)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(label)


def _draw_bands(ax, cases, quantity) -> None:
    factor, label = _quantity(quantity)
    nominal = None
    for name, data in cases.items():
        f, v = _xy(data)
        ax.plot(f, v * factor, "o-", ms=3.5, lw=1.2, label=name)
        nominal = f if nominal is None or len(f) > len(nominal) else nominal
    if nominal is not None:
        band_axis(ax, nominal)
    ax.set_ylabel(label)


def plot_panels(panels: Sequence[Mapping], title: str, stem, ncols: int | None = None,
                panel_size: tuple[float, float] = (6.0, 4.3)) -> list[Path]:
    """One figure of panels (a), (b), … in a row (or `ncols` per row). Each panel is a mapping:
    ``kind`` "time" or "bands"; ``cases`` name → (x, y) in SI; ``quantity`` a key of
    QUANTITIES or a (factor, label) pair; optional ``subtitle``, ``limit`` (SI; drawn at ±limit
    on time panels, or at exactly the levels of a tuple/list, e.g. ``(0.65,)``) and ``xlabel``
    (time panels)."""
    n = len(panels)
    if n == 0:
        raise ValueError("no panels to draw")
    ncols = n if ncols is None else ncols
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, squeeze=False, constrained_layout=True,
                             figsize=(panel_size[0] * ncols, panel_size[1] * nrows + 0.5))
    for i, (ax, panel) in enumerate(zip(axes.flat, panels)):
        kind = panel.get("kind", "time")
        if kind == "time":
            _draw_time(ax, panel["cases"], panel.get("quantity", "displacement"),
                       panel.get("limit"), panel.get("xlabel", "time (s)"))
        elif kind == "bands":
            _draw_bands(ax, panel["cases"], panel.get("quantity", "val"))
        else:
            raise ValueError(f"panel kind must be 'time' or 'bands', got {kind!r}")
        sub = panel.get("subtitle")
        if n > 1 or sub:
            ax.set_title(f"({chr(ord('a') + i)}) {sub}" if sub else f"({chr(ord('a') + i)})",
                         fontsize=10)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, stem)


def plot_time_histories(cases: Mapping, title: str, stem, quantity="displacement",
                        limit: float | None = None, xlabel: str = "time (s)") -> list[Path]:
    """Cases overlaid against time: `cases` name → (t in s, y in SI); `quantity` sets the unit
    (mm for displacements, kN for forces, m/s², –); optional ±`limit` lines (SI)."""
    return plot_panels([{"kind": "time", "cases": cases, "quantity": quantity,
                         "limit": limit, "xlabel": xlabel}], title, stem,
                       panel_size=(9.0, 4.8))


def plot_band_spectra(cases: Mapping, title: str, stem, quantity="val") -> list[Path]:
    """1/3-octave spectra overlaid: `cases` name → (nominal centres in Hz, levels); quantity
    "val" (dB) or "force_band" (band RMS in N, drawn in kN)."""
    return plot_panels([{"kind": "bands", "cases": cases, "quantity": quantity}], title, stem,
                       panel_size=(8.0, 4.8))


def plot_time_and_spectrum(time_cases: Mapping, band_cases: Mapping, title: str, stem,
                           time_quantity="acceleration", band_quantity="val",
                           subtitles: tuple[str, str] = ("time domain", "1/3-octave spectrum")
                           ) -> list[Path]:
    """(a) time histories and (b) 1/3-octave spectra of the same cases (Figs. 10, 11, 13, 14,
    16, 17): for slab acceleration ("acceleration", "val"), for the supporting force
    ("supporting_force", "force_band")."""
    return plot_panels([
        {"kind": "time", "cases": time_cases, "quantity": time_quantity, "subtitle": subtitles[0]},
        {"kind": "bands", "cases": band_cases, "quantity": band_quantity,
         "subtitle": subtitles[1]}], title, stem)


def plot_band_changes(changes: Mapping, title: str, stem, kind: str = "val",
                      bands: Sequence[float] | None = None,
                      highlight: Sequence[float] = (8.0, 10.0, 12.5)) -> list[Path]:
    """Grouped bars of the change per band of several cases against one reference.

    `changes`: name → (nominal centres in Hz, change) or a result of ``compare_bands`` (its
    ``per_band`` is used); `kind` "val" (ΔVAL in dB) or "force" (%); `bands` restricts the
    bars to these nominal centres; the `highlight` bands get a shaded background.
    """
    if kind not in CHANGE_LABELS:
        raise ValueError(f"kind must be 'val' or 'force', got {kind!r}")
    series = {}
    for name, data in changes.items():
        if isinstance(data, Mapping):
            data = data.get("per_band", data)
            data = (data["nominal_hz"], data["change"])
        f, v = data
        # compare_bands writes non-finite changes as None (JSON); draw them as gaps
        series[name] = _xy((f, [np.nan if x is None else x for x in v]))
    if not series:
        raise ValueError("no cases to draw")
    f_all = next(iter(series.values()))[0]
    keep = np.ones(f_all.shape, bool) if bands is None else \
        np.array([np.any(np.isclose(f, bands, rtol=1e-3)) for f in f_all])
    f_sel = f_all[keep]
    if f_sel.size == 0:
        raise ValueError("none of the requested bands is in the spectra")
    pos = np.arange(f_sel.size)
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * f_sel.size * len(series) + 2), 4.8),
                           constrained_layout=True)
    for j, f in enumerate(f_sel):
        if np.any(np.isclose(f, highlight, rtol=1e-3)):
            ax.axvspan(j - 0.45, j + 0.45, color="0.92", zorder=0)
    for i, (name, (f, v)) in enumerate(series.items()):
        if f.shape != f_all.shape or not np.allclose(f, f_all, rtol=1e-6):
            raise ValueError(f"case {name!r} is on other bands than the first case")
        ax.bar(pos - 0.4 + width * (i + 0.5), v[keep], width, label=name, zorder=2)
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.set_xticks(pos)
    ax.set_xticklabels([f"{f:g}" for f in f_sel], rotation=90 if f_sel.size > 12 else 0)
    ax.set_xlabel("1/3-octave band centre frequency (Hz)")
    ax.set_ylabel(CHANGE_LABELS[kind])
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=11)
    return save_figure(fig, stem)


def plot_profile(x, eta, path_stem, title: str | None = None) -> list[Path]:
    """Fig. 7 style plot: position (m) against irregularity (mm, downward positive).

    Writes ``<path_stem>.png`` and ``<path_stem>.pdf`` (Matplotlib, Agg) and returns both paths.
    x in m, eta in m.
    """
    import matplotlib.pyplot as plt

    xa = np.asarray(x, dtype=float).ravel()
    ea = np.asarray(eta, dtype=float).ravel()
    if xa.size != ea.size or xa.size == 0:
        raise InputError("eta", f"{ea.size} values", f"as many as x ({xa.size}), > 0")
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(10, 3.8), constrained_layout=True)
    ax.plot(xa, ea * 1e3, lw=0.7, color="tab:blue")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("position x (m)")
    ax.set_ylabel("irregularity (mm), positive downward")
    ax.set_xlim(xa.min(), xa.max())
    rms = float(np.sqrt(np.mean(ea**2))) * 1e3
    ax.set_title(title or "Time-domain vertical track irregularity")
    ax.text(0.99, 0.97, f"RMS {rms:.2f} mm, peak {np.max(np.abs(ea)) * 1e3:.2f} mm",
            transform=ax.transAxes, ha="right", va="top", fontsize=8)
    ax.grid(True, alpha=0.3)
    paths = [Path(f"{stem}.png"), Path(f"{stem}.pdf")]
    for pth in paths:
        fig.savefig(pth, dpi=150)
    plt.close(fig)
    return paths


def plot_series(t, y, name: str, unit: str, title: str = "", ax=None):
    """One time series (SI) against time into `ax` (a new figure if None), displacements in mm
    and forces in kN; returns the Axes. What :meth:`fstdyn.Result.plot` draws."""
    scale, label = {"m": (1e3, "mm"), "N": (1e-3, "kN")}.get(unit, (1.0, unit))
    if ax is None:
        _, ax = plt.subplots(figsize=(7.0, 3.5), layout="constrained")
    ax.plot(t, np.asarray(y) * scale, lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{name.replace('_', ' ')} ({label})")
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    return ax
