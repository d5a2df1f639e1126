"""Running cases from Python: :func:`simulate` one case, :func:`compare` several on the same track
and irregularity, :func:`generate` a model ahead of time.
"""
from __future__ import annotations

import hashlib
import json
import pickle
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterable

from fstdyn.generated import atomic
from fstdyn.runtime.case import results as case_results
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.case.run import CaseLog
from fstdyn.runtime.core import metrics, processes
from fstdyn.runtime.errors import IncompleteRunWarning, InputError
from fstdyn.runtime.provenance import provenance
from fstdyn.runtime.report import case as case_report

from .cases import Case
from .results import Result

Log = Callable[[str], None]


def stderr_log(msg: str) -> None:
    """The default progress log: one line on stderr (one write: the lines of cases simulated
    side by side do not interleave)."""
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def saved(case: Case, out: str | Path, note: Log | None = None) -> Result | None:
    """The result of `case` saved under `out` by an earlier run with the same configuration
    key (``out/<case>/<key>/``), or None. A damaged one (a file that cannot be read, or of
    another key) is None too, and `note` (default: a line on stderr) is told why: it is then
    simulated again and replaced."""
    folder = case_results.tagged_folder(Path(out), case.name, case.key)
    atomic.clean_stale_temporaries(folder.parent)       # what killed runs left
    raw, problem = case_results.check_saved(folder, case.key)
    if problem is not None:
        (note or stderr_log)(f"note: {case.name}: the saved result in {folder} is damaged "
                             f"({problem}); simulating it again")
    if raw is None or not raw.complete:
        return None
    return Result(raw, folder)


def simulate(case: Case | str, *, method: str | None = None, out: str | Path | None = None,
             force: bool = False, progress: bool = False, log: Log | None = None,
             model=None) -> Result:
    """Simulate one case: static equilibrium of the loaded track, then the train's run.

    Parameters
    ----------
    case : Case or str
        A :class:`Case`, or a shipped name (``"case4"``) or TOML case file path.
    method : {"cvodes", "idas", "zhai"}, optional
        The integrator (default: the case's, Zhai's method unless changed).
    out : str or Path, optional
        Save the result under ``out/<case>/<key>/`` (``out/<case>/latest`` points at it) and
        reuse a result saved there with the same configuration key instead of simulating again.
    force : bool
        With `out`: simulate even if a saved result matches.
    progress : bool
        Show a progress bar of the integration on stderr.
    log : callable, optional
        Called with one line per stage (model, statics, integration, post-processing).
    model : fstdyn.runtime.core.model.Model, optional
        An already loaded model of the case's spec (saves the load when running many cases).

    Returns
    -------
    Result

    Examples
    --------
    >>> import fstdyn
    >>> r = fstdyn.simulate(fstdyn.Case.table4("case4").reduced())       # doctest: +SKIP
    >>> r.summary["wheel_load_reduction"]                                # doctest: +SKIP
    """
    case = Case.resolve(case)
    if method is not None:
        case = case.with_integrator(method=method)
    if out is not None and not force:
        found = saved(case, out)
        if found is not None:
            return found
    if out is not None:
        case_results.check_output(Path(out) / case.name, case_results.expected_case_bytes(
            case.config))
    cfg = replace(case.config, integrator=replace(case.config.integrator, progress=progress))
    raw = case_run.run_case(cfg, model=model, log=log)
    result = Result(raw)
    if out is not None:
        result.folder = case_results.save_tagged(raw, Path(out))
    _warn_incomplete(result)
    return result


def _warn_incomplete(result: Result) -> None:
    """IncompleteRunWarning if the result does not cover its analysis window."""
    if not result.complete:
        warnings.warn(f"{result.name}: the run did not complete "
                      f"({result.failure or 'window cut short'}); result.complete is False and "
                      "its safety checks are not passed", IncompleteRunWarning, stacklevel=3)


