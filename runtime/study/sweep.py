"""Parameter sweeps: a grid or a seeded Latin hypercube over isolator and track parameters,
each point optionally an ensemble; the sweep file reader.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path

from fstdyn.runtime import provenance
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import groups, irregularity, metrics
from fstdyn.runtime.errors import FileInputError, InputError
from fstdyn.runtime.study.ensemble import seed_list, statistics
from fstdyn.runtime.study.execution import run_study, unique_tasks
from fstdyn.runtime.study.stats import STATS_VERSION, latin_hypercube
from fstdyn.runtime.study.tables import (
    CONFIG_COLUMNS,
    change_columns,
    metric_columns,
    run_row,
    time_split,
    write_json,
    write_table,
    write_timing,
)
from fstdyn.runtime.study.tasks import RunTask, run_configuration

# ================================================================================ sweeps
ISOLATOR_KEYS = case_files.ISOLATOR_KEYS
SWEEP_TOP = ("name", "base", "baseline", "seeds", "seed0", "design", "parameters", "plot",
             "model", "run", "integrator")
#: Parameters of the isolator design (replaced by the baseline's in its runs); the rest
#: (speed, class, track parameters) are conditions the baseline shares.
DESIGN_KEYS = ISOLATOR_KEYS + ("Cv",)


@dataclass
class Sweep:
    name: str
    base: case_config.CaseConfig
    baseline: case_config.CaseConfig | None
    seeds: list
    method: str                       # grid | lhs
    parameters: dict                  # name -> list of values (grid / discrete) or (lo, hi)
    points: list                      # list of {name: value} in user units
    plot: dict
    lhs_seed: int = 0
    source: str = ""                  # the sweep file


def _value(name: str, x, where: str, label: str):
    """One value of swept parameter `name`, checked as the table it belongs to would check it
    ([isolator], [run] speed_kmh, [irregularity] class or [parameters])."""
    if name in ISOLATOR_KEYS:
        return case_files.isolator_value(name, x, where, label)
    if name == "speed_kmh":
        return case_files.positive(label, x, where, "km/h")
    if name == "class":
        return case_files.track_class(label, x, where)
    return case_files.parameter_value(name, x, where, label)


def _values(name: str, v, method: str, where: str):
    """A grid's list of values, or an lhs range (lo, hi) / list of discrete values."""
    discrete = isinstance(v, dict) or name == "class" or method == "grid"
    label = f"[parameters] {name}"
    if isinstance(v, dict):
        if set(v) != {"values"}:
            raise InputError(label, v, "a list, or {values = [...]}", where)
        v, label = v["values"], f"{label}.values"
    if not isinstance(v, list) or not v:
        raise InputError(label, v, "a non-empty list of finite numbers", where)
    v = [_value(name, x, where, label) for x in v]   # types and ranges, as their tables check
    if discrete:
        return [float(x) if name != "class" else int(x) for x in v]
    if len(v) != 2 or not v[0] < v[1]:
        raise InputError(label, v, "[low, high] with low < high (lhs range), or "
                         "{values = [...]} for discrete values", where)
    return (float(v[0]), float(v[1]))


def _sweep_names() -> tuple:
    return ISOLATOR_KEYS + ("Cv", "speed_kmh", "class") + tuple(
        n for n in case_files.parameter_names() if n != "Cv")


