"""`fstdyn optimize SPEC.toml`: isolator / track design optimisation with Ipopt.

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
    [integrator]  method = "zhai" (default; or "cvodes"), dt (Zhai's step, s; default the
                  model's stable step), rtol = 1e-6, atol = 1e-9 (CVODES), dt_out = 5e-4
    [parameters]  SI overrides of runtime/data/track.toml (e.g. Cv = 2400.0)
    [check]       full_model = true (re-simulate the optimum and [compare] cases with the full
                  default model), method = "cvodes"

[model], [run], [irregularity], [integrator] and [parameters] are read by the readers case
files and sweep files use (runtime/case/files.py), and [design] values are checked as a case
file's [isolator]: the same bad value gets the same message in every kind of file. The keys an
optimisation cannot use ([irregularity] profile, [integrator] atol_v, method "idas") are refused.

Results in DIR/<name>/: result.json, report.txt and figures (PNG and PDF).
Exit status: 0 solved and feasible; 1 Ipopt failed or the optimum violates a constraint when
re-evaluated; 2 bad input.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import casadi as ca

from fstdyn.generated import spec as model_spec
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.case.files import toml_table
from fstdyn.runtime.core import groups, metrics
from fstdyn.runtime.core.groups import KN_PER_MM, MM
from fstdyn.runtime.errors import FileInputError, InputError
from fstdyn.runtime.optimize import design as optimize_design
from fstdyn.runtime.optimize import dynamic as optimize_dynamic
from fstdyn.runtime.optimize import static as optimize_static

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
_BY_USER = {u: n for n, (u, _, _) in optimize_design.USER.items()}
# read_irregularity's names → DynamicProblem's
_IRREGULARITY = {"k": "psd_k"}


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


def _design_value(u: str, v, where: str, label: str) -> float:
    """A design variable's value (user units → SI), in the isolator law's range."""
    n = _BY_USER[u]
    return case_files.isolator_value(u, v, where, label) * optimize_design.USER[n][1]


def _bounds(u: str, lo, hi, where: str, label: str, table: bool = False) -> tuple[float, float]:
    """[min, max] (or {min, max} when `table`) of a free design variable, SI."""
    unit = optimize_design.USER[_BY_USER[u]][2]
    lo_label, hi_label = (f"{label}.min", f"{label}.max") if table else (label, label)
    lo_si, hi_si = _design_value(u, lo, where, lo_label), _design_value(u, hi, where, hi_label)
    if not lo_si <= hi_si:
        raise InputError(label, [lo, hi], f"[min, max] with min <= max ({unit})", where)
    return lo_si, hi_si


def parse_design(d: dict, kind: str, base: str, where: str) -> optimize_design.Design:
    """The [design] table: free variables with bounds (and start), fixed values (SI); every
    value in the isolator law's range, as [isolator] of a case file checks it."""
    bvals = optimize_design.group_values(base)
    if "design" not in d:
        free = optimize_design.VARIABLES if kind == "static" else ("Kv", "alpha", "l_hat")
        return optimize_design.default_design(base, free)
    t = toml_table(d, "design", tuple(_BY_USER), where)
    free, fixed, start = {}, {}, {}
    for u, n in _BY_USER.items():
        unit = optimize_design.USER[n][2]
        label = f"[design] {u}"
        if u not in t:
            fixed[n] = bvals[n]
            continue
        v = t[u]
        if v == "free":
            lo, hi = optimize_design.DEFAULT_BOUNDS[n]
            free[n] = (lo, hi)
            start[n] = min(max(bvals[n], lo), hi)
        elif isinstance(v, list):
            if len(v) != 2:
                raise InputError(label, v, f"[min, max] in {unit}", where)
            free[n] = lo, hi = _bounds(u, v[0], v[1], where, label)
            start[n] = min(max(bvals[n], lo), hi)
        elif isinstance(v, dict):
            case_files.check_table(label, v, ("min", "max", "start"), where)
            if "min" not in v or "max" not in v:
                raise InputError(label, v, "a table with min and max (and optionally start)",
                                 where)
            free[n] = lo, hi = _bounds(u, v["min"], v["max"], where, label, table=True)
            if "start" in v:
                start[n] = _design_value(u, v["start"], where, f"{label}.start")
                if not lo <= start[n] <= hi:
                    raise InputError(f"{label}.start", v["start"], f"within [min, max] = "
                                     f"[{v['min']:g}, {v['max']:g}] {unit}", where)
            else:
                start[n] = min(max(bvals[n], lo), hi)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            fixed[n] = _design_value(u, v, where, label)
        else:
            raise InputError(label, v, f"a number (fixed), [min, max], {{min, max, start}} or "
                             f"\"free\" ({unit})", where)
    if not free:
        raise InputError("[design]", "no free variable", "at least one variable with bounds",
                         where)
    return optimize_design.Design(free=free, fixed=fixed, start=start)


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
        for k, v in t["ipopt"].items():
            if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                raise InputError(f"[solver.ipopt] {k}", v, "a number or a string (Ipopt's "
                                 "yes/no options take \"yes\" or \"no\")", where)
        out["ipopt_options"] = check_ipopt_options(dict(t["ipopt"]), where)
    return out