def compare(cases: Iterable[Case | str], *, baseline: Case | str | None = None,
            out: str | Path | None = None, force: bool = False, figures: bool = True,
            progress: bool = False, log: Log | None = None,
            on_result: Callable[[Result, bool], None] | None = None) -> dict:
    """Simulate (or reuse) several cases on the same model, run and irregularity, and compare
    them with a baseline: maxima, wheel-load reduction, resonance band, band-level changes
    ΔVAL (dB) and supporting-force changes (%) at 8, 10 and 12.5 Hz, safety checks, each beside
    the paper's number where it gives one.

    Parameters
    ----------
    cases : iterable of Case or str
        At least two distinct cases (names, TOML paths or :class:`Case` objects).
    baseline : Case or str, optional
        The reference (default: case1 if compared, else the first case).
    out : str or Path, optional
        Save each case under ``out/<case>/<key>/`` and the comparison (text, CSV, Markdown,
        JSON and, with `figures`, the figures) under ``out/compare_<names>/<key>/``.
    force, progress, log : as for :func:`simulate`.
    on_result : callable, optional
        Called with (result, reused) as each case is obtained.

    Returns
    -------
    dict
        The comparison (``rows``: the table's rows, the safety checks last; ``band_changes``,
        ``cases``, ``baseline``, ...), with ``results`` (name → :class:`Result`, each with its
        :attr:`Result.safety`) and ``folder`` (where it was written, or None).

    Examples
    --------
    >>> c = fstdyn.compare([fstdyn.Case.table4(n).reduced() for n in ("case1", "case4")])  # doctest: +SKIP
    >>> {n: all(k["ok"] for k in r.safety) for n, r in c["results"].items()}      # doctest: +SKIP
    """
    chosen = [Case.resolve(c) for c in cases]
    base = Case.resolve(baseline) if baseline is not None else None
    if base is not None:
        if base.name not in [c.name for c in chosen]:
            chosen.insert(0, base)
    by_name: dict[str, Case] = {}
    for c in chosen:
        if c.name in by_name:
            if by_name[c.name].key != c.key:
                raise InputError("CASE", c.name, f"cases with distinct names: {c.name!r} is "
                                 "already among the compared cases with another configuration")
            continue
        by_name[c.name] = c
    if len(by_name) < 2:
        raise InputError("CASE", " ".join(by_name), "at least two distinct cases to compare")
    ref_name = (base.name if base is not None
                else "case1" if "case1" in by_name else next(iter(by_name)))
    check_comparable(by_name, ref_name)
    order = [ref_name] + [n for n in by_name if n != ref_name]
    if out is not None:
        for name in order:
            case_results.check_output(Path(out) / name, case_results.expected_case_bytes(
                by_name[name].config) * len(order))
        case_results.check_output(Path(out) / ("compare_" + "_".join(order)),
                                  case_results.FIGURE_BYTES * 4)
    results: dict[str, Result] = {}
    found = {n: saved(by_name[n], out) if out is not None and not force else None for n in order}
    todo = [n for n in order if found[n] is None]
    if todo:
        model, _ = case_run.load_model(by_name[todo[0]].config.spec, log)
        workers = side_by_side(len(todo), log)
        if log:
            for name in todo:
                log(f"{name}: simulating ({by_name[name].isolator_text()})"
                    + (f", {workers} cases side by side" if workers > 1 else ""))
        if workers > 1:
            found.update(_simulate_side_by_side({n: by_name[n] for n in todo}, out, log, workers))
        else:
            with warnings.catch_warnings():          # said once for every case, below
                warnings.simplefilter("ignore", IncompleteRunWarning)
                for name in todo:
                    found[name] = simulate(by_name[name], out=out, force=True, model=model,
                                           log=CaseLog(name, log) if log else None,
                                           progress=progress)
    for name in order:
        results[name] = found[name]
        _warn_incomplete(found[name])
        if on_result is not None:
            on_result(found[name], name not in todo)
    comp = case_report.comparison({n: r.raw for n, r in results.items()}, ref_name)
    comp["results"] = results
    comp["folder"] = None
    if out is not None:
        key = comparison_key(results[n].key for n in order)
        folder = case_results.tagged_folder(Path(out), "compare_" + "_".join(order), key)
        written = {k: v for k, v in comp.items() if k not in ("results", "folder")}
        written["provenance"] = provenance({"baseline": ref_name, "cases": {
            n: {"key": results[n].key, "folder": str(results[n].folder or "")} for n in order}})
        t0 = time.perf_counter()
        paths = case_report.write_comparison(written, folder)
        if figures:
            paths += case_report.case_figures({n: r.raw for n, r in results.items()}, folder,
                                              ref_name, comp["band_changes"])
        case_results.point_latest(folder)
        comp["folder"], comp["paths"] = folder, paths
        comp["write_s"] = time.perf_counter() - t0
    return comp


