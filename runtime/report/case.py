"""Reports of simulated cases: terminal tables, comparison tables (CSV, Markdown, JSON) beside
the paper's printed Section 4 values, and the figures of Figs. 7-17 (PNG and PDF).

Figure files are named ``figNN_<what>``, NN the number of the paper's figure of that quantity
for the cases shown (:func:`figure_stems`); figures the paper does not have are named by what
they show (``band_changes_val``, ``band_changes_force``).

Works from saved results (:class:`fstdyn.runtime.case.config.CaseResult`, as written by
``simulation.save``), so a comparison can be redrawn without simulating again.
"""
from __future__ import annotations

import csv
import json
import math
import sys
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:                                              # pragma: no cover
    import tomli as tomllib

from fstdyn.generated.spec import ModelSpec, RunSpec
from fstdyn.runtime.case.config import CaseResult
from fstdyn.runtime.core import groups, metrics, processes
from fstdyn.runtime.core.isolator import PARAMETERS
from fstdyn.runtime.report import figures as plots
from fstdyn.runtime.study.tables import spec_summary

PAPER_BASELINE = "case1"
PAPER_TRACK_CLASS = 5            # the paper's random irregularity (Section 4): FRA class 5


@lru_cache(maxsize=1)
def paper() -> dict:
    """The printed values of the paper's Section 4 (runtime/data/paper_section4.toml)."""
    text = resources.files("fstdyn.runtime").joinpath("data/paper_section4.toml").read_text("utf-8")
    return tomllib.loads(text)


def paper_run(res: CaseResult) -> bool:
    """Whether the run is the paper's: its four-car train at 80 km/h over the whole default
    duration on a random class-5 track (any seed or mode count). A reduced model or a shorter run
    gets no paper column: its maxima and bands are not comparable with the paper's."""
    cfg = res.config
    train, run = (cfg.get("spec") or {}).get("train") or {}, cfg.get("run") or {}
    default_model, default_run = ModelSpec(), RunSpec()
    return (train.get("n_cars") == default_model.train.n_cars
            and math.isclose(float(run.get("speed", math.nan)), default_run.speed, rel_tol=1e-9)
            and float(run.get("duration", 0.0)) >= default_run.duration
            and cfg.get("track_class") == PAPER_TRACK_CLASS and not cfg.get("profile_csv"))


def shipped_case(res: CaseResult) -> dict | None:
    """The paper's printed values of a result's case if it is a Table 4 case with its shipped
    isolator (a user file or a changed isolator under that name gets None), on any run."""
    name = res.config.get("case", "")
    printed = paper()["cases"].get(name)
    if printed is None:
        return None
    iso = res.config.get("isolator_values") or {}
    shipped = dict(zip(PARAMETERS, groups.shipped().get(name).params))
    same = bool(iso) and all(math.isclose(float(iso.get(k, math.nan)), v, rel_tol=1e-12, abs_tol=0.0)
                             for k, v in shipped.items())
    return printed if same else None


def paper_case(res: CaseResult) -> dict | None:
    """The paper's values to print beside a result: those of :func:`shipped_case` on the
    paper's run (:func:`paper_run`), else None."""
    return shipped_case(res) if paper_run(res) else None


def _num(v) -> float:
    return math.nan if v is None else float(v)


def _arr(v) -> np.ndarray:
    return np.array([_num(x) for x in v], float)


def describe(res: CaseResult) -> str:
    """A short label: name and isolator (e.g. 'case4: QZS Kv 15 kN/mm, α 0.8, L 10 mm, l̂ 0.6')."""
    iso = res.summary.get("isolator") or res.config.get("isolator_values") or {}
    name = res.config.get("case", "?")
    if not iso:
        return name
    if iso.get("alpha", 0) == 0:
        return f"{name}: steel spring {iso['Kv'] / 1e6:g} kN/mm"
    return (f"{name}: QZS Kv {iso['Kv'] / 1e6:g} kN/mm, α {iso['alpha']:g}, "
            f"L {iso['L'] * 1e3:g} mm, l̂ {iso['l_hat']:g}")


