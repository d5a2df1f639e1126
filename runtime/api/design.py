"""Isolator design for the force into the tunnel invert: frequency-domain screening from
several starts (optimize/screening.py), then the best design simulated in the time domain on
the full default model, its sensitivity to the isolator damping and its robustness to a static
load off the design value (docs/user-guide.md, "fstdyn design").
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fstdyn.runtime.case.run import parameter_values
from fstdyn.runtime.core import frf, linear, metrics
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.core.model import Model
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize.design import default_design, fmt_design
from fstdyn.runtime.optimize.frequency import DESIGN, TransmittedForce
from fstdyn.runtime.optimize.screening import Screening, screen

from .cases import Case
from .running import simulate

__all__ = ["design", "DesignResult"]

#: isolator damping factors and static load factors of the robustness check
DAMPING_FACTORS = (0.5, 2.0)
LOAD_FACTORS = (0.8, 1.2)
#: points per band and per resonance of the screening's frequency grid (fstdyn frf's)
SCREEN_GRID = (60, 41)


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

    @property
    def best(self):
        return self.screening.best

    def to_dict(self) -> dict:
        return {"kind": self.kind, "limit_mm": self.limit_mm,
                "static_limit_mm": self.static_limit_mm,
                "screening": self.screening.to_dict(), "sensitivity": self.sensitivity,
                "properties": self.properties,
                "verification": self.verification}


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


def _verify(case: Case, best: dict, log) -> dict:
    """The best design simulated on the full default model: maxima and band forces."""
    c = case.with_isolator(Kv_kN_per_mm=best["Kv"] / KN_PER_MM, alpha=best["alpha"],
                           L_mm=best["L"] / MM, l_hat=best["l_hat"], name="design_optimum")
    s = simulate(c, log=log).summary
    return {"design": fmt_design(best),
            "max_slab_mm": s["max_slab_slab_mm"], "max_rail_mm": s["max_rail_slab_mm"],
            "wheel_load_reduction": s["wheel_load_reduction"],
            "safe": all(r["ok"] for r in s["safety"]),
            "bands_hz": s["bands"]["nominal_hz"],
            "isolator_force_band_N": s["isolator_force_band_N"],
            "slab_support_force_band_N": s["slab_support_force_band_N"]}


def design(case: Case | str = "case4", *, limit_mm: float = 3.0, qzs: bool = True,
           n_starts: int = 5, screen_on: str = "reduced", verify: bool = True,
           static_limit_mm: float | None = None, max_iter: int = 60, log=None) -> DesignResult:
    """The isolator that lets the least force into the invert (1/3-octave bands 5-80 Hz, per
    newton on the rail, the train standing over the observed slab) with a static deflection
    <= limit_mm (mm), from n_starts starts.

    qzs: free Kv, alpha and l_hat (alpha = 0, the steel spring, in the space); False: the
    steel spring, Kv alone. screen_on: "reduced" (one car over 13 slabs, seconds per
    evaluation) or "case" (the case's own model). verify: simulate the best design on the
    case's model (the full default model for a shipped case) in the time domain.
    static_limit_mm: the screening's limit on the static deflection (default limit_mm); the
    running train adds a dynamic part, so a design at the static limit exceeds it in the time
    domain: give the limit scaled by (limit / simulated maximum) to leave room for it.

    >>> r = fstdyn.design("case4", limit_mm=3.0)                        # doctest: +SKIP
    >>> r.best.end, r.verification["max_slab_mm"]                       # doctest: +SKIP
    """
    case = Case.table4(case) if isinstance(case, str) else case
    if not (isinstance(limit_mm, (int, float)) and 0 < limit_mm < 50):
        raise InputError("limit_mm", limit_mm, "a deflection limit in mm, 0 < limit < 50")
    if screen_on not in ("reduced", "case"):
        raise InputError("screen_on", screen_on, "\"reduced\" or \"case\"")
    sc = case.reduced() if screen_on == "reduced" else case
    model = Model.load(sc.config.spec)
    values = parameter_values(sc.config)
    obj = TransmittedForce(model, values, grid=SCREEN_GRID)
    dsn = default_design(case.name if case.name.startswith("case") else "case4",
                         ("Kv", "alpha", "l_hat") if qzs else ("Kv",))
    if not qzs:
        dsn.fixed["alpha"] = 0.0
    static = limit_mm if static_limit_mm is None else static_limit_mm
    res = screen(obj, dsn, limit=static * MM, n_starts=n_starts, max_iter=max_iter, log=log)
    out = DesignResult(kind="QZS" if qzs else "steel spring", limit_mm=float(limit_mm),
                       static_limit_mm=float(static), screening=res)
    if res.best is None:
        return out
    out.sensitivity = _sensitivity(model, values, res.best.values)
    out.properties = properties(model, values, res.best.values)
    if verify:
        out.verification = _verify(case, res.best.values, log)
    return out
