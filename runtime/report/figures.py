"""Figures of the dynamic response (paper Figs. 7–17 style), PNG and PDF, at print size.

Data-driven: every function takes mappings case name → arrays in SI units (s, m, N, m/s²,
dB), a title and an output stem (path without suffix, e.g. ``results/run/fig13_slab_acceleration``),
writes ``stem.png`` and ``stem.pdf`` and returns the paths. Units are converted at this
edge only: displacements to mm, forces to kN; every axis names its unit.

Print layout (one rule for every figure fstdyn writes): a fixed width of one journal column
(:data:`SINGLE_COLUMN_IN`, 3.5 in) or two (:data:`DOUBLE_COLUMN_IN`, 7.2 in), 8 pt text, PNG
at 300 dpi; legends outside the axes (below them) and inside the canvas; a caption line at the
foot saying which configuration produced the figure (:func:`save_figure`'s `meta`: the
configuration key, seed and model), which the PNG and PDF metadata carry too.

- :func:`plot_time_histories`: several cases overlaid, one quantity against time.
- :func:`plot_band_spectra`: 1/3-octave spectra overlaid, log frequency axis with the
  nominal band labels: VAL in dB (Figs. 10b, 13b, 16b) or band RMS supporting force in kN on
  a log axis (Figs. 11b, 14b, 17b); the values, linear, in ``stem.csv`` beside.
- :func:`plot_panels`: any row of such panels in one figure, e.g. (a) time history and
  (b) spectrum, or (a) rail and (b) slab displacement (Figs. 8, 12, 15);
  :func:`plot_time_and_spectrum` is the common (a)+(b) case.
- :func:`plot_envelopes`: every wheel of each case as a min–max band, one wheel drawn (Fig. 9).
- :func:`plot_band_changes`: grouped bars of ΔVAL or of the supporting-force change per band
  in dB (the percentage on the right-hand axis) for several cases against one reference
  (from :func:`fstdyn.runtime.core.metrics.compare_bands`).
"""
from __future__ import annotations

import csv
import functools
import textwrap
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np

from fstdyn.runtime import provenance
from fstdyn.runtime.core.metrics import db_to_pct, pct_to_db
from fstdyn.runtime.errors import InputError

#: Figure widths (in): one column and two columns of a journal page (89 and 183 mm).
SINGLE_COLUMN_IN = 3.5
DOUBLE_COLUMN_IN = 7.2
#: The tallest figure (in): a page's text height less room for its caption.
MAX_HEIGHT_IN = 9.0
#: PNG resolution (dots per inch): print quality at the widths above.
PNG_DPI = 300
#: Text and line sizes of every figure (Matplotlib rcParams).
STYLE = {"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7,
         "ytick.labelsize": 7, "legend.fontsize": 7, "figure.titlesize": 9,
         "lines.linewidth": 1.0, "lines.markersize": 3.0, "axes.linewidth": 0.6,
         "grid.linewidth": 0.4, "legend.frameon": False, "pdf.fonttype": 42}
#: Line styles cycled with the colours, so that overlaid cases stay apart in grey print.
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)))
CAPTION_PT = 5.5

#: quantity → (factor from SI, axis label with unit)
QUANTITIES = {
    "displacement": (1e3, "vertical displacement (mm), positive downward"),
    "rail_displacement": (1e3, "rail displacement (mm), positive downward"),
    "slab_displacement": (1e3, "slab displacement (mm), positive downward"),
    "force": (1e-3, "force (kN)"),
    "wheel_rail_force": (1e-3, "wheel–rail force (kN)"),
    "supporting_force": (1e-3, "vehicle-induced supporting force (kN)"),
    "acceleration": (1.0, "vertical acceleration (m/s²)"),
    "wheel_load_reduction": (1.0, "wheel-load reduction ratio (–)"),
    "val": (1.0, "VAL (dB re 10⁻⁶ m/s²)"),
    "vlz": (1.0, "Z-weighted level (dB re 10⁻⁶ m/s²)"),
    "force_band": (1e-3, "vehicle-induced force, band RMS (kN, log)"),
}
#: quantities drawn on a logarithmic value axis (amplitudes spanning decades)
LOG_QUANTITIES = ("force_band",)
CHANGE_LABELS = {"val": "ΔVAL (dB)", "force": "supporting-force change (dB)"}