def settings_line(res: CaseResult) -> str:
    s = res.summary
    irr = s.get("irregularity", {})
    src = (f"FRA class {irr.get('class')}, seed {irr.get('seed')}, wavelengths "
           f"{irr['band_m'][0]:g}–{irr['band_m'][1]:g} m, k {irr.get('k'):g}"
           if "band_m" in irr else f"profile {irr.get('source')}")
    m, run, integ = s.get("model", {}), s.get("run", {}), s.get("integrator", {})
    return (f"{src}; {run.get('speed_kmh', float('nan')):g} km/h, "
            f"{run.get('duration_s', float('nan')):g} s; model {m.get('n_cars')} car(s), "
            f"{m.get('n_slabs')} slabs, {m.get('n_rail_modes')} rail modes; "
            f"method {integ.get('method')}")


# ------------------------------------------------------------------------------ formatting
_FMT = {"mm": "{:.2f}", "kN": "{:.1f}", "kN2": "{:.2f}", "-": "{:.3f}", "dB": "{:+.1f}",
        "%": "{:+.0f}", "Hz": "{:g}", "m/s^2": "{:.3g}", "level": "{:.1f}"}


def fmt(v, unit: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, str):
        return v
    return _FMT.get(unit, "{:.4g}").format(v)


def fmt_paper(v, unit: str) -> str:
    """A printed value as the paper prints it (no added digits), signed for changes."""
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    return f"{v:+g}" if unit in ("dB", "%") else f"{v:g}"


def text_table(header: list[str], rows: list[list[str]], right_from: int = 1) -> str:
    """Aligned plain-text table (columns from `right_from` right-aligned)."""
    cols = list(zip(header, *rows))
    widths = [max(len(str(c)) for c in col) for col in cols]

    def line(cells):
        return "  ".join(str(c).rjust(w) if i >= right_from else str(c).ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()
    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), sep, *(line(r) for r in rows)])