def check_ipopt_options(options: dict, where: str) -> dict:
    """The options, if Ipopt knows each name and takes its value's type (InputError naming the
    option otherwise): a throwaway solver of one variable is made with them (milliseconds)."""
    x = ca.SX.sym("x")
    for k, v in options.items():
        try:
            ca.nlpsol("check", "ipopt", {"x": x, "f": x * x},
                      {"ipopt": {"print_level": 0, "sb": "yes", k: v}, "print_time": False})
        except RuntimeError as exc:
            why = str(exc).strip().splitlines()[-1].split(": ", 1)[-1]
            raise InputError(f"[solver.ipopt] {k}", v, f"an option Ipopt knows, with a value "
                             f"of its type (Ipopt: {why})", where) from None
    return options


def _cases(d: dict, where: str, default) -> tuple:
    t = toml_table(d, "compare", ("cases",), where)
    cases = t.get("cases", list(default))
    if not isinstance(cases, list) or not all(isinstance(c, str) for c in cases):
        raise InputError("[compare] cases", cases, "a list of shipped group names", where)
    out = []
    for c in cases:
        out.append(groups.shipped().get(c).name)           # InputError for unknown names
    return tuple(out)


#: The 1/3-octave bands a case is analysed in (Hz): an objective band must be one of them.
ANALYSIS_RANGE_HZ = (1.0, 200.0)


def check_train_fits(spec: model_spec.ModelSpec, where: str) -> None:
    """InputError unless the train, at its start position, stands on the modelled rail with
    the default margin at both ends (the design load's static solve needs every wheel on it)."""
    need = spec.train_span() + 2 * model_spec.RunSpec().margin
    if need > spec.rail_length:
        raise InputError("[operating_point.model]", f"{spec.slab.n_slabs} slabs",
                         f"a track longer than the train: the train spans "
                         f"{spec.train_span():.1f} m and needs {need:.1f} m of rail with the "
                         f"margins, the track has {spec.rail_length:.1f} m (raise "
                         "slab.n_slabs or lower train.n_cars)", where)


