"""Study runs as tasks: :func:`execute` simulates one configuration and returns a JSON-ready
*record* (status, metrics, band levels, timings, or the error and its traceback); it never
raises for a failing run. Records are written atomically, one file per run.
"""
from __future__ import annotations

import json
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fstdyn.generated import atomic
from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime import provenance
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.case import files as case_files
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.case.run import log_stderr
from fstdyn.runtime.core import metrics
from fstdyn.runtime.core.model import Model, is_loaded, is_stored
from fstdyn.runtime.errors import interrupted

RECORD_VERSION = 1


REPORT_BANDS = metrics.REPORT_BANDS           # 8, 10, 12.5 Hz

#: Scalar metrics of a run (case_config.SCALARS minus bookkeeping), plus the peak VAL.
SCALARS = [k for k, _, _ in case_config.SCALARS if k != "static_wheel_load_kN"]
BAND_KEYS = (("VAL", "VAL_dB", "dB"), ("F_iso", "isolator_force_band_N", "N"),
             ("F_slab", "slab_support_force_band_N", "N"))
#: Changes against the baseline: (prefix, band key of the record, compare_bands kind, unit).
CHANGE_KEYS = (("dVAL", "VAL_dB", "val", "dB"), ("dF_iso", "isolator_force_band_N", "force", "pct"),
               ("dF_slab", "slab_support_force_band_N", "force", "pct"))



# ================================================================================ run tasks
def run_configuration(cfg: case_config.CaseConfig) -> dict:
    """A run's full configuration for a provenance record (SI, JSON-ready): model spec, run
    (speed m/s, duration s), integrator, isolator, parameters, irregularity, and its key."""
    return metrics.jsonable({**cfg.to_dict(), "key": cfg.key()})


@dataclass
class RunTask:
    """One run of a study: its configuration, the inputs shown in the table, its key."""
    cfg: case_config.CaseConfig
    inputs: dict = field(default_factory=dict)

    def __post_init__(self):
        self.key = self.cfg.key()

    @property
    def filename(self) -> str:
        return f"{case_files.safe_name(self.cfg.case)}_seed{self.cfg.seed}_{self.key}.json"


def worker_model(spec: ModelSpec) -> tuple[Model, float]:
    """The model of `spec`, loaded once per process (core/model.py's cache; never generated
    here: a missing artefact is an error of the run); (model, seconds spent loading now)."""
    if is_loaded("model", spec):
        return Model.load(spec), 0.0
    t0 = time.perf_counter()
    model = Model.load(spec, generate=False)
    return model, time.perf_counter() - t0


def prepare_models(specs, log=log_stderr) -> None:
    """Generate (client side, once) every model the tasks need that the store lacks; the
    client keeps each one it generates loaded."""
    for spec in specs:
        if not is_stored("model", spec):
            case_run.load_model(spec, log)


def _band_list(values) -> list:
    return [None if v is None or not np.isfinite(v) else float(v) for v in values]


def execute(cfg: case_config.CaseConfig) -> dict:
    """Simulate one configuration (the task function): the run record. A run that raises or
    whose integration fails is returned with status "failed", its error and traceback."""
    t0 = time.perf_counter()
    rec = {"record_version": RECORD_VERSION, "key": cfg.key(), "case": cfg.case,
           "seed": cfg.seed, "status": "failed", "error": None, "traceback": None,
           "metrics": {}, "bands": {}, "worker": f"{socket.gethostname()}:{os.getpid()}",
           "provenance": provenance.provenance(run_configuration(cfg))}
    timing = {"model_load": 0.0}
    try:
        model, timing["model_load"] = worker_model(cfg.spec)
        res = case_run.run_case(cfg, model=model, log=None)
        s = res.summary
        rec["metrics"] = {k: s.get(k) for k in SCALARS}
        if "VAL_dB" in s:
            rec["bands"] = {"nominal_hz": s["bands_hz"],
                            **{k: _band_list(s[k]) for _, k, _ in BAND_KEYS}}
            val = np.array([np.nan if v is None else v for v in s["VAL_dB"]])
            rec["metrics"]["VAL_peak_dB"] = float(
                val[metrics.band_position(np.array(s["bands_hz"]), s["resonance_band_hz"])])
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
        if interrupted(exc):                              # Ctrl-C inside a CasADi call
            raise KeyboardInterrupt from exc
        rec["error"] = " ".join(f"{type(exc).__name__}: {exc}".split())
        rec["traceback"] = traceback.format_exc()
    timing["total"] = time.perf_counter() - t0
    rec["timing_s"] = timing
    rec["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    return metrics.jsonable(rec)


def failed_record(task: RunTask, exc: BaseException, tb: str = "") -> dict:
    """The record of a task that did not return (e.g. its worker died)."""
    return {"record_version": RECORD_VERSION, "key": task.key, "case": task.cfg.case,
            "seed": task.cfg.seed, "status": "failed",
            "error": " ".join(f"{type(exc).__name__}: {exc}".split()), "traceback": tb,
            "metrics": {}, "bands": {}, "timing_s": {}, "worker": None,
            "provenance": provenance.provenance(run_configuration(task.cfg)),
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


# ================================================================================ run files
def write_record(path: Path, rec: dict) -> None:
    """Write a run record atomically: a temporary file in the same folder, then rename."""
    atomic.write_file(path, json.dumps(rec, indent=1, allow_nan=False))


def read_record(path: Path, key: str) -> dict | None:
    """A stored record with this key, or None (absent, unreadable, other key or version)."""
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if rec.get("key") != key or rec.get("record_version") != RECORD_VERSION:
        return None
    return rec