def styled(fn):
    """Run a drawing function under :data:`STYLE` (fonts are fixed when artists are made and
    ticks when the figure is drawn, so the whole function, saving included, runs inside)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with plt.rc_context(STYLE):
            return fn(*args, **kwargs)
    return wrapper


def new_figure(nrows: int = 1, ncols: int = 1, width: float = DOUBLE_COLUMN_IN,
               height: float = 3.0, **kwargs):
    """(fig, axes) of a print-size figure: `width` and `height` in inches (width one of
    SINGLE_COLUMN_IN, DOUBLE_COLUMN_IN; height at most MAX_HEIGHT_IN), constrained layout,
    axes a 2-D array (squeeze=False). Use under :func:`styled`."""
    if width not in (SINGLE_COLUMN_IN, DOUBLE_COLUMN_IN) or not 0 < height <= MAX_HEIGHT_IN:
        raise ValueError(f"a figure is {SINGLE_COLUMN_IN} or {DOUBLE_COLUMN_IN} in wide and at "
                         f"most {MAX_HEIGHT_IN} in high, got {width} x {height}")
    return plt.subplots(nrows, ncols, squeeze=False, figsize=(width, height),
                        layout="constrained", **kwargs)


def line_style(i: int) -> dict:
    """Colour and line style of the i-th overlaid case (the same in every figure)."""
    return {"color": f"C{i % 10}", "ls": LINESTYLES[i % len(LINESTYLES)]}


def figure_legend(fig, axes, ncols: int | None = None):
    """One legend for the whole figure, below the axes and inside the canvas (the labelled
    artists of all `axes`, each label once; :func:`save_figure` makes room for it above the
    caption line). None if nothing is labelled."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
    if not handles:
        return None
    if ncols is None:            # as many columns as the widest label allows (≈ 0.5 em a glyph)
        widest = max(len(lab) for lab in labels) + 6
        ncols = max(1, min(len(labels), int(fig.get_figwidth() * 72 / (0.5 * 7 * widest))))
    return fig.legend(handles, labels, loc="lower center", ncols=ncols)


def make_room_at_foot(fig, n_caption_lines: int) -> None:
    """Lay out the axes above the figure legends (below the axes) and the caption line(s)
    (at the foot): the legends are measured once drawn, and the constrained layout's
    rectangle starts above them."""
    h = fig.get_figheight()
    strip = (n_caption_lines * 1.25 * CAPTION_PT / 72 + 0.05) / h
    engine = fig.get_layout_engine()
    if engine is None or "rect" not in engine.get():
        return
    for leg in fig.legends:
        leg.set_bbox_to_anchor((0.0, strip, 1.0, 1.0 - strip), transform=fig.transFigure)
    legend_h = 0.0
    if fig.legends:
        r = fig.canvas.get_renderer()
        legend_h = max(leg.get_window_extent(r).height for leg in fig.legends) / fig.bbox.height
        legend_h += 0.03 / h
    bottom = strip + legend_h
    engine.set(rect=(0.0, bottom, 1.0, 1.0 - bottom))


def caption_lines(meta: Mapping | None, width_in: float) -> list[str]:
    """The caption line(s) of a figure: fstdyn's version and what `meta` says (``setup``, a
    few words; ``key``, ``seed``, ``model``; each a string), wrapped to the figure's width."""
    if not meta:
        return []
    parts = [f"fstdyn {provenance.version()}"] + ([meta["setup"]] if meta.get("setup") else [])
    parts += [f"{k} {meta[k]}" for k in ("key", "seed", "model") if meta.get(k)]
    chars = int(width_in * 72 / (0.52 * CAPTION_PT))     # average glyph ≈ 0.52 em
    return textwrap.wrap(" · ".join(parts), chars)


