"""`make bench`: wall time of CVODES, IDAS and Zhai's explicit method on the same generated model.

Writes a JSON report: wall time per simulated second (median of repeats), the ratios between
integrators measured in the same run, integrator statistics, peak memory, accuracy against a
tight reference, the convergence of IDAS's Newton iteration against the age of its Newton
matrix, the default run at twice the rail modes (Zhai against IDAS, the whole
duration), and wall time against the number of rail modes. Machines are shared and
noisy: compare the ratios, not the absolute seconds.

With ``--markdown PATH`` the report is also rendered as a Markdown page
(:func:`performance_markdown`), and ``--from JSON --markdown PATH`` renders an existing report
without running anything: `make bench` writes results/bench.json, then docs/performance.md
from it.
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import time
from dataclasses import asdict, replace
from pathlib import Path

import casadi as ca
import numpy as np

from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime import bench_commands
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.core import integrate, metrics, processes, statics
from fstdyn.runtime.core.buffers import BufferCall
from fstdyn.runtime.core.model import Model


def _metrics(r: integrate.Result) -> dict:
    fs = 1.0 / (r.t[1] - r.t[0])
    bands = metrics.third_octave_bands(10.0, 100.0)
    return {"max_wheel_force_N": float(np.max(r.outputs["P_w"])),
            "max_slab_mm": float(np.max(np.abs(r.outputs["Z_s"]))) * 1e3,
            "slab_acc_rms": float(np.std(r.outputs["A_s"][:, 6])),
            "iso_force_rms": float(np.std(r.outputs["F_iso"][:, 2])),
            "VAL_10_100_dB": metrics.val_db(metrics.band_rms(r.outputs["A_s"][:, 6], fs, bands)).tolist(),
            "F_iso_band_N": metrics.band_rms(r.outputs["F_iso"][:, 2], fs, bands).tolist()}


def _accuracy(m: dict, ref: dict) -> dict:
    rel = lambda k: abs(m[k] - ref[k]) / abs(ref[k])
    a, b = np.array(m["VAL_10_100_dB"]), np.array(ref["VAL_10_100_dB"])
    ok = np.isfinite(a) & np.isfinite(b)                 # a short window leaves low bands empty
    dval = np.max(np.abs(a - b)[ok]) if ok.any() else np.nan
    fa, fb = np.array(m["F_iso_band_N"]), np.array(ref["F_iso_band_N"])
    ok = (fa > 0) & (fb > 0)
    dF = np.max(np.abs(20 * np.log10(fa[ok] / fb[ok]))) if ok.any() else np.nan
    return {"max_wheel_force_rel": rel("max_wheel_force_N"), "max_slab_rel": rel("max_slab_mm"),
            "slab_acc_rms_rel": rel("slab_acc_rms"), "VAL_max_dB": float(dval),
            "iso_force_bands_max_dB": float(dF)}


def _run(m, p, x0, opt, duration, repeats):
    walls, res = [], None
    for _ in range(repeats):
        res = integrate.simulate(m, p, x0, 0.0, duration, opt)
        if res.failure:
            return None, res
        walls.append(res.wall)
    return statistics.median(walls), res


def compile_deferred(m: Model) -> float | None:
    """Compile the model's deferred library (the IDAS functions, fwd1_ode) if it is not yet,
    so that no timed run pays it; its wall time (s), None without one."""
    t0 = time.perf_counter()
    try:
        m.library_of("fwd1_ode")
    except LookupError:
        return None
    return time.perf_counter() - t0


def case_setup(spec: ModelSpec, case: str = "case4"):
    m = Model.load(spec)
    compile_deferred(m)
    cfg = case_config.CaseConfig(case=case, spec=spec)
    p = case_run.parameters(m, cfg)[0]
    t0 = time.perf_counter()
    x0 = statics.solve(m, p).x
    return m, p, x0, time.perf_counter() - t0


def bench_default(duration: float, repeats: int) -> dict:
    t0 = time.perf_counter()
    m, p, x0, t_static = case_setup(ModelSpec())
    lib = m.manifest.library
    out = {"model": {"n_states": m.n_x, "rail_modes": m.layout.n_rail_modes,
                     "generation_s": m.manifest.generation_seconds,
                     "build": asdict(lib) if lib is not None else None},
           "setup_s": {"load_and_static": time.perf_counter() - t0, "static": t_static},
           "duration_s": duration, "integrators": {}}
    ref_opt = integrate.Options(method="zhai", dt=1.25e-5, progress=False, chunk=duration)
    ref = _metrics(integrate.simulate(m, p, x0, 0.0, duration, ref_opt))
    out["reference"] = {"method": "zhai", "dt": 1.25e-5, **ref}
    configs = {k: (integrate.Options(method=k, progress=False, chunk=duration), duration)
               for k in ("zhai", "cvodes", "idas")}
    for name, (opt, dur) in configs.items():
        wall, r = _run(m, p, x0, opt, dur, repeats)
        rec = {"simulated_s": dur, "options": {k: v for k, v in vars(opt).items() if k != "progress"},
               "stats": r.stats, "failure": r.failure}
        if wall is not None:
            rec["wall_s"] = wall
            rec["wall_per_simulated_s"] = wall / dur
            rec["setup_s"] = r.stats.get("setup_s", 0.0)       # CasADi integrator construction
            rec["wall_per_simulated_s_without_setup"] = (wall - rec["setup_s"]) / dur
            if dur == duration:
                rec["accuracy_vs_reference"] = _accuracy(_metrics(r), ref)
        out["integrators"][name] = rec
    z = out["integrators"]["zhai"].get("wall_per_simulated_s")
    out["ratios_explicit_over_implicit"] = {
        k: z / v["wall_per_simulated_s"] for k, v in out["integrators"].items()
        if k != "zhai" and "wall_per_simulated_s" in v and z}
    return out


def _row(n: int, duration: float, ref_divisor: int, names: tuple[str, ...], repeats: int = 1) -> dict:
    """Case 4 with n rail modes over `duration`: each integrator's wall time per simulated second
    (construction excluded; median of `repeats`, the integrators taking turns, so that a slow
    spell of the shared machine does not fall on one of them only) and accuracy against Zhai
    at its default step (integrate.zhai_dt) / ref_divisor."""
    spec = replace(ModelSpec(), rail=replace(ModelSpec().rail, n_modes=n))
    m, p, x0, _ = case_setup(spec)
    dt = integrate.zhai_dt(m, p, x0)                 # the step a run takes by default
    row = {"rail_modes": n, "half_wavelength_m": m.layout.rail_length / n, "zhai_dt": dt,
           "duration_s": duration, "reference": {"method": "zhai", "dt": dt / ref_divisor}}
    ref_opt = integrate.Options(method="zhai", dt=dt / ref_divisor, progress=False, chunk=duration)
    ref = _metrics(integrate.simulate(m, p, x0, 0.0, duration, ref_opt))
    opts = {k: integrate.Options(method=k, progress=False, chunk=duration, **({"dt": dt} if k == "zhai" else {}))
            for k in names}
    walls: dict[str, list[float]] = {k: [] for k in names}
    last: dict[str, integrate.Result] = {}
    for _ in range(repeats):
        for name in names:
            if name in last and last[name].failure:
                continue
            r = last[name] = integrate.simulate(m, p, x0, 0.0, duration, opts[name])
            if r.failure is None:
                walls[name].append((r.wall - r.stats.get("setup_s", 0.0)) / duration)
    for name in names:
        r, ok = last[name], last[name].failure is None
        row[name] = {"wall_per_simulated_s": statistics.median(walls[name]) if ok else None,
                     "wall_per_simulated_s_repeats": walls[name],
                     "setup_s": r.stats.get("setup_s", 0.0), "stats": r.stats, "failure": r.failure,
                     "accuracy_vs_reference": _accuracy(_metrics(r), ref) if ok else None}
    zw = row["zhai"]["wall_per_simulated_s"]
    for k in names[1:]:
        w = row[k]["wall_per_simulated_s"]
        row[f"ratio_explicit_over_{k}"] = zw / w if zw and w else None
    print(f"  {n} modes, {duration} s: zhai dt {dt:.2e} s, " + ", ".join(
        f"{k} {row[k]['wall_per_simulated_s'] and round(row[k]['wall_per_simulated_s'], 2)} s/s"
        for k in names), flush=True)
    return row


def bench_generation(n_modes: int | None = None) -> dict:
    """Generating a model from a cold store: the default model (or `n_modes` rail modes) into
    an empty temporary store, in this process (run it in a fresh one): wall time of the load
    that generates it, the manifest's split, and the artefact's size on disk."""
    import os
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FSTDYN_GENERATED"] = tmp
        spec = ModelSpec() if n_modes is None else replace(
            ModelSpec(), rail=replace(ModelSpec().rail, n_modes=n_modes))
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        m = Model.load(spec)
        wall = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in m.artefact.path.iterdir() if f.is_file())
        lib = m.manifest.library
        return {"rail_modes": m.layout.n_rail_modes, "wall_s": wall,
                "symbolic_s": m.manifest.generation_seconds,
                "compile_s": lib.compile_seconds if lib is not None else None,
                "artefact_MB": size / 1e6, "load_average_1min_before": load0,
                # what the first IDAS or CVODES run on the model adds, once
                "first_use_compile_s": compile_deferred(m)}


#: Each timed section runs in a new process: a process that has already run other models keeps
#: their memory, and in one the 860-mode run measured IDAS 7 % slower than Zhai, against 6 %
#: faster in a new process (the two taking turns in both).
fresh = processes.in_new_process


def bench_modes(counts: list[int], duration: float) -> list[dict]:
    """Wall time and accuracy against rail modes on a short window (the reference is Zhai at an
    eighth of its default step), each count in a new process."""
    return [fresh(_row, n, duration, 8, ("zhai", *IMPLICIT)) for n in counts]


def bench_twice_full(base_modes: int, duration: float, repeats: int = 3) -> dict:
    """The default run (case 4, whole duration) with twice the rail modes: Zhai at its default
    step against IDAS, each against Zhai at half that step, medians of `repeats`. CVODES
    (19 s/s at 860 modes) is left to the scan's 1 s window."""
    return _row(2 * base_modes, duration, 2, ("zhai", "idas"), repeats)