def load(path) -> tuple[str, str, object, dict]:
    """(kind, name, problem, extras) of an optimisation spec file (validated, SI)."""
    p = Path(path)
    if not p.is_file():
        raise FileInputError(p, "no such optimisation spec")
    d = groups.read_toml(p)
    where = f"file {str(p)!r}"
    kind = d.get("kind", "static")
    if not isinstance(kind, str) or kind not in _TOP:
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
        kw: dict = {"design": design, **cons, **sol}
        F = op.get("F_op_kN", "model")
        if F != "model":
            kw["F_op"] = _num("[operating_point] F_op_kN", F, where) * 1e3
        if "case" in op:
            if not isinstance(op["case"], str):
                raise InputError("[operating_point] case", op["case"], "a shipped group name",
                                 where)
            kw["F_op_case"] = groups.shipped().get(op["case"]).name
        if "model" in op:
            model = case_files.read_model(op["model"], where, "[operating_point.model]")
            kw["F_op_spec"], notes = case_files.build_spec(model)
            extras["notes"] = notes
            if F == "model":                      # the design load stands the train on it
                check_train_fits(kw["F_op_spec"], where)
        kw["compare"] = _cases(d, where, optimize_static.StaticProblem().compare)
        prob = optimize_static.StaticProblem(**kw)
        prob.check()
        return kind, case_files.safe_name(name), prob, extras
    # dynamic: the tables shared with case and sweep files have one reader each
    spec, notes = case_files.build_spec(case_files.read_model(d.get("model", {}), where))
    extras["notes"] = notes
    run_t = case_files.read_run(d.get("run", {}), where)
    run = model_spec.RunSpec()
    if "speed_kmh" in run_t:
        run = replace(run, speed=run_t["speed_kmh"] / 3.6)
    if "duration_s" in run_t:
        run = replace(run, duration=run_t["duration_s"])
    if "margin_m" in run_t:
        run = replace(run, margin=run_t["margin_m"])
    kw = {"design": design, "spec": spec, "run": run, **cons, **sol}
    win = toml_table(d, "window", ("start_s", "end_s"), where)
    if win:
        if set(win) != {"start_s", "end_s"}:
            raise InputError("[window]", win, "both start_s and end_s", where)
        kw["window"] = (_num("[window] start_s", win["start_s"], where, False),
                        _num("[window] end_s", win["end_s"], where))
    case_files.refuse(d.get("irregularity"), "[irregularity]", ("profile",), "only in a case "
                      "file (the optimisation runs on an FRA class sample)", where)
    irr = case_files.read_irregularity(d.get("irregularity", {}), where)
    kw.update({_IRREGULARITY.get(k, k): v for k, v in irr.items()})
    obj = toml_table(d, "objective", ("quantity", "bands_hz", "point"), where)
    if "quantity" in obj:
        q = obj["quantity"]
        if not isinstance(q, str) or q not in optimize_dynamic.QUANTITIES:
            raise InputError("[objective] quantity", obj["quantity"],
                             " or ".join(optimize_dynamic.QUANTITIES), where)
        kw["quantity"] = obj["quantity"]
    if "bands_hz" in obj:
        bl = obj["bands_hz"]
        if not isinstance(bl, list) or not bl:
            raise InputError("[objective] bands_hz", bl, "a non-empty list of 1/3-octave "
                             "band labels (Hz)", where)
        allb = metrics.third_octave_bands(*ANALYSIS_RANGE_HZ)
        for b in bl:
            try:
                allb.index(_num("[objective] bands_hz", b, where))
            except ValueError:
                raise InputError("[objective] bands_hz", b, "a nominal 1/3-octave band label "
                                 f"within {ANALYSIS_RANGE_HZ[0]:g}-{ANALYSIS_RANGE_HZ[1]:g} Hz, "
                                 "the bands every case is analysed in (e.g. 8, 10, 12.5)",
                                 where) from None
        kw["bands"] = tuple(float(b) for b in bl)
    if "point" in obj:
        kw["point"] = _int("[objective] point", obj["point"], where, 0)
    case_files.refuse(d.get("integrator"), "[integrator]", ("atol_v",),
                      "only in a case or sweep file (IDAS's velocity tolerance; the dynamic "
                      "design integrates with Zhai's method or CVODES)", where)
    kw.update(case_files.read_integrator(d.get("integrator", {}), where))
    if kw.get("method", "zhai") not in optimize_dynamic.METHODS:
        raise InputError("[integrator] method", kw["method"], " or ".join(f'"{m}"' for m in optimize_dynamic.METHODS)
                         + " (the forward sensitivities run on these; [check] method chooses the "
                         "full-model check's integrator)", where)
    if "dt" in kw and kw.get("method", "zhai") != "zhai":
        raise InputError("[integrator] dt", kw["dt"], 'only with method = "zhai" (CVODES '
                         "chooses its own steps within rtol and atol)", where)
    kw["overrides"] = case_files.read_parameters(d.get("parameters", {}), where)
    chk = toml_table(d, "check", ("full_model", "method"), where)
    extras["full_model"] = _bool("[check] full_model", chk.get("full_model", True), where)
    extras["method"] = case_files.method("[check] method", chk.get("method", "cvodes"), where)
    extras["cases"] = _cases(d, where, ("case1", "case4"))
    prob = optimize_dynamic.DynamicProblem(**kw)
    try:
        if prob.window is None:
            case_run.check_run(prob.spec, prob.run)
        else:
            model_spec.validate_run(prob.spec, prob.run)
    except InputError as exc:                 # name the file's key, not the run's field
        if exc.parameter == "duration" and exc.where is None:
            raise InputError("[run] duration_s", exc.value, exc.allowed, where) from None
        raise
    return kind, case_files.safe_name(name), prob, extras
