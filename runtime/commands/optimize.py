"""`fstdyn optimize SPEC.toml`: isolator / track design optimisation with Ipopt.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from fstdyn.runtime.core import integrate, metrics
from fstdyn.runtime.errors import InputError
from fstdyn.runtime.optimize import design as optimize_design
from fstdyn.runtime.optimize import dynamic as optimize_dynamic
from fstdyn.runtime.optimize import static as optimize_static
from fstdyn.runtime.optimize.files import load
from fstdyn.runtime.report.optimize import dynamic_report, static_report


# ------------------------------------------------------------------------------ CLI
def register(sub) -> None:
    p = sub.add_parser(
        "optimize", help="isolator / track design optimisation with Ipopt (TOML spec)",
        description="Optimise the isolator design: the static NLP (stiffness at the loaded "
                    "operating point under the bearing-capacity and snap-through constraints) "
                    "or the dynamic NLP (slab vibration in the 8-12.5 Hz bands of the coupled "
                    "simulation under the safety limits). See the module docstring / README for "
                    "the spec format.")
    p.add_argument("spec", metavar="SPEC.toml", help="optimisation spec (kind, design, ...)")
    p.add_argument("--out", default="results", metavar="DIR",
                   help="results folder (default: results); written to DIR/<name>/")
    p.add_argument("--max-iter", type=int, default=None, dest="max_iter",
                   help="Ipopt iteration limit (overrides [solver] max_iter)")
    p.add_argument("--check-gradient", action="store_true", dest="check_gradient",
                   help="dynamic: compare the sensitivities with central finite differences at "
                        "the start, then stop")
    p.add_argument("--no-full-check", action="store_true", dest="no_full_check",
                   help="dynamic: skip the re-simulation with the full default model")
    p.add_argument("--no-plots", action="store_true", help="tables and data files only")
    p.add_argument("--quiet", action="store_true", help="no per-iteration lines")
    p.set_defaults(func=run)


def _err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _write(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / name
    f.write_text(text)
    return f




def _write_result(folder: Path, res, text: str) -> list[str]:
    """Print the report and write result.json and report.txt; the files written."""
    print(text)
    _write(folder, "result.json", json.dumps(res.to_dict(), indent=2, allow_nan=False))
    _write(folder, "report.txt", text + "\n")
    return ["result.json", "report.txt"]


def _run_static(name: str, prob: optimize_static.StaticProblem, extras: dict, args) -> int:
    folder = Path(args.out) / name
    prog = None if args.quiet else _err
    res = optimize_static.solve_static(prob, progress=prog, log=_err)
    files = _write_result(folder, res, static_report(res))
    if not args.no_plots:
        from fstdyn.runtime.report import optimize_figures as plots_optimize
        designs = {"optimum": res.optimum.values}
        for c in ("case1", "case4"):
            designs[c] = optimize_design.group_values(c)
        marks = {"optimum": res.optimum.x_op}
        for e in res.comparison:
            if e.name in designs:
                marks[e.name] = e.x_op
        paths = plots_optimize.stiffness_figure(
            designs, prob.limit, folder / "stiffness", x_op=marks, F_op=res.F_op,
            F_req=prob.F_req, K_min=prob.K_min,
            title=f"Static design optimum beside Table 4 cases 1 and 4 ({name})")
        files += [p.name for p in paths]
    print(f"\nresults in {folder}/: {', '.join(files)}")
    return 0 if res.success else 1





def _run_dynamic(name: str, prob: optimize_dynamic.DynamicProblem, extras: dict, args) -> int:
    folder = Path(args.out) / name
    prog = None if args.quiet else _err
    if args.check_gradient:             # finite differences need tight tolerances (noise / h)
        prob = replace(prob, rtol=min(prob.rtol, 1e-10), atol=min(prob.atol, 1e-13))
    ev = optimize_dynamic.DynamicEvaluator(prob, log=_err)
    if args.check_gradient:
        chk = optimize_dynamic.sensitivity_check(ev)
        _write(folder, "gradient_check.json", json.dumps(metrics.jsonable(chk), indent=2))
        print(f"sensitivities vs central differences (h = {chk['h']:g}, scaled variables "
              f"{', '.join(chk['names'])}; rtol {prob.rtol:g}, atol {prob.atol:g}):")
        for fn, e in zip(chk["functions"], chk["relative_error"]):
            print(f"  {fn:12s} relative error {e:.2e}")
        print(f"results in {folder}/: gradient_check.json")
        return 0 if chk["max_relative_error"] <= 1e-4 else 1
    t0 = time.perf_counter()
    res = optimize_dynamic.solve_dynamic(prob, progress=prog, log=_err, evaluator=ev)
    if extras.get("full_model", True) and not args.no_full_check:
        _err("full-model check: simulating the optimum and "
             + ", ".join(extras["cases"]) + " with the default model ...")
        optimize_dynamic.full_model_check(res, extras["cases"], log=_err,
                                  integrator=integrate.Options(method=extras["method"],
                                                               progress=False))
    files = _write_result(folder, res, dynamic_report(res))
    if not args.no_plots:
        from fstdyn.runtime.report import optimize_figures as plots_optimize
        designs = {"optimum": res.optimum["values"], "case1": optimize_design.group_values("case1"),
                   "case4": optimize_design.group_values("case4")}
        paths = plots_optimize.stiffness_figure(designs, prob.guard_limit, folder / "stiffness",
                                                title=f"Dynamic design optimum ({name})")
        paths += plots_optimize.history_figure(res.history, folder / "history", prob)
        if res.full_model:
            paths += plots_optimize.spectra_figure(res.full_model["runs"], folder / "spectra",
                                                   bands=prob.bands)
        files += [p.name for p in paths]
    print(f"\nresults in {folder}/: {', '.join(files)} ({time.perf_counter() - t0:.0f} s)")
    ok = res.success and res.optimum["feasible_true"]
    if res.full_model:
        ok = ok and res.full_model["runs"]["optimum"]["safe"]
    return 0 if ok else 1


def run(args) -> int:
    kind, name, prob, extras = load(args.spec)
    for n in extras.get("notes", []):
        print(f"note: {n}", file=sys.stderr)
    if args.max_iter is not None:
        if args.max_iter < 1:
            raise InputError("--max-iter", args.max_iter, "an integer >= 1")
        prob.max_iter = args.max_iter
    if kind == "static":
        if args.check_gradient:
            raise InputError("--check-gradient", True, "only with kind = \"dynamic\"")
        return _run_static(name, prob, extras, args)
    return _run_dynamic(name, prob, extras, args)