def newton_matrix_age(m: Model, p: np.ndarray, x0: np.ndarray, h: float, order: int = 4,
                      ages_ms=(0.0, 1.0, 2.0, 5.0, 10.0)) -> dict:
    """How fast IDAS's modified Newton iteration converges with a Newton matrix evaluated
    `age` ms before the current step: the spectral radius of I - M(t - age)^-1 M(t), M = cj I - J
    the compiled approximation at cj = (1 + 1/2 + ... + 1/order) / h, on states of an IDAS run
    (0.5 ms apart, from t = 50 ms). The same radius with only the contact rows and columns taken
    at t (the rest stale) shows where the change comes from: the wheels move along the rail modes."""
    jac = m.idas_jacobian()
    if jac is None:
        return {"error": "no compiled IDAS oracle"}
    dt_out, n = 5e-4, 100 + int(max(ages_ms) / 0.5) + 1
    F = integrate.Buffered(integrate.sundials_integrator(m, p, integrate.Options(method="idas", progress=False), n))
    args = integrate.IdasLayout(m).start(integrate.Outputs(m, p), x0, 0.0, p)
    pe = args["p"]
    X, Z, _ = F(args)
    cj = sum(1.0 / j for j in range(1, order + 1)) / h
    nx, nz = X.shape[0], m.n_z

    def newton_matrix(k):
        out = dict(zip(jac.name_out(), jac((k + 1) * dt_out, X[:, k], Z[:, k], pe, np.zeros(0), 0, 0, 0, 0)))
        ox, oz, ax, az = (np.array(ca.densify(out[b])) for b in ("jac_ode_x", "jac_ode_z", "jac_alg_x", "jac_alg_z"))
        return np.block([[cj * np.eye(nx) - ox, -oz], [ax, az]])

    def radius(Ma, Mt):
        return float(np.max(np.abs(np.linalg.eigvals(np.eye(len(Mt)) - np.linalg.solve(Ma, Mt)))))

    k0 = n - 1
    M_now = newton_matrix(k0)
    rows = []
    for age in ages_ms:
        M_old = newton_matrix(k0 - int(round(age / 0.5)))
        mixed = M_old.copy()
        mixed[-nz:, :], mixed[:, -nz:] = M_now[-nz:, :], M_now[:, -nz:]
        rows.append({"age_ms": age, "radius": radius(M_old, M_now),
                     "radius_contact_rows_and_columns_fresh": radius(mixed, M_now)})
    return {"h_s": h, "order": order, "cj": cj, "t_s": (k0 + 1) * dt_out, "by_age": rows}