def markdown_table(header: list[str], rows: list[list[str]], right_from: int = 1) -> str:
    al = [":---" if i < right_from else "---:" for i in range(len(header))]
    out = ["| " + " | ".join(header) + " |", "| " + " | ".join(al) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# ------------------------------------------------------------------------------ one case
def case_rows(res: CaseResult) -> list[list[str]]:
    """Rows (quantity, value, unit, paper §4, limit, check) of one case's terminal summary."""
    s = res.summary
    pc = paper_case(res) or {}
    safety = {r["quantity"]: r for r in s.get("safety", [])}
    obs = s.get("observed", {})
    rows = []

    def add(label, value, unit, form=None, paper_value=None, safety_q=None):
        lim = chk = ""
        r = safety.get(safety_q) if safety_q else None
        if r is not None:
            lim = f"{'<' if 'ratio' in safety_q else '≤'} {r['limit']:g}"
            chk = "ok" if r["ok"] else "EXCEEDED"
        pv = fmt_paper(paper_value, unit if form != "level" else "")
        rows.append([label, fmt(value, form or unit), unit, pv, lim, chk])

    def scalar(label, key, unit, form=None, paper_key=None, safety_q=None):
        if key in s:
            add(label, s[key], unit, form, pc.get(paper_key) if paper_key else None, safety_q)
    scalar("max rail displacement, mid-point", "max_rail_mid_mm", "mm", paper_key="max_rail_mm")
    scalar("max rail displacement, observed slab", "max_rail_slab_mm", "mm",
           safety_q="max rail displacement")
    scalar("max slab displacement, mid-point", "max_slab_mid_mm", "mm", paper_key="max_slab_mm")
    scalar("max slab displacement, observed slab", "max_slab_slab_mm", "mm",
           safety_q="max slab displacement")
    scalar("max wheel–rail force", "max_wheel_force_kN", "kN")
    scalar("min wheel–rail force", "min_wheel_force_kN", "kN")
    scalar("static wheel load P0", "static_wheel_load_kN", "kN", form="kN2")
    scalar("wheel-load reduction ratio", "wheel_load_reduction", "-",
           paper_key="wheel_load_reduction", safety_q="wheel-load reduction ratio")
    scalar("slab acceleration RMS, mid-point", "slab_acc_rms_m_s2", "m/s^2")
    scalar("max |slab acceleration|, mid-point", "max_slab_acc_mid_m_s2", "m/s^2")
    scalar("VLz (W_k weighted, re 1e-6 m/s²), mid-point", "VLz_dB", "dB", form="level")
    scalar("resonance band (VAL peak, 5–20 Hz)", "resonance_band_hz", "Hz",
           paper_key="resonance_band_text")
    scalar(f"max supporting force, isolator at {obs.get('isolator_m', float('nan')):g} m",
           "max_isolator_force_kN", "kN")
    scalar("max supporting force, slab total", "max_support_force_total_kN", "kN")
    if "VAL_dB" in s:
        f = _arr(s["bands_hz"])
        val, fb = _arr(s["VAL_dB"]), _arr(s["isolator_force_band_N"])
        for b in metrics.REPORT_BANDS:
            add(f"VAL at {b:g} Hz", val[metrics.band_position(f, b)], "dB", form="level")
        for b in metrics.REPORT_BANDS:
            add(f"supporting force (isolator), band RMS at {b:g} Hz",
                fb[metrics.band_position(f, b)] / 1e3, "kN", form="kN2")
    return rows


def case_table(res: CaseResult) -> str:
    s = res.summary
    head = [f"{describe(res)}", settings_line(res)]
    if not s.get("complete", False):
        fail = s.get("integrator", {}).get("failure")
        head.append(f"INCOMPLETE: {fail or s.get('note', 'the record does not cover the analysis window')}")
    w = s.get("window_s")
    if w and w[1] <= w[0]:
        head.append("nothing to evaluate: no samples in the analysis window")
        return "\n".join(head)
    if w:
        head.append(f"analysis window {w[0]:.3f}–{w[1]:.3f} s; observed slab "
                    f"{s.get('observed', {}).get('slab')} (mid-point "
                    f"{s.get('observed', {}).get('point_m', float('nan')):g} m)")
    rows = case_rows(res)
    return "\n".join(head) + "\n\n" + text_table(
        ["quantity", "value", "unit", "paper §4", "limit", "check"], rows, right_from=1)


# ------------------------------------------------------------------------------ comparisons
def _bands(res: CaseResult, key: str):
    s = res.summary
    return _arr(s["bands_hz"]), _arr(s[key])


def band_changes(ref: CaseResult, case: CaseResult) -> dict | None:
    """compare_bands of VAL (dB), isolator supporting force and slab total force (%)."""
    if "VAL_dB" not in ref.summary or "VAL_dB" not in case.summary:
        return None
    return {"val": metrics.compare_bands(_bands(ref, "VAL_dB"), _bands(case, "VAL_dB"), "val"),
            "force": metrics.compare_bands(_bands(ref, "isolator_force_band_N"),
                                           _bands(case, "isolator_force_band_N"), "force"),
            "force_total": metrics.compare_bands(_bands(ref, "slab_support_force_band_N"),
                                                 _bands(case, "slab_support_force_band_N"),
                                                 "force")}


def _paper_change(pc: dict | None, reading: str, band: float | None, what: str):
    if not pc:
        return None
    for ch in pc.get("changes", []):
        if ch["reading"] == reading and (band is None or math.isclose(ch.get("band_hz", -1), band)):
            return ch[what]
    return None


_SAFETY_ROWS = (("slab ≤ 3 mm (observed slab)", "max slab displacement"),
                ("rail ≤ 4 mm (observed slab)", "max rail displacement"),
                ("wheel-load reduction < 0.65", "wheel-load reduction ratio"))


def comparison(results: dict[str, CaseResult], baseline: str) -> dict:
    """The comparison of several cases against `baseline`: rows for the tables, the band
    changes in both readings, and the paper's values where they apply (JSON-ready)."""
    names = list(results)
    ref = results[baseline]
    paper_ok = baseline == PAPER_BASELINE and paper_case(ref) is not None
    changes = {n: band_changes(ref, r) if (ref.complete and r.complete) else None
               for n, r in results.items() if n != baseline}
    rows = []       # {quantity, unit, key, values: {case: v}, paper: {case: v}, notes: {case: s}}

    def row(quantity, unit, get, paper_get=None, notes=None):
        vals, pap, nts = {}, {}, {}
        for n, r in results.items():
            vals[n] = get(n, r)
            pc = paper_case(r) if paper_ok else None
            pap[n] = paper_get(n, pc) if (paper_get and pc is not None) else None
            if notes:
                nts[n] = notes(n, r)
        rows.append({"quantity": quantity, "unit": unit, "values": vals, "paper": pap,
                     "notes": nts})

    def scalar(key):
        return lambda n, r: r.summary.get(key)

    def pkey(key):
        return lambda n, pc: pc.get(key)
    row("max rail displacement, mid-point", "mm", scalar("max_rail_mid_mm"), pkey("max_rail_mm"))
    row("max rail displacement, observed slab", "mm", scalar("max_rail_slab_mm"))
    row("max slab displacement, mid-point", "mm", scalar("max_slab_mid_mm"), pkey("max_slab_mm"))
    row("max slab displacement, observed slab", "mm", scalar("max_slab_slab_mm"))
    row("wheel-load reduction ratio", "-", scalar("wheel_load_reduction"),
        pkey("wheel_load_reduction"))
    row("max wheel–rail force", "kN", scalar("max_wheel_force_kN"))
    row("resonance band (VAL peak, 5–20 Hz)", "Hz", scalar("resonance_band_hz"),
        lambda n, pc: pc.get("resonance_band_text"))
    row("supporting-force peak band (5–20 Hz)", "Hz", scalar("resonance_band_force_hz"))
    row("VLz (W_k weighted, re 1e-6 m/s²), mid-point", "level", scalar("VLz_dB"))

    def change(kind, reading, band=None):
        def get(n, r):
            c = changes.get(n)
            if c is None:
                return None
            if reading == "same":
                return next(x["change"] for x in c[kind]["same_band"]
                            if math.isclose(x["band_hz"], band))
            return c[kind]["peak_band"]["change"]
        return get

    def peak_note(kind):
        def note(n, r):
            c = changes.get(n)
            if c is None:
                return ""
            pb = c[kind]["peak_band"]
            return f"{pb['ref_band_hz']:g} → {pb['case_band_hz']:g} Hz"
        return note
    for kind, label, unit, what in (("val", "ΔVAL", "dB", "dVAL_dB"),
                                    ("force", "Δ supporting force (isolator)", "%", "dforce_pct"),
                                    ("force_total", "Δ supporting force (slab total)", "%", None)):
        for b in metrics.REPORT_BANDS:
            row(f"{label} at {b:g} Hz (same band)", unit, change(kind, "same", b),
                (lambda n, pc, b=b, what=what: _paper_change(pc, "same", b, what)) if what else None)
        row(f"{label}, peak band vs peak band (5–20 Hz)", unit, change(kind, "peak"),
            (lambda n, pc, what=what: _paper_change(pc, "peak", None, what)) if what else None,
            peak_note(kind))
    def check(r, q):
        return next((x for x in r.summary.get("safety", []) if x["quantity"] == q), None)

    def verdict(r, q):
        x = check(r, q)
        return None if x is None else "ok" if x["ok"] else "EXCEEDED"

    def checked_value(r, q):                     # the value the verdict is on, with its unit
        x = check(r, q)
        if x is None or x.get("value") is None:
            return ""
        return f"{x['value']:.3g}" + (f" {x['unit']}" if x["unit"] != "-" else "")
    for label, q in _SAFETY_ROWS:
        row(label, "check", lambda n, r, q=q: verdict(r, q),
            notes=lambda n, r, q=q: checked_value(r, q))
    return {"baseline": baseline, "cases": names, "paper_shown": paper_ok,
            "paper_source": paper().get("source"), "rows": rows,
            "band_changes": changes,
            "complete": {n: r.complete for n, r in results.items()},
            "descriptions": {n: describe(r) for n, r in results.items()},
            "settings": settings_line(ref)}


def _cell(v, unit, note=""):
    s = fmt(v, unit)
    return f"{s} ({note})" if note and s != "—" else s


def comparison_grid(comp: dict, markdown: bool = False) -> tuple[list[str], list[list[str]]]:
    names, paper_ok = comp["cases"], comp["paper_shown"]
    header = ["quantity", "unit"]
    for n in names:
        header += [n] + ([f"{n} paper"] if paper_ok else [])
    out = []
    for r in comp["rows"]:
        unit = r["unit"]
        shown_unit = {"level": "dB", "check": ""}.get(unit, unit)
        cells = [r["quantity"], shown_unit]
        for n in names:
            v = r["values"][n]
            if n == comp["baseline"] and unit in ("dB", "%"):
                cells.append("(baseline)")
            else:
                cells.append(_cell(v, unit, r["notes"].get(n, "")))
            if paper_ok:
                pv = r["paper"][n]
                cells.append(fmt_paper(pv, unit))
        out.append(cells)
    return header, out


def write_comparison(comp: dict, folder: Path) -> list[Path]:
    """comparison.csv (long format), comparison.md, comparison.json and comparison.txt."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    p = folder / "comparison.csv"
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["quantity", "unit", "case", "computed", "paper", "note"])
        for r in comp["rows"]:
            unit = {"level": "dB", "check": ""}.get(r["unit"], r["unit"])
            for n in comp["cases"]:
                v, pv = r["values"][n], r["paper"][n]
                w.writerow([r["quantity"], unit, n,
                            "" if v is None else (f"{v:.12g}" if isinstance(v, float) else v),
                            "" if pv is None else pv, r["notes"].get(n, "")])
    paths.append(p)
    header, grid = comparison_grid(comp)
    txt = comparison_text(comp)
    (folder / "comparison.txt").write_text(txt + "\n")
    paths.append(folder / "comparison.txt")
    md = [f"# Comparison against {comp['baseline']}", "", f"Settings: {comp['settings']}.", ""]
    md += [f"- {comp['descriptions'][n]}"
           + ("" if comp["complete"][n] else " — INCOMPLETE (integration failed)")
           for n in comp["cases"]]
    md += ["", markdown_table(header, grid, right_from=2), "", *NOTES]
    if comp["paper_shown"]:
        md += [f"- Paper values: {comp['paper_source']} (runtime/data/paper_section4.toml)."]
    (folder / "comparison.md").write_text("\n".join(md) + "\n")
    paths.append(folder / "comparison.md")
    (folder / "comparison.json").write_text(json.dumps(metrics.jsonable(comp), indent=2,
                                                       allow_nan=False))
    paths.append(folder / "comparison.json")
    return paths


NOTES = [
    "Notes:",
    "",
    "- Maxima are over the analysis window (first wheel one slab length before the observed "
    "(middle) slab to the last wheel one slab length after it), at the slab's mid-point and "
    "over its 13 output points (its ends pitch more than its middle); the paper does not say "
    "which, so its one number stands beside both.",
    "- VAL = 20 log10(a_rms / 1e-6 m/s²) per base-10 1/3-octave band of the mid-point slab "
    "acceleration; supporting force = band RMS of the isolator nearest the mid-point (and of "
    "the slab's total), vehicle-induced part.",
    "- Band changes in both readings: the same band (8, 10, 12.5 Hz), and the peak band of each "
    "case within 5–20 Hz against the baseline's (bands in brackets). The paper's 'at the "
    "resonance frequency' values are shown beside the peak reading, case 5's beside the same "
    "band.",
    "- Every case runs on the same irregularity sample (same seed); one realisation carries "
    "seed-to-seed scatter of several dB in the resonance bands. Nothing is fitted to the "
    "paper's numbers.",
]


def comparison_text(comp: dict) -> str:
    header, grid = comparison_grid(comp)
    lines = [f"Comparison against {comp['baseline']} — {comp['settings']}"]
    lines += [f"  {comp['descriptions'][n]}" + ("" if comp["complete"][n] else "  [INCOMPLETE]")
              for n in comp["cases"]]
    return "\n".join(lines) + "\n\n" + text_table(header, grid, right_from=2)


# ------------------------------------------------------------------------------ figures
def _window(res: CaseResult) -> slice:
    w = res.meta.get("window", {})
    return slice(w.get("start", 0), w.get("stop", len(res.t)))


def _wheel_index(res: CaseResult) -> int:
    per = res.summary.get("per_wheel", {}).get("wheel_load_reduction")
    return int(np.nanargmax(_arr(per))) if per else 0


#: The paper's response figures by the Table 4 cases they show: the figure numbers of the
#: displacements (rail, slab), the slab acceleration and the supporting force. Fig. 7 is the
#: irregularity and Fig. 9 the wheel–rail system of cases 1–5.
PAPER_FIGURES = ((("case1", "case2", "case3"), (8, 10, 11)),
                 (("case1", "case3", "case4"), (12, 13, 14)),
                 (("case1", "case4", "case5"), (15, 16, 17)))


def figure_numbers(results: dict[str, CaseResult]) -> tuple[int, int, int]:
    """The paper's figure numbers (displacement, acceleration, supporting force) for these
    cases: those of the first paper figure whose cases include every case shown, each a
    Table 4 case with its shipped isolator (case1 alone: 8, 10, 11; case1 and case4: 12, 13,
    14); any other set (a user's case, a changed isolator, case2 with case5) takes the first
    paper figure of each quantity, 8, 10 and 11 (the titles say "cf. Fig. NN")."""
    names = {r.config.get("case") for r in results.values() if shipped_case(r) is not None}
    if len(names) == len(results):
        for cases, numbers in PAPER_FIGURES:
            if names <= set(cases):
                return numbers
    return PAPER_FIGURES[0][1]


def figure_stems(results: dict[str, CaseResult]) -> list[str]:
    """The stems of the figures :func:`case_figures` writes for one or several cases (without
    the band-change figures of a comparison), e.g. for case1 and case4
    ``['fig07_irregularity', 'fig12_displacement', 'fig09_wheel_rail',
    'fig13_slab_acceleration', 'fig14_supporting_force']``."""
    d, a, f = figure_numbers(results)
    return ["fig07_irregularity", f"fig{d:02d}_displacement", "fig09_wheel_rail",
            f"fig{a:02d}_slab_acceleration", f"fig{f:02d}_supporting_force"]


def figure_meta(results: dict[str, CaseResult]) -> dict:
    """What a figure of these cases records (strings): ``key`` (each case's configuration
    key), ``seed`` (the irregularity seed or profile) and ``model`` (the model spec in words
    and the generated model's key)."""
    keys = ", ".join(f"{n} {r.summary.get('key', '?')}" for n, r in results.items())
    seeds = []
    for r in results.values():
        irr = r.summary.get("irregularity", {})
        v = f"{irr['seed']}" if "seed" in irr else f"profile {irr.get('source')}"
        if v not in seeds:
            seeds.append(v)
    models = []
    for r in results.values():
        spec = r.config.get("spec")
        v = (f"{spec_summary(spec)} (model key {r.config.get('model_key', '?')})"
             if spec else "?")
        if v not in models:
            models.append(v)
    return {"key": keys, "seed": ", ".join(seeds), "model": " / ".join(models)}


def case_figures(results: dict[str, CaseResult], folder: Path, baseline: str | None = None,
                 changes: dict | None = None, workers: int | None = None) -> list[Path]:
    """Figs. 7-17 style figures of one or several cases (PNG and PDF, the band spectra's
    values in CSV) into `folder`, named as :func:`figure_stems` says; drawn side by side in
    up to `workers` processes (default: one per usable core; 1 draws them in this one)."""
    folder.mkdir(parents=True, exist_ok=True)
    jobs = figure_jobs(results, folder, baseline, changes)
    return [p for paths in processes.forked_map(jobs, workers) for p in paths]


def figure_jobs(results: dict[str, CaseResult], folder: Path, baseline: str | None = None,
                changes: dict | None = None) -> list[processes.Job]:
    """The figures of case_figures as (plot function, args, kwargs), each writing its files
    and returning their paths."""
    names = list(results)
    first = results[baseline or names[0]]
    label = {n: describe(r) for n, r in results.items()}
    meta = figure_meta(results)
    jobs: list[processes.Job] = []
    ttl = ", ".join(names)
    s_irr, s_disp, s_wheel, s_acc, s_force = figure_stems(results)
    n_disp, n_acc, n_force = figure_numbers(results)
    if "irr_x" in first.arrays:
        irr = first.summary.get("irregularity", {})
        what = (f"FRA class {irr.get('class')}, seed {irr.get('seed')}" if "class" in irr
                else f"profile {irr.get('source')}")
        jobs.append((plots.plot_profile, (first.arrays["irr_x"], first.arrays["irr_eta"],
                     folder / s_irr, f"Vertical track irregularity ({what}; cf. Fig. 7)"),
                     {"meta": figure_meta({names[0]: first})}))
    usable = {n: r for n, r in results.items() if len(r.t) > 1 and "max_rail_mid_mm" in r.summary}
    if not usable:
        return jobs

    def series(key, col=None, fn=None):
        out = {}
        for n, r in usable.items():
            w = _window(r)
            y = r.outputs[key][w]
            y = y[:, col] if col is not None else y
            out[label[n]] = (r.t[w], fn(y, r) if fn else y)
        return out
    mid = first.meta["mid_index"]
    k_iso = first.meta["isolator_index"]
    obs = first.summary.get("observed", {})
    jobs.append((plots.plot_panels, ([
        {"kind": "time", "cases": series("Z_r", mid), "quantity": "rail_displacement",
         "subtitle": "rail", "limit": (4e-3,)},
        {"kind": "time", "cases": series("Z_s", mid), "quantity": "slab_displacement",
         "subtitle": "floating slab", "limit": (3e-3,)}],
        f"Vertical dynamic displacements at the observed slab's mid-point "
        f"(x = {obs.get('point_m', 3.0):g} m), {ttl} (cf. Fig. {n_disp})",
        folder / s_disp), {"meta": meta}))

    def wheels(fn=None):
        out = {}
        for n, r in usable.items():
            w = _window(r)
            y = r.outputs["P_w"][w]
            out[label[n]] = (r.t[w], fn(y, r) if fn else y, _wheel_index(r))
        return out
    jobs.append((plots.plot_envelopes, ([
        {"cases": wheels(), "quantity": "wheel_rail_force", "subtitle": "wheel–rail force"},
        {"cases": wheels(lambda y, r: (r.meta["P0_N"] - y) / r.meta["P0_N"]),
         "quantity": "wheel_load_reduction", "subtitle": "wheel-load reduction ratio",
         "limit": (0.65,)}],
        f"Wheel–rail system, {ttl}: every wheel, and the wheel of the largest load reduction "
        "(cf. Fig. 9)", folder / s_wheel), {"meta": meta}))

    def bands(key):
        return {label[n]: {"nominal_hz": _arr(r.summary["bands_hz"]), "values": _arr(r.summary[key]),
                           **({"n_bins": r.summary["bands"]["n_bins"]}
                              if "n_bins" in r.summary.get("bands", {}) else {})}
                for n, r in usable.items() if key in r.summary}
    jobs.append((plots.plot_time_and_spectrum, (
        series("A_s", mid), bands("VAL_dB"),
        f"Slab vertical acceleration at the mid-point, {ttl} (cf. Fig. {n_acc})",
        folder / s_acc, "acceleration", "val", ("time domain", "1/3-octave VAL")), {"meta": meta}))
    jobs.append((plots.plot_time_and_spectrum, (
        series("F_iso", k_iso), bands("isolator_force_band_N"),
        f"Supporting force of the isolator at x = {obs.get('isolator_m', 3.0):g} m, {ttl} "
        f"(cf. Fig. {n_force})", folder / s_force, "supporting_force",
        "force_band", ("time domain", "1/3-octave spectrum")), {"meta": meta}))
    if changes:
        ch = {label[n]: c for n, c in changes.items() if c is not None}
        styles = {label[n]: i for i, n in enumerate(results) if n in changes}   # as in the lines
        if ch:
            jobs.append((plots.plot_band_changes, ({n: c["val"] for n, c in ch.items()},
                         f"ΔVAL of the slab against {baseline}", folder / "band_changes_val"),
                         {"kind": "val", "meta": meta, "styles": styles}))
            jobs.append((plots.plot_band_changes, ({n: c["force"] for n, c in ch.items()},
                         f"Supporting-force change (isolator) against {baseline}",
                         folder / "band_changes_force"),
                         {"kind": "force", "meta": meta, "styles": styles}))
    return jobs
