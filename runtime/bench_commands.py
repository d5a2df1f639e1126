"""The bench's whole-command sections (runtime/bench.py runs them): what a user waits for.

- `make run` after the install: `fstdyn compare case1 case4` from an empty model store, in a new
  process, with its timing lines;
- the dynamic design benchmark, `fstdyn optimize runtime/data/optimize_dynamic.toml`;
- a study on the default model, serial against two workers, and how far the machine lets two
  processes go at once: two copies of a compute loop against one (a pure-Python loop, which
  touches no memory to speak of, and the compiled right-hand side, which a study worker runs
  most of the time).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fstdyn.runtime.core import processes

DATA = Path(__file__).resolve().parent / "data"
DESIGN_SPEC = DATA / "optimize_dynamic.toml"
#: The stage lines of a run that carry its timing.
TIMING_MARKS = ("model:", "static equilibrium:", "integration:", "post-processing:", "comparison in")


def _cli(args: list[str], env: dict) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "fstdyn.runtime.cli", *args], env=env,
                       capture_output=True, text=True)
    return time.perf_counter() - t0, p


def _env(store: str) -> dict:
    return {**os.environ, "FSTDYN_GENERATED": store, "MPLBACKEND": "Agg"}


def bench_make_run() -> dict:
    """`fstdyn compare case1 case4` (what `make run` runs) from an empty store: wall time (s),
    exit code, the timing lines, the load average before."""
    with tempfile.TemporaryDirectory() as tmp:
        load0 = os.getloadavg()
        wall, p = _cli(["compare", "case1", "case4", "--out", f"{tmp}/results"], _env(f"{tmp}/store"))
    lines = [ln for ln in (p.stderr + p.stdout).splitlines() if any(m in ln for m in TIMING_MARKS)]
    return {"command": "fstdyn compare case1 case4 (empty model store)", "wall_s": wall,
            "exit_code": p.returncode, "timing_lines": lines, "load_average_before": list(load0)}


def bench_design() -> dict:
    """The dynamic design benchmark (runtime/data/optimize_dynamic.toml) with the default model
    store: wall time (s), exit code, and the optimum the run reports (its result JSON)."""
    with tempfile.TemporaryDirectory() as tmp:
        load0 = os.getloadavg()
        wall, p = _cli(["optimize", str(DESIGN_SPEC), "--out", tmp], dict(os.environ))
        result = {}
        for f in sorted(Path(tmp).rglob("result.json")):
            try:
                result = json.loads(f.read_text())
            except ValueError:
                pass
    opt = result.get("optimum") or {}
    optimum = {"success": result.get("success"), "design": opt.get("values_user"),
               "objective_dB": opt.get("objective_dB")} if result else None
    return {"spec": "runtime/data/optimize_dynamic.toml", "wall_s": wall,
            "exit_code": p.returncode, "optimum": optimum, "load_average_before": list(load0),
            "tail": p.stderr.splitlines()[-3:]}


# ------------------------------------------------------------------ two processes at once
def _loop_seconds(kind: str, n: int, barrier=None) -> float:
    """Wall seconds of n iterations of the `kind` loop, timed after `barrier` (if any)."""
    if kind == "python":
        step = None
    else:
        from fstdyn.generated.spec import ModelSpec
        from fstdyn.runtime.bench import rhs_call
        step = rhs_call(ModelSpec())[0]
    if barrier is not None:
        barrier.wait()
    t0 = time.perf_counter()
    if step is None:
        s = 0
        for i in range(n):
            s += (i * i) % 7
    else:
        for _ in range(n):
            step()
    return time.perf_counter() - t0


def compute_scaling(loops: dict | None = None, rounds: int = 3) -> dict:
    """Two copies of each loop at once against one alone (new processes; the pair starts its
    loops together), `rounds` times in turn: speedup = 2 × alone / the slower of the pair (2 at
    most), the median over the rounds."""
    loops = loops or {"python": 15_000_000, "rhs": 60_000}
    ctx = multiprocessing.get_context("spawn")
    out = {}
    for kind, n in loops.items():
        alone, pair, speedups = [], [], []
        for _ in range(rounds):
            alone.append(processes.in_new_process(_loop_seconds, kind, n))
            with ctx.Manager() as mgr, ctx.Pool(2) as pool:
                b = mgr.Barrier(2)
                pair.append(pool.starmap(_loop_seconds, [(kind, n, b), (kind, n, b)]))
            speedups.append(2 * alone[-1] / max(pair[-1]))
        out[kind] = {"iterations": n, "alone_s": statistics.median(alone),
                     "pair_s": [statistics.median(p) for p in zip(*pair)],
                     "speedup_2": statistics.median(speedups), "speedups": speedups}
    return out


def bench_studies(n_runs: int = 4, workers: int = 2, rounds: int = 3) -> dict:
    """A study of n_runs seeds of case 4 on the default model, serial against `workers` Dask
    workers (runtime/study/bench.py), `rounds` times (two serial or parallel passes on this
    shared machine differed by up to 1.4 times), and compute_scaling beside it. The report is
    the round of the median speedup, with every round's speedup beside it."""
    from fstdyn.generated.spec import ModelSpec, RunSpec
    from fstdyn.runtime.study import bench as study_bench
    reps = []
    for _ in range(rounds):
        rep = study_bench.bench(n_runs=n_runs, workers=workers, spec=ModelSpec(), run=RunSpec(),
                                model="the default model and run (4 cars, 43 slabs, 430 rail "
                                      "modes, 6.5 s)")
        s, c = rep["serial"]["runs_per_min"], rep["local_cluster"]["runs_per_min"]
        rep["speedup"] = c / s
        rep["speedup_with_startup"] = rep["local_cluster"]["runs_per_min_with_startup"] / s
        reps.append(rep)
    speedups = [r["speedup"] for r in reps]
    rep = sorted(reps, key=lambda r: r["speedup"])[(len(reps) - 1) // 2]
    rep["speedups"] = speedups
    rep["compute_scaling"] = compute_scaling()
    rep["speedup_bound"] = speedup_bound(rep)
    return rep


def speedup_bound(rep: dict) -> float | None:
    """What the machine lets two workers give this study, from two measurements: a serial run
    that keeps `cores_used` cores busy on average can gain at most 2 / cores_used on two cores,
    and two processes at once each run at (the right-hand side pair's speedup) / 2 of their
    speed alone; so at most pair speedup / cores_used."""
    pair = (rep.get("compute_scaling") or {}).get("rhs", {}).get("speedup_2")
    used = rep.get("serial", {}).get("cores_used")
    return pair / max(used, 1.0) if pair and used else None


# ------------------------------------------------------------------------------ the page
def _s(v, spec: str = ".1f") -> str:
    return "—" if v is None else format(v, spec)


def commands_markdown(report: dict) -> list[str]:
    """The page's sections of make run, the studies and the dynamic design (those present)."""
    out: list[str] = []
    mr = report.get("make_run")
    if mr:
        out += ["## `make run` after the install", "",
                f"{mr['command']}, in a new process: {_s(mr.get('wall_s'))} s wall, exit code "
                f"{mr.get('exit_code')}, load average before "
                f"{', '.join(f'{v:.1f}' for v in mr.get('load_average_before', []))}. Its timing lines:",
                "", "```", *mr.get("timing_lines", []), "```", ""]
    st = report.get("studies")
    if st:
        ser, lc = st["serial"], st["local_cluster"]
        out += ["## Studies: serial against two workers", "",
                f"{st['runs']} runs of case 4 ({st['model']}; {st['method']}), serial and on "
                f"{st['workers']} Dask workers (LocalCluster, one thread each).", "",
                "| | wall | runs per minute |", "| :--- | ---: | ---: |",
                f"| serial | {_s(ser['wall_s'])} s | {_s(ser['runs_per_min'])} |",
                f"| {st['workers']} workers | {_s(lc['wall_s'])} s (+ {_s(lc['startup_s'])} s start-up) "
                f"| {_s(lc['runs_per_min'])} ({_s(lc['runs_per_min_with_startup'])} with start-up) |",
                "", f"Two workers against serial: {_s(st.get('speedup'), '.2f')}× "
                f"({_s(st.get('speedup_with_startup'), '.2f')}× with the start-up)"
                + (f", the median of {len(st['speedups'])} rounds (the table is that round's; "
                   f"every round: {', '.join(_s(x, '.2f') for x in st['speedups'])})."
                   if st.get("speedups") else ".")]
        if ser.get("cores_used") is not None:
            out += ["", f"The serial runs kept {_s(ser['cores_used'], '.2f')} cores busy on "
                    f"average ({_s(ser['cpu_s'])} s of CPU in {_s(ser['wall_s'])} s: Zhai's "
                    "stability limit is found in a thread beside a process's first run), so two "
                    f"workers on two cores can gain at most 2 / {_s(ser['cores_used'], '.2f')}; "
                    "with the machine's factor for two processes at once (the compiled "
                    "right-hand side below), "
                    f"at most {_s(st.get('speedup_bound'), '.2f')}× (`speedup_bound`)."]
        cs = st.get("compute_scaling") or {}
        if cs:
            out += ["", "What the machine gives two processes at once: each loop alone, then two "
                    "copies together (new processes, started together); speedup = 2 × alone / "
                    "the slower of the two, the median of three rounds (times: medians).", "",
                    "| loop | iterations | alone | two at once | speedup |",
                    "| :--- | ---: | ---: | ---: | ---: |"]
            names = {"python": "pure Python (integer arithmetic)",
                     "rhs": "the compiled right-hand side, default model"}
            for k, v in cs.items():
                out.append(f"| {names.get(k, k)} | {v['iterations']:,} | {_s(v['alone_s'], '.2f')} s | "
                           f"{' / '.join(_s(x, '.2f') for x in v['pair_s'])} s | "
                           f"{_s(v['speedup_2'], '.2f')}× |")
        out.append("")
    dd = report.get("dynamic_design")
    if dd:
        o = dd.get("optimum") or {}
        design = ", ".join(f"{k} {v:.4g}" for k, v in (o.get("design") or {}).items())
        out += ["## The dynamic design benchmark", "",
                f"`fstdyn optimize {dd['spec']}`: {_s(dd.get('wall_s'), '.0f')} s wall, exit code "
                f"{dd.get('exit_code')}; optimum {design or '—'}, objective "
                f"{_s(o.get('objective_dB'), '.2f')} dB.", ""]
    return out