BOUNDS = {"max_slab_rel": 0.01, "max_wheel_force_rel": 0.02, "VAL_max_dB": 0.5}
IMPLICIT = ("cvodes", "idas")


def targets(report: dict) -> dict:
    """The issue's performance targets, each with the numbers it is judged on."""
    d = report["default_run_case4"]["integrators"]
    wall = {k: v.get("wall_per_simulated_s") for k, v in d.items()}
    accurate = {k: all(v.get("accuracy_vs_reference", {}).get(b, np.inf) <= lim
                       for b, lim in BOUNDS.items()) for k, v in d.items()}
    best = min((k for k in ("cvodes", "idas") if wall.get(k) and accurate[k]),
               key=lambda k: wall[k], default=None)
    out = {"explicit_at_1e-4_s_per_s": {"value": wall.get("zhai"), "limit": 2.0,
                                         "met": bool(wall.get("zhai") and wall["zhai"] <= 2.0)},
           "within_accuracy_bounds": {"bounds": BOUNDS, **accurate}}
    ratio = wall["zhai"] / wall[best] if best else None
    out["default_explicit_over_implicit"] = {"implicit": best, "ratio": ratio, "limit": 0.5,
                                             "met": bool(ratio and ratio >= 0.5)}
    default = integrate.Options().method
    fastest = min((k for k in wall if wall[k] and accurate[k]), key=lambda k: wall[k], default=None)
    if fastest and wall.get(default):
        out["default_method_fastest_accurate"] = {
            "default": default, "fastest_accurate": fastest, "value": wall[default] / wall[fastest],
            "limit": 1.0, "met": default == fastest}
    out.update(issue_targets(report))
    base = report["default_run_case4"]["model"]["rail_modes"]
    twice = [r for r in report.get("rail_modes_scan", []) if r["rail_modes"] == 2 * base]
    if twice:
        out["twice_the_rail_modes_implicit_faster_1s_window"] = faster(twice[0])
    if "twice_the_rail_modes_full_run" in report:
        out["twice_the_rail_modes_implicit_faster"] = faster(report["twice_the_rail_modes_full_run"])
    return out


#: The speed issue's targets: report key -> (limit, how the value is found in the report).
#: A target whose numbers the report lacks is left out; new targets add an entry here.
SPEED_TARGETS = {
    "generation_default_s": (20.0, lambda r: r.get("generation", {}).get("default", {}).get("wall_s")),
    "generation_twice_the_modes_s": (40.0, lambda r: r.get("generation", {}).get("twice", {}).get("wall_s")),
    "artefact_default_MB": (20.0, lambda r: r.get("generation", {}).get("default", {}).get("artefact_MB")),
    "zhai_default_s_per_s": (0.35, lambda r: r["default_run_case4"]["integrators"]["zhai"].get("wall_per_simulated_s")),
    "idas_default_s_per_s": (0.8, lambda r: r["default_run_case4"]["integrators"]["idas"].get("wall_per_simulated_s")),
    "rhs_factored_over_dense": (0.5, lambda r: 1.0 / r["right_hand_side"]["dense_over_factored_default"]),
    "rhs_track_x2": (2.5, lambda r: r["right_hand_side"]["along_the_track"]["x2"]),
    "rhs_track_x4": (6.0, lambda r: r["right_hand_side"]["along_the_track"]["x4"]),
    "make_run_s": (35.0, lambda r: r["make_run"]["wall_s"] if r["make_run"]["exit_code"] == 0 else None),
    "dynamic_design_s": (120.0, lambda r: r["dynamic_design"]["wall_s"]
                         if r["dynamic_design"]["exit_code"] == 0 else None),
    "studies_speedup_2_workers": (1.6, lambda r: r["studies"]["speedup"], "at least"),
    "two_processes_rhs_speedup": (1.6, lambda r: r["studies"]["compute_scaling"]["rhs"]["speedup_2"],
                                  "at least"),
}


