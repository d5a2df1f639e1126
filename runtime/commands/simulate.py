"""`fstdyn simulate CASE` and `fstdyn compare CASE...`: run Table 4 cases, write and compare.

simulate: one case (a shipped group name such as case1..case5, or a TOML case file, see
:mod:`fstdyn.runtime.case.files`) into DIR/<case>/<key>/ (DIR/<case>/latest points at the last
one; the key hashes the whole configuration): summary.json, timeseries.npz, bands.csv,
summary.csv, maxima.csv and the Figs. 7-11 style figures; a terminal summary with the safety
checks flagged. A saved result with the same configuration key is reused (unless --force).

compare: several cases on the same irregularity sample (same seed), each simulated or reused
as by simulate, and DIR/compare_<names>/<key>/: comparison.{txt,csv,md,json} (beside the
paper's printed Section 4 values) and the figures of Figs. 7-17 plus ΔVAL / Δforce bars.

Exit status: 0 done; 2 bad input (one line); 1 no usable static equilibrium (one line naming
the cause) or an integration failure (what was computed is kept, written and reported).
"""
from __future__ import annotations

import sys
from pathlib import Path

from fstdyn import running
from fstdyn.cases import Case
from fstdyn.results import Result
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.report import case as case_report

DATA_FILES = ("summary.json", "timeseries.npz", "bands.csv", "summary.csv", "maxima.csv")


def _common(p) -> None:
    commands_options.add_output_flags(
        p, out_help="results folder (default: results); a case goes to DIR/<case>/<key>/")
    commands_options.add_run_flags(p)
    p.add_argument("--seed", type=int, default=None, help="irregularity seed (integer >= 0)")
    p.add_argument("--profile", default=None, metavar="CSV",
                   help="measured irregularity profile (x_m, eta_mm) instead of an FRA sample")
    p.add_argument("--force", action="store_true", help="simulate even if a saved result matches")


def register(sub) -> None:
    p = sub.add_parser(
        "simulate", help="simulate one case (Table 4 name or TOML case file)",
        description="Simulate the train over the floating slab track for one isolator case "
                    "and write its results (see docs/user-guide.md, 'fstdyn simulate').")
    p.add_argument("case", metavar="CASE",
                   help="case1..case5 (Table 4), another shipped group, or a TOML case file")
    _common(p)
    p.set_defaults(func=run_simulate)
    c = sub.add_parser(
        "compare", help="simulate (or reuse) several cases and compare them",
        description="Simulate or reuse each case with the same irregularity sample and write "
                    "their comparison beside the paper's Section 4 values "
                    "(see docs/user-guide.md, 'fstdyn compare').")
    c.add_argument("cases", nargs="+", metavar="CASE", help="cases to compare")
    c.add_argument("--baseline", default=None, metavar="CASE",
                   help="reference case (default: case1 if compared, else the first)")
    _common(c)
    c.set_defaults(func=run_compare)


# ------------------------------------------------------------------------------ helpers
def _logger(args):
    """The stage-line log: None with --quiet; else the API's stderr_log, a module-level function,
    so that it reaches the forked processes of cases simulated side by side (a lambda cannot
    be pickled and would keep `compare` to one case at a time)."""
    return None if args.quiet else running.stderr_log


def _case(name: str, args) -> Case:
    """The CASE argument with the command-line flags on top, as a validated Case."""
    case = Case.from_settings(case_files.apply_flags(case_files.resolve(name), args))
    case_run.check_run(case.config.spec, case.config.run)
    return case


def _progress(args) -> bool:
    # the progress bar redraws one line with carriage returns: only on a terminal
    return not args.quiet and sys.stderr.isatty()


def _notes(notes) -> None:
    for n in notes:
        print(f"note: {n}", file=sys.stderr)


def _announce(args):
    """What to print as each case is obtained (reused or simulated)."""
    def on_result(res: Result, reused: bool) -> None:
        if reused:
            print(f"{res.name}: reusing the saved result in {res.folder} (same configuration, "
                  f"key {res.key}); --force simulates again")
        elif not args.quiet:
            what = "done" if res.complete else "incomplete (the integration failed)"
            print(f"{res.name}: {what}; results in {res.folder}", file=sys.stderr, flush=True)
    return on_result


def _figures_missing(folder: Path, stems: list[str]) -> bool:
    return not all((folder / f"{f}.{e}").is_file() for f in stems for e in ("png", "pdf"))


def _report_failure(res: Result) -> None:
    fail = res.summary.get("integrator", {}).get("failure")
    print(f"fstdyn: warning: case {res.name!r} is incomplete: "
          f"{fail or 'the record does not cover the analysis window'}", file=sys.stderr)


# ------------------------------------------------------------------------------ simulate
def run_simulate(args) -> int:
    case = _case(args.case, args)
    _notes(case.notes)
    found = None if args.force else running.saved(case, args.out)
    if found is None:
        log = _logger(args)
        if log:
            log(f"{case.name}: simulating ({case.isolator_text()})")
        res = running.simulate(case, out=args.out, force=True, progress=_progress(args), log=log)
        _announce(args)(res, False)
    else:
        res = found
        _announce(args)(res, True)
    folder = res.folder
    print()
    print(res.table())
    stems = case_report.figure_stems({res.name: res.raw})
    if not args.no_plots and (found is None or _figures_missing(folder, stems)):
        res.figures(folder)
    files = [f for f in DATA_FILES if (folder / f).is_file()]
    n_fig = sum(1 for f in stems for e in ("png", "pdf") if (folder / f"{f}.{e}").is_file())
    print(f"\nresults in {folder}/: {', '.join(files)}"
          + (f", {n_fig} figure files (PNG and PDF)" if n_fig else ""))
    if not res.complete:
        _report_failure(res)
        return 1
    return 0


# ------------------------------------------------------------------------------ compare
def run_compare(args) -> int:
    names = list(args.cases)
    cases = [_case(n, args) for n in names]
    try:
        baseline = _case(args.baseline, args) if args.baseline is not None else None
    except InputError as exc:
        if exc.parameter != "CASE":
            raise
        raise InputError("--baseline", exc.value, exc.allowed) from None
    notes: list[str] = []
    for c in cases:
        notes += [n for n in c.notes if n not in notes]
    _notes(notes)
    log = _logger(args)
    comp = running.compare(cases, baseline=baseline, out=args.out, force=args.force,
                           figures=not args.no_plots, progress=_progress(args), log=log,
                           on_result=_announce(args))
    folder = comp["folder"]
    print()
    print(case_report.comparison_text(comp))
    n_fig = len([p for p in comp["paths"] if p.suffix in (".png", ".pdf")])
    print(f"\ncomparison in {folder}/: comparison.txt, .csv, .md, .json"
          + (f", {n_fig} figure files (PNG and PDF)" if not args.no_plots else "")
          + (f", written in {comp['write_s']:.1f} s" if "write_s" in comp else ""))
    bad = [r for r in comp["results"].values() if not r.complete]
    for r in bad:
        _report_failure(r)
    return 1 if bad else 0
