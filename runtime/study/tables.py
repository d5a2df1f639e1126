"""Study tables: per-run rows, same-seed changes against a baseline, CSV writers.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.core import metrics
from fstdyn.runtime.study.tasks import BAND_KEYS, CHANGE_KEYS, REPORT_BANDS, SCALARS, RunTask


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
    if col in case_config.UNITS:
        return case_config.UNITS[col]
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