def read_sweep(path, args=None) -> Sweep:
    """Read and validate a sweep file (format: docs/user-guide.md, "Sweep files"); command-line flags
    (--method, --spec, --duration, ...) apply on top of its tables."""
    p = Path(path)
    if not p.is_file():
        raise FileInputError(p, "no such sweep file")
    d, where, name = case_files.read_named(p, SWEEP_TOP)

    def case_path(key, c):
        if not isinstance(c, str):
            raise InputError(key, c, "a case name or a case file", where)
        q = Path(c)
        return str(p.parent / q) if c.lower().endswith(".toml") and not q.is_absolute() else c

    # the shared tables: read once, applied on top of the base (and baseline) case
    model = case_files.read_model(d.get("model", {}), where)
    case_files.refuse(d.get("run"), "[run]", ("margin_m",), case_files.MARGIN_ONLY, where)
    run = case_files.read_run(d.get("run", {}), where)
    integ = case_files.read_integrator(d.get("integrator", {}), where)

    def settings(key, case):
        s = case_files.resolve(case_path(key, case))
        s.model = case_files.merge_tables(s.model, model)
        s.speed_kmh = run.get("speed_kmh", s.speed_kmh)
        s.duration_s = run.get("duration_s", s.duration_s)
        s.integrator.update(integ)
        if args is not None:
            s = case_files.apply_flags(s, args)
        cfg, _ = case_files.to_config(s, progress=False)
        if cfg.profile_csv:
            raise InputError(key, case, "an FRA class sample (a measured profile has no "
                             "seeds to sweep)", where)
        return cfg

    base = settings("base", d.get("base", "case1"))
    baseline = settings("baseline", d["baseline"]) if "baseline" in d else None
    seeds_n = d.get("seeds", 1)
    if isinstance(seeds_n, bool) or not isinstance(seeds_n, int) or seeds_n < 1:
        raise InputError("seeds", seeds_n, "an integer >= 1 (realisations per point)", where)
    seed0 = case_files.seed("seed0", d.get("seed0", irregularity.DEFAULT_SEED), where)
    design = case_files.toml_table(d, "design", ("method", "samples", "seed"), where)
    method = design.get("method", "grid")
    if method not in ("grid", "lhs"):
        raise InputError("[design] method", method, "grid or lhs", where)
    params = d.get("parameters", {})
    if not isinstance(params, dict) or not params:
        raise InputError("[parameters]", params, "a table of at least one parameter", where)
    known = _sweep_names()
    values = {}
    for k, v in params.items():
        if k not in known:
            raise InputError("[parameters] key", k, f"one of {', '.join(known)}", where)
        values[k] = _values(k, v, method, where)
    lhs_seed = 0
    if method == "grid":
        if "samples" in design:
            raise InputError("[design] samples", design["samples"], "only with method = lhs",
                             where)
        points = [dict(zip(values, combo)) for combo in itertools.product(*values.values())]
    else:
        n = design.get("samples")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError("[design] samples", n if n is not None else groups.MISSING,
                             "an integer >= 1 (lhs points)", where)
        lhs_seed = case_files.seed("[design] seed", design.get("seed", 0), where)
        u = latin_hypercube(n, len(values), lhs_seed)
        points = []
        for row in u:
            pt = {}
            for (k, v), x in zip(values.items(), row):
                pt[k] = v[0] + x * (v[1] - v[0]) if isinstance(v, tuple) else \
                    v[min(int(x * len(v)), len(v) - 1)]
            points.append(pt)
    plot = case_files.toml_table(d, "plot", ("x", "y", "z"), where)
    names = list(values)
    plot = {"x": plot.get("x", names[0]), "y": plot.get("y", names[1] if len(names) > 1 else None),
            "z": plot.get("z", "dVAL_peak_dB" if baseline else "VAL_peak_dB")}
    for axis in ("x", "y"):
        if plot[axis] is not None and plot[axis] not in names:
            raise InputError(f"[plot] {axis}", plot[axis], f"a swept parameter ({', '.join(names)})",
                             where)
    zcols = metric_columns(metrics.third_octave_bands().nominal, baseline is not None)
    if plot["z"] not in zcols:
        raise InputError("[plot] z", plot["z"], "a metric column of sweep.csv, e.g. "
                         "dVAL_peak_dB, VAL_peak_dB, dVAL_10Hz_dB, max_slab_slab_mm", where)
    sw = Sweep(name=case_files.safe_name(name), base=base, baseline=baseline,
               seeds=seed_list(seeds_n, seed0), method=method, parameters=values,
               points=points, plot=plot, lhs_seed=lhs_seed, source=str(p))
    for i, _ in enumerate(points):          # every point must make a valid run (fail early)
        case_run.check_run(point_config(sw, i).spec, point_config(sw, i).run)
    return sw


