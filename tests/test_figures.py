"""Every figure fstdyn writes, rendered from small synthetic results (no simulation): it is
drawn, nothing (legend, label, title, caption) lies outside the canvas and no figure legend
covers the data (checked from the artists' extents once drawn), its size is one of the two
print widths, and its files carry the configuration in their metadata. The checker itself is
shown to catch a clipped legend and a legend drawn over the data."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.figure  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from fstdyn.generated.spec import ModelSpec  # noqa: E402
from fstdyn.runtime.case.config import CaseResult  # noqa: E402
from fstdyn.runtime.core import groups, metrics  # noqa: E402
from fstdyn.runtime.core.isolator import PARAMETERS, evaluate, reference_stiffness  # noqa: E402
from fstdyn.runtime.report import case as case_report  # noqa: E402
from fstdyn.runtime.report import design_figures, figures, optimize_figures, qzs_figures  # noqa: E402
from fstdyn.runtime.report import study_figures  # noqa: E402
from fstdyn.runtime.report.qzs import curves  # noqa: E402
from fstdyn.runtime.study.ensemble import EnsembleResult  # noqa: E402
from fstdyn.runtime.study.stats import MIN_SEEDS, describe, describe_ratio  # noqa: E402

TOL_PX = 1.0


def layout_problems(fig, draw: bool = True) -> list[str]:
    """What is wrong with a figure's layout once drawn (`draw` False: it just was): a size
    off the print widths, any axes' labels/ticks/title, figure text or legend outside the
    canvas, a figure legend over the data area of an axes, a text of an axes (a value label)
    cut by the axes."""
    if draw:
        fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    w_in, h_in = fig.get_size_inches()
    out = []
    if not any(math.isclose(w_in, w) for w in (figures.SINGLE_COLUMN_IN, figures.DOUBLE_COLUMN_IN)):
        out.append(f"width {w_in:.2f} in is not a print width")
    if not 1.5 <= h_in <= figures.MAX_HEIGHT_IN:
        out.append(f"height {h_in:.2f} in out of bounds")

    def outside(bb):
        return bb.x0 < -TOL_PX or bb.y0 < -TOL_PX or bb.x1 > W + TOL_PX or bb.y1 > H + TOL_PX
    axes = [ax for ax in fig.axes if ax.get_visible()]
    for ax in axes:
        if outside(ax.get_tightbbox(r)):
            out.append(f"axes {ax.get_title()!r}: labels outside the canvas")
        for t in ax.texts:
            bb = t.get_window_extent(r)
            if t.get_visible() and t.get_text().strip() and not (
                    bb.x0 >= ax.bbox.x0 - TOL_PX and bb.x1 <= ax.bbox.x1 + TOL_PX
                    and bb.y0 >= ax.bbox.y0 - TOL_PX and bb.y1 <= ax.bbox.y1 + TOL_PX):
                out.append(f"text {t.get_text()!r} cut by its axes")
    for t in fig.texts + [x for x in (fig._suptitle,) if x is not None]:
        if t.get_text().strip() and outside(t.get_window_extent(r)):
            out.append(f"figure text {t.get_text()[:40]!r} outside the canvas")
    legends = list(fig.legends) + [ax.get_legend() for ax in axes if ax.get_legend()]
    for leg in legends:
        bb = leg.get_window_extent(r)
        if outside(bb):
            out.append("legend outside the canvas")
        for ax in axes:
            if bb.overlaps(ax.bbox):
                out.append(f"legend over the data of axes {ax.get_title()!r}")
    for t in fig.texts:                              # the caption clear of the legends
        if any(t.get_window_extent(r).overlaps(leg.get_window_extent(r)) for leg in legends):
            out.append("caption under a legend")
    return out


@pytest.fixture(autouse=True)
def checked(monkeypatch):
    """Every figure saved while the test runs: {file name: layout problems}, checked as the
    PNG is drawn. To keep the test cheap the PNG is drawn at 72 dpi (the layout is in inches)
    and only the first PDF of a test is written in full (the others: its header alone)."""
    seen = {}
    original = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        if str(fname).endswith(".pdf"):
            if any(v == "pdf" for v in seen.values()):
                Path(fname).write_bytes(b"%PDF-")
                return None
            seen[Path(fname).name] = "pdf"
            return original(self, fname, *args, **kwargs)
        out = original(self, fname, *args, **{**kwargs, "dpi": 72})
        seen[Path(fname).name] = layout_problems(self, draw=False)
        return out
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return seen


def assert_clean(seen: dict, names):
    assert set(names) <= set(seen), sorted(seen)
    bad = {k: v for k, v in seen.items() if v and v != "pdf"}
    assert not bad, bad


def assert_metadata(png: Path, fields=("key", "seed", "model")):
    with Image.open(png) as im:
        text = dict(im.text)
    assert text.get("Title") and text.get("Description", "").startswith("fstdyn "), text
    for f in fields:
        assert text.get(f"fstdyn {f}"), (png.name, f, text)


def assert_pdf_metadata(pdf: Path):
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF-") and b"/Keywords" in data and b"/Subject" in data


# ------------------------------------------------------------------------------ synthetic data
def synthetic_case(name: str, seed: int = 1981, scale: float = 1.0) -> CaseResult:
    """A CaseResult of the shipped case `name` on made-up signals (13 slab points, 4 wheels,
    5 isolators, 24 bands): what the figures read, nothing simulated."""
    rng = np.random.default_rng(hash(name) % 2**32)
    n = 800
    t = np.linspace(0.0, 2.0, n)
    wave = np.sin(2 * np.pi * 1.2 * t)[:, None]
    bands = metrics.third_octave_bands().nominal
    P = 78e3 + 8e3 * scale * rng.standard_normal((n, 4))
    iso = dict(zip(PARAMETERS, groups.shipped().get(name).params))
    spec = ModelSpec().structural()
    summary = {
        "key": f"{name}0123456789ab"[-16:], "max_rail_mid_mm": 3.5 * scale,
        "bands_hz": bands.tolist(), "VAL_dB": (80 + 10 * np.sin(bands) * scale).tolist(),
        "isolator_force_band_N": (9e3 / bands * scale).tolist(),
        "slab_support_force_band_N": (4e4 / bands * scale).tolist(),
        "per_wheel": {"wheel_load_reduction": [0.2, 0.3 * scale, 0.25, 0.1]},
        "irregularity": {"class": 5, "seed": seed, "band_m": [0.1, 30.0], "k": 0.25},
        "observed": {"point_m": 3.0, "isolator_m": 3.0, "slab": 7}, "isolator": iso,
        "complete": True}
    return CaseResult(
        config={"case": name, "isolator_values": iso, "spec": spec, "model_key": "c2472bd49d8c1d8d"},
        t=t, outputs={"Z_r": 3e-3 * scale * wave + np.zeros((n, 13)),
                      "Z_s": 2.5e-3 * scale * wave + np.zeros((n, 13)),
                      "A_s": 0.3 * rng.standard_normal((n, 13)), "P_w": P,
                      "F_iso": 25e3 * wave + np.zeros((n, 5))},
        summary=summary, arrays={"irr_x": np.linspace(0, 200, 500),
                                 "irr_eta": 1e-3 * rng.standard_normal(500)},
        meta={"window": {"start": 50, "stop": n - 50}, "mid_index": 6, "isolator_index": 2,
              "P0_N": 78e3})


def synthetic_ensemble(n_seeds: int, folder: Path) -> EnsembleResult:
    rng = np.random.default_rng(n_seeds)
    f = metrics.third_octave_bands().nominal
    seeds = list(range(1981, 1981 + n_seeds))
    bands, stats = {}, {}
    for c, k in (("case1", 1.0), ("case4", 0.6)):
        bands[c] = {"nominal_hz": f.tolist(),
                    "VAL_dB": {"mean": (80 + 5 * np.cos(f)).tolist(), "std": [2.0] * len(f)},
                    "isolator_force_band_N": {"mean": (9e3 * k / f).tolist(),
                                              "std": (2e3 * k / f).tolist()}}
        stats[c] = {}
    for prefix, unit, fn in (("dVAL", "dB", describe), ("dF_iso", "pct", describe_ratio)):
        per_run = (rng.normal(-3, 3, (n_seeds, len(f))) if unit == "dB"
                   else 100 * (np.exp(rng.normal(-0.5, 0.8, (n_seeds, len(f)))) - 1))
        d = [fn(per_run[:, j]) for j in range(len(f))]
        bands["case4"][prefix] = {k: [x.get(k, math.nan) for x in d]
                                  for k in ("mean", "std", "ci_low", "ci_high", "half_width",
                                            "mean_dB", "half_width_dB")}
        bands["case4"][prefix].update(n=n_seeds, few_seeds=n_seeds < MIN_SEEDS)
        for j, b in enumerate(list(metrics.REPORT_BANDS) + ["peak"]):
            col = f"{prefix}_{b:g}Hz_{unit}" if b != "peak" else f"{prefix}_peak_{unit}"
            stats["case4"][col] = fn(per_run[:, 9 + j])
    spec = ModelSpec().structural()
    res = EnsembleResult(cases=["case1", "case4"], baseline="case1", seeds=seeds, rows=[],
                         columns=[], stats=stats, bands=bands, missing=0, failed=0,
                         precision={}, timing={},
                         configuration={"cases": {"case1": {"spec": spec, "model_key": "c2472bd49d8c1d8d"}}})
    res.folder = folder
    return res


def sweep_points(n_x: int, n_y: int, n_seeds: int) -> dict:
    pts = []
    for i, kv in enumerate(np.linspace(5, 25, n_x)):
        for j, a in enumerate(np.linspace(0.2, 0.8, n_y)):
            z = -0.2 * kv + 5 * a
            pts.append({"point": len(pts), "Kv_kN_per_mm": kv, "alpha": a, "n_ok": n_seeds,
                        "n_failed": 0, "dVAL_peak_dB": z, "dVAL_peak_dB_ci_low": z - 1,
                        "dVAL_peak_dB_ci_high": z + 1, "max_slab_slab_mm": 2 + 0.1 * kv,
                        "max_rail_slab_mm": 3.0, "wheel_load_reduction": 0.3})
    pts.append({**pts[-1], "point": len(pts), "n_ok": 0, "alpha": 0.9})      # a failed point
    return {"points": pts}


# ------------------------------------------------------------------------------ the tests
@pytest.mark.slow            # make test-all: every paper figure drawn and checked for print
def test_case_figures_print_ready_named_by_paper_figure(checked, tmp_path, monkeypatch):
    drawn = {}
    original = figures.save_figure

    colours = {}

    def keep(fig, stem, meta=None):
        drawn[Path(stem).name] = [(len(ax.collections), len(ax.lines)) for ax in fig.axes]
        ax = fig.axes[0]
        colours[Path(stem).name] = ([matplotlib.colors.to_hex(ln.get_color()) for ln in ax.lines]
                                    + [matplotlib.colors.to_hex(p.get_facecolor())
                                       for p in ax.patches[-1:]])
        return original(fig, stem, meta)
    monkeypatch.setattr(figures, "save_figure", keep)
    res = {"case1": synthetic_case("case1"), "case4": synthetic_case("case4", scale=1.2)}
    changes = {"case4": case_report.band_changes(res["case1"], res["case4"])}
    paths = case_report.case_figures(res, tmp_path, "case1", changes, workers=1)   # drawn here
    # every wheel: per panel one min-max band per case and its drawn wheel (+ the limit in b)
    assert drawn["fig09_wheel_rail"] == [(2, 2), (2, 3)]
    # case 4 keeps its colour: its line in the displacement figure, its bars in the changes
    case4_colour = colours["fig12_displacement"][1]
    assert colours["band_changes_val"][-1] == case4_colour != colours["fig12_displacement"][0]
    stems = case_report.figure_stems(res)
    assert stems == ["fig07_irregularity", "fig12_displacement", "fig09_wheel_rail",
                     "fig13_slab_acceleration", "fig14_supporting_force"]
    assert case_report.figure_stems({"case1": res["case1"]})[1] == "fig08_displacement"
    names = [f"{s}.png" for s in stems] + ["band_changes_val.png", "band_changes_force.png"]
    assert_clean(checked, names)
    for n in names:
        assert_metadata(tmp_path / n)
    assert_pdf_metadata(tmp_path / "fig07_irregularity.pdf")
    with Image.open(tmp_path / "fig12_displacement.png") as im:
        text = dict(im.text)
    assert text["fstdyn key"].startswith("case1 ") and ", case4 " in text["fstdyn key"]
    assert text["fstdyn seed"] == "1981"
    assert "4 cars" in text["fstdyn model"]
    # the force spectrum on a log axis, its values linear in the CSV beside
    csv_path = tmp_path / "fig14_supporting_force.csv"
    assert csv_path in paths
    rows = csv_path.read_text().splitlines()
    assert rows[0] == "panel,case,band_hz,value,unit" and len(rows) == 1 + 2 * 24
    assert float(rows[1].split(",")[3]) == pytest.approx(9e3)


@pytest.mark.slow
def test_band_changes_have_a_fixed_size(checked, tmp_path):
    f = metrics.third_octave_bands().nominal
    sizes = []
    for n_cases in (1, 5):
        ch = {f"case{i}": (f, 100 * (np.exp(np.sin(f + i)) - 1)) for i in range(n_cases)}
        png = figures.plot_band_changes(ch, "force", tmp_path / f"c{n_cases}", kind="force")[0]
        with Image.open(png) as im:
            sizes.append(im.size)
    assert sizes[0] == sizes[1] and sizes[0][0] == int(figures.DOUBLE_COLUMN_IN * 72)
    assert_clean(checked, ["c1.png", "c5.png"])


@pytest.mark.slow
@pytest.mark.parametrize("n_seeds", [3, 8])
def test_ensemble_figures_draw_intervals_only_from_enough_seeds(checked, tmp_path, n_seeds,
                                                                 monkeypatch):
    kept = {}
    original = study_figures.save_figure

    def keep(fig, stem, meta=None):
        kept[Path(stem).name] = [(ax.get_title(), len(ax.collections)) for ax in fig.axes
                                 if ax.get_title()]
        return original(fig, stem, meta)
    monkeypatch.setattr(study_figures, "save_figure", keep)
    res = synthetic_ensemble(n_seeds, tmp_path / "0123abcd")
    study_figures.ensemble_figures(res, tmp_path)
    assert_clean(checked, ["ensemble_spectra.png", "ensemble_changes.png"])
    assert_metadata(tmp_path / "ensemble_changes.png")
    with Image.open(tmp_path / "ensemble_changes.png") as im:
        title = im.text["Title"]
    assert "geometric" in title
    (title_a, bands_a), *_ = kept["ensemble_changes"]
    assert ("no intervals" in title_a) == (n_seeds < MIN_SEEDS)
    assert bands_a == (0 if n_seeds < MIN_SEEDS else 1)        # the 95 % band, or none


@pytest.mark.slow
@pytest.mark.parametrize("grid", [(2, 2), (4, 3)])
def test_design_map(checked, tmp_path, grid, monkeypatch):
    result = sweep_points(*grid, n_seeds=3)
    kinds = {}
    original = study_figures.save_figure

    def keep(fig, stem, meta=None):
        kinds["contours"] = any(type(c).__name__ == "TriContourSet" for ax in fig.axes
                                for c in ax.collections)
        kinds["labels"] = [ax.get_xlabel() for ax in fig.axes]
        return original(fig, stem, meta)
    monkeypatch.setattr(study_figures, "save_figure", keep)
    study_figures.design_map(result, {"x": "Kv_kN_per_mm", "y": "alpha", "z": "dVAL_peak_dB"},
                             "case1", tmp_path)
    assert kinds["contours"] == (grid[0] * grid[1] >= study_figures.MIN_MAP_POINTS)
    assert "PSE stiffness Kv (kN/mm)" in kinds["labels"]
    assert_clean(checked, ["design_map.png"])
    study_figures.design_map(result, {"x": "Kv_kN_per_mm", "y": None, "z": "dVAL_peak_dB"},
                             "case1", tmp_path)
    assert_clean(checked, ["design_map.png"])


def _design_record(limit_mm: float, kind: str = "QZS", safe: bool = True) -> dict:
    """A design.json record as `fstdyn design` writes it, with values of the width it prints."""
    f = metrics.third_octave_bands().nominal
    fs = [x for x in f if 5 <= x <= 80]
    return {"kind": kind, "static_limit_mm": limit_mm,
            "screening": {"best": {"values": {"Kv": 30e6, "alpha": 0.2635228323970855,
                                              "L": 0.01, "l_hat": 0.3},
                                   "objective_dB": 100.0 + limit_mm}},
            "properties": {"bands_hz": fs, "invert_force_dB": list(np.linspace(5, -30, len(fs))),
                           "insertion_loss_dB": list(np.linspace(0, -25, len(fs))),
                           "f_natural_hz": 12.0 / limit_mm, "f_eq5_hz": 11.0 / limit_mm},
            "verification": {"bands_hz": list(f), "isolator_force_band_N": list(1e4 / f),
                             "safe": safe, "max_slab_mm": 2.97, "max_rail_mm": 3.38}}


def test_design_figures_print_ready(checked, tmp_path):
    meta = {"setup": "design on case4", "key": "1e43fc80331b9486",
            "model": "screening 1 car; 13 slabs (3 bending modes); 130 rail modes; time domain "
                     "4 cars; 43 slabs (3 bending modes); 430 rail modes"}
    design_figures.design_figure(_design_record(2.35), tmp_path / "design", meta)
    design_figures.tradeoff_figure([_design_record(x, k) for x in (1.0, 2.0, 3.0)
                                    for k in ("steel spring", "QZS")], tmp_path / "tradeoff", meta)
    assert_clean(checked, ["design.png", "tradeoff.png"])
    assert_metadata(tmp_path / "design.png", fields=("setup", "key", "model"))


@pytest.mark.slow
def test_qzs_and_optimize_figures(checked, tmp_path):
    sel = [groups.shipped().get(n) for n in ("T1-3", "T1-4", "T1-5")]
    evs = [evaluate(g, K_ref=reference_stiffness()) for g in sel]
    qzs_figures.write_figures(evs, curves(evs), tmp_path)
    assert_metadata(tmp_path / "fig03_table1_cases3-5.png", fields=("setup",))
    v = dict(zip(PARAMETERS, groups.shipped().get("case4").params))
    optimize_figures.stiffness_figure({"optimum": v, "case1": dict(
        zip(PARAMETERS, groups.shipped().get("case1").params))}, 4e-3, tmp_path / "stiffness",
        x_op={"optimum": 1e-3}, F_op=20e3, F_req=30e3, K_min=2e6, title="optimum")
    optimize_figures.history_figure([{"iter": k, "objective_dB": 80 - k, "g": [0.9, 0.8, 0.5]}
                                     for k in range(5)], tmp_path / "history")
    f = metrics.third_octave_bands().nominal
    optimize_figures.spectra_figure({n: {"bands_hz": f, "VAL_dB": 80 + np.cos(f + k),
                                         "slab_support_force_band_N": 1e4 / f * (k + 1)}
                                     for k, n in enumerate(("optimum", "case1"))},
                                    tmp_path / "spectra")
    assert_clean(checked, ["fig03_table1_cases3-5.png", "stiffness.png", "history.png",
                           "spectra.png"])


@figures.styled
def _band_changes_figure(tmp_path, clip=None):
    """A real band-change figure; `clip`: move its legend after the layout, e.g. half off
    the canvas's foot, as a figure laid out by hand might have it."""
    f = metrics.third_octave_bands().nominal
    fig, axes = figures.new_figure(1, 1, figures.DOUBLE_COLUMN_IN, 3.0)
    for i in range(3):
        axes[0, 0].plot(f, np.sin(f + i), label=f"case{i}: a label as long as a case's")
    figures.figure_legend(fig, axes)
    figures.make_room_at_foot(fig, 1)
    fig.canvas.draw()
    if clip is not None:
        fig.legends[0].set_bbox_to_anchor(clip, transform=fig.transFigure)
    return fig