def _caption_text(fig, lines: list[str]) -> list[str]:
    """Draw the caption at the foot, wrapped until its widest line fits the canvas (the
    estimate of :func:`caption_lines` is rough for wide glyphs); returns its lines."""
    margin = 0.04 / fig.get_figwidth()
    text = fig.text(margin, 0.03 / fig.get_figheight(), "\n".join(lines), fontsize=CAPTION_PT,
                    color="0.35", ha="left", va="bottom", in_layout=False)
    r = fig.canvas.get_renderer()
    whole, chars = " ".join(lines), max(len(x) for x in lines)
    while text.get_window_extent(r).width > (1 - 2 * margin) * fig.bbox.width and chars > 20:
        chars = int(chars * 0.9)
        lines = textwrap.wrap(whole, chars)
        text.set_text("\n".join(lines))
    return lines


def save_figure(fig, stem, meta: Mapping | None = None) -> list[Path]:
    """Write `fig` as stem.png (PNG_DPI) and stem.pdf, close it, return the paths.

    `meta` (strings): ``title``, and ``setup``, ``key``, ``seed``, ``model`` — what was run,
    the configuration key(s), irregularity seed(s) and model that produced the figure (each
    where it applies) — drawn as a caption line at the foot and stored in the files'
    metadata (PNG text chunks ``Title``, ``Description``, ``fstdyn setup``, ``fstdyn key``,
    ``fstdyn seed``, ``fstdyn model``; PDF ``Title``, ``Subject`` and ``Keywords``).

    >>> fig, axes = new_figure(1, 1, SINGLE_COLUMN_IN, 2.5)
    >>> save_figure(fig, "/tmp/demo", {"title": "demo", "seed": "1981"})  # doctest: +SKIP
    [PosixPath('/tmp/demo.png'), PosixPath('/tmp/demo.pdf')]
    """
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    lines = caption_lines(meta, fig.get_figwidth())
    if lines:
        lines = _caption_text(fig, lines)
    make_room_at_foot(fig, len(lines))
    caption = " ".join(lines)
    who = f"fstdyn {provenance.version()}"
    fields = [k for k in ("setup", "key", "seed", "model") if meta.get(k)]
    png_meta = {"Title": meta.get("title", ""), "Description": caption, "Software": who,
                **{f"fstdyn {k}": str(meta[k]) for k in fields}}
    keywords = "; ".join(f"{k}={meta[k]}" for k in fields)
    pdf_meta = {"Title": meta.get("title", ""), "Subject": caption, "Keywords": keywords,
                "Creator": who}
    paths = []
    for ext, md in (("png", png_meta), ("pdf", pdf_meta)):
        p = stem.with_name(stem.name + "." + ext)
        fig.savefig(p, dpi=PNG_DPI if ext == "png" else None, metadata=md)
        paths.append(p)
    plt.close(fig)
    return paths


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


def band_axis(ax, nominal: np.ndarray) -> None:
    """A log frequency axis with the nominal 1/3-octave centres as tick labels."""
    ax.set_xscale("log")
    ax.set_xticks(nominal)
    ax.set_xticklabels([f"{f:g}" for f in nominal], rotation=90, fontsize=6)
    ax.minorticks_off()
    ax.set_xlim(nominal[0] / 1.12, nominal[-1] * 1.12)
    ax.set_xlabel("1/3-octave band centre frequency (Hz)")


def _unit(label: str) -> str:
    """The unit in a label's first brackets ('' for none or a dimensionless '–')."""
    u = label[label.find("(") + 1:label.find(")")] if "(" in label else ""
    return "" if u in ("–", "-") else f" {u}"


