"""`fstdyn ensemble CASE... --seeds N` and `fstdyn sweep SPEC.toml`: studies on Dask.

Both are argparse faces of the Python API (:mod:`fstdyn.studies`: ``ensemble``,
``sweep``): this module reads the arguments, calls the API, prints and returns the status.

ensemble: N irregularity seeds (seed0, seed0 + 1, ...) per case, the same seeds for every
case, into DIR/ensemble_<cases>/<key>/: runs/ (one JSON record per run, written as it finishes),
runs.csv (one row per run: case, seed, status, the run's key and configuration, metrics,
changes against the baseline of the same seed), timing.csv, summary.csv / .json / .md (mean,
std, 95 % interval per metric and case, seeds needed for a stated precision), provenance.json
and the figures ensemble_spectra, ensemble_changes.

sweep: a grid or Latin hypercube over isolator and run parameters (format: docs/user-guide.md, "Sweep files", and
:func:`fstdyn.runtime.study.sweep.read_sweep`) into DIR/sweep_<name>/<key>/: runs/, sweep.csv (one row
per run: inputs, key, configuration and metrics), points.csv (per point: means and 95 %
half-widths), timing.csv, sweep.json, provenance.json and the figure design_map.

Runs go to a LocalCluster of 2 worker processes by default (--workers K), to an existing
Dask cluster (--scheduler ADDRESS) or run in this process (--serial). Run again with the
same arguments to resume: finished runs are read from runs/, not simulated again.

Exit status: 0 every run ok; 1 some run failed or is still missing (recorded, the rest is
reported); 2 bad input (one line); 130 interrupted (finished runs kept).
"""
from __future__ import annotations

import sys
from pathlib import Path

from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.core import irregularity
from fstdyn.runtime.errors import EXIT_INTERRUPTED, InputError
from fstdyn.runtime.report.study_figures import SAFETY
from fstdyn.runtime.study import ensemble as study_ensemble
from fstdyn.runtime.study import execution as study_execution
from fstdyn.runtime.study import sweep as study_sweep


def _study_options(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=2, metavar="K",
                   help="worker processes of the local Dask cluster (default 2, one thread each)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on an existing Dask cluster (e.g. tcp://host:8786); its workers "
                        "must see the same artefact store (FSTDYN_GENERATED)")
    g.add_argument("--serial", action="store_true", help="run in this process, one by one")
    p.add_argument("--max-runs", type=int, default=None, dest="max_runs", metavar="K",
                   help="simulate at most K new runs now (the rest on the next call)")
    p.add_argument("--retry-failed", action="store_true", dest="retry_failed",
                   help="simulate again the runs recorded as failed")
    commands_options.add_output_flags(p, plots_help="tables only", quiet_help="no progress lines")


def register(sub) -> None:
    e = sub.add_parser(
        "ensemble", help="N irregularity seeds per case: statistics and confidence intervals",
        description="Simulate every case on N seeded irregularity samples (the same seeds for "
                    "every case) and report mean, standard deviation and 95 % confidence "
                    "intervals of every metric and of the changes against the baseline.")
    e.add_argument("cases", nargs="+", metavar="CASE",
                   help="case1..case5, another shipped group, or a TOML case file")
    e.add_argument("--seeds", type=int, required=True, metavar="N", help="seeds per case")
    e.add_argument("--seed0", type=int, default=None, metavar="S",
                   help=f"first seed (default {irregularity.DEFAULT_SEED})")
    e.add_argument("--baseline", default=None, metavar="CASE",
                   help="reference of the changes (default: case1 if given, else the first)")
    e.add_argument("--precision", type=float, default=0.5, metavar="dB",
                   help="wanted 95 %% half-width of dB metrics, for the seeds-needed estimate "
                        "(default 0.5 dB)")
    e.add_argument("--precision-force", type=float, default=5.0, metavar="%",
                   dest="precision_force", help="the same for force changes (default 5 %%)")
    commands_options.add_run_flags(e)
    _study_options(e)
    e.set_defaults(func=run_ensemble)
    s = sub.add_parser(
        "sweep", help="a grid or Latin hypercube over isolator and run parameters",
        description="Simulate the points of a sweep file (grid or Latin hypercube), each "
                    "optionally an ensemble, into one table and a design map.")
    s.add_argument("sweep_file", metavar="SPEC.toml", help="the sweep file (format: docs/user-guide.md)")
    commands_options.add_run_flags(s)
    _study_options(s)
    s.set_defaults(func=run_sweep)


# ------------------------------------------------------------------------------ helpers
def _api():
    """The Python API, imported when a study runs rather than whenever the `fstdyn` parser is
    built for any command."""
    from fstdyn import studies
    return studies


def _check_study_args(args) -> None:
    if args.scheduler is not None:
        study_execution.check_scheduler_address(args.scheduler)
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", args.workers, "an integer >= 1")
    if args.max_runs is not None and args.max_runs < 0:
        raise InputError("--max-runs", args.max_runs, "an integer >= 0")