@pytest.mark.parametrize("clip, problem", [
    (None, None),
    ((0.0, -0.08, 1.0, 1.0), "legend outside the canvas"),        # cut at the foot
    ((0.6, 0.0, 1.0, 1.0), "legend outside the canvas"),          # cut at the right edge
    ((0.0, 0.4, 1.0, 0.2), "legend over the data"),               # over the curves
])
def test_checker_catches_a_clipped_or_covering_legend(tmp_path, clip, problem):
    fig = _band_changes_figure(tmp_path, clip)
    found = layout_problems(fig)
    plt.close(fig)
    assert (found == []) if problem is None else any(problem in p for p in found), found


def test_checker_catches_a_wrong_size():
    fig = plt.figure(figsize=(13, 4))
    assert any("print width" in p for p in layout_problems(fig))
    plt.close(fig)


def test_modes_and_frf_figures(checked, tmp_path):
    """The natural frequency against load and the frequency-response figures, from synthetic
    reports, in the same print layout with their metadata."""
    from fstdyn.runtime.case.modal import FrequencyResponse, ModalReport
    from fstdyn.runtime.core import frf
    from fstdyn.runtime.report.frf_figures import frf_figure
    from fstdyn.runtime.report.modes_figures import frequency_vs_load
    meta = {"key": "case1 0123456789abcdef", "model": "4 cars; 43 slabs; 430 rail modes"}

    def report(case, load, f):
        return ModalReport(case=case, load_factor=load, x_front_m=60.0, wheel_load_kN=78.4 * load,
                           slab_displacement_mm=2.0 * load, isolator_stiffness_kN_mm=10.0,
                           eq5_hz=f + 0.5, fundamental={"f [Hz]": f, "zeta [%]": 2.9},
                           band_hz=(f - 0.3, f + 6.0), band_count=43)
    sweeps = {c: [report(c, x, f0 + 0.4 * x) for x in (0.0, 0.5, 1.0, 1.5)]
              for c, f0 in (("case1", 9.6), ("case4", 8.5))}
    frequency_vs_load(sweeps, tmp_path / "frequency_vs_load", meta)
    f = np.geomspace(1.0, 200.0, 400)
    outputs = ("rail", "slab", "invert_observed", "invert_all")
    s = 2j * np.pi * f
    h = 1.0 / (1e8 + 1e3 * s + 1e4 * s ** 2)           # one mass on a spring, m/N
    H = np.stack([np.stack([h * k], axis=-1) for k in (1.0, 0.8, 1e7, 5e7)], axis=1)
    bands = metrics.third_octave_bands(1.0, 200.0)
    ms = frf.band_mean_square(f, np.abs(H) ** 2, bands)
    r = FrequencyResponse(case="case4", load_factor=1.0, x_front_m=60.0, inputs=("force",),
                          outputs=outputs, f_hz=f, H=H, H_ref=0.5 * H, bands=bands, band_ms=ms,
                          band_ms_ref=0.25 * ms)
    frf_figure(r, "force", tmp_path / "frf_force", meta)
    assert_clean(checked, ["frequency_vs_load.png", "frf_force.png"])
    for n in ("frequency_vs_load.png", "frf_force.png"):
        assert_metadata(tmp_path / n, fields=("key", "model"))      # no irregularity: no seed


