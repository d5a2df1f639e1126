"""`fstdyn optimize SPEC.toml`: isolator / track design optimisation with Ipopt (issue 5).

The spec is a TOML file; units are in the key names and converted to SI here, once. Every
table is optional; unknown keys are errors (one line, exit status 2).

    kind = "static"              # "static" (isolator law only) or "dynamic" (coupled simulation)
    name = "my-design"           # results folder name (default: the file's stem)
    base = "case4"               # values of the variables not listed in [design] (shipped group)

    [design]                     # each of Kv_kN_per_mm, alpha, L_mm, l_hat is one of
    Kv_kN_per_mm = [5.0, 30.0]   #   [min, max]             free, starting from base's value
    alpha = { min = 0.0, max = 2.0, start = 0.8 }   # free with a start
    L_mm = 10.0                  #   a number               fixed
    l_hat = "free"               #   "free"                 free within the default bounds
    # Without [design]: static frees all four, dynamic Kv, alpha and l_hat (L at base's value);
    # with it, variables it does not list are fixed at base's values.

    [operating_point]            # static only
    F_op_kN = "model"            # "model": the largest static isolator force under the train
                                 #   (coupled model static solve, smooth rail), or a number
    case = "case4"               # the isolators of that static solve
    [operating_point.model.rail] # its model spec (default: the full default model)

    [constraints]                # static
    F_req_kN = 28.0              # bearing capacity F(limit) >= F_req
    limit_mm = 3.0
    K_min_kN_per_mm = 1.0        # K(x) >= K_min over [-limit, limit] (grid, checked densely)
    L_max_mm = 10.0              # installation limit
    grid = 61
    nse_compressed = false       # also L sqrt(1 - l_hat^2) >= limit
    op_within_limit = false      # also x_op <= limit
    #                            # dynamic
    # slab_mm = 3.0, rail_mm = 4.0, wheel_load_reduction = 0.65, ks_rho = 1000.0,
    # K_min_kN_per_mm = 1.0, guard_limit_mm = 3.0, guard_grid = 31

    [compare]
    cases = ["case1", "case2", "case3", "case4", "case5"]   # static: evaluated under the same
                                 # constraints; dynamic: the full-model check's cases

    [solver]
    max_iter = 200
    tol = 1e-10                  # Ipopt tol (dynamic default 1e-5)
    acceptable_tol = 1e-3        # dynamic
    multistart = true            # static: restart from each feasible compared case
    [solver.ipopt]               # any other Ipopt option, passed on

    # dynamic only
    [model.rail] / [model.slab] / [model.train] / [model.output]   # the reduced model's spec
    [run]         speed_kmh = 80.0, duration_s = 2.52, margin_m = 4.0
    [window]      start_s = 0.0, end_s = 2.52  # default: the standard analysis window
    [irregularity] class = 5, seed = 1981, band_m = [0.1, 30.0], k = 0.25
    [objective]   quantity = "slab_acceleration" (or "support_force"),
                  bands_hz = [8.0, 10.0, 12.5], point = 6 (index into slab_points; default mid)
    [integrator]  rtol = 1e-6, atol = 1e-9, dt_out = 5e-4
    [parameters]  SI overrides of runtime/data/track.toml (e.g. Cv = 2400.0)
    [check]       full_model = true (re-simulate the optimum and [compare] cases with the full
                  default model), method = "cvodes"

Results in DIR/<name>/: result.json, report.txt and figures (PNG and PDF).
Exit status: 0 solved and feasible; 1 Ipopt failed or the optimum violates a constraint when
re-evaluated; 2 bad input.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

from fstdyn.generated import spec as model_spec

from . import casefile, groups, integrate, metrics, optimize
from .casefile import toml_table
from .errors import FileInputError, InputError
from .groups import KN_PER_MM, MM

_TOP_COMMON = ("kind", "name", "base", "design", "constraints", "compare", "solver")
_TOP = {"static": _TOP_COMMON + ("operating_point",),
        "dynamic": _TOP_COMMON + ("model", "run", "window", "irregularity", "objective",
                                  "integrator", "parameters", "check")}
_CONSTRAINTS = {
    "static": {"F_req_kN": 1e3, "limit_mm": MM, "K_min_kN_per_mm": KN_PER_MM, "L_max_mm": MM,
               "grid": None, "nse_compressed": bool, "op_within_limit": bool},
    "dynamic": {"slab_mm": MM, "rail_mm": MM, "wheel_load_reduction": 1.0, "ks_rho": 1.0,
                "K_min_kN_per_mm": KN_PER_MM, "guard_limit_mm": MM, "guard_grid": None},
}
_FIELD = {"F_req_kN": "F_req", "limit_mm": "limit", "K_min_kN_per_mm": "K_min",
          "L_max_mm": "L_max", "grid": "grid", "nse_compressed": "nse_compressed",
          "op_within_limit": "op_within_limit", "slab_mm": "slab_limit",
          "rail_mm": "rail_limit", "wheel_load_reduction": "wlr_limit", "ks_rho": "ks_rho",
          "guard_limit_mm": "guard_limit", "guard_grid": "guard_grid"}
_SOLVER = {"static": ("max_iter", "tol", "multistart", "ipopt"),
           "dynamic": ("max_iter", "tol", "acceptable_tol", "ipopt")}
_BY_USER = {u: n for n, (u, _, _) in optimize.USER.items()}


# ------------------------------------------------------------------------------ parsing
def _num(label: str, v, where: str, positive: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(label, v, "a finite number", where)
    if positive and v <= 0:
        raise InputError(label, v, "> 0", where)
    return float(v)


def _int(label: str, v, where: str, least: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < least:
        raise InputError(label, v, f"an integer >= {least}", where)
    return int(v)


def _bool(label: str, v, where: str) -> bool:
    if not isinstance(v, bool):
        raise InputError(label, v, "true or false", where)
    return v


def parse_design(d: dict, kind: str, base: str, where: str) -> optimize.Design:
    """The [design] table: free variables with bounds (and start), fixed values (SI)."""
    bvals = optimize.group_values(base)
    if "design" not in d:
        free = optimize.VARIABLES if kind == "static" else ("Kv", "alpha", "l_hat")
        return optimize.default_design(base, free)
    t = toml_table(d, "design", tuple(_BY_USER), where)
    free, fixed, start = {}, {}, {}
    for u, n in _BY_USER.items():
        f, unit = optimize.USER[n][1], optimize.USER[n][2]
        label = f"[design] {u}"
        if u not in t:
            fixed[n] = bvals[n]
            continue
        v = t[u]
        if v == "free":
            lo, hi = optimize.DEFAULT_BOUNDS[n]
            free[n] = (lo, hi)
            start[n] = min(max(bvals[n], lo), hi)
        elif isinstance(v, list):
            if len(v) != 2:
                raise InputError(label, v, f"[min, max] in {unit}", where)
            lo, hi = (_num(label, x, where, positive=False) * f for x in v)
            free[n] = (lo, hi)
            start[n] = min(max(bvals[n], lo), hi)
        elif isinstance(v, dict):
            for k in v:
                if k not in ("min", "max", "start"):
                    raise InputError(f"{label} key", k, "min, max, start", where)
            if "min" not in v or "max" not in v:
                raise InputError(label, v, "a table with min and max (and optionally start)",
                                 where)
            lo, hi = (_num(label, v[k], where, positive=False) * f for k in ("min", "max"))
            free[n] = (lo, hi)
            s = v.get("start")
            start[n] = (_num(f"{label} start", s, where, positive=False) * f if s is not None
                        else min(max(bvals[n], lo), hi))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            fixed[n] = _num(label, v, where, positive=False) * f
        else:
            raise InputError(label, v, f"a number (fixed), [min, max], {{min, max, start}} or "
                             f"\"free\" ({unit})", where)
    if not free:
        raise InputError("[design]", "no free variable", "at least one variable with bounds",
                         where)
    return optimize.Design(free=free, fixed=fixed, start=start)


def _constraints(d: dict, kind: str, where: str) -> dict:
    t = toml_table(d, "constraints", tuple(_CONSTRAINTS[kind]), where)
    out = {}
    for k, v in t.items():
        conv = _CONSTRAINTS[kind][k]
        label = f"[constraints] {k}"
        if conv is bool:
            out[_FIELD[k]] = _bool(label, v, where)
        elif conv is None:
            out[_FIELD[k]] = _int(label, v, where, 3)
        else:
            out[_FIELD[k]] = _num(label, v, where) * conv
    return out


def _solver(d: dict, kind: str, where: str) -> dict:
    t = toml_table(d, "solver", _SOLVER[kind], where)
    out = {}
    if "max_iter" in t:
        out["max_iter"] = _int("[solver] max_iter", t["max_iter"], where, 1)
    for k in ("tol", "acceptable_tol"):
        if k in t:
            out[k] = _num(f"[solver] {k}", t[k], where)
    if "multistart" in t:
        out["multistart"] = _bool("[solver] multistart", t["multistart"], where)
    if "ipopt" in t:
        if not isinstance(t["ipopt"], dict):
            raise InputError("[solver.ipopt]", t["ipopt"], "a table of Ipopt options", where)
        out["ipopt_options"] = dict(t["ipopt"])
    return out


def _cases(d: dict, where: str, default) -> tuple:
    t = toml_table(d, "compare", ("cases",), where)
    cases = t.get("cases", list(default))
    if not isinstance(cases, list) or not all(isinstance(c, str) for c in cases):
        raise InputError("[compare] cases", cases, "a list of shipped group names", where)
    out = []
    for c in cases:
        out.append(groups.shipped().get(c).name)           # InputError for unknown names
    return tuple(out)


def load(path) -> tuple[str, str, object, dict]:
    """(kind, name, problem, extras) of an optimisation spec file (validated, SI)."""
    p = Path(path)
    if not p.is_file():
        raise FileInputError(p, "no such optimisation spec")
    d = groups.read_toml(p)
    where = f"file {str(p)!r}"
    kind = d.get("kind", "static")
    if kind not in _TOP:
        raise InputError("kind", kind, "\"static\" or \"dynamic\"", where)
    for k in d:
        if k not in _TOP[kind]:
            raise InputError("top-level key", k, f"one of {', '.join(_TOP[kind])} "
                             f"(kind = {kind!r})", where)
    name = d.get("name", p.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError("name", name, "a non-empty string", where)
    base = d.get("base", "case4")
    if not isinstance(base, str):
        raise InputError("base", base, "a shipped group name", where)
    base = groups.shipped().get(base).name
    design = parse_design(d, kind, base, where)
    cons = _constraints(d, kind, where)
    sol = _solver(d, kind, where)
    extras: dict = {"spec_file": str(p)}
    if kind == "static":
        op = toml_table(d, "operating_point", ("F_op_kN", "case", "model"), where)
        kw: dict = {"design": design, **cons, **{k: v for k, v in sol.items()
                                                  if k != "ipopt_options"}}
        F = op.get("F_op_kN", "model")
        if F != "model":
            kw["F_op"] = _num("[operating_point] F_op_kN", F, where) * 1e3
        if "case" in op:
            kw["F_op_case"] = groups.shipped().get(op["case"]).name
        if "model" in op:
            kw["F_op_spec"], notes = casefile.build_spec(op["model"])
            extras["notes"] = notes
        kw["compare"] = _cases(d, where, optimize.StaticProblem().compare)
        prob = optimize.StaticProblem(**kw)
        prob.check()
        return kind, casefile._safe_name(name), prob, extras
    # dynamic
    model = d.get("model", {})
    if not isinstance(model, dict):
        raise InputError("[model]", model, "a table of model spec tables", where)
    spec, notes = casefile.build_spec(model)
    extras["notes"] = notes
    run_t = toml_table(d, "run", ("speed_kmh", "duration_s", "margin_m"), where)
    run = model_spec.RunSpec()
    if "speed_kmh" in run_t:
        run = replace(run, speed=_num("[run] speed_kmh", run_t["speed_kmh"], where) / 3.6)
    if "duration_s" in run_t:
        run = replace(run, duration=_num("[run] duration_s", run_t["duration_s"], where))
    if "margin_m" in run_t:
        run = replace(run, margin=_num("[run] margin_m", run_t["margin_m"], where, False))
    kw = {"design": design, "spec": spec, "run": run, **cons, **sol}
    win = toml_table(d, "window", ("start_s", "end_s"), where)
    if win:
        if set(win) != {"start_s", "end_s"}:
            raise InputError("[window]", win, "both start_s and end_s", where)
        kw["window"] = (_num("[window] start_s", win["start_s"], where, False),
                        _num("[window] end_s", win["end_s"], where))
    irr = toml_table(d, "irregularity", ("class", "seed", "band_m", "k"), where)
    if "class" in irr:
        kw["track_class"] = casefile.track_class("[irregularity] class", irr["class"], where)
    if "seed" in irr:
        kw["seed"] = casefile.seed("[irregularity] seed", irr["seed"], where)
    if "band_m" in irr:
        b = irr["band_m"]
        if not (isinstance(b, list) and len(b) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)
                and 0 < b[0] < b[1]):
            raise InputError("[irregularity] band_m", b, "[shortest, longest] in m", where)
        kw["band_m"] = (float(b[0]), float(b[1]))
    if "k" in irr:
        kw["psd_k"] = _num("[irregularity] k", irr["k"], where)
    obj = toml_table(d, "objective", ("quantity", "bands_hz", "point"), where)
    if "quantity" in obj:
        if obj["quantity"] not in optimize.QUANTITIES:
            raise InputError("[objective] quantity", obj["quantity"],
                             " or ".join(optimize.QUANTITIES), where)
        kw["quantity"] = obj["quantity"]
    if "bands_hz" in obj:
        bl = obj["bands_hz"]
        if not isinstance(bl, list) or not bl:
            raise InputError("[objective] bands_hz", bl, "a non-empty list of 1/3-octave "
                             "band labels (Hz)", where)
        allb = metrics.third_octave_bands(0.5, 500.0)
        for b in bl:
            try:
                allb.index(_num("[objective] bands_hz", b, where))
            except ValueError:
                raise InputError("[objective] bands_hz", b, "a nominal 1/3-octave band label "
                                 "(e.g. 8, 10, 12.5)", where) from None
        kw["bands"] = tuple(float(b) for b in bl)
    if "point" in obj:
        kw["point"] = _int("[objective] point", obj["point"], where, 0)
    integ = toml_table(d, "integrator", ("rtol", "atol", "dt_out"), where)
    for k in integ:
        kw[k] = _num(f"[integrator] {k}", integ[k], where)
    if kw.get("dt_out", 5e-4) > casefile.MAX_DT_OUT * (1 + 1e-9):
        raise InputError("[integrator] dt_out", kw["dt_out"], f"<= {casefile.MAX_DT_OUT:g} s",
                         where)
    params = toml_table(d, "parameters", tuple(casefile.parameter_names()), where)
    kw["overrides"] = {k: casefile._parameter(k, v, where) for k, v in params.items()}
    chk = toml_table(d, "check", ("full_model", "method"), where)
    extras["full_model"] = _bool("[check] full_model", chk.get("full_model", True), where)
    extras["method"] = casefile.method("[check] method", chk.get("method", "cvodes"), where)
    extras["cases"] = _cases(d, where, ("case1", "case4"))
    prob = optimize.DynamicProblem(**kw)
    if prob.window is None:
        from . import simulation
        simulation.check_run(prob.spec, prob.run)
    else:
        model_spec.validate_run(prob.spec, prob.run)
    return kind, casefile._safe_name(name), prob, extras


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


def static_report(res: optimize.StaticResult) -> str:
    pr = res.problem
    o = res.optimum
    src = res.F_op_source
    if src.get("from") == "user value":
        fop = f"F_op = {res.F_op / 1e3:.3f} kN (user value)"
    else:
        fop = (f"F_op = {res.F_op / 1e3:.3f} kN: largest static isolator force under the train "
               f"({src.get('case')}, model {src.get('model')}, {src.get('n_cars')} car(s), "
               f"slab {src.get('slab')} isolator {src.get('isolator') + 1} at "
               f"{src.get('isolator_x_m'):g} m, smooth rail, t0 = {src.get('t0_s'):g} s"
               + (", cached" if src.get("cached") else "") + ")")
    lines = [
        "Static isolator design: minimise K(x_op), F(x_op) = F_op",
        f"  {fop}",
        f"  constraints: F({pr.limit / MM:g} mm) >= {pr.F_req / 1e3:g} kN; K >= "
        f"{pr.K_min / KN_PER_MM:g} kN/mm over ±{pr.limit / MM:g} mm ({pr.grid | 1}-point grid"
        f"{f', refined {res.grid_refinements}x' if res.grid_refinements else ''}) and at x_op; "
        f"L <= {pr.L_max / MM:g} mm"
        + ("; NSE compressed over the range" if pr.nse_compressed else "")
        + ("; x_op <= limit" if pr.op_within_limit else ""),
        f"  design space: " + ", ".join(
            f"{optimize.USER[n][0]} in [{optimize.user_value(n, lo):g}, "
            f"{optimize.user_value(n, hi):g}]" for n, (lo, hi) in pr.design.free.items())
        + ("; fixed " + ", ".join(f"{optimize.USER[n][0]} = {optimize.user_value(n, v):g}"
                                  for n, v in pr.design.fixed.items()) if pr.design.fixed else ""),
        f"  Ipopt: {res.ipopt['return_status']} in {res.ipopt['iter_count']} iterations "
        f"(best of {len(res.ipopt['starts'])} start(s): "
        + ", ".join(f"{s['start']} {s['objective_kN_mm']:.6g} ({s['iter_count']} it)"
                    for s in res.ipopt["starts"]) + f"), {res.ipopt['wall_s']:.2f} s",
        "",
        f"Optimum: {optimize.fmt_design(o.values)}; x_op = "
        + (f"{o.x_op / MM:.4f} mm, K(x_op) = {o.objective / KN_PER_MM:.6f} kN/mm"
           if o.x_op is not None else "none"),
        "Re-evaluated independently (closed-form law in NumPy, dense grid; generated functions "
        f"agree to {o.generated_vs_closed_form:.1e} relative):",
    ] + [f"  {c.line()}" for c in o.checks]
    if o.x_op is not None and o.x_op > pr.limit:
        lines.append(f"  note: the static operating point x_op = {o.x_op / MM:.3f} mm lies beyond "
                     f"the {pr.limit / MM:g} mm limit: F_op exceeds the bearing capacity "
                     f"F_req, so the static load alone deflects the slab past the limit "
                     f"(set op_within_limit = true to forbid it)")
    lines += ["", "Beside the compared cases under the same constraints:", "",
              optimize.static_table(res), ""]
    cmp = res.not_worse_than_feasible_cases()
    if cmp:
        lines.append("At least as good as each feasible case inside the design space: "
                     + ", ".join(f"{c} {'yes' if ok else 'NO'}" for c, ok in cmp))
    else:
        lines.append("No compared case is feasible inside the design space under these "
                     "constraints.")
    return "\n".join(lines)


def _write_result(folder: Path, res, text: str) -> list[str]:
    """Print the report and write result.json and report.txt; the files written."""
    print(text)
    _write(folder, "result.json", json.dumps(res.to_dict(), indent=2, allow_nan=False))
    _write(folder, "report.txt", text + "\n")
    return ["result.json", "report.txt"]


def _run_static(name: str, prob: optimize.StaticProblem, extras: dict, args) -> int:
    folder = Path(args.out) / name
    prog = None if args.quiet else _err
    res = optimize.solve_static(prob, progress=prog, log=_err)
    files = _write_result(folder, res, static_report(res))
    if not args.no_plots:
        from . import plots_optimize
        designs = {"optimum": res.optimum.values}
        for c in ("case1", "case4"):
            designs[c] = optimize.group_values(c)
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


def dynamic_report(res: optimize.DynamicResult) -> str:
    pr = res.problem
    o, s = res.optimum, res.start
    unit = optimize.QUANTITIES[pr.quantity][2]
    m = res.model
    lines = [
        f"Dynamic design: minimise the {pr.quantity.replace('_', ' ')} energy in the "
        f"{', '.join(f'{b:g}' for b in pr.bands)} Hz bands ({unit}), seed {pr.seed}",
        f"  model: {m['n_rail_modes']} rail modes, {m['n_slabs']} slabs, {m['n_cars']} car(s), "
        f"{m['n_states']} states ({m['artefact']}); run {pr.run.duration:g} s at "
        f"{pr.run.speed * 3.6:g} km/h; window {res.window['t_start_s']:.3f}–"
        f"{res.window['t_end_s']:.3f} s ({res.window['note']}); point x = "
        f"{res.window['point_m']:g} m",
        f"  constraints: KS (rho = {pr.ks_rho:g}) max slab <= {pr.slab_limit / MM:g} mm, max rail "
        f"<= {pr.rail_limit / MM:g} mm, wheel-load reduction <= {pr.wlr_limit:g}; K >= "
        f"{pr.K_min / KN_PER_MM:g} kN/mm over ±{pr.guard_limit / MM:g} mm",
        f"  Ipopt (L-BFGS, exact gradients by forward sensitivities): {res.ipopt['return_status']}"
        f" in {res.ipopt['iter_count']} iterations, {res.ipopt['wall_min']:.1f} min; "
        f"{res.evaluations['simulations']['nominal']} nominal + "
        f"{res.evaluations['simulations']['sensitivity']} sensitivity simulations",
        f"  start:   {optimize.fmt_design(s['values'])}",
        f"  optimum: {optimize.fmt_design(o['values'])}",
        "",
        f"{'':34s}{'start':>12s}{'optimum':>12s}",
        f"{'objective (dB)':34s}{s['objective_dB']:12.3f}{o['objective_dB']:12.3f}",
    ]
    for k, lab, form in (("slab_mm", "max slab (mm)", ".4f"), ("rail_mm", "max rail (mm)", ".4f"),
                         ("wheel_load_reduction", "wheel-load reduction", ".4f")):
        for src, what in (("ks", "KS"), ("true_max", "sampled max")):
            lines.append(f"{lab + ' ' + what:34s}{s[src][k]:12{form}}{o[src][k]:12{form}}")
    lines.append("KS minus true maximum at the optimum (relative): "
                 + ", ".join(f"{v:.2e}" for v in o["ks_minus_true_relative"]))
    lines.append(f"objective recomputed with metrics.band_rms: {o['objective_check_dB']:.6f} dB")
    fm = res.full_model
    if fm:
        lines += ["", "Full default model re-simulation (same seed):",
                  f"{'':12s}{'slab mm':>9s}{'rail mm':>9s}{'WLR':>7s}"
                  + "".join(f"{b:>8g}Hz" for b in pr.bands) + f"{'comb dB':>9s}{'safe':>6s}"]
        for n, r in fm["runs"].items():
            safe = r["complete"] and all(c["ok"] for c in r["safety"])
            lines.append(f"{n:12s}{r['max_slab_mm']:9.3f}{r['max_rail_mm']:9.3f}"
                         f"{r['wheel_load_reduction']:7.3f}"
                         + "".join(f"{r['VAL_bands_dB'][str(b)]:10.2f}" for b in pr.bands)
                         + f"{r['VAL_combined_dB']:9.2f}{'yes' if safe else 'NO':>6s}")
        ro = fm["runs"]["optimum"]
        for c in fm["runs"]:
            if c != "optimum":
                lines.append(f"optimum vs {c}: combined {'/'.join(f'{b:g}' for b in pr.bands)} "
                             f"Hz slab VAL {ro[f'VAL_combined_change_vs_{c}_dB']:+.2f} dB")
    return "\n".join(lines)


def _run_dynamic(name: str, prob: optimize.DynamicProblem, extras: dict, args) -> int:
    folder = Path(args.out) / name
    prog = None if args.quiet else _err
    if args.check_gradient:             # finite differences need tight tolerances (noise / h)
        prob = replace(prob, rtol=min(prob.rtol, 1e-10), atol=min(prob.atol, 1e-13))
    ev = optimize.DynamicEvaluator(prob, log=_err)
    if args.check_gradient:
        chk = optimize.sensitivity_check(ev)
        _write(folder, "gradient_check.json", json.dumps(metrics._jsonable(chk), indent=2))
        print(f"sensitivities vs central differences (h = {chk['h']:g}, scaled variables "
              f"{', '.join(chk['names'])}; rtol {prob.rtol:g}, atol {prob.atol:g}):")
        for fn, e in zip(chk["functions"], chk["relative_error"]):
            print(f"  {fn:12s} relative error {e:.2e}")
        print(f"results in {folder}/: gradient_check.json")
        return 0 if chk["max_relative_error"] <= 1e-4 else 1
    t0 = time.perf_counter()
    res = optimize.solve_dynamic(prob, progress=prog, log=_err, evaluator=ev)
    if extras.get("full_model", True) and not args.no_full_check:
        _err("full-model check: simulating the optimum and "
             + ", ".join(extras["cases"]) + " with the default model ...")
        optimize.full_model_check(res, extras["cases"], log=_err,
                                  integrator=integrate.Options(method=extras["method"],
                                                               progress=False))
    files = _write_result(folder, res, dynamic_report(res))
    if not args.no_plots:
        from . import plots_optimize
        designs = {"optimum": res.optimum["values"], "case1": optimize.group_values("case1"),
                   "case4": optimize.group_values("case4")}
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