def _draw_limits(ax, limit, factor: float, label: str) -> None:
    """Limit lines: at exactly the levels of a tuple/list (one-sided), or at ±limit."""
    what = label.split(" (")[0].split(",")[0]
    if limit is None:
        return
    levels = list(limit) if isinstance(limit, (tuple, list)) else [-limit, limit]
    sign = "" if isinstance(limit, (tuple, list)) else "±"
    for i, lv in enumerate(levels):
        ax.axhline(lv * factor, color="0.35", ls=":", lw=0.9, label=(
            f"{what} limit {sign}{abs(lv) * factor if sign else lv * factor:g}{_unit(label)}"
            if i == len(levels) - 1 else None))


def _draw_time(ax, cases, quantity, limit=None, xlabel="time (s)") -> None:
    factor, label = _quantity(quantity)
    for i, (name, data) in enumerate(cases.items()):
        t, y = _xy(data)
        ax.plot(t, y * factor, lw=0.8, label=name, **line_style(i))
    _draw_limits(ax, limit, factor, label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(label)


#: A band value from fewer FFT bins than this is drawn with an open marker: the band holds
#: only a few spectral lines of the analysis window (the lowest bands of a short record)
COARSE_BINS = 3


def draw_bands(ax, cases, quantity) -> None:
    """Each case's band values; where a case's data (a mapping) has ``n_bins``, the bands with
    fewer than COARSE_BINS bins are drawn open and named so in the legend."""
    factor, label = _quantity(quantity)
    nominal, coarse_drawn = None, False
    for i, (name, data) in enumerate(cases.items()):
        f, v = _xy(data)
        style = line_style(i)
        ax.plot(f, v * factor, marker="o", ms=2.5, lw=1.0, label=name, **style)
        if isinstance(data, Mapping) and "n_bins" in data:
            few = np.asarray(data["n_bins"]) < COARSE_BINS
            if few.any():
                ax.plot(f[few], v[few] * factor, "o", ms=3.5, mfc="white", color=style["color"],
                        label="_coarse")
                coarse_drawn = True
        nominal = f if nominal is None or len(f) > len(nominal) else nominal
    if coarse_drawn:                                   # one neutral legend entry for them all
        ax.plot([], [], "o", ms=3.5, mfc="white", color="0.3",
                label=f"open marker: fewer than {COARSE_BINS} FFT bins in the band")
    if nominal is not None:
        band_axis(ax, nominal)
    if quantity in LOG_QUANTITIES:
        ax.set_yscale("log")
    ax.set_ylabel(label)


def write_band_csv(path: Path, panels: Sequence[Mapping]) -> Path:
    """The band values of the "bands" panels, linear and in SI, long format:
    ``panel, case, band_hz, value, unit`` (N for forces, dB for levels)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["panel", "case", "band_hz", "value", "unit"])
        for i, panel in enumerate(panels):
            if panel.get("kind") != "bands":
                continue
            q = panel.get("quantity", "val")
            unit = "N" if q == "force_band" else "dB" if q in ("val", "vlz") else "SI"
            for name, data in panel["cases"].items():
                for f, v in zip(*_xy(data)):
                    w.writerow([chr(ord("a") + i), name, f"{f:g}",
                                "" if not np.isfinite(v) else repr(float(v)), unit])
    return path


@styled
def plot_panels(panels: Sequence[Mapping], title: str, stem, ncols: int | None = None,
                meta: Mapping | None = None, height: float | None = None) -> list[Path]:
    """One double-column figure of panels (a), (b), … in a row (or `ncols` per row), one
    legend below them. Each panel is a mapping: ``kind`` "time" or "bands"; ``cases`` name →
    (x, y) in SI; ``quantity`` a key of QUANTITIES or a (factor, label) pair; optional
    ``subtitle``, ``limit`` (SI; drawn at ±limit on time panels, or at exactly the levels of a
    tuple/list, e.g. ``(0.65,)``) and ``xlabel`` (time panels). With a "bands" panel the
    band values are written, linear, to ``stem.csv`` too. `meta`: see :func:`save_figure`.

    >>> plot_panels([{"kind": "time", "cases": {"a": ([0, 1], [0, 1e-3])},
    ...               "quantity": "slab_displacement"}], "demo", "/tmp/demo")  # doctest: +SKIP
    """
    n = len(panels)
    if n == 0:
        raise ValueError("no panels to draw")
    ncols = n if ncols is None else ncols
    nrows = -(-n // ncols)
    fig, axes = new_figure(nrows, ncols, DOUBLE_COLUMN_IN,
                           height or min(MAX_HEIGHT_IN, 2.6 * nrows + 0.9))
    for i, (ax, panel) in enumerate(zip(axes.flat, panels)):
        kind = panel.get("kind", "time")
        if kind == "time":
            _draw_time(ax, panel["cases"], panel.get("quantity", "displacement"),
                       panel.get("limit"), panel.get("xlabel", "time (s)"))
        elif kind == "bands":
            draw_bands(ax, panel["cases"], panel.get("quantity", "val"))
        else:
            raise ValueError(f"panel kind must be 'time' or 'bands', got {kind!r}")
        sub = panel.get("subtitle")
        if n > 1 or sub:
            ax.set_title(f"({chr(ord('a') + i)}) {sub}" if sub else f"({chr(ord('a') + i)})")
        ax.grid(True, alpha=0.3, which="both")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    figure_legend(fig, axes.flat[:n])
    fig.suptitle(title)
    paths = []
    if any(p.get("kind") == "bands" for p in panels):
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        paths.append(write_band_csv(stem.with_name(stem.name + ".csv"), panels))
    return save_figure(fig, stem, {"title": title, **(meta or {})}) + paths


def plot_time_histories(cases: Mapping, title: str, stem, quantity="displacement",
                        limit: float | None = None, xlabel: str = "time (s)",
                        meta: Mapping | None = None) -> list[Path]:
    """Cases overlaid against time: `cases` name → (t in s, y in SI); `quantity` sets the unit
    (mm for displacements, kN for forces, m/s², –); optional ±`limit` lines (SI)."""
    return plot_panels([{"kind": "time", "cases": cases, "quantity": quantity,
                         "limit": limit, "xlabel": xlabel}], title, stem, meta=meta)


def plot_band_spectra(cases: Mapping, title: str, stem, quantity="val",
                      meta: Mapping | None = None) -> list[Path]:
    """1/3-octave spectra overlaid: `cases` name → (nominal centres in Hz, levels); quantity
    "val" (dB) or "force_band" (band RMS in N, drawn in kN on a log axis); values in stem.csv."""
    return plot_panels([{"kind": "bands", "cases": cases, "quantity": quantity}], title, stem,
                       meta=meta)


def plot_time_and_spectrum(time_cases: Mapping, band_cases: Mapping, title: str, stem,
                           time_quantity="acceleration", band_quantity="val",
                           subtitles: tuple[str, str] = ("time domain", "1/3-octave spectrum"),
                           meta: Mapping | None = None) -> list[Path]:
    """(a) time histories and (b) 1/3-octave spectra of the same cases (Figs. 10, 11, 13, 14,
    16, 17): for slab acceleration ("acceleration", "val"), for the supporting force
    ("supporting_force", "force_band")."""
    return plot_panels([
        {"kind": "time", "cases": time_cases, "quantity": time_quantity, "subtitle": subtitles[0]},
        {"kind": "bands", "cases": band_cases, "quantity": band_quantity,
         "subtitle": subtitles[1]}], title, stem, meta=meta)


@styled
def plot_envelopes(panels: Sequence[Mapping], title: str, stem,
                   meta: Mapping | None = None) -> list[Path]:
    """Every wheel of each case at once (Fig. 9): per panel, ``cases`` name → (t in s, Y in
    SI of shape (time, wheels), j the wheel to draw), the min–max over the wheels shaded and
    wheel j drawn; ``quantity``, ``subtitle`` and ``limit`` (levels) as in :func:`plot_panels`."""
    fig, axes = new_figure(1, len(panels), DOUBLE_COLUMN_IN, 3.5)
    for i, (ax, panel) in enumerate(zip(axes.flat, panels)):
        factor, label = _quantity(panel.get("quantity", "wheel_rail_force"))
        for k, (name, (t, Y, j)) in enumerate(panel["cases"].items()):
            Y = np.asarray(Y, float) * factor
            st = line_style(k)
            ax.fill_between(t, Y.min(axis=1), Y.max(axis=1), color=st["color"], alpha=0.3,
                            lw=0, label=f"{name}: all {Y.shape[1]} wheels (min–max)")
            ax.plot(t, Y[:, j], lw=0.5, label=f"{name}: wheel {j + 1}", **st)
        _draw_limits(ax, panel.get("limit"), factor, label)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.set_title(f"({chr(ord('a') + i)}) {panel.get('subtitle', '')}".rstrip())
        ax.grid(True, alpha=0.3)
    figure_legend(fig, axes.flat, ncols=2)
    fig.suptitle(title)
    return save_figure(fig, stem, {"title": title, **(meta or {})})


def _change_series(changes: Mapping) -> dict:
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
    return series


#: Candidate percentage ticks of :func:`percent_axis` (a log scale reads best on these).
PERCENT_TICKS = (-90, -75, -50, -40, -30, -20, -10, -5, 0, 5, 10, 20, 30, 50, 100, 200, 400, 900)


def percent_axis(ax) -> None:
    """A right-hand axis reading a dB level-change axis as percentages of the amplitude:
    ticks from PERCENT_TICKS inside the range, none closer than 7 % of the axis to another."""
    sec = ax.secondary_yaxis("right", functions=(
        db_to_pct, lambda p: pct_to_db(np.maximum(p, -99.9))))
    sec.set_ylabel("change of the band RMS force (%)")
    lo, hi = ax.get_ylim()
    ticks, last = [], -np.inf
    for p in PERCENT_TICKS:
        y = float(pct_to_db(p))
        if lo <= y <= hi and y - last >= 0.07 * (hi - lo):
            ticks.append(p)
            last = y
    if ticks:
        sec.set_yticks(ticks)
        sec.set_yticklabels([f"{p:+g} %".replace("-", "−") if p else "0 %" for p in ticks])


def _room_for_labels(ax, share: float = 0.25) -> None:
    """Widen the value axis so that the value labels at the zero line (pointing away from
    their bars) stay inside: at least `share` of the range on either side of zero."""
    lo, hi = ax.get_ylim()
    span = hi - lo
    ax.set_ylim(min(lo, -share * span), max(hi, share * span))


@styled
def plot_band_changes(changes: Mapping, title: str, stem, kind: str = "val",
                      bands: Sequence[float] | None = None,
                      highlight: Sequence[float] = (8.0, 10.0, 12.5),
                      meta: Mapping | None = None, styles: Mapping[str, int] | None = None) -> list[Path]:
    """Grouped bars of the change per band of several cases against one reference, in a
    double-column figure of fixed size whatever the number of bands and cases.

    `changes`: name → (nominal centres in Hz, change) or a result of ``compare_bands`` (its
    ``per_band`` is used); `kind` "val" (ΔVAL in dB) or "force" (changes in %, drawn as the
    level change 20 log10(F_case / F_ref) in dB with the percentages on the right-hand axis);
    `bands` restricts the bars to these nominal centres; the `highlight` bands are shaded
    and named in the legend. `styles` maps a series' name to its :func:`line_style` index, so
    that each case keeps the colour it has in the figures beside (default: in order, from 0).
    """
    if kind not in CHANGE_LABELS:
        raise ValueError(f"kind must be 'val' or 'force', got {kind!r}")
    series = _change_series(changes)
    f_all = next(iter(series.values()))[0]
    keep = np.ones(f_all.shape, bool) if bands is None else \
        np.array([np.any(np.isclose(f, bands, rtol=1e-3)) for f in f_all])
    f_sel = f_all[keep]
    if f_sel.size == 0:
        raise ValueError("none of the requested bands is in the spectra")
    pos = np.arange(f_sel.size)
    width = 0.8 / len(series)
    fig, axes = new_figure(1, 1, DOUBLE_COLUMN_IN, 3.4)
    ax = axes[0, 0]
    shaded = [j for j, f in enumerate(f_sel) if np.any(np.isclose(f, highlight, rtol=1e-3))]
    for n, j in enumerate(shaded):
        ax.axvspan(j - 0.45, j + 0.45, color="0.9", zorder=0, label=(
            f"highlighted bands: {', '.join(f'{f:g}' for f in f_sel[shaded])} Hz"
            if n == 0 else None))
    for i, (name, (f, v)) in enumerate(series.items()):
        if f.shape != f_all.shape or not np.allclose(f, f_all, rtol=1e-6):
            raise ValueError(f"case {name!r} is on other bands than the first case")
        y = v[keep] if kind == "val" else pct_to_db(v[keep])
        x = pos - 0.4 + width * (i + 0.5)
        st = line_style(styles[name] if styles and name in styles else i)
        ax.bar(x, y, width, label=name, zorder=2, color=st["color"])
        for j in shaded:           # the value, on the other side of the zero line
            if np.isfinite(y[j]):
                text = f"{v[keep][j]:+.0f} %" if kind == "force" else f"{y[j]:+.1f} dB"
                ax.text(x[j], 0.0, f" {text.replace('-', '−')} ", rotation=90, fontsize=5.5,
                        zorder=3, ha="center", va="top" if y[j] > 0 else "bottom")
    _room_for_labels(ax)
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_xticks(pos)
    ax.set_xticklabels([f"{f:g}" for f in f_sel], rotation=90 if f_sel.size > 12 else 0,
                       fontsize=6 if f_sel.size > 12 else 7)
    ax.set_xlim(-0.6, f_sel.size - 0.4)
    ax.set_xlabel("1/3-octave band centre frequency (Hz)")
    ax.set_ylabel(CHANGE_LABELS[kind])
    ax.grid(True, axis="y", alpha=0.3)
    if kind == "force":
        percent_axis(ax)
    figure_legend(fig, axes)
    ax.set_title(title)
    return save_figure(fig, stem, {"title": title, **(meta or {})})


@styled
def plot_profile(x, eta, path_stem, title: str | None = None,
                 meta: Mapping | None = None) -> list[Path]:
    """Fig. 7 style plot: position (m) against irregularity (mm, downward positive).

    Writes ``<path_stem>.png`` and ``<path_stem>.pdf`` (Matplotlib, Agg) and returns both paths.
    x in m, eta in m.
    """
    xa = np.asarray(x, dtype=float).ravel()
    ea = np.asarray(eta, dtype=float).ravel()
    if xa.size != ea.size or xa.size == 0:
        raise InputError("eta", f"{ea.size} values", f"as many as x ({xa.size}), > 0")
    fig, axes = new_figure(1, 1, DOUBLE_COLUMN_IN, 2.6)
    ax = axes[0, 0]
    ax.plot(xa, ea * 1e3, lw=0.5, color="C0")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel("position x (m)")
    ax.set_ylabel("irregularity (mm), positive downward")
    ax.set_xlim(xa.min(), xa.max())
    rms = float(np.sqrt(np.mean(ea**2))) * 1e3
    title = title or "Time-domain vertical track irregularity"
    ax.set_title(f"{title}\nRMS {rms:.2f} mm, peak {np.max(np.abs(ea)) * 1e3:.2f} mm")
    ax.grid(True, alpha=0.3)
    return save_figure(fig, path_stem, {"title": title, **(meta or {})})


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