def point_config(sw: Sweep, i: int, seed: int | None = None) -> case_config.CaseConfig:
    """The configuration of sweep point i: the base with the point's values (user units)."""
    pt, base = sw.points[i], sw.base
    iso = base.isolator_values()
    user = {"Kv_kN_per_mm": iso["Kv"] / groups.KN_PER_MM, "alpha": iso["alpha"],
            "L_mm": iso["L"] / groups.MM, "l_hat": iso["l_hat"]}
    user.update({k: v for k, v in pt.items() if k in ISOLATOR_KEYS})
    g = groups.make_group("point", user["Kv_kN_per_mm"], user["alpha"], user["L_mm"],
                          user["l_hat"], where=f"sweep point {i}")
    over = {**base.overrides, **{k: float(v) for k, v in pt.items()
                                 if k not in ISOLATOR_KEYS + ("speed_kmh", "class")}}
    for k, v in over.items():
        case_files.parameter_value(k, v, f"sweep point {i}")
    run = base.run
    if "speed_kmh" in pt:            # same travel distance as the base run: T scales with 1/v
        v = case_files.positive("speed_kmh", pt["speed_kmh"], f"sweep point {i}", "km/h") / 3.6
        run = replace(run, speed=v, duration=case_files.same_distance_duration(run.duration,
                                                                               run.speed, v))
    return replace(base, case="point", isolator={"Kv": g.Kv, "alpha": g.alpha, "L": g.L,
                                                 "l_hat": g.l_hat},
                   overrides=over, run=run,
                   track_class=int(pt.get("class", base.track_class)),
                   seed=base.seed if seed is None else seed, source=f"sweep point {i}")


def baseline_config(sw: Sweep, point: case_config.CaseConfig) -> case_config.CaseConfig:
    """The baseline design under a point's conditions (speed, class, seed, track values)."""
    b = sw.baseline
    over = {k: v for k, v in point.overrides.items() if k not in DESIGN_KEYS}
    if "Cv" in b.overrides:
        over["Cv"] = b.overrides["Cv"]
    return replace(b, overrides=over, run=point.run, track_class=point.track_class,
                   seed=point.seed)


def point_inputs(i: int, cfg: case_config.CaseConfig, role: str = "point") -> dict:
    iso = cfg.isolator_values()
    vals = case_run.parameter_values(cfg)
    return {"point": i if role == "point" else "baseline", "Kv_kN_per_mm": iso["Kv"] / 1e6,
            "alpha": iso["alpha"], "L_mm": iso["L"] * 1e3, "l_hat": iso["l_hat"],
            "Cv": vals["Cv"], "speed_kmh": round(cfg.run.speed * 3.6, 9), "class": cfg.track_class,
            **{k: v for k, v in cfg.overrides.items() if k != "Cv"}}


def sweep_tasks(sw: Sweep) -> tuple[list, list]:
    """(point tasks, baseline tasks): every point × seed, and the baseline runs they need
    (shared by the points with the same conditions)."""
    pts, bases = [], []
    for i in range(len(sw.points)):
        for s in sw.seeds:
            cfg = point_config(sw, i, s)
            pts.append(RunTask(cfg, point_inputs(i, cfg)))
            if sw.baseline is not None:
                b = baseline_config(sw, cfg)
                bases.append(RunTask(b, point_inputs(i, b, "baseline")))
    return pts, unique_tasks(bases)


INPUT_COLUMNS = ("point", "Kv_kN_per_mm", "alpha", "L_mm", "l_hat", "Cv", "speed_kmh", "class")
POINT_METRICS = ("max_slab_slab_mm", "max_rail_slab_mm", "wheel_load_reduction", "VAL_peak_dB",
                 "resonance_band_hz")


def sweep_result(sw: Sweep, records: dict) -> dict:
    """Rows (one per run: points, then baseline runs), per-point statistics and columns."""
    pts, bases = sweep_tasks(sw)
    base_by = {}
    if sw.baseline is not None:
        for t in pts:
            base_by[t.key] = baseline_config(sw, t.cfg).key()
    nominal = next((r["bands"]["nominal_hz"] for r in records.values() if r.get("bands")),
                   metrics.third_octave_bands().nominal.tolist())
    extra = sorted({k for t in pts for k in t.inputs if k not in INPUT_COLUMNS})
    columns = list(INPUT_COLUMNS) + extra + ["seed", "status", "error"] + \
        [c for c in CONFIG_COLUMNS if c not in INPUT_COLUMNS] + \
        metric_columns(nominal, sw.baseline is not None)
    rows = [run_row(t, records.get(t.key), records.get(base_by.get(t.key, ""))) for t in pts]
    rows += [run_row(t, records.get(t.key)) for t in bases]
    zcols = list(POINT_METRICS) + ([sw.plot["z"]] if sw.plot["z"] not in POINT_METRICS else []) \
        + (change_columns() if sw.baseline is not None else [])
    zcols = list(dict.fromkeys(zcols))
    points = []
    for i, pt in enumerate(sw.points):
        rs = [r for r in rows if r["point"] == i]
        ok = [r for r in rs if r["status"] == "ok"]
        rec = {**{k: rs[0][k] for k in list(INPUT_COLUMNS) + extra if k in rs[0]},
               "n_ok": len(ok), "n_failed": sum(1 for r in rs if r["status"] == "failed"),
               "errors": "; ".join(sorted({r["error"] for r in rs if r["error"]}))}
        for col in zcols:                 # % changes: geometric means from log ratios
            dsc = statistics(col)([r.get(col, math.nan) for r in ok])
            rec[col] = dsc["mean"]
            for k in ("ci_low", "ci_high", "half_width"):
                rec[f"{col}_{k}"] = dsc[k]
        points.append(rec)
    pcols = list(INPUT_COLUMNS) + extra + ["n_ok", "n_failed"] + \
        [c for col in zcols for c in (col, f"{col}_ci_low", f"{col}_ci_high",
                                      f"{col}_half_width")] + ["errors"]
    return {"rows": rows, "columns": columns, "points": points, "point_columns": pcols,
            "timing": time_split([records[t.key] for t in pts + bases if t.key in records])}