def _execution(args) -> dict:
    """The API's execution keywords from the study options."""
    return {"workers": args.workers or 2, "serial": args.serial, "scheduler": args.scheduler,
            "max_runs": args.max_runs, "retry_failed": args.retry_failed,
            "plots": not args.no_plots, "progress": not args.quiet}


def _config(case: str, args):
    """A CASE argument with the command-line flags applied (validated; the flags named as
    typed)."""
    cfg, _ = case_files.to_config(case_files.apply_flags(case_files.resolve(case), args),
                                  progress=False)
    return cfg


def _interrupted(command: str, folder) -> int:
    """What Ctrl-C prints: one line (the finished runs counted on disk), and exit 130."""
    done = len(list((Path(folder) / "runs").glob("*.json")))
    print(f"fstdyn {command}: interrupted; {done} finished runs are kept in {folder}/runs/: "
          "run the same command again to resume", file=sys.stderr)
    return EXIT_INTERRUPTED


def _status(interrupted: bool, missing: int, failed: int, folder, lost: str | None = None) -> int:
    """0 every run ok; 1 some failed or missing (said why); 130 interrupted."""
    if interrupted:
        return EXIT_INTERRUPTED
    if lost:
        print(f"the connection to the Dask scheduler was lost ({lost}); {missing} runs not "
              "run: run the same command again to do them", file=sys.stderr)
    elif missing:
        print(f"\n{missing} runs not simulated yet: run the same command again to continue")
    if failed:
        print(f"{failed} runs failed; their errors are in {folder}/runs/ (status "
              "\"failed\", with the traceback)", file=sys.stderr)
    return 1 if (lost or missing or failed) else 0


def _written(folder, files: list, runs: int) -> str:
    return f"{folder}/: runs/ ({runs} run files), " + ", ".join(files)


# ------------------------------------------------------------------------------ ensemble
def run_ensemble(args) -> int:
    _check_study_args(args)
    if args.seeds < 1:
        raise InputError("--seeds", args.seeds, "an integer >= 1 (2 or more for intervals)")
    seed0 = case_files.seed("--seed0", args.seed0 if args.seed0 is not None
                            else irregularity.DEFAULT_SEED)
    for flag, v in (("--precision", args.precision), ("--precision-force", args.precision_force)):
        case_files.positive(flag, v)
    cases = [_config(c, args) for c in args.cases]
    baseline = None if args.baseline is None else _config(args.baseline, args)
    res = _api().ensemble(cases, seeds=args.seeds, seed0=seed0, baseline=baseline, out=args.out,
                          precision_dB=args.precision, precision_pct=args.precision_force,
                          **_execution(args))
    if res.interrupted:
        return _interrupted("ensemble", res.folder)
    print()
    print(study_ensemble.ensemble_text(res))
    print(f"\nensemble in {_written(res.folder, res.files, res.runs - res.missing)}")
    return _status(res.interrupted, res.missing, res.failed, res.folder, res.lost)


# ------------------------------------------------------------------------------ sweep
def sweep_text(sw: study_sweep.Sweep, result: dict, limit: int = 40) -> str:
    z = sw.plot["z"]
    names = list(sw.parameters)
    lines = [f"Sweep {sw.name}: {sw.method}, {len(sw.points)} points × {len(sw.seeds)} seed(s)"
             + (f", changes vs {sw.baseline.case}" if sw.baseline else "")
             + f"; {z} mean [95 % interval]"]
    for p in result["points"][:limit]:
        vals = ", ".join(f"{k} {p[k]:g}" for k in names)
        fmt = study_ensemble.fmt_number
        zs = fmt(p.get(z)) + (f" [{fmt(p.get(z + '_ci_low'))}, {fmt(p.get(z + '_ci_high'))}]"
                              if len(sw.seeds) > 1 else "")
        flag = "" if p["n_ok"] else f"  FAILED: {p['errors']}"
        if p["n_ok"]:
            unsafe = [lab for k, lim, lab in SAFETY if p.get(k, 0) > lim]
            flag = f"  max slab {study_ensemble.fmt_number(p['max_slab_slab_mm'])} mm" + \
                (f"  beyond {', '.join(unsafe)}" if unsafe else "")
        lines.append(f"  {p['point']:>4}  {vals}: {z} {zs}{flag}")
    if len(result["points"]) > limit:
        lines.append(f"  ... {len(result['points']) - limit} more points in points.csv")
    return "\n".join(lines)


def run_sweep(args) -> int:
    _check_study_args(args)
    sw = study_sweep.read_sweep(args.sweep_file, args)       # the run flags on top of the file
    result = _api().sweep(sw, out=args.out, **_execution(args))
    if result["interrupted"]:
        return _interrupted("sweep", result["folder"])
    print()
    print(sweep_text(sw, result))
    done = result["runs"] - result["missing"]
    print(f"\nsweep in {_written(result['folder'], result['files'], done)}")
    return _status(result["interrupted"], result["missing"], result["failed"], result["folder"],
                   result.get("lost"))
