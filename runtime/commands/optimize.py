"""`fstdyn optimize SPEC.toml`: isolator / track design optimisation with Ipopt.

The argparse face of the Python API (:mod:`fstdyn.studies`: ``optimize``,
``gradient_check``): this module reads the arguments, calls the API, prints the report and
returns the exit status: 0 a converged, feasible (and, re-simulated, safe) optimum or a
passed sensitivity check; 1 otherwise (a run that stops before converging, at its iteration
limit for instance, reports its last iterate, never an "optimum", and says why it stopped);
2 bad input (one line).
"""
from __future__ import annotations

import sys
import time

from fstdyn.runtime.commands import options as commands_options
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize.design import stop_note
from fstdyn.runtime.optimize.static import StaticResult
from fstdyn.runtime.report.optimize import dynamic_report, static_report


# ------------------------------------------------------------------------------ CLI
def register(sub) -> None:
    p = commands_options.add_spec_command(
        sub, "optimize", help="isolator / track design optimisation with Ipopt (TOML spec)",
        description="Optimise the isolator design: the static NLP (stiffness at the loaded "
                    "operating point under the bearing-capacity and snap-through constraints) "
                    "or the dynamic NLP (slab vibration in the 8-12.5 Hz bands of the coupled "
                    "simulation under the safety limits). See docs/user-guide.md ('fstdyn "
                    "optimize') for the spec format.",
        spec_help="optimisation spec (kind, design, ...)")
    p.add_argument("--max-iter", type=int, default=None, dest="max_iter",
                   help="Ipopt iteration limit (overrides [solver] max_iter)")
    p.add_argument("--check-gradient", action="store_true", dest="check_gradient",
                   help="dynamic: compare the sensitivities with central finite differences at "
                        "the start, then stop")
    p.add_argument("--no-full-check", action="store_true", dest="no_full_check",
                   help="dynamic: skip the re-simulation with the full default model")
    commands_options.add_output_flags(
        p, out_help="results folder (default: results); written to DIR/<name>/<key>/",
        quiet_help="no per-iteration lines")
    p.set_defaults(func=run)


def _api():
    """The Python API, imported when an optimisation runs rather than whenever the `fstdyn`
    parser is built for any command."""
    from fstdyn import studies
    return studies


def _check_gradient(args) -> int:
    chk = _api().gradient_check(args.spec, out=args.out)
    print(f"sensitivities vs central differences (h = {chk['h']:g}, scaled variables "
          f"{', '.join(chk['names'])}; rtol {chk['rtol']:g}, atol {chk['atol']:g}):")
    for fn, e in zip(chk["functions"], chk["relative_error"]):
        print(f"  {fn:12s} relative error {e:.2e}")
    print(f"results in {chk['folder']}/: {', '.join(chk['files'])}")
    return 0 if chk["max_relative_error"] <= 1e-4 else 1


def run(args) -> int:
    if args.max_iter is not None and args.max_iter < 1:
        raise InputError("--max-iter", args.max_iter, "an integer >= 1")
    if args.check_gradient:
        return _check_gradient(args)
    t0 = time.perf_counter()
    res = _api().optimize(args.spec, out=args.out, plots=not args.no_plots,
                          progress=not args.quiet, max_iter=args.max_iter,
                          full_check=not args.no_full_check)
    print(static_report(res) if isinstance(res, StaticResult) else dynamic_report(res))
    print(f"\nresults in {res.folder}/: {', '.join(res.files)} "
          f"({time.perf_counter() - t0:.0f} s)")
    note = stop_note(res.ipopt, res.problem.max_iter)
    if note:
        print(f"fstdyn optimize: {note}", file=sys.stderr)
    return 0 if res.ok else 1
