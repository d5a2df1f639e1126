"""Isolator design for the force into the tunnel invert: frequency-domain screening from
several starts (optimize/screening.py), then the best design simulated in the time domain on
the full default model, its sensitivity to the isolator damping and its robustness to a static
load off the design value (docs/user-guide.md, "fstdyn design").
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fstdyn.runtime.case.run import parameter_values
from fstdyn.runtime.core import frf, linear, metrics
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize.design import default_design, fmt_design
from fstdyn.runtime.optimize.frequency import DESIGN, TransmittedForce
from fstdyn.runtime.optimize.screening import STARTS, Screening, screen
from fstdyn.runtime.report import design as report_design
from fstdyn.runtime.report.modes import write_csv
from fstdyn.runtime.study.tables import spec_summary

from .cases import Case
from .running import comparison_key, simulate, write_keyed

__all__ = ["design", "tradeoff", "write_design", "write_tradeoff", "DesignResult"]

#: isolator damping factors and static load factors of the robustness check
DAMPING_FACTORS = (0.5, 2.0)
LOAD_FACTORS = (0.8, 1.2)
#: points per band and per resonance of the screening's frequency grid (fstdyn frf's)
SCREEN_GRID = (60, 41)
#: fit_static_limit: at most this many screenings after the first, each at the static limit
#: scaled by (limit / simulated maximum) x FIT_MARGIN
FIT_ROUNDS = 3
FIT_MARGIN = 0.98


@dataclass
class DesignResult:
    """The screening (all starts, distinct minima, best), and for the best design: J at other
    isolator damping and static loads, and the time-domain check (summary of `simulate`)."""
    kind: str                             # "steel spring" or "QZS"
    limit_mm: float
    static_limit_mm: float                # the screening's static deflection limit
    screening: Screening
    sensitivity: dict = field(default_factory=dict)
    properties: dict = field(default_factory=dict)
    verification: dict | None = None
    fit: list = field(default_factory=list)   # fit_static_limit: each screening's static limit
                                              # and simulated maxima (mm)
    asked: dict = field(default_factory=dict)  # design()'s arguments (user units)

    @property
    def best(self):
        return self.screening.best

    def to_dict(self) -> dict:
        return {"kind": self.kind, "limit_mm": self.limit_mm,
                "static_limit_mm": self.static_limit_mm,
                "screening": self.screening.to_dict(), "sensitivity": self.sensitivity,
                "properties": self.properties,
                "verification": self.verification, "fit": self.fit,
                "asked": self.asked}


def _theta(values: dict) -> np.ndarray:
    return np.array([values[n] for n in DESIGN])


def _sensitivity(model: Model, values: dict, best: dict) -> dict:
    """J (dB) and the deflection (mm) at the best design for the isolator damping scaled and
    for the static load off its design value (the train's weight scaled)."""
    th = _theta(best)
    out = {"damping": [], "load": []}
    for k in DAMPING_FACTORS:
        obj = TransmittedForce(model, {**values, "Cv": values["Cv"] * k})
        out["damping"].append({"factor": k, "objective_dB": obj.evaluate(th).value_dB})
    for k in LOAD_FACTORS:
        obj = TransmittedForce(model, values, load_factor=k)
        out["load"].append({"factor": k, "objective_dB": obj.evaluate(th).value_dB,
                            "deflection_mm": obj.deflection(th)[0] / MM})
    return out


def properties(model: Model, values: dict, best: dict) -> dict:
    """At the loaded operating point of a design: the fundamental slab mode's natural frequency
    (Hz; the mode in which the observed slab's bounce participates most), the paper's Eq. 5
    single-mass estimate, and the force into the invert through all isolators and its insertion
    loss against the slabs held to the invert, per 1/3-octave band 5-80 Hz (dB)."""
    v = {**values, **dict(zip(DESIGN, _theta(best)))}
    op = linear.operating_point(model, v)
    sm = linear.slab_modes(linear.modes(linear.linearise(model, op)))
    fst = frf.state_space(model, op, inputs=("force",))
    ref = frf.state_space(model, op, reference=True, inputs=("force",))
    bands = metrics.third_octave_bands(5.0, 80.0)
    f = frf.frequency_grid([fst, ref], 5.0, 80.0)
    o = fst.outputs.index("invert_all")
    L = [frf.band_mean_square(f, np.abs(ss.response(f)[:, o, 0]) ** 2, bands)
         for ss in (fst, ref)]
    return {"f_natural_hz": float(sm.modes.f_hz[sm.fundamental]),
            "f_eq5_hz": linear.single_mass_frequency(model, op),
            "bands_hz": bands.nominal.tolist(), "invert_force_dB": frf.db(L[0]).tolist(),
            "insertion_loss_dB": frf.db(L[1] / L[0]).tolist()}


def _verify(case: Case, best: dict, limit_mm: float, log) -> dict:
    """The best design simulated on the case's model: maxima and band forces; safe against
    the slab limit `limit_mm` (mm) and the paper's rail and wheel-load limits."""
    c = case.with_isolator(Kv_kN_per_mm=best["Kv"] / KN_PER_MM, alpha=best["alpha"],
                           L_mm=best["L"] / MM, l_hat=best["l_hat"], name="design_optimum")
    s = simulate(c, log=log).summary
    return {"design": fmt_design(best),
            "max_slab_mm": s["max_slab_slab_mm"], "max_rail_mm": s["max_rail_slab_mm"],
            "wheel_load_reduction": s["wheel_load_reduction"],
            "safe": all(r["ok"] for r in metrics.safety_checks(
                s["max_slab_slab_mm"], s["max_rail_slab_mm"], s["wheel_load_reduction"],
                (limit_mm, *metrics.SAFETY_LIMITS[1:]))),
            "bands_hz": s["bands"]["nominal_hz"],
            "isolator_force_band_N": s["isolator_force_band_N"],
            "slab_support_force_band_N": s["slab_support_force_band_N"]}


def design(case: Case | str = "case4", *, limit_mm: float = 3.0, qzs: bool = True,
           n_starts: int = 5, screen_on: str = "reduced", verify: bool = True,
           static_limit_mm: float | None = None, fit_static_limit: bool = False,
           max_iter: int = 60, log=None) -> DesignResult:
    """The isolator that lets the least force into the invert (1/3-octave bands 5-80 Hz, per
    newton on the rail, the train standing over the observed slab) with a static deflection
    <= static_limit_mm (mm), from n_starts starts.

    qzs: free Kv, alpha and l_hat (alpha = 0, the steel spring, in the space); False: the
    steel spring, Kv alone. screen_on: "reduced" (one car over 13 slabs, seconds per
    evaluation) or "case" (the case's own model). verify: simulate the best design on the
    case's model (the full default model for a shipped case) in the time domain; it is safe
    with the slab within limit_mm (mm), the rail within 4 mm and a wheel-load reduction below
    0.65. static_limit_mm: the screening's limit on the static deflection (default limit_mm);
    the running train adds a dynamic part, so a design at the static limit exceeds it in the
    time domain. fit_static_limit (with verify): screen again, up to FIT_ROUNDS times, at the
    static limit scaled by (limit / simulated maximum) x FIT_MARGIN, slab and rail, until the
    simulated design is within the limits (DesignResult.fit lists each round).

    >>> r = fstdyn.design("case4", limit_mm=3.0, fit_static_limit=True)   # doctest: +SKIP
    >>> r.best.end, r.verification["max_slab_mm"]                       # doctest: +SKIP
    """
    case = Case.table4(case) if isinstance(case, str) else case
    if not (isinstance(limit_mm, (int, float)) and 0 < limit_mm < 50):
        raise InputError("limit_mm", limit_mm, "a deflection limit in mm, 0 < limit < 50")
    static = limit_mm if static_limit_mm is None else static_limit_mm
    if not (isinstance(static, (int, float)) and 0 < static <= limit_mm):
        raise InputError("static_limit_mm", static, f"mm, 0 < static_limit_mm <= limit_mm = "
                         f"{limit_mm:g}")
    if screen_on not in ("reduced", "case"):
        raise InputError("screen_on", screen_on, "\"reduced\" or \"case\"")
    if isinstance(n_starts, bool) or not isinstance(n_starts, int) or \
            not 1 <= n_starts <= len(STARTS):
        raise InputError("n_starts", n_starts, f"an integer from 1 to {len(STARTS)}")
    sc = case.reduced() if screen_on == "reduced" else case
    model = Model.load(sc.config.spec)
    values = parameter_values(sc.config)
    obj = TransmittedForce(model, values, grid=SCREEN_GRID)
    dsn = default_design(case.name if case.name.startswith("case") else "case4",
                         ("Kv", "alpha", "l_hat") if qzs else ("Kv",))
    if not qzs:
        dsn.fixed["alpha"] = 0.0
    fit = []
    asked = {"case": case.name, "limit_mm": limit_mm, "static_limit_mm": static, "qzs": qzs,
             "n_starts": n_starts, "screen_on": screen_on, "verify": verify,
             "fit_static_limit": fit_static_limit, "max_iter": max_iter}
    for _ in range(1 + (FIT_ROUNDS if fit_static_limit and verify else 0)):
        res = screen(obj, dsn, limit=static * MM, n_starts=n_starts, max_iter=max_iter, log=log)
        out = DesignResult(kind="QZS" if qzs else "steel spring", limit_mm=float(limit_mm),
                           static_limit_mm=float(static), screening=res, fit=fit,
                           asked=asked)
        if res.best is None:
            return out
        out.sensitivity = _sensitivity(model, values, res.best.values)
        out.properties = properties(model, values, res.best.values)
        if not verify:
            return out
        v = out.verification = _verify(case, res.best.values, limit_mm, log)
        fit.append({"static_limit_mm": static, "max_slab_mm": v["max_slab_mm"],
                    "max_rail_mm": v["max_rail_mm"]})
        room = min(limit_mm / v["max_slab_mm"], metrics.SAFETY_LIMITS[1] / v["max_rail_mm"])
        if v["safe"] or not fit_static_limit:
            return out
        static = static * min(room, 1.0) * FIT_MARGIN
        if log:
            log(f"design: simulated slab {v['max_slab_mm']:.3f} mm, rail {v['max_rail_mm']:.3f} "
                f"mm: screening again at a static limit of {static:.3f} mm")
    return out


def tradeoff(case: Case | str = "case4", limits_mm=(2.0, 3.0, 4.0, 5.0), *, n_starts: int = 5,
             screen_on: str = "reduced", verify: bool = True, max_iter: int = 60,
             log=None) -> list[DesignResult]:
    """For each static deflection limit (mm) the best steel spring (Kv alone, one start: the
    spring whose static deflection is the limit) and the best QZS isolator (n_starts starts),
    each screened and, with verify, simulated as :func:`design` does (safe: the slab within
    the paper's 3 mm).

    >>> rows = fstdyn.tradeoff("case4", (2.0, 3.0, 4.0, 5.0))            # doctest: +SKIP
    >>> [(r.kind, r.static_limit_mm, r.best.objective_dB) for r in rows]  # doctest: +SKIP
    """
    limits = [float(v) for v in limits_mm]
    if not limits or not all(0 < v < 50 for v in limits):
        raise InputError("limits_mm", limits_mm, "static deflection limits in mm, each 0 < "
                         "limit < 50")
    slab = metrics.SAFETY_LIMITS[0]
    out = []
    for lim in limits:
        for qzs in (False, True):
            if log:
                log(f"tradeoff: {'QZS isolator' if qzs else 'steel spring'}, static "
                    f"deflection <= {lim:g} mm")
            out.append(design(case, limit_mm=max(lim, slab), static_limit_mm=lim, qzs=qzs,
                              n_starts=n_starts if qzs else 1, screen_on=screen_on,
                              verify=verify, max_iter=max_iter, log=log))
    return out


def _write_tagged(case: Case, out, name: str, what, write) -> Path:
    """`out/<name>/<key>/` by write_keyed, the key a hash of the case's key and `what` was
    asked."""
    key = comparison_key([case.key, json.dumps(what, sort_keys=True)])
    return write_keyed(out, name, key, write, {case.name: case.config.to_dict()}, design=what)


def _meta(case: Case, asked: dict) -> dict:
    """Figure caption: the case, and the screening model beside the time-domain one."""
    screened = case.reduced() if asked["screen_on"] == "reduced" else case
    model = f"screening {spec_summary(screened.config.spec)}"
    if asked["verify"]:
        model += f"; time domain {spec_summary(case.config.spec)}"
    return {"setup": f"design on {case.name}", "key": case.key, "model": model}


def write_design(r: DesignResult, case: Case | str, out: str | Path, name: str = "design",
                 figures: bool = True) -> Path:
    """Write ``design.json`` (every start, the best design, its robustness and check),
    ``summary.txt`` and, with figures, ``design.png``/``.pdf`` into ``out/<name>/<key>/``
    atomically, with ``provenance.json``; ``out/<name>/latest`` points at the folder.

    >>> folder = fstdyn.write_design(r, "case4", "results", "design_invert")  # doctest: +SKIP
    """
    case = Case.resolve(case)
    d = metrics.jsonable(r.to_dict())

    def write(tmp: Path) -> None:
        (tmp / "design.json").write_text(json.dumps(d, indent=2))
        (tmp / "summary.txt").write_text(report_design.design_text(d) + "\n", encoding="utf-8")
        if figures and d["screening"]["best"]:
            from fstdyn.runtime.report.design_figures import design_figure
            design_figure(d, tmp / "design", _meta(case, d["asked"]))
    return _write_tagged(case, out, name, d["asked"], write)


def write_tradeoff(results: list[DesignResult], case: Case | str, out: str | Path,
                   name: str = "tradeoff", figures: bool = True) -> Path:
    """Write ``tradeoff.json`` (each design's record), ``tradeoff.csv`` and ``tradeoff.md`` (the
    table) and, with figures, ``tradeoff.png``/``.pdf`` into ``out/<name>/<key>/`` atomically,
    with ``provenance.json``; ``out/<name>/latest`` points at the folder.

    >>> folder = fstdyn.write_tradeoff(rows, "case4", "results")          # doctest: +SKIP
    """
    case = Case.resolve(case)
    ds = [metrics.jsonable(r.to_dict()) for r in results]

    def write(tmp: Path) -> None:
        (tmp / "tradeoff.json").write_text(json.dumps(ds, indent=2))
        write_csv(report_design.tradeoff_rows(ds), tmp / "tradeoff.csv")
        (tmp / "tradeoff.md").write_text(report_design.tradeoff_markdown(ds) + "\n",
                                         encoding="utf-8")
        if figures and any(d["screening"]["best"] for d in ds):
            from fstdyn.runtime.report.design_figures import tradeoff_figure
            tradeoff_figure(ds, tmp / "tradeoff", _meta(case, ds[0]["asked"]))
    return _write_tagged(case, out, name, [d["asked"] for d in ds], write)
    out.sensitivity = _sensitivity(model, values, res.best.values)
    out.properties = properties(model, values, res.best.values)
    if verify:
        out.verification = _verify(case, res.best.values, log)
    return out
