"""Studies and design optimisation from Python: :func:`ensemble`, :func:`sweep`,
:func:`optimize` (and :func:`gradient_check`).

Each function simulates or optimises, writes its files into a folder below `out` and returns
the result; the commands `fstdyn ensemble`, `fstdyn sweep` and `fstdyn optimize` are these
functions behind argparse. Every file written records its provenance: the fstdyn version, the
git commit, the Python, CasADi, SymPy and NumPy versions, the time and the full configuration
(model spec, run, integrator, isolator, irregularity), in SI.

Studies run on a local Dask cluster of `workers` processes by default, on an existing cluster
(`scheduler`) or in this process (`serial=True`); each finished run is written at once to
``<folder>/runs/``, so that calling again with the same arguments resumes a study.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

from .cases import Case
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import results as case_results
from fstdyn.runtime.case.config import CaseConfig
from fstdyn.runtime.case.run import log_stderr
from fstdyn.runtime.core import integrate, irregularity
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize import design as optimize_design
from fstdyn.runtime.optimize import dynamic as optimize_dynamic
from fstdyn.runtime.optimize import files as optimize_files
from fstdyn.runtime.optimize import results as optimize_results
from fstdyn.runtime.optimize import static as optimize_static
from fstdyn.runtime.optimize.dynamic import DynamicResult
from fstdyn.runtime.optimize.static import StaticResult
from fstdyn.runtime.report import optimize as report_optimize
from fstdyn.runtime.study import ensemble as study_ensemble
from fstdyn.runtime.study import execution as study_execution
from fstdyn.runtime.study import sweep as study_sweep
from fstdyn.runtime.study.ensemble import EnsembleResult
from fstdyn.runtime.study.sweep import Sweep

__all__ = ["ensemble", "sweep", "optimize", "gradient_check", "EnsembleResult"]


# ------------------------------------------------------------------------------ helpers
def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _config(case) -> CaseConfig:
    """A validated configuration from a Case, a case name, a TOML case file or a CaseConfig."""
    if isinstance(case, CaseConfig):
        return case
    return Case.resolve(case).config


def _integer(name: str, value, least: int, what: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise InputError(name, value, f"an integer >= {least}{what}")
    return int(value)


def _backend(workers, serial: bool, scheduler: str | None, max_runs):
    """The execution backend, after checking the execution options."""
    _integer("workers", workers, 1)
    if max_runs is not None:
        _integer("max_runs", max_runs, 0)
    return study_execution.backend_for(bool(serial), scheduler, workers)


# ------------------------------------------------------------------------------ ensemble
def ensemble(cases, seeds: int = 12, seed0: int = irregularity.DEFAULT_SEED, baseline=None,
             out: str | Path = "results", workers: int = 2, serial: bool = False,
             scheduler: str | None = None, max_runs: int | None = None,
             retry_failed: bool = False, precision_dB: float | None = None,
             precision_pct: float | None = None, plots: bool = True,
             progress: bool = True) -> EnsembleResult:
    """Simulate every case on `seeds` seeded irregularity samples and form the statistics.

    Every case runs on the same seeds (seed0, seed0 + 1, ...); the changes against the
    baseline (ΔVAL in dB, supporting-force changes in %) are formed seed by seed, and each
    metric gets its mean, standard deviation and 95 % confidence interval (Student t).

    Parameters
    ----------
    cases : Case, str or path, or a list of them
        The cases: `Case` objects, shipped group names (``'case1'`` ... ``'case5'``,
        ``'T1-4'``, ...) or TOML case files (also a `CaseConfig`, as `Case.config`). They
        must share the model spec, the run (speed, duration) and the irregularity settings
        (class, wavelengths, k), and be FRA class samples (a measured profile has no seeds).
    seeds : int
        Seeds per case, >= 1 (2 or more for intervals).
    seed0 : int
        The first seed, >= 0.
    baseline : Case, str or path, optional
        The reference of the changes (added to the cases if not among them); default case1
        if given, else the first case.
    out : str or Path
        Results folder; the ensemble goes to ``out/ensemble_<baseline>_<case>...``.
    workers : int
        Processes of the local Dask cluster (one thread each), >= 1.
    serial : bool
        Run in this process, one run after the other (no Dask).
    scheduler : str, optional
        Address of an existing Dask cluster (e.g. ``'tcp://host:8786'``); its workers must
        see the same artefact store (FSTDYN_GENERATED).
    max_runs : int, optional
        Simulate at most this many new runs now (the rest on the next call).
    retry_failed : bool
        Simulate again the runs recorded as failed (they are kept otherwise: a design that
        snaps through fails again).
    precision_dB : float, optional
        Wanted 95 % half-width of the dB metrics for the seeds-needed estimate, dB
        (default 0.5 dB).
    precision_pct : float, optional
        The same for the force changes, % (default 5 %).
    plots : bool
        Draw the figures ensemble_spectra and ensemble_changes (PNG, PDF).
    progress : bool
        A progress line per finished run on stderr.

    Returns
    -------
    EnsembleResult
        rows (one per run, as in runs.csv), stats (case -> metric -> mean, std, ci_low,
        ci_high, half_width, n), bands, precision, timing; folder and files (what was
        written: runs/, runs.csv, timing.csv, summary.csv / .json / .md, provenance.json and
        the figures); failed, missing and interrupted runs (`complete` is False then).

    Examples
    --------
    >>> import fstdyn
    >>> from fstdyn.studies import ensemble
    >>> cases = [fstdyn.Case.table4(c).reduced() for c in ("case1", "case4")]
    >>> res = ensemble(cases, seeds=2, serial=True, out="results")     # doctest: +SKIP
    >>> res.stats["case4"]["dVAL_peak_dB"]["mean"]                     # doctest: +SKIP
    """
    seeds = _integer("seeds", seeds, 1, " (2 or more for intervals)")
    seed0 = case_files.seed("seed0", seed0)
    precision_dB = case_files.positive("precision_dB", 0.5 if precision_dB is None
                                       else precision_dB, unit="dB")
    precision_pct = case_files.positive("precision_pct", 5.0 if precision_pct is None
                                        else precision_pct, unit="%")
    backend = _backend(workers, serial, scheduler, max_runs)
    if isinstance(cases, (str, Path, Case, CaseConfig)):
        cases = [cases]
    configs, base = study_ensemble.ensemble_configs(
        [_config(c) for c in cases], None if baseline is None else _config(baseline))
    seed_list = study_ensemble.seed_list(seeds, seed0)
    folder = study_folder(out, "ensemble_" + "_".join(configs),
                          {"cases": {n: c.key() for n, c in configs.items()}, "baseline": base,
                           "seeds": seed_list})
    check_study_output(folder, len(configs) * len(seed_list))
    res = study_ensemble.run_ensemble(
        configs, base, seed_list, folder, backend,
        max_runs=max_runs, retry_failed=retry_failed, precision_db=precision_dB,
        precision_pct=precision_pct, others=folder.parent, log=log_stderr if progress else None)
    mark_latest(folder)
    if plots and res.runs > res.missing:
        from fstdyn.runtime.report import study_figures     # matplotlib only when drawing
        paths = _drawn(lambda: study_figures.ensemble_figures(res, folder))
        if paths is None:
            res.interrupted = True
        else:
            res.files += [p.name for p in paths]
    return res


def _drawn(draw) -> list[Path] | None:
    """The files draw() wrote, or None when Ctrl-C came while it drew (the runs and tables
    are on disk then: a re-run draws them)."""
    try:
        return list(draw() or [])
    except KeyboardInterrupt:
        return None


def study_folder(out: str | Path, name: str, identity) -> Path:
    """Where a study or optimisation is written: ``out/<name>/<key>/``, the key a hash of
    what defines it (JSON-ready `identity`), so another configuration never replaces it;
    ``out/<name>/latest`` links to the last one (made by :func:`mark_latest`)."""
    key = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return case_results.tagged_folder(Path(out), name, key)


#: What one run's record in runs/ and its rows in the tables take on disk, at most (B), and the
#: figures and summaries of a study or an optimisation.
RUN_RECORD_BYTES = 100_000
STUDY_FILES_BYTES = 20_000_000


def check_study_output(folder: Path, runs: int = 0) -> None:
    """OutputError before a study or an optimisation starts if `folder` cannot take its files
    (see fstdyn.runtime.case.results.check_output)."""
    case_results.check_output(folder, runs * RUN_RECORD_BYTES + STUDY_FILES_BYTES)


def mark_latest(folder: Path) -> None:
    """Point ``<folder>/../latest`` at a study folder once something is written there."""
    if folder.is_dir():
        case_results.point_latest(folder)


# ------------------------------------------------------------------------------ sweep
def sweep(path: str | Path | Sweep, out: str | Path = "results", workers: int = 2,
          serial: bool = False, scheduler: str | None = None, max_runs: int | None = None,
          retry_failed: bool = False, plots: bool = True, progress: bool = True) -> dict:
    """Simulate the points of a sweep file (a grid or a Latin hypercube over isolator, run and
    track parameters, each point optionally an ensemble) into one table and a design map.

    Parameters
    ----------
    path : str, Path or Sweep
        The sweep file (format: docs/user-guide.md, "Sweep files"), or a sweep already read with
        :func:`fstdyn.runtime.study.sweep.read_sweep` (which can apply command-line
        overrides).
    out : str or Path
        Results folder; the sweep goes to ``out/sweep_<name>/<key>/`` (see :func:`study_folder`).
    workers, serial, scheduler, max_runs, retry_failed, progress
        As for :func:`ensemble`.
    plots : bool
        Draw the design map (PNG, PDF), when some point has a successful run.

    Returns
    -------
    dict
        rows and columns (sweep.csv: one row per run, inputs in user units, configuration,
        metrics), points and point_columns (points.csv: per point means and 95 % half-widths),
        timing (s), sweep (the Sweep), folder, files (names written: sweep.csv, points.csv,
        timing.csv, sweep.json, provenance.json, figures), runs, failed, missing, interrupted.

    Examples
    --------
    >>> from fstdyn.studies import sweep
    >>> res = sweep("kv-alpha.toml", serial=True)                      # doctest: +SKIP
    >>> [(p["Kv_kN_per_mm"], p["dVAL_peak_dB"]) for p in res["points"]]  # doctest: +SKIP
    """
    backend = _backend(workers, serial, scheduler, max_runs)
    sw = path if isinstance(path, Sweep) else study_sweep.read_sweep(path)
    points, bases = study_sweep.sweep_tasks(sw)
    folder = study_folder(out, f"sweep_{sw.name}",
                          {"points": [t.key for t in points], "baselines": [t.key for t in bases],
                           "plot": sw.plot})
    check_study_output(folder, len(points) + len(bases))
    result = study_sweep.run_sweep(sw, folder, backend, max_runs=max_runs,
                                   retry_failed=retry_failed, others=folder.parent,
                                   log=log_stderr if progress else None)
    mark_latest(folder)
    if plots and any(p["n_ok"] for p in result["points"]):
        from fstdyn.runtime.report import study_figures     # matplotlib only when drawing
        paths = _drawn(lambda: study_figures.design_map(
            result, sw.plot, sw.baseline.case if sw.baseline else None, folder))
        if paths is None:
            result["interrupted"] = True
        else:
            result["files"] += [p.name for p in paths]
    return result


# ------------------------------------------------------------------------------ optimisation
def _load(path: str | Path, max_iter: int | None):
    """(kind, name, problem, extras) of a spec file, its notes on stderr, max_iter applied."""
    kind, name, prob, extras = optimize_files.load(str(path))
    for note in extras.get("notes", []):
        _err(f"note: {note}")
    if max_iter is not None:
        prob.max_iter = _integer("max_iter", max_iter, 1)
    return kind, name, prob, extras


def optimize(path: str | Path, out: str | Path = "results", plots: bool = True,
             progress: bool = True, *, max_iter: int | None = None,
             full_check: bool = True) -> StaticResult | DynamicResult:
    """Optimise the isolator design of an optimisation spec file with Ipopt.

    kind = "static": the least stiffness K(x_op) (kN/mm) at the loaded operating point under
    the bearing-capacity and snap-through constraints, re-evaluated on a dense grid and
    compared with Table 4's cases. kind = "dynamic": the slab vibration level (dB) in the
    8-12.5 Hz bands of the coupled simulation under the slab and rail displacement (mm) and
    wheel-load reduction limits, with exact sensitivities; the optimum is re-simulated with
    the full default model unless `full_check` is False or the file's [check] says so.

    Parameters
    ----------
    path : str or Path
        The optimisation spec (TOML; format: docs/user-guide.md, "Optimisation files").
    out : str or Path
        Results folder; the optimisation goes to ``out/<name>/<key>/`` (name: the file's ``name``,
        else its stem).
    plots : bool
        Draw the stiffness (and for dynamic, history and spectra) figures, PNG and PDF.
    progress : bool
        One line per Ipopt iteration on stderr. Notes and the stages (design load,
        full-model check) are printed on stderr either way.
    max_iter : int, optional
        Ipopt iteration limit (overrides the file's [solver] max_iter).
    full_check : bool
        Dynamic: re-simulate the optimum and the compared cases with the full default model.

    Returns
    -------
    StaticResult or DynamicResult
        The optimum (SI values and user units), the Ipopt record and history; `ok` says
        whether it converged to a feasible (and, re-simulated, safe) design; folder and files
        name what was written: result.json (with provenance), report.txt, the figures.

    Examples
    --------
    >>> from fstdyn.studies import optimize
    >>> res = optimize("runtime/data/optimize_static.toml", plots=False)  # doctest: +SKIP
    >>> res.optimum.values_user                                           # doctest: +SKIP
    >>> dyn = optimize("runtime/data/optimize_dynamic_tiny.toml", plots=False)  # doctest: +SKIP
    >>> dyn.optimum["values_user"]        # a dynamic result's optimum is a dict  # doctest: +SKIP
    """
    kind, name, prob, extras = _load(path, max_iter)
    if not full_check:                       # the check's switch is part of the result's key
        extras = {**extras, "full_model": False}
    iterations = _err if progress else None
    config = optimize_results.configuration(kind, name, prob, extras)
    folder = study_folder(out, f"optimize_{name}",      # never a case's folder
                          {k: v for k, v in config.items() if k != "file"})
    check_study_output(folder)
    if kind == "static":
        res = optimize_static.solve_static(prob, progress=iterations, log=_err)
        text = report_optimize.static_report(res)
    else:
        ev = optimize_dynamic.DynamicEvaluator(prob, log=_err)
        check = optimize_dynamic.FullModelCheck(
            prob, extras["cases"], log=_err,
            integrator=integrate.Options(method=extras["method"], progress=False)) \
            if extras.get("full_model", True) else None
        with check or contextlib.nullcontext():
            res = optimize_dynamic.solve_dynamic(prob, progress=iterations, log=_err, evaluator=ev)
            if check is not None:
                check.finish(res)
        text = report_optimize.dynamic_report(res)
    paths = optimize_results.write_result(folder, res, config, text)
    if plots:
        paths += _optimum_figures(kind, name, prob, res, folder)
    res.folder, res.files = folder, [p.name for p in paths]
    mark_latest(folder)
    return res


def _optimum_figures(kind: str, name: str, prob, res, folder: Path) -> list[Path]:
    """The stiffness law of the optimum beside Table 4 cases 1 and 4; for a dynamic optimum
    also the Ipopt history and, after a full-model check, the spectra."""
    from fstdyn.runtime.report import optimize_figures     # matplotlib only when drawing
    ref = {c: optimize_design.group_values(c) for c in ("case1", "case4")}
    if kind == "static":
        marks = {"optimum": res.optimum.x_op}
        for e in res.comparison:
            if e.name in ref:
                marks[e.name] = e.x_op
        return optimize_figures.stiffness_figure(
            {"optimum": res.optimum.values, **ref}, prob.limit, folder / "stiffness",
            x_op=marks, F_op=res.F_op, F_req=prob.F_req, K_min=prob.K_min,
            title=f"Static design optimum beside Table 4 cases 1 and 4 ({name})")
    paths = optimize_figures.stiffness_figure({"optimum": res.optimum["values"], **ref},
                                              prob.guard_limit, folder / "stiffness",
                                              title=f"Dynamic design optimum ({name})")
    paths += optimize_figures.history_figure(res.history, folder / "history", prob)
    if res.full_model:
        paths += optimize_figures.spectra_figure(res.full_model["runs"], folder / "spectra",
                                                 bands=prob.bands)
    return paths


def gradient_check(path: str | Path, out: str | Path = "results") -> dict:
    """Compare the dynamic optimisation's sensitivities with central finite differences of
    whole simulations at the start design (tolerances tightened to rtol <= 1e-10,
    atol <= 1e-13 m: a difference quotient needs noise << h), into
    ``out/<name>/gradient_check.json``.

    Returns
    -------
    dict
        h (step in the scaled variables), names, functions, sensitivity, relative_error,
        max_relative_error; rtol, atol (m) used; folder and files.

    Examples
    --------
    >>> from fstdyn.studies import gradient_check
    >>> gradient_check("runtime/data/optimize_dynamic_tiny.toml")["max_relative_error"]  # doctest: +SKIP
    """
    kind, name, prob, extras = _load(path, None)
    check_study_output(study_folder(out, f"optimize_{name}_gradient_check", {}))
    if kind != "dynamic":
        raise InputError("kind", kind, "\"dynamic\" for a sensitivity check (a static "
                         "optimisation simulates nothing)", f"file {str(path)!r}")
    prob = replace(prob, rtol=min(prob.rtol, 1e-10), atol=min(prob.atol, 1e-13))
    ev = optimize_dynamic.DynamicEvaluator(prob, log=_err)
    chk = optimize_dynamic.sensitivity_check(ev)
    config = optimize_results.configuration(kind, name, prob, extras)
    folder = study_folder(out, f"optimize_{name}_gradient_check",
                          {k: v for k, v in config.items() if k != "file"})
    written = optimize_results.write_gradient_check(folder, chk, config)
    mark_latest(folder)
    return {**chk, "rtol": prob.rtol, "atol": prob.atol, "folder": folder,
            "files": [written.name]}
