"""The loaded track's linear dynamics from Python: :func:`modes` (natural frequencies, damping
ratios and mode shapes at one operating point), :func:`modes_vs_load` (the slab modes against
the static load, empty track included) and :func:`frf` (the frequency response, with the
insertion loss against the reference track).

The train stands on a smooth rail with its leading bogie over the observed slab (or where
`x_front_m` puts its first wheel); the model is linearised at that static equilibrium with the
generated exact Jacobian (docs/model.md, "Natural frequencies under load").
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from fstdyn.runtime.case import modal
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.case.config import RunError
from fstdyn.runtime.case.modal import LOAD_FACTORS, FrequencyResponse, ModalReport
from fstdyn.runtime.core.statics import StaticError
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.report import frf as report_frf
from fstdyn.runtime.report import modes as report_modes
from fstdyn.runtime.study.tables import spec_summary

from .cases import Case
from .running import comparison_key, write_keyed

__all__ = ["modes", "modes_vs_load", "write_modes", "frf", "write_frf", "check_load",
           "ModalReport", "FrequencyResponse", "LOAD_FACTORS"]


def check_load(load: float) -> float:
    """A load factor as a float, 0 (empty track) to 5 (x the nominal static wheel load), or
    InputError.

    >>> from fstdyn import dynamics
    >>> dynamics.check_load("1.5")
    1.5
    """
    try:
        v = float(load)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and 0 <= v <= 5):
        raise InputError("load factor", load, "a number from 0 (empty track) to 5 (x the "
                         "nominal static wheel load)")
    return v


def check_x_front(case: Case, x_front_m: float | None) -> float | None:
    """The first wheel's position (m) if the whole train then stands on the case's modelled
    rail, None for the default; else InputError.

    >>> dynamics.check_x_front(fstdyn.Case.table4("case4"), 120.0)
    120.0
    """
    if x_front_m is None:
        return None
    spec = case.config.spec
    lo, hi = spec.train_span(), spec.rail_length
    try:
        v = float(x_front_m)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and lo <= v <= hi):
        raise InputError("x_front_m", x_front_m,
                         f"{lo:.1f}-{hi:.1f} m (the first wheel's position along the rail: the "
                         f"whole train, {lo:.1f} m from first to last wheel, on the modelled "
                         f"{hi:.1f} m)")
    return v


def _analyse(model, case: Case, load: float, x_front_m: float | None) -> ModalReport:
    try:
        return modal.analyse(model, case.config, check_load(load), x_front_m)
    except StaticError as exc:
        raise RunError(f"{case.name}: {exc}") from None


def modes(case: Case | str, *, load_factor: float = 1.0, x_front_m: float | None = None,
          model=None) -> ModalReport:
    """The natural frequencies and damping ratios of a case's loaded coupled track.

    Parameters
    ----------
    case : Case or str
        A :class:`Case`, a shipped name (``"case4"``) or a TOML case file path.
    load_factor : float
        The static wheel load over the nominal P0 (-): 1 the car as given, 0 the empty track.
    x_front_m : float, optional
        The first wheel's position along the rail (m); default: the leading bogie centred on
        the observed slab.
    model : optional
        An already loaded model of the case's spec.

    Returns
    -------
    ModalReport
        ``fundamental`` (the mode with the observed slab's largest bounce share: Hz, %, shares),
        ``eq5_hz`` (the slab alone on its isolators at their operating stiffness), ``band_hz``
        (the band of slab modes), ``rows`` (the listed modes, user units in the keys).

    Examples
    --------
    >>> import fstdyn
    >>> r = fstdyn.modes(fstdyn.Case.table4("case1").reduced())        # doctest: +SKIP
    >>> round(r.fundamental["f [Hz]"], 1), round(r.eq5_hz, 2)          # doctest: +SKIP
    """
    case = Case.resolve(case)
    load_factor = check_load(load_factor)
    x_front_m = check_x_front(case, x_front_m)
    model = model or case_run.load_model(case.config.spec, None)[0]
    return _analyse(model, case, load_factor, x_front_m)


def modes_vs_load(cases: Iterable[Case | str], *, load_factors: Iterable[float] = LOAD_FACTORS,
                  x_front_m: float | None = None) -> dict[str, list[ModalReport]]:
    """:func:`modes` of each case at each load factor (default 0, 0.25, ... 1.5; 0 is the empty
    track), keyed by case name; cases on the same model spec share one loaded model.

    >>> s = fstdyn.modes_vs_load(["case1", "case4"])                    # doctest: +SKIP
    >>> [r.fundamental["f [Hz]"] for r in s["case4"]]                   # doctest: +SKIP
    """
    loads = [check_load(k) for k in load_factors]
    if not loads:
        raise InputError("load factors", "", "at least one load factor")
    out: dict[str, list[ModalReport]] = {}
    cases = [Case.resolve(c) for c in cases]
    x_fronts = [check_x_front(case, x_front_m) for case in cases]   # all before any work
    for case, x_front in zip(cases, x_fronts):
        model = case_run.load_model(case.config.spec, None)[0]
        out[case.name] = [_analyse(model, case, k, x_front) for k in loads]
    return out


def figure_meta(cases) -> dict:
    """The caption and file metadata of a modes or frf figure: the cases' configuration keys,
    seed (none: no irregularity enters) and model."""
    cases = list(cases)
    return {"key": ", ".join(f"{c.name} {c.key}" for c in cases),
            "model": spec_summary(cases[0].config.spec)}


def write_modes(reports: dict[str, ModalReport], sweeps: dict[str, list[ModalReport]],
                cases: Iterable[Case], out: str | Path, figures: bool = True) -> Path:
    """Write the modes (CSV per case), the load sweep (CSV, Markdown) and, with figures, the
    frequency-against-load figure (PNG, PDF) into ``out/modes_<names>/<key>/``, atomically,
    with ``provenance.json`` (version, commit, the cases' configurations, the operating points:
    load factor and first wheel's position, m) beside them; the key is a hash of the cases'
    keys and operating points, and ``out/modes_<names>/latest`` points at the folder.

    >>> folder = dynamics.write_modes(reports, sweeps, cases, "results")   # doctest: +SKIP
    """
    cases = list(cases)
    points = {n: {"load_factor": r.load_factor, "x_front_m": r.x_front_m}
              for n, r in reports.items()}
    key = comparison_key([c.key for c in cases] + [repr(sorted(points.items()))] + [repr(sorted(
        (n, [r.load_factor for r in rs], [r.x_front_m for r in rs]) for n, rs in sweeps.items()))])

    def write(tmp: Path) -> None:
        for name, r in reports.items():
            report_modes.write_csv(r.rows, tmp / f"modes_{name}.csv")
        every = [r for rs in sweeps.values() for r in rs]
        if every:
            report_modes.write_csv([r.summary_row() for r in every], tmp / "frequency_vs_load.csv")
            (tmp / "frequency_vs_load.md").write_text(report_modes.sweep_markdown(every),
                                                      encoding="utf-8")
            if figures:
                from fstdyn.runtime.report.modes_figures import frequency_vs_load
                frequency_vs_load(sweeps, tmp / "frequency_vs_load", figure_meta(cases))
    return write_keyed(out, "modes_" + "_".join(c.name for c in cases), key, write,
                       {c.name: c.config.to_dict() for c in cases}, operating_points=points,
                       load_factors=sorted({r.load_factor for rs in sweeps.values() for r in rs}))


def frf(case: Case | str, *, load_factor: float = 1.0, x_front_m: float | None = None,
        f_min_hz: float = 1.0, f_max_hz: float = 200.0, model=None) -> FrequencyResponse:
    """The frequency response of a case's loaded coupled track and of its reference track (the
    same rail and fasteners with the slabs held to the invert; both on a rigid invert).

    Inputs: ``"force"``, a harmonic force on the rail above the observed slab's mid-point (N);
    ``"roughness"``, a harmonic roughness under the wheel nearest that point (m), the car in the
    loop. Outputs: ``"rail"`` and ``"slab"`` displacement there (m), ``"contact"`` force of that
    wheel (N), the force into the invert ``"invert_observed"`` (the observed slab's isolators)
    and ``"invert_all"`` (all isolators) (N).

    Parameters
    ----------
    case, load_factor, x_front_m, model : as for :func:`modes`.
    f_min_hz, f_max_hz : float
        The 1/3-octave bands covering this range (Hz); default 1-200 Hz.

    Returns
    -------
    FrequencyResponse
        ``f_hz``, ``H`` and ``H_ref`` (frequency, output, input; SI), ``bands``, ``band_ms`` and
        ``band_ms_ref`` (per band the mean |H|^2), ``insertion_loss(output, input)`` (dB per band).

    Examples
    --------
    >>> r = fstdyn.frf(fstdyn.Case.table4("case1").reduced())           # doctest: +SKIP
    >>> r.insertion_loss("invert_all", "force")                          # doctest: +SKIP
    """
    case = Case.resolve(case)
    load_factor = check_load(load_factor)
    if not (0 < float(f_min_hz) <= float(f_max_hz) <= 1000):
        raise InputError("frequency range", f"{f_min_hz}-{f_max_hz} Hz",
                         "0 < f_min <= f_max <= 1000 Hz")
    x_front_m = check_x_front(case, x_front_m)
    model = model or case_run.load_model(case.config.spec, None)[0]
    try:
        return modal.frequency_response(model, case.config, load_factor, x_front_m,
                                        float(f_min_hz), float(f_max_hz))
    except StaticError as exc:
        raise RunError(f"{case.name}: {exc}") from None


def write_frf(r: FrequencyResponse, case: Case, out: str | Path, figures: bool = True) -> Path:
    """Write ``spectra.csv``, ``bands.csv``, ``summary.txt`` and, with figures, one figure per
    input (PNG, PDF) into ``out/frf_<case>/<key>/`` atomically, with ``provenance.json``;
    ``out/frf_<case>/latest`` points at the folder.

    >>> folder = dynamics.write_frf(r, case, "results")          # doctest: +SKIP
    """
    key = comparison_key([case.key, repr((r.load_factor, r.x_front_m, r.bands.n.tolist()))])

    def write(tmp: Path) -> None:
        report_frf.write_spectra(r, tmp / "spectra.csv")
        report_frf.write_bands(r, tmp / "bands.csv")
        (tmp / "summary.txt").write_text(report_frf.frf_text(r) + "\n", encoding="utf-8")
        if figures:
            from fstdyn.runtime.report.frf_figures import frf_figure
            for inp in r.inputs:
                frf_figure(r, inp, tmp / f"frf_{inp}", figure_meta([case]))
    return write_keyed(out, f"frf_{case.name}", key, write, {case.name: case.config.to_dict()},
                       load_factor=r.load_factor, x_front_m=r.x_front_m)