def issue_targets(report: dict) -> dict:
    """Each of SPEED_TARGETS the report has numbers for: value, limit (at most, or at least
    where the entry says so), met."""
    out = {}
    for key, (limit, value_of, *kind) in SPEED_TARGETS.items():
        try:
            v = value_of(report)
        except KeyError:
            v = None
        if v is not None:
            at_least = kind == ["at least"]
            out[key] = {"value": v, "limit": limit, "met": bool(v >= limit if at_least else v <= limit),
                        **({"at_least": True} if at_least else {})}
    return out


def faster(r: dict) -> dict:
    """Is an implicit integrator inside the bounds and faster than Zhai in this record? With
    repeats, faster means every repeat of it beat every repeat of Zhai: medians 1 % apart on a
    machine whose runs spread by 5–10 % decide nothing."""
    names = [k for k in IMPLICIT if k in r]
    ws = {k: r[k]["wall_per_simulated_s"] for k in ("zhai", *names)}
    ok = {k: all((r[k]["accuracy_vs_reference"] or {}).get(b, np.inf) <= lim for b, lim in BOUNDS.items())
          for k in names}
    fastest = min((k for k in names if ws[k] and ok[k]), key=lambda k: ws[k], default=None)
    met = bool(fastest and ws["zhai"] and ws[fastest] < ws["zhai"])
    reps = {k: r[k].get("wall_per_simulated_s_repeats") or [] for k in ("zhai", *names)}
    if met and len(reps["zhai"]) > 1 and len(reps[fastest]) > 1:
        met = max(reps[fastest]) < min(reps["zhai"])
    return {"rail_modes": r["rail_modes"], "zhai_dt": r["zhai_dt"], "wall_per_simulated_s": ws,
            "repeats": {k: v for k, v in reps.items() if v}, "within_accuracy_bounds": ok,
            "implicit": fastest,
            "explicit_over_implicit": ws["zhai"] / ws[fastest] if fastest and ws["zhai"] else None,
            "met": met}


# ================================================================ the right-hand side
#: The track grown at the default's mode density (10 rail modes per 6 m slab): 43, 86, 172 slabs.
RHS_SLABS = (43, 86, 172)


def rhs_call(spec: ModelSpec):
    """The compiled ode of `spec` bound to a zero-copy buffer at the static equilibrium of case 4
    (t = 0), and its model."""
    m, p, x0, _ = case_setup(spec)
    return BufferCall(m.fast("ode"), [np.zeros(1), x0, p]), m


def _cpu_seconds_per_call(call, n: int) -> float:
    """CPU seconds per call over n calls: process time, so that the other processes of a
    shared machine do not count (they still share its caches)."""
    t0 = time.process_time()
    for _ in range(n):
        call()
    return (time.process_time() - t0) / n


def rail_slab_product_flops(n_modes: int, n_slabs: int, per_slab: int, factored: bool) -> int:
    """Floating-point operations (multiplies and adds) of the products A v and A^T w with
    A = Phi^T S_f (n_modes × n_slabs per_slab), dense or slab by slab (generator/fasteners.py:
    halving transforms while the slab count is even and at least 16, twiddles, the dense base
    folded over the slab pairs (s, S - s), and the sparse spread of 2 per_slab entries per
    mode)."""
    if not factored:
        return 2 * 2 * n_modes * n_slabs * per_slab
    S, c, flops = n_slabs, per_slab, 2 * 2 * 2 * n_modes * per_slab       # spread, both ways
    levels = 1
    while S % 2 == 0 and S >= 16:                    # generator/fasteners.py HALVE_FROM
        flops += 2 * levels * 8 * (S + 1) * c        # twiddles and sums, both ways
        S //= 2
        levels *= 2
    h = (S - 1) // 2                                  # pairs; columns h + 1 (+ 1 for even S)
    base = 2 * 2 * (S + 1) * (h + 1 + (S % 2 == 0)) * c + 2 * h * c
    return flops + 2 * levels * base


