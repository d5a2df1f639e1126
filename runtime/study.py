"""Studies: ensembles of irregularity seeds and parameter sweeps, run as tasks on Dask.

One irregularity sample is one realisation of a random process; a study runs many cases
(:class:`fstdyn.runtime.simulation.CaseConfig`) and reports statistics over them.

- **Runs are tasks.** :func:`execute` simulates one configuration and returns a *record* (a
  JSON-ready dict: status, metrics, band levels, timings, or the error and its traceback); it
  never raises for a failing run. It runs in-process (:class:`SerialBackend`) or on
  ``dask.distributed`` workers (:class:`DaskBackend`: a LocalCluster on this machine, or an
  existing scheduler). Workers load the generated model from the artefact store once per
  process (:data:`_MODELS`), never regenerate it; the client generates missing artefacts
  before submitting (:func:`prepare_models`).
- **Results stream to disk.** As each run finishes the client writes ``runs/<case>_seed<seed>_
  <key>.json`` atomically (temporary file + rename). The run key is the configuration key
  (:meth:`CaseConfig.key`: physics, seed, integrator, model, code), so a restarted study skips
  every run already on disk (:func:`run_study`) and an interrupted one loses no finished run.
- **Statistics** (:func:`describe`): mean, standard deviation (n - 1) and the 95 % confidence
  interval of the mean with Student's t (:func:`t_quantile`, exact for integer degrees of
  freedom, no SciPy), and the number of seeds a stated half-width needs (:func:`seeds_needed`).
  Changes against a baseline are formed seed by seed (paired), then summarised.
- **Sweeps** (:func:`read_sweep`, :func:`sweep_tasks`): a grid or a seeded Latin hypercube
  (:func:`latin_hypercube`) over isolator Kv, alpha, L, l_hat, damping Cv, speed, PSD class
  (or any track parameter), each point optionally an ensemble.

``python -m fstdyn.runtime.study --bench`` measures runs per minute, serial against a
LocalCluster, on the reduced model, and the split of the time per run.
"""
from __future__ import annotations

import csv
import itertools
import json
import logging
import math
import os
import socket
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fstdyn.generated import store
from fstdyn.generated.spec import ModelSpec

from . import casefile, groups, irregularity, metrics, simulation
from .errors import InputError
from .model import Model

RECORD_VERSION = 1
LEVEL = 0.95                                  # confidence level of every interval
REPORT_BANDS = metrics.REPORT_BANDS           # 8, 10, 12.5 Hz

#: Scalar metrics of a run (simulation.SCALARS minus bookkeeping), plus the peak VAL.
SCALARS = [k for k, _, _ in simulation.SCALARS if k != "static_wheel_load_kN"]
BAND_KEYS = (("VAL", "VAL_dB", "dB"), ("F_iso", "isolator_force_band_N", "N"),
             ("F_slab", "slab_support_force_band_N", "N"))