def side_by_side(n_cases: int, log: Log | None = None) -> int:
    """How many cases `compare` simulates at once: one per core this process may use, when
    processes can be forked (they then share the loaded model) and `log` can be handed to
    them; 1 otherwise."""
    if n_cases < 2 or not processes.can_fork():
        return 1
    try:
        pickle.dumps(log)
    except Exception:                   # e.g. a lambda: its lines could not come back
        return 1
    return min(n_cases, processes.usable_cores())


def _simulate_forked(case: Case, out, log) -> Result:
    """One case in a forked worker, on the model its parent loaded (no progress bar: the
    cases' bars would overwrite each other)."""
    return simulate(case, out=out, force=True, log=log)


def _simulate_side_by_side(cases: dict[str, Case], out, log, workers: int) -> dict[str, Result]:
    """Simulate the cases in `workers` forked processes; each inherits the loaded model, so
    none loads it again."""
    jobs = [(_simulate_forked, (c, out, CaseLog(n, log) if log else None), {})
            for n, c in cases.items()]
    return dict(zip(cases, processes.forked_map(jobs, workers)))


def comparison_key(keys: Iterable[str]) -> str:
    """The key of a comparison: a hash of its cases' keys, in order."""
    return hashlib.sha256(json.dumps(list(keys)).encode()).hexdigest()[:16]


def write_keyed(out: str | Path, name: str, key: str, write, configurations: dict,
                **asked) -> Path:
    """Fill ``out/<name>/<key>/`` atomically: write(tmp) writes the result files into the
    temporary folder, then ``provenance.json`` records version, commit, dependency versions,
    the `configurations` (name -> CaseConfig.to_dict()), the key and what else was `asked`;
    ``out/<name>/latest`` points at the folder.

    >>> write_keyed("results", "frf_case4", key, write, {"case4": cfg.to_dict()})  # doctest: +SKIP
    """
    folder = case_results.tagged_folder(Path(out), name, key)

    def fill(tmp: Path) -> None:
        write(tmp)
        record = provenance(configurations)
        record.update(key=key, **asked)
        (tmp / "provenance.json").write_text(json.dumps(metrics.jsonable(record), indent=2))
    case_results.write_folder(folder, fill)
    case_results.point_latest(folder)
    return folder


def check_comparable(cases: dict[str, Case], baseline: str) -> None:
    """Compared cases share the model spec, the run and the irregularity sample (InputError)."""
    ref = cases[baseline].config
    for name, case in cases.items():
        cfg = case.config
        for what, a, b in (("irregularity", cfg.irregularity_dict(), ref.irregularity_dict()),
                           ("model spec", cfg.spec.structural(), ref.spec.structural()),
                           ("run (speed, duration)", (cfg.run.speed, cfg.run.duration),
                            (ref.run.speed, ref.run.duration))):
            if a != b:
                raise InputError("CASE", name, f"the same {what} as the baseline {baseline!r}: "
                                 "compared cases run on the same model and irregularity sample "
                                 "(set it on the command line, e.g. --seed, --spec, --duration)")


def generate(case: Case | str | None = None, *, log: Log | None = None):
    """Generate (or find) the model a case runs on — the default model without an argument — so
    that later runs start at once; returns the loaded model.

    >>> m = fstdyn.generate(fstdyn.Case.table4("case1").reduced())      # doctest: +SKIP
    >>> m.n_x                                                            # doctest: +SKIP
    """
    spec = (Case.resolve(case).config.spec if case is not None
            else Case.table4("case1").config.spec)
    t0 = time.perf_counter()
    model, _ = case_run.load_model(spec, log)
    if log:
        log(f"model ready in {time.perf_counter() - t0:.1f} s")
    return model