def peak_flops() -> float | None:
    """One core's peak in flop/s: its clock (/proc/cpuinfo) × 16 (two 4-wide fused multiply-
    adds per cycle, AVX2); None when the clock is not known."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("cpu MHz"):
                return float(line.split(":")[1]) * 1e6 * 16
    except (OSError, ValueError):
        pass
    return None


def bench_rhs(slabs=RHS_SLABS, rounds: int = 9) -> dict:
    """Cost of one evaluation of the compiled right-hand side (CPU µs, medians of `rounds`, all
    models taking turns): the default model with its rail–slab products slab by slab and with
    the dense matrices (rail_products = "dense"), and along the track at the default's mode
    density. Each model is generated on a miss."""
    default = ModelSpec()
    specs = {"dense": replace(default, rail_products="dense")}
    for S in slabs:
        specs[str(S)] = replace(default, rail=replace(default.rail, n_modes=10 * S),
                                slab=replace(default.slab, n_slabs=S))
    calls = {k: rhs_call(s) for k, s in specs.items()}
    times = {k: [] for k in calls}
    for _ in range(rounds):
        for k, (call, m) in calls.items():
            times[k].append(_cpu_seconds_per_call(call, max(50, 40_000 // m.layout.n_rail_modes)) * 1e6)
    peak = peak_flops()
    out = {"date": time.strftime("%Y-%m-%d"), "rounds": rounds, "peak_flops_per_core": peak,
           "load_average": list(__import__("os").getloadavg()), "models": {}}
    for k, (call, m) in calls.items():
        lay = m.layout
        flops = rail_slab_product_flops(lay.n_rail_modes, lay.n_slabs, lay.modes_per_slab, k != "dense")
        us = statistics.median(times[k])
        out["models"][k] = {"slabs": lay.n_slabs, "rail_modes": lay.n_rail_modes,
                            "rail_products": specs[k].rail_products, "us_per_call": us,
                            "us_repeats": times[k], "product_flops": flops,
                            "product_flop_rate": flops / (us * 1e-6),
                            "product_share_of_peak": flops / (us * 1e-6) / peak if peak else None}
    base = out["models"][str(slabs[0])]["us_per_call"]
    out["dense_over_factored_default"] = out["models"]["dense"]["us_per_call"] / base
    out["along_the_track"] = {k: out["models"][str(S)]["us_per_call"] / base for k, S in
                              zip(("x2", "x4"), slabs[1:])}
    print(f"  right-hand side: {json.dumps({k: round(v['us_per_call'], 1) for k, v in out['models'].items()})} us",
          flush=True)
    return out


# ================================================================ the Markdown page
#: First line of a rendered page: docs/performance.md is written by this module, not by hand.
GENERATED = "<!-- generated by fstdyn.runtime.bench (performance_markdown); do not edit by hand -->"
LABELS = {"zhai": "Zhai, explicit", "cvodes": "CVODES, BDF + functional iteration",
          "idas": "IDAS, BDF + modified Newton, sparse LU"}
TARGET_NAMES = {
    "explicit_at_1e-4_s_per_s": "default run: Zhai at dt = 1e-4 s, wall per simulated second (s)",
    "default_explicit_over_implicit": "default run: Zhai / fastest accurate implicit integrator",
    "twice_the_rail_modes_implicit_faster_1s_window":
        "twice the rail modes, 1 s window: an accurate implicit integrator beats Zhai",
    "twice_the_rail_modes_implicit_faster":
        "twice the rail modes, whole run: an accurate implicit integrator beats Zhai",
    "generation_default_s": "generating the default model from a cold store, wall (s)",
    "generation_twice_the_modes_s": "generating twice the rail modes from a cold store, wall (s)",
    "artefact_default_MB": "the default model's artefact on disk (MB)",
    "zhai_default_s_per_s": "default run: Zhai, wall per simulated second (s)",
    "idas_default_s_per_s": "default run: IDAS, wall per simulated second (s)",
    "rhs_factored_over_dense": "right-hand side at the default: slab by slab / as before (dense)",
    "rhs_track_x2": "right-hand side, 86 slabs and 860 modes / 43 slabs",
    "rhs_track_x4": "right-hand side, 172 slabs and 1720 modes / 43 slabs",
    "default_method_fastest_accurate": "the default method's wall / the fastest accurate one's (default run)",
    "make_run_s": "`make run` after the install (compare case1 case4, empty store), wall (s)",
    "studies_speedup_2_workers": "study on the default model: 2 workers / serial, runs per minute",
    "two_processes_rhs_speedup": "two copies of the right-hand side loop / one (what the machine allows)",
    "dynamic_design_s": "dynamic design benchmark (optimize_dynamic.toml), wall (s)",
}


def _fmt(v, spec: str = ".2f", unit: str = "") -> str:
    """A number as text ('—' when missing or not finite), with an optional unit."""
    if v is None or isinstance(v, bool) or not np.isfinite(v):
        return "—"
    return f"{v:{spec}}" + (f" {unit}" if unit else "")


def _sci(v) -> str:
    """A step or tolerance in short scientific form: 1e-4, 2.5e-5 ('—' when missing)."""
    if v is None or not np.isfinite(v):
        return "—"
    mantissa, exponent = f"{v:.6e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def _pct(rel, spec: str = ".2g") -> str:
    """A relative error as a percentage (two significant digits)."""
    return "—" if rel is None else _fmt(100.0 * rel, spec, "%")


def _md_table(header: list[str], rows: list[list[str]], right_from: int = 1) -> list[str]:
    align = [":---" if i < right_from else "---:" for i in range(len(header))]
    return ["| " + " | ".join(r) + " |" for r in (header, align, *rows)]


def _accuracy_cells(acc: dict | None) -> list[str]:
    a = acc or {}
    return [_pct(a.get("max_wheel_force_rel")), _pct(a.get("max_slab_rel")),
            _fmt(a.get("VAL_max_dB"), ".2g", "dB")]


def _label(name: str, rec: dict) -> str:
    opt = rec.get("options") or {}
    dt = opt.get("dt") or (rec.get("stats") or {}).get("dt")
    if name == "zhai" and dt:
        return f"{LABELS[name]}, dt = {_sci(dt)} s"
    if name != "zhai" and opt.get("rtol"):
        return f"{LABELS.get(name, name)}, rtol {_sci(opt['rtol'])}"
    return LABELS.get(name, name)


def _default_run_section(d: dict) -> list[str]:
    model, ref = d.get("model", {}), d.get("reference", {})
    ratios = d.get("ratios_explicit_over_implicit", {})
    out = [f"## The default run: case 4, {_fmt(d.get('duration_s'), 'g')} s simulated", "",
           f"{model.get('rail_modes', '—')} rail modes, {model.get('n_states', '—')} states. "
           f"Wall time per simulated second is the median of the repeats, integrator "
           f"construction included; errors are against Zhai at dt = "
           f"{_sci(ref.get('dt'))} s.", ""]
    rows = []
    for name, rec in d.get("integrators", {}).items():
        st = rec.get("stats") or {}
        rows.append([_label(name, rec), _fmt(rec.get("wall_per_simulated_s"), ".2f", "s"),
                     "—" if name == "zhai" else _fmt(ratios.get(name), ".2f"),
                     _fmt(rec.get("setup_s"), ".1f", "s"), _fmt(st.get("nsteps"), ",.0f"),
                     _fmt(st.get("nfevals"), ",.0f"), *_accuracy_cells(rec.get("accuracy_vs_reference"))])
    out += _md_table(["integrator", "wall per simulated second", "Zhai / it", "construction",
                      "steps", "residuals", "max wheel force", "max slab displacement",
                      "band VAL 10–100 Hz"], rows)
    return out + [""]


def _newton_section(n: dict) -> list[str]:
    if "by_age" not in n:
        return []
    out = ["## Newton matrix age", "",
           f"Contraction factor of IDAS's modified Newton iteration (spectral radius of "
           f"I − M(t − age)⁻¹ M(t)) on the default run, h = {_sci(n.get('h_s'))} s, "
           f"BDF order {n.get('order', '—')}.", ""]
    rows = [[_fmt(r["age_ms"], "g", "ms"), _fmt(r["radius"], ".3g"),
             _fmt(r.get("radius_contact_rows_and_columns_fresh"), ".3g")] for r in n["by_age"]]
    out += _md_table(["age of the Newton matrix", "contraction factor",
                      "the same, contact rows and columns fresh"], rows)
    return out + [""]


def _twice_section(r: dict) -> list[str]:
    out = [f"## Twice the rail modes, the whole run: {r.get('rail_modes', '—')} modes", "",
           f"{_fmt(r.get('duration_s'), 'g')} s simulated; Zhai at its default step dt = "
           f"{_sci(r.get('zhai_dt'))} s; errors against Zhai at dt = "
           f"{_sci((r.get('reference') or {}).get('dt'))} s; integrator construction "
           f"excluded; median of the repeats.", ""]
    rows = []
    for name in ("zhai", *IMPLICIT):
        if name not in r:
            continue
        rec, st = r[name], r[name].get("stats") or {}
        reps = rec.get("wall_per_simulated_s_repeats") or []
        rows.append([LABELS[name], _fmt(rec.get("wall_per_simulated_s"), ".2f", "s"),
                     ", ".join(_fmt(w, ".2f") for w in reps) or "—",
                     _fmt(st.get("nsteps"), ",.0f"), _fmt(st.get("nfevals"), ",.0f"),
                     *_accuracy_cells(rec.get("accuracy_vs_reference"))])
    out += _md_table(["integrator", "wall per simulated second", "repeats (s)", "steps",
                      "residuals", "max wheel force", "max slab displacement",
                      "band VAL 10–100 Hz"], rows)
    ratio = r.get("ratio_explicit_over_idas")
    if ratio:
        out += ["", f"Zhai / IDAS: {ratio:.3f}."]
    return out + [""]


def _scan_section(scan: list[dict]) -> list[str]:
    names = [k for k in ("zhai", *IMPLICIT) if any(k in r for r in scan)]
    dur = scan[0].get("duration_s")
    out = [f"## Rail-mode scan: {_fmt(dur, 'g')} s windows", "",
           "Wall time per simulated second (construction excluded); errors against Zhai at an "
           "eighth of its default step (integrate.zhai_dt).", ""]
    rows = []
    for r in scan:
        cells = [str(r["rail_modes"]), _fmt(r.get("half_wavelength_m"), ".3f", "m"),
                 f"{_sci(r.get('zhai_dt'))} s"]
        cells += [_fmt((r.get(k) or {}).get("wall_per_simulated_s"), ".2f", "s") for k in names]
        acc = (r.get("idas") or {}).get("accuracy_vs_reference")
        cells.append(" / ".join(_accuracy_cells(acc)))
        rows.append(cells)
    out += _md_table(["rail modes", "half-wavelength", "Zhai dt", *(LABELS[k].split(",")[0]
                      for k in names), "IDAS: max wheel force / slab / VAL error"], rows,
                     right_from=0)
    return out + [""]


def _round_ratios(r: dict) -> str:
    """The dense / slab-by-slab ratio round by round (the models took turns): its spread."""
    m = r["models"]
    first = next((k for k in m if k != "dense"), None)
    if "dense" not in m or first is None or not m["dense"].get("us_repeats"):
        return ""
    q = sorted(a / b for a, b in zip(m["dense"]["us_repeats"], m[first]["us_repeats"]))
    return (f" (the ratio of the medians; round by round {q[0]:.2f}–{q[-1]:.2f}, "
            f"median {statistics.median(q):.2f})")


def _rhs_section(r: dict) -> list[str]:
    peak = r.get("peak_flops_per_core")
    rows = [[f"{v['slabs']} slabs, {v['rail_modes']} modes, {v['rail_products']}",
             _fmt(v["us_per_call"], ".1f", "µs"), f"{v['product_flops']:,}",
             _fmt(v["product_flop_rate"] / 1e9, ".2f", "Gflop/s"),
             _pct(v.get("product_share_of_peak"))] for v in r["models"].values()]
    load = ", ".join(f"{x:.1f}" for x in r.get("load_average", []))
    when = f"Measured on {r['date']}: one" if r.get("date") else "One"
    return ["## Right-hand side", "",
            f"{when} evaluation of the compiled ODE right-hand side, CPU time, median of "
            f"{r.get('rounds')} rounds with the models taking turns (load average {load}). The "
            "flops are those of the rail–slab products A v and Aᵀ w, dense or slab by slab "
            "(docs/model.md); their rate is counted against the whole evaluation, a lower bound"
            + (f", and against one core's peak of {peak / 1e9:.0f} Gflop/s." if peak else "."), ""] + \
        _md_table(["model", "per evaluation", "product flops", "product rate", "of peak"], rows) + \
        ["", f"Dense / slab by slab at the default: {_fmt(r['dense_over_factored_default'], '.2f')}"
         f"{_round_ratios(r)}; "
         "along the track, against 43 slabs: " + ", ".join(
             f"{k.replace('x', '×')} the track {_fmt(v, '.2f')}" for k, v in r["along_the_track"].items())
         + ".", ""]


def _target_value(t: dict | None):
    if t is None:
        return None
    return t.get("value", t.get("ratio", t.get("explicit_over_implicit")))


def _target_row(key: str, t: dict, before: dict | None = None) -> list[str]:
    limit = t.get("limit")
    if key.startswith("twice"):
        limit = "> 1 (every repeat)"
    elif t.get("at_least"):
        limit = f"≥ {limit:g}"
    row = [TARGET_NAMES.get(key, key), _fmt(_target_value(t), ".3f"),
           limit if isinstance(limit, str) else _fmt(limit, "g"),
           "yes" if t.get("met") else "no"]
    if before is not None:
        row.insert(1, _fmt(_target_value(before.get(key)), ".3f"))
    return row


def report_targets(report: dict) -> dict:
    """The targets a report records, with those of SPEED_TARGETS it has the numbers for."""
    out = dict(report.get("targets", {}))
    try:
        out.update({k: v for k, v in issue_targets(report).items() if k not in out})
    except (TypeError, AttributeError):      # an older report without some sections
        pass
    return out


def _targets_section(targets: dict, before: dict | None = None) -> list[str]:
    """The targets table; with `before` (an earlier report), its values in a column beside."""
    old = report_targets(before) if before is not None else None
    rows = [_target_row(k, v, old) for k, v in targets.items() if k in TARGET_NAMES]
    head = ["target", "value", "limit", "met"]
    if before is not None:
        head.insert(1, f"before ({before.get('source') or before.get('date', 'earlier')})")
    out = ["## Targets", ""] + _md_table(head, rows)
    acc = targets.get("within_accuracy_bounds")
    if acc:
        b = acc.get("bounds", {})
        inside = ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in acc.items() if k != "bounds")
        out += ["", f"Accuracy bounds (default run): max wheel force "
                f"{_pct(b.get('max_wheel_force_rel'))}, max slab displacement "
                f"{_pct(b.get('max_slab_rel'))}, band VAL {_fmt(b.get('VAL_max_dB'), 'g', 'dB')}"
                f"; within them: {inside}."]
    return out + [""]


def _header(report: dict, source: str) -> list[str]:
    m = report.get("machine", {})
    how = (f"Rendered from `{source}` by `python -m fstdyn.runtime.bench --from {source} "
           f"--markdown docs/performance.md`" if source else
           "Rendered by `python -m fstdyn.runtime.bench --markdown docs/performance.md`")
    when = f", measured on {report['date']}" if report.get("date") else ""
    where = (f" on a {m['cpu_count']}-core machine" if m.get("cpu_count") else "") + \
        (f" (Python {m['python']}, {m.get('machine', '')})" if m.get("python") else "")
    out = [GENERATED, "", "# Performance", "",
           f"{how}{when}{where}. `make bench` writes the report (`results/bench.json`) and then "
           "this page. The machine is shared and noisy: compare the ratios between integrators "
           "measured in the same run, not the absolute seconds. How the integrators get there is "
           "in [integrators.md](integrators.md).", ""]
    if report.get("note"):
        out += [f"> {report['note']}", ""]
    return out


def _generation_section(gen: dict) -> list[str]:
    rows = [[str(g["rail_modes"]), _fmt(g.get("wall_s"), ".1f", "s"), _fmt(g.get("symbolic_s"), ".1f", "s"),
             _fmt(g.get("compile_s"), ".1f", "s"), _fmt(g.get("artefact_MB"), ".1f", "MB"),
             _fmt(g.get("first_use_compile_s"), ".1f", "s"),
             _fmt(g.get("load_average_1min_before"), ".1f")] for g in gen.values()]
    return (["## Generating a model from a cold store", "",
             "Wall time of the first load of the model into an empty store, in a new process; "
             "of which the symbolic build, and the C compilation (units side by side while "
             "the functions are written); the artefact folder's size as generated; and what the "
             "first IDAS or CVODES run on the model adds once, compiling the library of their "
             "functions (derivatives.so, docs/integrators.md).", ""]
            + _md_table(["rail modes", "wall", "symbolic build", "compilation", "artefact",
                         "first IDAS/CVODES run compiles", "load average before"], rows) + [""])


def _footer(report: dict) -> list[str]:
    mem, wall = report.get("peak_memory_MB"), report.get("bench_wall_s")
    if mem is None and wall is None:
        return []
    m = report.get("machine", {})
    load = "".join(f"; load average (1, 5, 15 min) at the {w} {', '.join(_fmt(x, '.1f') for x in m[k])}"
                   for w, k in (("start", "load_average_at_start"), ("end", "load_average_at_end"))
                   if m.get(k))
    return ["## The bench run", "", f"Peak memory {_fmt(mem, '.0f', 'MB')}; the whole bench took "
            f"{_fmt(wall, '.0f', 's')}{load}.", ""]


def performance_markdown(report: dict, source: str = "", before: dict | None = None) -> str:
    """The bench report (as written by :func:`main`) as a Markdown page: the default run, the
    Newton-matrix age, the whole run at twice the rail modes, the rail-mode scan and the
    targets, each section only if the report holds it. `source`: the report's path, named in
    the page's header; `before`: an earlier report, whose target values stand beside."""
    out = _header(report, source)
    if report.get("generation"):
        out += _generation_section(report["generation"])
    if "default_run_case4" in report:
        out += _default_run_section(report["default_run_case4"])
    out += _newton_section(report.get("newton_matrix_age", {}))
    if "twice_the_rail_modes_full_run" in report:
        out += _twice_section(report["twice_the_rail_modes_full_run"])
    if report.get("rail_modes_scan"):
        out += _scan_section(report["rail_modes_scan"])
    if report.get("right_hand_side"):
        out += _rhs_section(report["right_hand_side"])
    out += bench_commands.commands_markdown(report)
    if report.get("targets"):
        out += _targets_section(report["targets"], before)
    out += _footer(report)
    return "\n".join(out).rstrip() + "\n"