def test_bands_from_few_fft_bins_are_drawn_open_with_one_legend_entry():
    import matplotlib.pyplot as plt

    from fstdyn.runtime.report import figures
    fig, ax = plt.subplots()
    f = np.array([1.0, 1.25, 10.0])
    figures.draw_bands(ax, {"a": {"nominal_hz": f, "values": [90.0, 91.0, 110.0],
                                   "n_bins": [1, 2, 40]},
                             "b": {"nominal_hz": f, "values": [80.0, 81.0, 100.0],
                                   "n_bins": [1, 2, 40]}}, "val")
    open_lines = [ln for ln in ax.get_lines() if ln.get_markerfacecolor() == "white"]
    drawn = [ln for ln in open_lines if len(ln.get_xdata())]
    assert [list(ln.get_xdata()) for ln in drawn] == [[1.0, 1.25], [1.0, 1.25]]
    labels = [t for t in ax.get_legend_handles_labels()[1] if "FFT bins" in t]
    assert labels == [f"open marker: fewer than {figures.COARSE_BINS} FFT bins in the band"]
    plt.close(fig)


@pytest.mark.slow            # make test-all: drawing every figure twice
def test_case_figures_side_by_side_are_the_serial_ones(tmp_path):
    """Drawn in two forked processes, the figures are the same files as drawn one after the
    other in this one: the same paths, in the same order, the CSVs byte for byte."""
    res = {"case1": synthetic_case("case1"), "case4": synthetic_case("case4", scale=1.2)}
    changes = {"case4": case_report.band_changes(res["case1"], res["case4"])}
    serial = case_report.case_figures(res, tmp_path / "serial", "case1", changes, workers=1)
    forked = case_report.case_figures(res, tmp_path / "forked", "case1", changes, workers=2)
    assert [p.relative_to(tmp_path / "forked") for p in forked] == \
        [p.relative_to(tmp_path / "serial") for p in serial]
    for a, b in zip(serial, forked):
        assert b.stat().st_size > 0
        if a.suffix == ".csv":
            assert a.read_bytes() == b.read_bytes()
