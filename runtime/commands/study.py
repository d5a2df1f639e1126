"""`fstdyn ensemble CASE... --seeds N` and `fstdyn sweep SPEC.toml`: studies on Dask.

ensemble: N irregularity seeds (seed0, seed0 + 1, ...) per case, the same seeds for every
case, into DIR/ensemble_<cases>/: runs/ (one JSON record per run, written as it finishes),
runs.csv (one row per run: case, seed, status, metrics, changes against the baseline of the
same seed), timing.csv, summary.csv / .json / .md (mean, std, 95 % interval per metric and
case, seeds needed for a stated precision) and the figures ensemble_spectra, ensemble_changes.

sweep: a grid or Latin hypercube over isolator and run parameters (format: the README and
:func:`fstdyn.runtime.study.sweep.read_sweep`) into DIR/sweep_<name>/: runs/, sweep.csv (one row
per run: inputs and metrics), points.csv (per point: means and 95 % half-widths),
timing.csv, sweep.json and the figure design_map.

Runs go to a LocalCluster of 2 worker processes by default (--workers K), to an existing
Dask cluster (--scheduler ADDRESS) or run in this process (--serial). Run again with the
same arguments to resume: finished runs are read from runs/, not simulated again.

Exit status: 0 every run ok; 1 some run failed or is still missing (recorded, the rest is
reported); 2 bad input (one line); 130 interrupted (finished runs kept).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.core import irregularity, metrics
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.report import study_figures as plots_study
from fstdyn.runtime.study import ensemble as study_ensemble
from fstdyn.runtime.study import execution as study_execution
from fstdyn.runtime.study import sweep as study_sweep
from fstdyn.runtime.study import tables as study_tables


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
    p.add_argument("--out", default="results", metavar="DIR", help="results folder")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def register(sub) -> None:
    e = sub.add_parser(
        "ensemble", help="N irregularity seeds per case: statistics and confidence intervals",
        description="Simulate every case on N seeded irregularity samples (the same seeds for "
                    "every case) and report mean, standard deviation and 95 %% confidence "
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
def _log(args):
    return None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))


def _check_study_args(args) -> None:
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", args.workers, "an integer >= 1")
    if args.max_runs is not None and args.max_runs < 0:
        raise InputError("--max-runs", args.max_runs, "an integer >= 0")


def _backend(args):
    return study_execution.backend_for(args.serial, args.scheduler, args.workers or 2)


def _finish(out: study_execution.Outcome, n_tasks: int, folder: Path) -> int:
    if out.interrupted:
        return 130
    missing = n_tasks - len(out.records)
    if missing:
        print(f"\n{missing} runs not simulated yet: run the same command again to continue")
    if out.failed:
        print(f"{out.failed} runs failed; their errors are in {folder}/runs/ (status "
              "\"failed\", with the traceback)", file=sys.stderr)
    return 1 if (missing or out.failed) else 0


def _configs(cases, args) -> dict:
    configs: dict[str, case_config.CaseConfig] = {}
    for case in cases:
        s = case_files.apply_flags(case_files.resolve(case), args)
        cfg, _ = case_files.to_config(s, progress=False)
        case_run.check_run(cfg.spec, cfg.run)
        if cfg.profile_csv:
            raise InputError("CASE", case, "an FRA class sample (a measured profile has no "
                             "seeds to vary)")
        if cfg.case in configs and configs[cfg.case].key() != cfg.key():
            raise InputError("CASE", case, f"cases with distinct names: {cfg.case!r} is already "
                             "in the ensemble with another configuration")
        configs.setdefault(cfg.case, cfg)
    return configs


# ------------------------------------------------------------------------------ ensemble
def run_ensemble(args) -> int:
    _check_study_args(args)
    if args.seeds < 1:
        raise InputError("--seeds", args.seeds, "an integer >= 1 (2 or more for intervals)")
    seed0 = case_files.seed("--seed0", args.seed0 if args.seed0 is not None
                          else irregularity.DEFAULT_SEED)
    for flag, v in (("--precision", args.precision), ("--precision-force", args.precision_force)):
        case_files.positive(flag, v)
    names = list(args.cases)
    if args.baseline is not None and args.baseline not in names:
        names.insert(0, args.baseline)
    configs = _configs(names, args)
    if args.baseline is not None:
        baseline = case_files.apply_flags(case_files.resolve(args.baseline), args).name
    else:
        baseline = "case1" if "case1" in configs else next(iter(configs))
    ref = configs[baseline]
    for name, cfg in configs.items():
        for what, a, b in (("irregularity (class, wavelengths, k)",
                            (cfg.track_class, cfg.band, cfg.psd_k),
                            (ref.track_class, ref.band, ref.psd_k)),
                           ("model spec", cfg.spec.structural(), ref.spec.structural()),
                           ("run (speed, duration)", (cfg.run.speed, cfg.run.duration),
                            (ref.run.speed, ref.run.duration))):
            if a != b:
                raise InputError("CASE", name, f"the same {what} as the baseline {baseline!r}: "
                                 "cases of an ensemble are compared seed by seed")
    order = [baseline] + [n for n in configs if n != baseline]
    configs = {n: configs[n] for n in order}
    seeds = study_ensemble.seed_list(args.seeds, seed0)
    folder = Path(args.out) / ("ensemble_" + "_".join(order))
    tasks = study_ensemble.ensemble_tasks(configs, seeds)
    out = study_execution.run_study(tasks, folder, _backend(args), max_runs=args.max_runs,
                          retry_failed=args.retry_failed, log=_log(args))
    res = study_ensemble.ensemble_result(configs, baseline, seeds, out.records, args.precision,
                                args.precision_force)
    paths = study_ensemble.write_ensemble(res, folder)
    study_tables.write_timing(folder / "timing.csv", tasks, out.records)
    print()
    print(study_ensemble.ensemble_text(res))
    if not args.no_plots and len(out.records):
        paths += plots_study.ensemble_figures(res, folder)
    print(f"\nensemble in {folder}/: runs/ ({len(out.records)} run files), runs.csv, timing.csv, "
          f"summary.csv, summary.json, summary.md"
          + ("" if args.no_plots else ", ensemble_spectra and ensemble_changes (PNG, PDF)"))
    return _finish(out, len(tasks), folder)


# ------------------------------------------------------------------------------ sweep
def sweep_text(sw: study_sweep.Sweep, result: dict, limit: int = 40) -> str:
    z = sw.plot["z"]
    names = list(sw.parameters)
    lines = [f"Sweep {sw.name}: {sw.method}, {len(sw.points)} points × {len(sw.seeds)} seed(s)"
             + (f", changes vs {sw.baseline.case}" if sw.baseline else "")
             + f"; {z} mean ± 95 % half-width"]
    for p in result["points"][:limit]:
        vals = ", ".join(f"{k} {p[k]:g}" for k in names)
        zs = study_ensemble.fmt_number(p.get(z)) + (f" ± {study_ensemble.fmt_number(p.get(z + '_half_width'))}"
                                     if len(sw.seeds) > 1 else "")
        flag = "" if p["n_ok"] else f"  FAILED: {p['errors']}"
        if p["n_ok"]:
            unsafe = [lab for k, lim, lab in plots_study.SAFETY if p.get(k, 0) > lim]
            flag = f"  max slab {study_ensemble.fmt_number(p['max_slab_slab_mm'])} mm" + \
                (f"  beyond {', '.join(unsafe)}" if unsafe else "")
        lines.append(f"  {p['point']:>4}  {vals}: {z} {zs}{flag}")
    if len(result["points"]) > limit:
        lines.append(f"  ... {len(result['points']) - limit} more points in points.csv")
    return "\n".join(lines)


def run_sweep(args) -> int:
    _check_study_args(args)
    sw = study_sweep.read_sweep(args.sweep_file, args)
    folder = Path(args.out) / f"sweep_{sw.name}"
    pts, bases = study_sweep.sweep_tasks(sw)
    tasks = study_execution.unique_tasks(bases + pts)
    out = study_execution.run_study(tasks, folder, _backend(args), max_runs=args.max_runs,
                          retry_failed=args.retry_failed, log=_log(args))
    result = study_sweep.sweep_result(sw, out.records)
    study_tables.write_table(folder / "sweep.csv", result["rows"], result["columns"])
    study_tables.write_table(folder / "points.csv", result["points"], result["point_columns"])
    study_tables.write_timing(folder / "timing.csv", tasks, out.records)
    design = {"name": sw.name, "method": sw.method, "lhs_seed": sw.lhs_seed,
              "parameters": {k: list(v) for k, v in sw.parameters.items()},
              "points": sw.points, "seeds": sw.seeds, "base": sw.base.case,
              "baseline": sw.baseline.case if sw.baseline else None, "plot": sw.plot,
              "runs": len(tasks), "failed": out.failed, "timing_s": result["timing"]}
    (folder / "sweep.json").write_text(json.dumps(metrics.jsonable(design), indent=1))
    print()
    print(sweep_text(sw, result))
    if not args.no_plots and any(p["n_ok"] for p in result["points"]):
        plots_study.design_map(result, sw.plot, sw.baseline.case if sw.baseline else None,
                               folder)
    print(f"\nsweep in {folder}/: runs/ ({len(out.records)} run files), sweep.csv, points.csv, "
          f"timing.csv, sweep.json" + ("" if args.no_plots else ", design_map (PNG, PDF)"))
    return _finish(out, len(tasks), folder)