def write_markdown(report: dict, path, source: str = "", before: dict | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(performance_markdown(report, source, before), encoding="utf-8")
    print(f"performance page: {path}")
    return path


def run_bench(a) -> dict:
    """Every timed section, in order: the report (before it is made JSON-ready)."""
    t0 = time.perf_counter()
    import os
    report = {"machine": {"python": platform.python_version(), "machine": platform.machine(),
                          "cpu_count": os.cpu_count(), "load_average_at_start": os.getloadavg()},
              "date": time.strftime("%Y-%m-%d")}
    if not a.skip_generation:
        report["generation"] = {"default": fresh(bench_generation)}
        report["generation"]["twice"] = fresh(bench_generation, 2 * ModelSpec().rail.n_modes)
        print(json.dumps(report["generation"]), flush=True)
    report["default_run_case4"] = fresh(bench_default, a.duration, a.repeats)
    print(json.dumps({k: v.get("wall_per_simulated_s") for k, v in
                      report["default_run_case4"]["integrators"].items()}), flush=True)
    idas = report["default_run_case4"]["integrators"]["idas"]["stats"]
    m, p, x0, _ = case_setup(ModelSpec())
    report["newton_matrix_age"] = newton_matrix_age(m, p, x0, h=a.duration / idas["nsteps"])
    print(json.dumps(report["newton_matrix_age"].get("by_age", report["newton_matrix_age"])), flush=True)
    report["twice_the_rail_modes_full_run"] = fresh(bench_twice_full,
        report["default_run_case4"]["model"]["rail_modes"], a.duration, a.twice_repeats)
    report["rail_modes_scan"] = bench_modes([int(c) for c in a.modes.split(",")], a.modes_duration)
    slabs = tuple(int(c) for c in a.rhs_slabs.split(",")) if a.rhs_slabs else ()
    if slabs:
        report["right_hand_side"] = fresh(bench_rhs, slabs)
    if not a.skip_commands:
        report["make_run"] = bench_commands.bench_make_run()
        print(json.dumps({"make_run_s": report["make_run"]["wall_s"]}), flush=True)
        report["studies"] = bench_commands.bench_studies()       # here: it starts processes
        print(json.dumps({"studies_speedup": report["studies"]["speedup"]}), flush=True)
    if not a.skip_design:
        report["dynamic_design"] = bench_commands.bench_design()
        print(json.dumps({"dynamic_design_s": report["dynamic_design"]["wall_s"]}), flush=True)
    report["targets"] = targets(report)
    print(json.dumps(report["targets"], indent=1), flush=True)
    report["machine"]["load_average_at_end"] = os.getloadavg()
    report["peak_memory_MB"] = max(resource.getrusage(w).ru_maxrss for w in
                                   (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)) / 1024
    report["bench_wall_s"] = time.perf_counter() - t0
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fstdyn.runtime.bench", description=__doc__)
    ap.add_argument("--out", default="results/bench.json")
    ap.add_argument("--duration", type=float, default=6.5, help="simulated seconds per run (the default run)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", default="215,430,645,860,1075")
    ap.add_argument("--twice-repeats", type=int, default=3,
                    help="repeats of the whole run at twice the rail modes (medians)")
    ap.add_argument("--modes-duration", type=float, default=1.0,
                    help="s per scan run: >= 1 s puts two FFT bins in the 10 Hz band")
    ap.add_argument("--skip-generation", action="store_true",
                    help="do not time generating the default model and twice its rail modes "
                         "from a cold store")
    ap.add_argument("--skip-commands", action="store_true",
                    help="do not time make run's command and the study (serial against two workers)")
    ap.add_argument("--skip-design", action="store_true",
                    help="do not time the dynamic design benchmark (about 10 minutes)")
    ap.add_argument("--rhs-slabs", default=",".join(map(str, RHS_SLABS)),
                    help="slab counts of the right-hand-side scaling (10 rail modes per slab; "
                         "the first is the reference); empty: skip that section")
    ap.add_argument("--markdown", default=None, metavar="PATH",
                    help="also write the report as a Markdown page (e.g. docs/performance.md)")
    ap.add_argument("--from", default=None, dest="from_json", metavar="JSON",
                    help="render an existing report (with --markdown) instead of running the bench")
    ap.add_argument("--before", default=None, metavar="JSON",
                    help="with --markdown: an earlier report, its target values beside the new")
    a = ap.parse_args(argv)
    before = json.loads(Path(a.before).read_text(encoding="utf-8")) if a.before else None
    if before is not None:               # its column is named by its file (several a day)
        before["source"] = Path(a.before).name
    if a.from_json is not None:
        if a.markdown is None:
            ap.error("--from needs --markdown PATH")
        report = json.loads(Path(a.from_json).read_text(encoding="utf-8"))
        write_markdown(report, a.markdown, a.from_json, before)
        return 0
    report = run_bench(a)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(metrics.jsonable(report), indent=2))
    print(f"bench report: {a.out}")
    if a.markdown is not None:
        write_markdown(metrics.jsonable(report), a.markdown, a.out, before)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