#: Changes against the baseline: (prefix, band key of the record, compare_bands kind, unit).
CHANGE_KEYS = (("dVAL", "VAL_dB", "val", "dB"), ("dF_iso", "isolator_force_band_N", "force", "pct"),
               ("dF_slab", "slab_support_force_band_N", "force", "pct"))


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ================================================================================ statistics
def t_cdf(t: float, df: int) -> float:
    """P(T <= t) of Student's t with integer df >= 1: the closed forms of Abramowitz & Stegun
    26.7.3-4 with theta = atan(t / sqrt(df)) (exact up to rounding)."""
    df = int(df)
    if df < 1:
        raise ValueError(f"df must be an integer >= 1, got {df}")
    th = math.atan(abs(t) / math.sqrt(df))
    c2, s = math.cos(th) ** 2, math.sin(th)
    if df % 2:                               # odd: (2/pi) [theta + sin cos (1 + 2/3 c2 + ...)]
        term, total = math.cos(th), 0.0
        if df > 1:
            total = term
            for k in range(1, (df - 3) // 2 + 1):
                term *= c2 * (2 * k) / (2 * k + 1)
                total += term
        a = 2.0 / math.pi * (th + s * total)
    else:                                    # even: sin (1 + 1/2 c2 + 1.3/(2.4) c2^2 + ...)
        term = total = 1.0
        for k in range(1, (df - 2) // 2 + 1):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        a = s * total
    return 0.5 + math.copysign(0.5 * a, t)


def _normal_quantile(p: float) -> float:
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p else (lo, mid)
    return 0.5 * (lo + hi)


def t_quantile(p: float, df: int) -> float:
    """The p-quantile of Student's t with integer df >= 1 (e.g. t_0.975 = 12.706 for df 1,
    2.228 for df 10): bisection on theta of :func:`t_cdf`; above df = 300 the Cornish-Fisher
    expansion in 1/df (error < 1e-9 there)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    df = int(df)
    if df > 300:
        z = _normal_quantile(p)
        g1 = (z ** 3 + z) / 4
        g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96
        g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384
        return z + g1 / df + g2 / df ** 2 + g3 / df ** 3
    lo, hi = 0.0, math.pi / 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_cdf(math.sqrt(df) * math.tan(mid), df) < p else (lo, mid)
    return math.sqrt(df) * math.tan(0.5 * (lo + hi))


def describe(values, level: float = LEVEL) -> dict:
    """n, mean, std (n - 1), the confidence interval of the mean (Student t) and its half-width;
    non-finite values are left out. With n < 2 the spread and interval are NaN."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    n = int(v.size)
    out = {"n": n, "mean": float(v.mean()) if n else math.nan, "std": math.nan,
           "ci_low": math.nan, "ci_high": math.nan, "half_width": math.nan}
    if n >= 2:
        s = float(v.std(ddof=1))
        h = t_quantile(0.5 + level / 2, n - 1) * s / math.sqrt(n)
        out.update(std=s, ci_low=out["mean"] - h, ci_high=out["mean"] + h, half_width=h)
    return out


def seeds_needed(std: float, half_width: float, level: float = LEVEL) -> int | None:
    """The least n >= 2 with t_(n-1) * std / sqrt(n) <= half_width: n ~ (t s / h)^2 with t
    itself depending on n (None when std is not finite)."""
    if not (np.isfinite(std) and half_width > 0):
        return None
    p = 0.5 + level / 2
    n = max(2, math.ceil((_normal_quantile(p) * std / half_width) ** 2))   # t > z: a lower bound
    while t_quantile(p, n - 1) * std / math.sqrt(n) > half_width:
        n += 1
    return n


def latin_hypercube(n: int, d: int, seed: int = 0) -> np.ndarray:
    """n points in [0, 1)^d, one in each of the n equal strata of every dimension (a random
    permutation of the strata per dimension, a uniform position inside each), seeded."""
    rng = np.random.default_rng(seed)
    strata = np.array([rng.permutation(n) for _ in range(d)]).T      # (n, d)
    return (strata + rng.random((n, d))) / n


# ================================================================================ run tasks
@dataclass
class RunTask:
    """One run of a study: its configuration, the inputs shown in the table, its key."""
    cfg: simulation.CaseConfig
    inputs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.key = self.cfg.key()

    @property
    def filename(self) -> str:
        return f"{casefile._safe_name(self.cfg.case)}_seed{self.cfg.seed}_{self.key}.json"


#: Models loaded in this process (a worker keeps one per model spec), by artefact key.
_MODELS: dict[str, Model] = {}


def worker_model(spec: ModelSpec) -> tuple[Model, float]:
    """The model of `spec`, loaded from the artefact store once per process (never generated
    here: a missing artefact is an error of the run); (model, seconds spent loading now)."""
    key = store.artefact_key("model", spec.structural())
    if key in _MODELS:
        return _MODELS[key], 0.0
    t0 = time.perf_counter()
    model = Model.load(spec, generate=False)
    _MODELS[key] = model
    return model, time.perf_counter() - t0


def prepare_models(specs, log=_stderr) -> None:
    """Generate (client side, once) every model the tasks need that the store lacks."""
    seen = set()
    for spec in specs:
        k = store.artefact_key("model", spec.structural())
        if k in seen:
            continue
        seen.add(k)
        if not store.artefact_path("model", spec.structural()).exists():
            model, dt = simulation.load_model(spec, log)
            _MODELS[k] = model


def _band_list(values) -> list:
    return [None if v is None or not np.isfinite(v) else float(v) for v in values]


def execute(cfg: simulation.CaseConfig) -> dict:
    """Simulate one configuration (the task function): the run record. A run that raises or
    whose integration fails is returned with status "failed", its error and traceback."""
    t0 = time.perf_counter()
    rec = {"record_version": RECORD_VERSION, "key": cfg.key(), "case": cfg.case,
           "seed": cfg.seed, "status": "failed", "error": None, "traceback": None,
           "metrics": {}, "bands": {}, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    timing = {"model_load": 0.0}
    try:
        model, timing["model_load"] = worker_model(cfg.spec)
        res = simulation.run_case(cfg, model=model, log=None)
        s = res.summary
        rec["metrics"] = {k: s.get(k) for k in SCALARS}
        if "VAL_dB" in s:
            rec["bands"] = {"nominal_hz": s["bands_hz"],
                            **{k: _band_list(s[k]) for _, k, _ in BAND_KEYS}}
            val = np.array([np.nan if v is None else v for v in s["VAL_dB"]])
            rec["metrics"]["VAL_peak_dB"] = float(
                val[metrics._band_position(np.array(s["bands_hz"]), s["resonance_band_hz"])])
        rec["safety_ok"] = all(c["ok"] for c in s.get("safety", [])) if "safety" in s else None
        if res.complete:
            rec["status"] = "ok"
        else:
            rec["error"] = "integration incomplete: " + str(
                s["integrator"].get("failure") or "the record does not cover the analysis window")
        for k in ("static", "integration", "post_processing"):
            timing[k] = s["timing_s"][k]
        rec["integrator_stats"] = s["integrator"].get("stats", {})
    except Exception as exc:                              # recorded, the study goes on
        rec["error"] = " ".join(f"{type(exc).__name__}: {exc}".split())
        rec["traceback"] = traceback.format_exc()
    timing["total"] = time.perf_counter() - t0
    rec["timing_s"] = timing
    rec["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return metrics._jsonable(rec)


def failed_record(task: RunTask, exc: BaseException, tb: str = "") -> dict:
    """The record of a task that did not return (e.g. its worker died)."""
    return {"record_version": RECORD_VERSION, "key": task.key, "case": task.cfg.case,
            "seed": task.cfg.seed, "status": "failed",
            "error": " ".join(f"{type(exc).__name__}: {exc}".split()), "traceback": tb,
            "metrics": {}, "bands": {}, "timing_s": {}, "worker": None,
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


# ================================================================================ run files
def write_record(path: Path, rec: dict) -> None:
    """Write a run record atomically: a temporary file in the same folder, then rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(rec, f, indent=1, allow_nan=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_record(path: Path, key: str) -> dict | None:
    """A stored record with this key, or None (absent, unreadable, other key or version)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if rec.get("key") != key or rec.get("record_version") != RECORD_VERSION:
        return None
    return rec


# ================================================================================ execution
class blas_threads:
    """Context manager: OpenBLAS (NumPy's) limited to `n` threads, restored on exit; a no-op
    where the library or its setter cannot be found. Like the Dask workers (OMP/OPENBLAS_
    NUM_THREADS=1), serial runs then use one BLAS thread: on this 2-core machine the
    multithreaded small solves of the static Newton were ~10x slower, and the results agree
    with the workers' to the last bit."""

    _NAMES = ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_",
              "scipy_openblas_set_num_threads", "openblas_set_num_threads")

    def __init__(self, n: int = 1):
        self.n, self.restore = int(n), []

    @staticmethod
    def _libraries():
        import ctypes
        try:
            maps = Path("/proc/self/maps").read_text()
        except OSError:
            return []
        paths = sorted({ln.split()[-1] for ln in maps.splitlines()
                        if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
        out = []
        for p in paths:
            try:
                out.append(ctypes.CDLL(p))
            except OSError:
                pass
        return out

    def __enter__(self):
        for lib in self._libraries():
            for name in self._NAMES:
                setter = getattr(lib, name, None)
                getter = getattr(lib, name.replace("set_", "get_"), None)
                if setter is not None and getter is not None:
                    self.restore.append((setter, int(getter())))
                    setter(self.n)
                    break
        return self

    def __exit__(self, *exc):
        for setter, n in self.restore:
            setter(n)
        self.restore = []
        return False


class SerialBackend:
    """Runs the tasks one after the other in this process (one BLAS thread, see
    :class:`blas_threads`)."""

    def __enter__(self):
        self._blas = blas_threads(1).__enter__()
        return self

    def __exit__(self, *exc):
        self._blas.__exit__(*exc)
        return False

    def describe(self) -> str:
        return "this process (serial)"

    def run(self, tasks):
        for t in tasks:
            yield t, execute(t.cfg)


class DaskBackend:
    """Runs the tasks on dask.distributed: a LocalCluster of `n_workers` processes with one
    thread each (no dashboard), or the existing cluster at `scheduler`. Results are yielded
    as they finish."""

    def __init__(self, scheduler: str | None = None, n_workers: int = 2):
        self.scheduler, self.n_workers = scheduler, int(n_workers)
        self.cluster = self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise InputError("--scheduler", self.scheduler, "the address of a running "
                                 f"Dask scheduler (cannot connect: {exc})") from None
        else:
            # workers see the same artefact store; one BLAS thread each (one task per core)
            env = {"FSTDYN_GENERATED": str(store.store_dir()), "OMP_NUM_THREADS": "1",
                   "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
            self.cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1,
                                        processes=True, dashboard_address=None,
                                        silence_logs=logging.ERROR, env=env)
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def describe(self) -> str:
        if self.scheduler:
            n = len(self.client.scheduler_info().get("workers", {}))
            return f"the Dask cluster at {self.scheduler} ({n} workers)"
        return f"a local Dask cluster ({self.n_workers} worker processes, 1 thread each)"

    def run(self, tasks):
        from distributed import as_completed
        futures = {self.client.submit(execute, t.cfg, key=f"fstdyn-run-{t.key}", pure=False): t
                   for t in tasks}
        try:
            for fut in as_completed(list(futures)):
                task = futures[fut]
                if fut.status == "finished":
                    rec = fut.result()
                else:                             # the task itself did not return
                    exc = fut.exception()
                    rec = failed_record(task, exc, "".join(traceback.format_tb(fut.traceback())))
                fut.release()
                yield task, rec
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)


def backend_for(serial: bool = False, scheduler: str | None = None, workers: int = 2):
    return SerialBackend() if serial else DaskBackend(scheduler, workers)


@dataclass
class Outcome:
    """What a study has on disk after a call of :func:`run_study`."""
    records: dict                     # run key -> record (finished runs only)
    executed: int = 0                 # runs simulated by this call
    reused: int = 0                   # runs found on disk
    remaining: int = 0                # runs neither on disk nor simulated (max_runs, interrupt)
    interrupted: bool = False

    @property
    def failed(self) -> int:
        return sum(1 for r in self.records.values() if r["status"] != "ok")


def _duration(s: float) -> str:
    if not np.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def unique_tasks(tasks) -> list[RunTask]:
    out: dict[str, RunTask] = {}
    for t in tasks:
        out.setdefault(t.key, t)
    return list(out.values())


def run_study(tasks, folder: Path, backend, *, max_runs: int | None = None,
              retry_failed: bool = False, log=_stderr) -> Outcome:
    """Run the tasks not yet on disk under folder/runs/ (each record written as it finishes)
    and return every record of the tasks. Failed runs on disk are kept (a snap-through design
    fails again) unless `retry_failed`. `max_runs` caps the runs simulated by this call.
    A KeyboardInterrupt stops the study; what finished is on disk (Outcome.interrupted)."""
    log = log or (lambda m: None)
    runs = Path(folder) / "runs"
    tasks = unique_tasks(tasks)
    records, pending = {}, []
    for t in tasks:
        rec = read_record(runs / t.filename, t.key)
        if rec is not None and (rec["status"] == "ok" or not retry_failed):
            records[t.key] = rec
        else:
            pending.append(t)
    out = Outcome(records=records, reused=len(records))
    todo = pending if max_runs is None else pending[:max(0, int(max_runs))]
    out.remaining = len(pending)
    if not todo:
        log(f"study: all {len(records)} of {len(tasks)} runs on disk in {runs}"
            if not pending else f"study: {len(pending)} runs left, none started (--max-runs 0)")
        return out
    prepare_models({t.key: t.cfg.spec for t in todo}.values(), log)
    with backend as be:
        log(f"study: {len(tasks)} runs, {len(records)} on disk, {len(todo)} to simulate on "
            f"{be.describe()}; results in {runs}/")
        t0 = time.perf_counter()
        finished = be.run(todo)
        try:
            for task, rec in finished:
                write_record(runs / task.filename, rec)
                records[task.key] = rec
                out.executed += 1
                out.remaining -= 1
                el = time.perf_counter() - t0
                left = len(todo) - out.executed
                msg = (f"  {len(records)}/{len(tasks)} done, {out.failed} failed, "
                       f"{out.remaining} remaining; {out.executed / el * 60:.1f} runs/min, "
                       f"ETA {_duration(el / out.executed * left)}")
                if rec["status"] != "ok":
                    msg += f"  [{task.cfg.case} seed {task.cfg.seed} FAILED: {rec['error']}]"
                log(msg)
        except KeyboardInterrupt:
            out.interrupted = True
            log(f"study interrupted: {len(records)} finished runs are on disk in {runs}; "
                "run the same command again to resume")
        finally:
            finished.close()                      # cancels what is still queued
    return out


# ================================================================================ tables
def _num(v) -> float:
    return math.nan if v is None else float(v)


def band_columns(nominal) -> list[str]:
    return [f"{p}_{f:g}Hz_{u}" for p, _, u in BAND_KEYS for f in nominal]


def change_columns() -> list[str]:
    return [f"{p}_{f:g}Hz_{u}" for p, _, _, u in CHANGE_KEYS for f in REPORT_BANDS] + \
           [f"{p}_peak_{u}" for p, _, _, u in CHANGE_KEYS]


def metric_columns(nominal, with_changes: bool) -> list[str]:
    return SCALARS + ["VAL_peak_dB"] + band_columns(nominal) + \
        (change_columns() if with_changes else [])


def unit_of(col: str) -> str:
    if col in simulation.UNITS:
        return simulation.UNITS[col]
    return {"dB": "dB", "pct": "%", "N": "N"}.get(col.rsplit("_", 1)[-1], "")


def changes(ref: dict, rec: dict) -> dict:
    """Changes of a run against the baseline run of the same seed: per change key the values
    at 8, 10, 12.5 Hz (same band), peak band against peak band (5-20 Hz), and per band."""
    out = {}
    if ref.get("status") != "ok" or rec.get("status") != "ok":
        return out
    f = np.asarray(ref["bands"]["nominal_hz"], float)
    for prefix, key, kind, unit in CHANGE_KEYS:
        c = metrics.compare_bands((f, [_num(v) for v in ref["bands"][key]]),
                                  (f, [_num(v) for v in rec["bands"][key]]), kind)
        for s in c["same_band"]:
            out[f"{prefix}_{s['band_hz']:g}Hz_{unit}"] = _num(s["change"])
        out[f"{prefix}_peak_{unit}"] = _num(c["peak_band"]["change"])
        out[f"{prefix}_per_band"] = [_num(v) for v in c["per_band"]["change"]]
    return out


def run_row(task: RunTask, rec: dict | None, ref: dict | None = None) -> dict:
    """One table row: the task's inputs, status, scalar metrics, band levels, changes."""
    row = {**task.inputs, "run_key": task.key, "case": task.cfg.case, "seed": task.cfg.seed,
           "status": "missing" if rec is None else rec["status"],
           "error": "" if rec is None else (rec.get("error") or "")}
    if rec is None:
        return row
    row.update({k: _num(rec["metrics"].get(k)) for k in SCALARS + ["VAL_peak_dB"]})
    b = rec.get("bands") or {}
    for p, key, u in BAND_KEYS:
        for f, v in zip(b.get("nominal_hz", []), b.get(key, [])):
            row[f"{p}_{f:g}Hz_{u}"] = _num(v)
    if ref is not None and rec is not ref:
        row.update(changes(ref, rec))
    return row


def _cell(v) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return "" if v is None else str(v)


def write_table(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """CSV of rows (floats in full precision, NaN and missing as empty cells)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])
    return path


def write_timing(path: Path, tasks, records) -> Path:
    cols = ["run_key", "case", "seed", "status", "worker", "model_load_s", "static_s",
            "integration_s", "post_processing_s", "total_s"]
    rows = []
    for t in tasks:
        r = records.get(t.key)
        if r is None:
            continue
        tm = r.get("timing_s") or {}
        rows.append({"run_key": t.key, "case": t.cfg.case, "seed": t.cfg.seed,
                     "status": r["status"], "worker": r.get("worker"),
                     **{f"{k}_s": tm.get(k) for k in ("model_load", "static", "integration",
                                                       "post_processing", "total")}})
    return write_table(path, rows, cols)


def time_split(records) -> dict:
    """Mean seconds per successful run of each stage (static solve, integration,
    post-processing, total; "other" is the rest: configuration, parameters, record), and the
    model loads (once per process, on its first task)."""
    records = list(records)
    ok = [r["timing_s"] for r in records if r["status"] == "ok" and r.get("timing_s")]
    loads = [r["timing_s"].get("model_load", 0.0) for r in records if r.get("timing_s")]
    stages = ("static", "integration", "post_processing", "total")
    out = {k: float(np.mean([t.get(k, 0.0) for t in ok])) if ok else math.nan for k in stages}
    out["other"] = float(np.mean([t["total"] - t.get("model_load", 0.0) - sum(
        t.get(k, 0.0) for k in stages[:3]) for t in ok])) if ok else math.nan
    done = [x for x in loads if x > 0]
    out["model_loads"] = len(done)
    out["model_load_per_process"] = float(np.mean(done)) if done else 0.0
    return out


# ================================================================================ ensembles
def seed_list(n: int, seed0: int = irregularity.DEFAULT_SEED) -> list[int]:
    return [int(seed0) + i for i in range(int(n))]


def ensemble_tasks(configs: dict, seeds) -> list[RunTask]:
    """N seeded realisations per case, the same seeds for every case (cases outer)."""
    return [RunTask(replace(cfg, seed=s), {}) for cfg in configs.values() for s in seeds]


@dataclass
class EnsembleResult:
    cases: list
    baseline: str
    seeds: list
    rows: list                        # one per run (cases outer, seeds inner)
    columns: list
    stats: dict                       # case -> column -> describe()
    bands: dict                       # case -> per-band mean/std, comparisons per band
    missing: int
    failed: int
    precision: dict
    timing: dict


def ensemble_result(configs: dict, baseline: str, seeds, records: dict,
                    precision_db: float = 0.5, precision_pct: float = 5.0) -> EnsembleResult:
    """Tables and statistics of an ensemble from its records (missing runs allowed)."""
    cases = list(configs)
    tasks = {c: [RunTask(replace(configs[c], seed=s)) for s in seeds] for c in cases}
    nominal = next((r["bands"]["nominal_hz"] for r in records.values() if r.get("bands")),
                   metrics.third_octave_bands().nominal.tolist())
    columns = ["case", "seed", "status", "run_key", "error"] + \
        metric_columns(nominal, len(cases) > 1)
    rows, per_case = [], {}
    for c in cases:
        per_case[c] = []
        for t, tb in zip(tasks[c], tasks[baseline]):
            rec, ref = records.get(t.key), records.get(tb.key)
            row = run_row(t, rec, ref if (c != baseline and ref is not None) else None)
            rows.append(row)
            per_case[c].append(row)
    stats, bands = {}, {}
    for c in cases:
        ok = [r for r in per_case[c] if r["status"] == "ok"]
        stats[c] = {col: describe([r.get(col, math.nan) for r in ok])
                    for col in columns[5:] if c != baseline or not col.startswith("d")}
        bands[c] = {"nominal_hz": nominal}
        for p, key, u in BAND_KEYS:
            d = [describe([r.get(f"{p}_{f:g}Hz_{u}", math.nan) for r in ok]) for f in nominal]
            bands[c][key] = {"mean": [x["mean"] for x in d], "std": [x["std"] for x in d]}
        if c != baseline:
            for prefix, _, _, unit in CHANGE_KEYS:
                arr = [r[f"{prefix}_per_band"] for r in ok if f"{prefix}_per_band" in r]
                d = [describe([a[j] for a in arr]) for j in range(len(nominal))]
                bands[c][prefix] = {k: [x[k] for x in d] for k in ("mean", "std", "ci_low",
                                                                    "ci_high", "half_width")}
                bands[c][prefix]["n"] = len(arr)
    prec = {"level": LEVEL, "half_width_dB": precision_db, "half_width_pct": precision_pct,
            "needed": {}}
    for c in cases:
        for col, d in stats[c].items():
            h = precision_db if unit_of(col) == "dB" else precision_pct \
                if unit_of(col) == "%" else None
            if h is not None and (col.startswith("d") or col == "VAL_peak_dB"):
                d["seeds_for_precision"] = seeds_needed(d["std"], h)
        key = "dVAL_peak_dB" if c != baseline else "VAL_peak_dB"
        prec["needed"][c] = {"metric": key, **stats[c][key]}
    all_recs = [records[t.key] for c in cases for t in tasks[c] if t.key in records]
    return EnsembleResult(cases=cases, baseline=baseline, seeds=list(seeds), rows=rows,
                          columns=columns, stats=stats, bands=bands,
                          missing=sum(1 for r in rows if r["status"] == "missing"),
                          failed=sum(1 for r in rows if r["status"] == "failed"),
                          precision=prec, timing=time_split(all_recs))


def _fmt(v, nd=2) -> str:
    return "nan" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


def _interval(d: dict, nd: int = 2) -> str:
    if d["n"] == 0:
        return "no runs"
    if d["n"] < 2:
        return f"{_fmt(d['mean'], nd)} (1 run)"
    return (f"{_fmt(d['mean'], nd)} ± {_fmt(d['half_width'], nd)} "
            f"[{_fmt(d['ci_low'], nd)}, {_fmt(d['ci_high'], nd)}]")


HEADLINE = ("max_slab_mid_mm", "max_slab_slab_mm", "max_rail_slab_mm", "wheel_load_reduction",
            "VAL_peak_dB", "resonance_band_hz", "VLz_dB")


def headline_columns(with_changes: bool) -> list[str]:
    return list(HEADLINE) + (change_columns() if with_changes else [])


def precision_lines(res: EnsembleResult) -> list[str]:
    p = res.precision
    out = []
    for c, d in p["needed"].items():
        what = (f"ΔVAL at the resonance band (peak band vs peak band), {c} − {res.baseline}"
                if d["metric"].startswith("d") else f"VAL at the resonance band, {c}")
        if d["n"] < 2:
            out.append(f"{what}: fewer than 2 successful seeds, no spread yet")
            continue
        need = seeds_needed(d["std"], p["half_width_dB"])
        out.append(f"{what}: s = {d['std']:.2f} dB over {d['n']} seeds, now ±"
                   f"{d['half_width']:.2f} dB ({100 * p['level']:g} %); ±{p['half_width_dB']:g} dB "
                   f"needs {need} seeds (n ≈ (t·s/h)²)")
    return out


def ensemble_text(res: EnsembleResult) -> str:
    lines = [f"Ensemble of {len(res.seeds)} seeds ({res.seeds[0]}…{res.seeds[-1]}) per case, "
             f"baseline {res.baseline}; mean ± half-width [95 % interval] (Student t)"]
    if res.missing or res.failed:
        lines.append(f"  {res.failed} failed and {res.missing} missing runs are left out")
    for c in res.cases:
        n_ok = sum(1 for r in res.rows if r["case"] == c and r["status"] == "ok")
        lines.append(f"\n{c} ({n_ok} of {len(res.seeds)} runs ok)")
        for col in headline_columns(c != res.baseline):
            d = res.stats[c].get(col)
            if d is not None:
                lines.append(f"  {col:<28s} {unit_of(col):>4s}  {_interval(d)}")
    lines += [""] + precision_lines(res)
    t = res.timing
    if np.isfinite(t["total"]):
        lines.append(f"\ntime per run (mean of the successful runs): static "
                     f"{t['static']:.1f} s, integration {t['integration']:.1f} s, "
                     f"post-processing {t['post_processing']:.2f} s, total {t['total']:.1f} s; "
                     f"model loads {t['model_loads']} ({t['model_load_per_process']:.1f} s "
                     "each: one per process and session)")
    return "\n".join(lines)


def _stats_rows(res: EnsembleResult) -> list[dict]:
    rows = []
    for c in res.cases:
        for col, d in res.stats[c].items():
            rows.append({"case": c, "metric": col, "unit": unit_of(col), **d})
    return rows


def write_ensemble(res: EnsembleResult, folder: Path) -> list[Path]:
    """runs.csv (one row per run), timing.csv, summary.csv / .json / .md."""
    folder = Path(folder)
    paths = [write_table(folder / "runs.csv", res.rows, res.columns)]
    cols = ["case", "metric", "unit", "n", "mean", "std", "ci_low", "ci_high", "half_width",
            "seeds_for_precision"]
    paths.append(write_table(folder / "summary.csv", _stats_rows(res), cols))
    summary = {"cases": res.cases, "baseline": res.baseline, "seeds": res.seeds,
               "level": LEVEL, "failed": res.failed, "missing": res.missing,
               "stats": res.stats, "bands": res.bands, "precision": res.precision,
               "timing_s": res.timing,
               "units": {col: unit_of(col) for col in res.columns[5:]}}
    (folder / "summary.json").write_text(json.dumps(metrics._jsonable(summary), indent=1,
                                                    allow_nan=False))
    paths.append(folder / "summary.json")
    md = [f"# Ensemble: {', '.join(res.cases)} (baseline {res.baseline})", "",
          f"{len(res.seeds)} irregularity seeds per case ({res.seeds[0]}…{res.seeds[-1]}), the "
          f"same for every case; changes formed seed by seed. Mean, standard deviation and "
          f"{100 * LEVEL:g} % confidence interval of the mean (Student t).", ""]
    for c in res.cases:
        md += [f"## {c}", "", "| metric | unit | n | mean | std | 95 % interval |",
               "|---|---|---:|---:|---:|---|"]
        for col in headline_columns(c != res.baseline):
            d = res.stats[c].get(col)
            if d is not None:
                md.append(f"| {col} | {unit_of(col)} | {d['n']} | {_fmt(d['mean'])} | "
                          f"{_fmt(d['std'])} | [{_fmt(d['ci_low'])}, {_fmt(d['ci_high'])}] |")
        md.append("")
    md += [f"- {line}" for line in precision_lines(res)]
    (folder / "summary.md").write_text("\n".join(md) + "\n")
    paths.append(folder / "summary.md")
    return paths


# ================================================================================ sweeps
ISOLATOR_KEYS = ("Kv_kN_per_mm", "alpha", "L_mm", "l_hat")
SWEEP_TOP = ("name", "base", "baseline", "seeds", "seed0", "design", "parameters", "plot",
             "model", "run", "integrator")
#: Parameters of the isolator design (replaced by the baseline's in its runs); the rest
#: (speed, class, track parameters) are conditions the baseline shares.
DESIGN_KEYS = ISOLATOR_KEYS + ("Cv",)


@dataclass
class Sweep:
    name: str
    base: simulation.CaseConfig
    baseline: simulation.CaseConfig | None
    seeds: list
    method: str                       # grid | lhs
    parameters: dict                  # name -> list of values (grid / discrete) or (lo, hi)
    points: list                      # list of {name: value} in user units
    plot: dict
    lhs_seed: int = 0


def _values(name: str, v, method: str, where: str):
    """A grid's list of values, or an lhs range (lo, hi) / list of discrete values."""
    discrete = isinstance(v, dict) or name == "class" or method == "grid"
    if isinstance(v, dict):
        if set(v) != {"values"}:
            raise InputError(f"[parameters] {name}", v, "a list, or {values = [...]}", where)
        v = v["values"]
    if not isinstance(v, list) or not v or any(isinstance(x, bool) or not isinstance(
            x, (int, float)) or not math.isfinite(x) for x in v):
        raise InputError(f"[parameters] {name}", v, "a non-empty list of finite numbers", where)
    if name == "class":
        for x in v:
            casefile.track_class("[parameters] class", x, where)
    if discrete:
        return [float(x) if name != "class" else int(x) for x in v]
    if len(v) != 2 or not v[0] < v[1]:
        raise InputError(f"[parameters] {name}", v, "[low, high] with low < high (lhs range), or "
                         "{values = [...]} for discrete values", where)
    return (float(v[0]), float(v[1]))


def _sweep_names() -> tuple:
    return ISOLATOR_KEYS + ("Cv", "speed_kmh", "class") + tuple(
        n for n in casefile.parameter_names() if n != "Cv")


def read_sweep(path, args=None) -> Sweep:
    """Read and validate a sweep file (format: README, `fstdyn sweep`); command-line flags
    (--method, --spec, --duration, ...) apply on top of its tables."""
    p = Path(path)
    if not p.is_file():
        from .errors import FileInputError
        raise FileInputError(p, "no such sweep file")
    d, where, name = casefile.read_named(p, SWEEP_TOP)

    def case_path(c):
        if not isinstance(c, str):
            raise InputError("base/baseline", c, "a case name or a case file", where)
        q = Path(c)
        return str(p.parent / q) if c.lower().endswith(".toml") and not q.is_absolute() else c

    def settings(case):
        s = casefile.resolve(case_path(case))
        s.model = casefile._merge(s.model, d.get("model", {}))
        run = casefile.toml_table(d, "run", casefile._RUN, where)
        if "speed_kmh" in run:
            s.speed_kmh = casefile.positive("[run] speed_kmh", run["speed_kmh"], where, "km/h")
        if "duration_s" in run:
            s.duration_s = casefile.positive("[run] duration_s", run["duration_s"], where, "s")
        for k, v in casefile.toml_table(d, "integrator", casefile._INT, where).items():
            s.integrator[k] = casefile.method(f"[integrator] {k}", v, where) if k == "method" \
                else casefile.positive(f"[integrator] {k}", v, where)
        if args is not None:
            s = casefile.apply_flags(s, args)
        cfg, _ = casefile.to_config(s, progress=False)
        if cfg.profile_csv:
            raise InputError("base", case, "an FRA class sample (a measured profile has no "
                             "seeds to sweep)", where)
        return cfg

    base = settings(d.get("base", "case1"))
    baseline = settings(d["baseline"]) if "baseline" in d else None
    seeds_n = d.get("seeds", 1)
    if isinstance(seeds_n, bool) or not isinstance(seeds_n, int) or seeds_n < 1:
        raise InputError("seeds", seeds_n, "an integer >= 1 (realisations per point)", where)
    seed0 = casefile.seed("seed0", d.get("seed0", irregularity.DEFAULT_SEED), where)
    design = casefile.toml_table(d, "design", ("method", "samples", "seed"), where)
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
        lhs_seed = casefile.seed("[design] seed", design.get("seed", 0), where)
        u = latin_hypercube(n, len(values), lhs_seed)
        points = []
        for row in u:
            pt = {}
            for (k, v), x in zip(values.items(), row):
                pt[k] = v[0] + x * (v[1] - v[0]) if isinstance(v, tuple) else \
                    v[min(int(x * len(v)), len(v) - 1)]
            points.append(pt)
    plot = casefile.toml_table(d, "plot", ("x", "y", "z"), where)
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
    sw = Sweep(name=casefile._safe_name(name), base=base, baseline=baseline,
               seeds=seed_list(seeds_n, seed0), method=method, parameters=values,
               points=points, plot=plot, lhs_seed=lhs_seed)
    for i, _ in enumerate(points):          # every point must make a valid run (fail early)
        simulation.check_run(point_config(sw, i).spec, point_config(sw, i).run)
    return sw


def point_config(sw: Sweep, i: int, seed: int | None = None) -> simulation.CaseConfig:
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
        casefile._parameter(k, v, f"sweep point {i}")
    run = base.run
    if "speed_kmh" in pt:            # same travel distance as the base run: T scales with 1/v
        v = casefile.positive("speed_kmh", pt["speed_kmh"], f"sweep point {i}", "km/h") / 3.6
        run = replace(run, speed=v, duration=run.duration * run.speed / v)
    return replace(base, case="point", isolator={"Kv": g.Kv, "alpha": g.alpha, "L": g.L,
                                                 "l_hat": g.l_hat},
                   overrides=over, run=run,
                   track_class=int(pt.get("class", base.track_class)),
                   seed=base.seed if seed is None else seed, source=f"sweep point {i}")


def baseline_config(sw: Sweep, point: simulation.CaseConfig) -> simulation.CaseConfig:
    """The baseline design under a point's conditions (speed, class, seed, track values)."""
    b = sw.baseline
    over = {k: v for k, v in point.overrides.items() if k not in DESIGN_KEYS}
    if "Cv" in b.overrides:
        over["Cv"] = b.overrides["Cv"]
    return replace(b, overrides=over, run=point.run, track_class=point.track_class,
                   seed=point.seed)


def point_inputs(i: int, cfg: simulation.CaseConfig, role: str = "point") -> dict:
    iso = cfg.isolator_values()
    vals = simulation.parameter_values(cfg)
    return {"point": i if role == "point" else "baseline", "Kv_kN_per_mm": iso["Kv"] / 1e6,
            "alpha": iso["alpha"], "L_mm": iso["L"] * 1e3, "l_hat": iso["l_hat"],
            "Cv": vals["Cv"], "speed_kmh": cfg.run.speed * 3.6, "class": cfg.track_class,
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
    columns = list(INPUT_COLUMNS) + extra + ["seed", "status", "run_key", "error"] + \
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
        for col in zcols:
            dsc = describe([r.get(col, math.nan) for r in ok])
            rec[col] = dsc["mean"]
            rec[f"{col}_half_width"] = dsc["half_width"]
        points.append(rec)
    pcols = list(INPUT_COLUMNS) + extra + ["n_ok", "n_failed"] + \
        [c for col in zcols for c in (col, f"{col}_half_width")] + ["errors"]
    return {"rows": rows, "columns": columns, "points": points, "point_columns": pcols,
            "timing": time_split([records[t.key] for t in pts + bases if t.key in records])}


# ================================================================================ benchmark
def bench(n_runs: int = 8, workers: int = 2, method: str = "zhai", out: Path | None = None,
          log=_stderr) -> dict:
    """Runs per minute on the reduced model (1 car, 13 slabs, 130 rail modes, 1.75 s), serial
    against a LocalCluster, and the split of the time per run. Fresh study folders each time
    (nothing reused); the LocalCluster start-up is timed separately."""
    from fstdyn.generated.spec import RailSpec, RunSpec, SlabSpec, TrainSpec
    from . import integrate
    spec = ModelSpec(rail=RailSpec(n_modes=130), slab=SlabSpec(n_slabs=13),
                     train=TrainSpec(n_cars=1))
    cfg = simulation.CaseConfig(case="case4", spec=spec, run=RunSpec(duration=1.75),
                                integrator=integrate.Options(method=method, progress=False))
    t0 = time.perf_counter()
    prepare_models([spec], log)
    t_gen = time.perf_counter() - t0
    tasks = ensemble_tasks({"case4": cfg}, seed_list(n_runs))
    report = {"model": "reduced: 1 car, 13 slabs, 130 rail modes, 1.75 s", "method": method,
              "runs": n_runs, "workers": workers, "cpu_count": os.cpu_count(),
              "model_prepare_s": t_gen}
    with tempfile.TemporaryDirectory() as tmp:
        _MODELS.clear()                       # the serial run pays its model load once, too
        t0 = time.perf_counter()
        res = run_study(tasks, Path(tmp) / "serial", SerialBackend(), log=None)
        wall = time.perf_counter() - t0
        report["serial"] = {"wall_s": wall, "runs_per_min": n_runs / wall * 60,
                            "time_split_s": time_split(res.records.values())}
        log(f"serial: {n_runs} runs in {wall:.1f} s = {n_runs / wall * 60:.1f} runs/min")
        t0 = time.perf_counter()
        with DaskBackend(n_workers=workers) as be:
            t_up = time.perf_counter() - t0
            t1 = time.perf_counter()
            recs = dict((t.key, r) for t, r in be.run(tasks))
            wall = time.perf_counter() - t1
        report["local_cluster"] = {"startup_s": t_up, "wall_s": wall,
                                   "runs_per_min": n_runs / wall * 60,
                                   "runs_per_min_with_startup": n_runs / (wall + t_up) * 60,
                                   "time_split_s": time_split(recs.values())}
        log(f"LocalCluster ({workers} workers): start-up {t_up:.1f} s, {n_runs} runs in "
            f"{wall:.1f} s = {n_runs / wall * 60:.1f} runs/min "
            f"({n_runs / (wall + t_up) * 60:.1f} with start-up)")
    for k in ("serial", "local_cluster"):
        t = report[k]["time_split_s"]
        log(f"{k}: per run static {t['static']:.2f} s, integration {t['integration']:.2f} s, "
            f"post-processing {t['post_processing']:.3f} s, total {t['total']:.2f} s; model load "
            f"{t['model_load_per_process']:.2f} s × {t['model_loads']} process(es)")
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(metrics._jsonable(report), indent=2))
    return report


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m fstdyn.runtime.study",
                                 description="Study benchmark: runs per minute, serial vs "
                                             "LocalCluster, on the reduced model.")
    ap.add_argument("--bench", action="store_true", help="run the benchmark")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", default="zhai")
    ap.add_argument("--out", default=None, help="write the report as JSON here")
    a = ap.parse_args(argv)
    if not a.bench:
        ap.print_help()
        return 2
    bench(a.runs, a.workers, a.method, Path(a.out) if a.out else None)
    return 0


if __name__ == "__main__":
    # through the imported module: Dask then ships the task function by reference
    # (fstdyn.runtime.study.execute), not by value from __main__ with this process's models
    from fstdyn.runtime import study as _study
    sys.exit(_study.main())
