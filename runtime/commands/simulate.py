"""`fstdyn simulate CASE` and `fstdyn compare CASE...`: run Table 4 cases, write and compare.

simulate: one case (a shipped group name such as case1..case5, or a TOML case file, see
:mod:`fstdyn.runtime.case.files`) into DIR/<case>/: summary.json, timeseries.npz, bands.csv,
summary.csv, maxima.csv and the Figs. 7-11 style figures; a terminal summary with the safety
checks flagged. A saved result with the same configuration key is reused (unless --force).

compare: several cases on the same irregularity sample (same seed), each simulated or reused
as by simulate, and DIR/compare_<names>/: comparison.{txt,csv,md,json} (computed beside the
paper's printed Section 4 values) and the figures of Figs. 7-17 plus ΔVAL / Δforce bars.

Exit status: 0 done; 2 bad input (one line); 1 no usable static equilibrium (one line naming
the cause) or an integration failure (what was computed is kept, written and reported).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import results as case_results
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.report import case as case_report

FIGURES = ("fig07_irregularity", "fig08_displacement", "fig09_wheel_rail",
           "fig10_slab_acceleration", "fig11_supporting_force")
DATA_FILES = ("summary.json", "timeseries.npz", "bands.csv", "summary.csv", "maxima.csv")


def _common(p) -> None:
    p.add_argument("--out", default="results", metavar="DIR",
                   help="results folder (default: results); a case goes to DIR/<case>/")
    commands_options.add_run_flags(p)
    p.add_argument("--seed", type=int, default=None, help="irregularity seed (integer >= 0)")
    p.add_argument("--profile", default=None, metavar="CSV",
                   help="measured irregularity profile (x_m, eta_mm) instead of an FRA sample")
    p.add_argument("--no-plots", action="store_true", help="tables and data files only")
    p.add_argument("--force", action="store_true", help="simulate even if a saved result matches")
    p.add_argument("--quiet", action="store_true", help="no stage lines or progress bar")


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="simulate one case (Table 4 name or TOML case file)",
        description="Simulate the train over the floating slab track for one isolator case "
                    "and write its results (see README: 'fstdyn simulate').")
    p.add_argument("case", metavar="CASE",
                   help="case1..case5 (Table 4), another shipped group, or a TOML case file")
    _common(p)
    p.set_defaults(func=run_simulate)
    c = sub.add_parser(
        "compare", help="simulate (or reuse) several cases and compare them",
        description="Simulate or reuse each case with the same irregularity sample and write "
                    "their comparison beside the paper's Section 4 values "
                    "(see README: 'fstdyn compare').")
    c.add_argument("cases", nargs="+", metavar="CASE", help="cases to compare")
    c.add_argument("--baseline", default=None, metavar="CASE",
                   help="reference case (default: case1 if compared, else the first)")
    _common(c)
    c.set_defaults(func=run_compare)


# ------------------------------------------------------------------------------ helpers
def _logger(args):
    if args.quiet:
        return None
    return lambda msg: print(msg, file=sys.stderr, flush=True)


def _config(case: str, args) -> tuple[case_config.CaseConfig, list[str]]:
    s = case_files.apply_flags(case_files.resolve(case), args)
    # the progress bar redraws one line with carriage returns: only on a terminal
    cfg, notes = case_files.to_config(s, progress=not args.quiet and sys.stderr.isatty())
    case_run.check_run(cfg.spec, cfg.run)
    return cfg, notes


def _saved(cfg: case_config.CaseConfig, folder: Path) -> case_config.CaseResult | None:
    saved = case_results.load_saved(folder)
    if saved is None or saved.summary.get("key") != cfg.key() or not saved.complete:
        return None
    if not all((folder / f).is_file() for f in DATA_FILES):
        return None
    return saved


def _obtain(cfg, folder: Path, args, model_box: dict) -> tuple[case_config.CaseResult, bool]:
    """A saved result with the same key (unless --force), else a new simulation (saved)."""
    if not args.force:
        saved = _saved(cfg, folder)
        if saved is not None:
            print(f"{cfg.case}: reusing the saved result in {folder} (same configuration, key "
                  f"{cfg.key()}); --force simulates again")
            return saved, True
    log = _logger(args)
    if log:
        log(f"{cfg.case}: simulating ({describe_cfg(cfg)})")
    if "model" not in model_box:
        model_box["model"], _ = case_run.load_model(cfg.spec, log)
    t0 = time.perf_counter()
    res = case_run.run_case(cfg, model=model_box["model"], log=log)
    case_results.save(res, folder)
    if log:
        log(f"{cfg.case}: done in {time.perf_counter() - t0:.1f} s; results in {folder}")
    return res, False


def describe_cfg(cfg: case_config.CaseConfig) -> str:
    iso = cfg.isolator_values()
    if iso["alpha"] == 0:
        return f"steel spring {iso['Kv'] / 1e6:g} kN/mm"
    return (f"QZS Kv {iso['Kv'] / 1e6:g} kN/mm, alpha {iso['alpha']:g}, L {iso['L'] * 1e3:g} mm, "
            f"l_hat {iso['l_hat']:g}")


def _notes(notes: list[str]) -> None:
    for n in notes:
        print(f"note: {n}", file=sys.stderr)


def _figures_missing(folder: Path) -> bool:
    return not all((folder / f"{f}.{e}").is_file() for f in FIGURES for e in ("png", "pdf"))


def _report_failure(res: case_config.CaseResult) -> None:
    fail = res.summary.get("integrator", {}).get("failure")
    print(f"fstdyn: warning: case {res.config.get('case')!r} is incomplete: "
          f"{fail or 'the record does not cover the analysis window'}", file=sys.stderr)


# ------------------------------------------------------------------------------ simulate
def run_simulate(args) -> int:
    cfg, notes = _config(args.case, args)
    _notes(notes)
    folder = Path(args.out) / cfg.case
    res, reused = _obtain(cfg, folder, args, {})
    print()
    print(case_report.case_table(res))
    figs = []
    if not args.no_plots and (not reused or _figures_missing(folder)):
        figs = case_report.case_figures({cfg.case: res}, folder)
    files = [f for f in DATA_FILES if (folder / f).is_file()]
    n_fig = sum(1 for f in FIGURES for e in ("png", "pdf") if (folder / f"{f}.{e}").is_file())
    print(f"\nresults in {folder}/: {', '.join(files)}"
          + (f", {n_fig} figure files (PNG and PDF)" if n_fig else ""))
    if not res.complete:
        _report_failure(res)
        return 1
    return 0


# ------------------------------------------------------------------------------ compare
def run_compare(args) -> int:
    names = list(args.cases)
    if args.baseline is not None and args.baseline not in names:
        names.insert(0, args.baseline)
    configs: dict[str, case_config.CaseConfig] = {}
    all_notes: list[str] = []
    for case in names:
        cfg, notes = _config(case, args)
        if cfg.case in configs:
            if configs[cfg.case].key() != cfg.key():
                raise InputError("CASE", case, f"cases with distinct names: {cfg.case!r} is "
                                 "already among the compared cases with another configuration")
            continue
        configs[cfg.case] = cfg
        all_notes += [n for n in notes if n not in all_notes]
    if len(configs) < 2:
        raise InputError("CASE", " ".join(args.cases), "at least two distinct cases to compare")
    if args.baseline is not None:
        baseline = case_files.apply_flags(case_files.resolve(args.baseline), args).name
    else:
        baseline = "case1" if "case1" in configs else next(iter(configs))
    ref = configs[baseline]
    for name, cfg in configs.items():
        for what, a, b in (("irregularity", cfg.irregularity_dict(), ref.irregularity_dict()),
                           ("model spec", cfg.spec.structural(), ref.spec.structural()),
                           ("run (speed, duration)", (cfg.run.speed, cfg.run.duration),
                            (ref.run.speed, ref.run.duration))):
            if a != b:
                raise InputError("CASE", name, f"the same {what} as the baseline {baseline!r}: "
                                 "compared cases run on the same model and irregularity sample "
                                 "(set it on the command line, e.g. --seed, --spec, --duration)")
    _notes(all_notes)
    order = [baseline] + [n for n in configs if n != baseline]
    out = Path(args.out)
    results, model_box = {}, {}
    for n in order:
        results[n], _ = _obtain(configs[n], out / n, args, model_box)
    comp = case_report.comparison(results, baseline)
    folder = out / ("compare_" + "_".join(order))
    paths = case_report.write_comparison(comp, folder)
    print()
    print(case_report.comparison_text(comp))
    if not args.no_plots:
        paths += case_report.case_figures(results, folder, baseline, comp["band_changes"])
    print(f"\ncomparison in {folder}/: comparison.txt, .csv, .md, .json"
          + (f", {len([p for p in paths if p.suffix in ('.png', '.pdf')])} figure files "
             "(PNG and PDF)" if not args.no_plots else ""))
    bad = [r for r in results.values() if not r.complete]
    for r in bad:
        _report_failure(r)
    return 1 if bad else 0