def sweep_configuration(sw: Sweep) -> dict:
    """What a sweep's provenance records: the sweep file, the design (method, parameters,
    points in user units, seeds), the full configuration of the base and baseline cases
    (model spec, run, integrator, isolator, irregularity; SI) and each run's key, point and
    seed (as in sweep.csv)."""
    def case(cfg):
        if cfg is None:
            return None
        d = run_configuration(cfg)
        for k in ("seed", "key"):
            d.pop(k, None)
        return d
    pts, bases = sweep_tasks(sw)
    return {"study": "sweep", "file": sw.source, "name": sw.name, "method": sw.method,
            "lhs_seed": sw.lhs_seed, "parameters": {k: list(v) for k, v in sw.parameters.items()},
            "points": sw.points, "seeds": sw.seeds, "plot": sw.plot, "base": case(sw.base),
            "baseline": case(sw.baseline),
            "runs": [{"key": t.key, "point": t.inputs["point"], "case": t.cfg.case,
                      "seed": t.cfg.seed} for t in pts + bases]}


def run_sweep(sw: Sweep, folder: Path, backend, *, max_runs: int | None = None,
              retry_failed: bool = False, others: Path | None = None, log=None) -> dict:
    """Simulate the runs of a sweep not yet on disk (with `others`, runs finished in the
    studies under it are copied in: execution.run_study), then write its tables into `folder`:
    runs/, sweep.csv (one row per run), points.csv (per point: means and 95 % half-widths),
    timing.csv, sweep.json (the design, counts, timing and provenance) and provenance.json.

    Returns :func:`sweep_result` plus sweep (the Sweep), folder, files (names written), runs
    (how many), failed, missing, interrupted and lost (why the scheduler was lost, or None)."""
    folder = Path(folder)
    pts, bases = sweep_tasks(sw)
    tasks = unique_tasks(bases + pts)
    out = run_study(tasks, folder, backend, max_runs=max_runs, retry_failed=retry_failed,
                    others=others, log=log)
    result = sweep_result(sw, out.records)
    paths = [write_table(folder / "sweep.csv", result["rows"], result["columns"]),
             write_table(folder / "points.csv", result["points"], result["point_columns"]),
             write_timing(folder / "timing.csv", tasks, out.records)]
    prov = provenance.provenance(sweep_configuration(sw))
    design = {"results_version": STATS_VERSION, "name": sw.name, "method": sw.method, "lhs_seed": sw.lhs_seed,
              "parameters": {k: list(v) for k, v in sw.parameters.items()},
              "points": sw.points, "seeds": sw.seeds, "base": sw.base.case,
              "baseline": sw.baseline.case if sw.baseline else None, "plot": sw.plot,
              "runs": len(tasks), "failed": out.failed, "timing_s": result["timing"],
              "provenance": prov}
    paths.append(write_json(folder / "sweep.json", design))
    paths.append(write_json(folder / "provenance.json", prov))
    result.update(sweep=sw, folder=folder, files=[p.name for p in paths], runs=len(tasks),
                  failed=out.failed, missing=len(tasks) - len(out.records),
                  interrupted=out.interrupted, lost=out.lost)
    return result
