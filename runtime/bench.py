"""`make bench`: wall time of CVODES, IDAS and Zhai's explicit method on the same generated model.

Writes a JSON report: wall time per simulated second (median of repeats), the ratios between
integrators measured in the same run, integrator statistics, peak memory, accuracy against a
tight reference, and wall time against the number of rail modes. Machines are shared and
noisy: compare the ratios, not the absolute seconds.
"""
from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fstdyn.generated.spec import ModelSpec

from . import integrate, metrics, simulation, statics
from .model import Model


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
    dval = np.max(np.abs(np.array(m["VAL_10_100_dB"]) - np.array(ref["VAL_10_100_dB"])))
    dF = np.max(np.abs(20 * np.log10(np.array(m["F_iso_band_N"]) / np.array(ref["F_iso_band_N"]))))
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


def _stable_zhai_dt(m, p, x0, duration, dt0=1e-4):
    """The largest dt = dt0 / 2^k that stays bounded over the window (explicit stability)."""
    dt = dt0
    while dt > 1e-6:
        opt = integrate.Options(method="zhai", dt=dt, dt_out=5e-4, progress=False, chunk=duration)
        r = integrate.simulate(m, p, x0, 0.0, min(duration, 0.05), opt)
        if r.failure is None and np.max(np.abs(r.outputs["P_w"])) < 10 * m.static_wheel_load():
            return dt
        dt /= 2
    return dt


def case_setup(spec: ModelSpec, case: str = "case4"):
    m = Model.load(spec)
    cfg = simulation.CaseConfig(case=case, spec=spec)
    p = simulation.parameters(m, cfg)[0]
    t0 = time.perf_counter()
    x0 = statics.solve(m, p).x
    return m, p, x0, time.perf_counter() - t0


def bench_default(duration: float, repeats: int, idas_duration: float) -> dict:
    t0 = time.perf_counter()
    m, p, x0, t_static = case_setup(ModelSpec())
    out = {"model": {"n_states": m.n_x, "rail_modes": m.layout["n_rail_modes"],
                     "generation_s": m.manifest["generation_seconds"], "build": m.manifest.get("build")},
           "setup_s": {"load_and_static": time.perf_counter() - t0, "static": t_static},
           "duration_s": duration, "integrators": {}}
    ref_opt = integrate.Options(method="zhai", dt=1.25e-5, progress=False, chunk=duration)
    ref = _metrics(integrate.simulate(m, p, x0, 0.0, duration, ref_opt))
    out["reference"] = {"method": "zhai", "dt": 1.25e-5, **ref}
    configs = {"zhai": (integrate.Options(method="zhai", progress=False, chunk=duration), duration),
               "cvodes": (integrate.Options(method="cvodes", progress=False, chunk=duration), duration),
               "idas": (integrate.Options(method="idas", progress=False, chunk=idas_duration), idas_duration)}
    for name, (opt, dur) in configs.items():
        wall, r = _run(m, p, x0, opt, dur, repeats if name != "idas" else 1)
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


def bench_modes(counts: list[int], duration: float) -> list[dict]:
    """Wall time against rail modes on a short window (integrator construction excluded)."""
    rows = []
    for n in counts:
        spec = replace(ModelSpec(), rail=replace(ModelSpec().rail, n_modes=n))
        m, p, x0, _ = case_setup(spec)
        dt = _stable_zhai_dt(m, p, x0, duration)
        row = {"rail_modes": n, "half_wavelength_m": m.layout["rail_length"] / n, "zhai_dt": dt}
        for name, opt in (("zhai", integrate.Options(method="zhai", dt=dt, progress=False, chunk=duration)),
                          ("cvodes", integrate.Options(method="cvodes", progress=False, chunk=duration))):
            wall, r = _run(m, p, x0, opt, duration, 1)
            setup = r.stats.get("setup_s", 0.0)
            row[name] = {"wall_per_simulated_s": None if wall is None else (wall - setup) / duration,
                         "setup_s": setup, "stats": r.stats, "failure": r.failure}
        zw, cw = row["zhai"]["wall_per_simulated_s"], row["cvodes"]["wall_per_simulated_s"]
        row["ratio_explicit_over_cvodes"] = zw / cw if zw and cw else None
        rows.append(row)
        print(f"  {n} modes: zhai dt {dt:.2e} s, {zw and round(zw, 2)} s/s; cvodes {cw and round(cw, 2)} s/s",
              flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fstdyn.runtime.bench", description=__doc__)
    ap.add_argument("--out", default="results/bench.json")
    ap.add_argument("--duration", type=float, default=6.5, help="simulated seconds per run (the default run)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--idas-duration", type=float, default=0.25, help="IDAS is slow here: a window")
    ap.add_argument("--modes", default="215,430,645,860")
    ap.add_argument("--modes-duration", type=float, default=0.2)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    report = {"machine": {"python": platform.python_version(), "machine": platform.machine(),
                          "cpu_count": __import__("os").cpu_count()},
              "default_run_case4": bench_default(a.duration, a.repeats, a.idas_duration)}
    print(json.dumps({k: v.get("wall_per_simulated_s") for k, v in
                      report["default_run_case4"]["integrators"].items()}), flush=True)
    report["rail_modes_scan"] = bench_modes([int(c) for c in a.modes.split(",")], a.modes_duration)
    report["peak_memory_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report["bench_wall_s"] = time.perf_counter() - t0
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(metrics._jsonable(report), indent=2))
    print(f"bench report: {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
