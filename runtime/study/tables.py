"""Study tables: per-run rows, same-seed changes against a baseline, CSV writers.
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from fstdyn.generated import atomic
from fstdyn.generated import spec as model_spec
from fstdyn.generated.spec import ModelSpec
from fstdyn.runtime.case import config as case_config
from fstdyn.runtime.core import metrics
from fstdyn.runtime.core import model as core_model
from fstdyn.runtime.study.tasks import (
    BAND_KEYS,
    CHANGE_KEYS,
    REPORT_BANDS,
    SCALARS,
    RunTask,
)

#: The status of a run that has no record (interrupted, capped by --max-runs, lost with the
#: scheduler): a plain re-run simulates it.
NOT_RUN = "not run"

#: Columns that say which configuration a row ran: the run's configuration key (its record in
#: runs/ and its entry in provenance.json), the model spec (a summary and the generated
#: model's key), the simulated time (s), the train speed (km/h) and the integrator. A column
#: rather than comment lines above the header: spreadsheets read it as data.
CONFIG_COLUMNS = ["key", "model", "model_key", "duration_s", "speed_kmh", "method"]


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


def spec_summary(spec: ModelSpec | dict) -> str:
    """The model spec (or its structural dict) in a few words, without commas for CSV cells,
    e.g. ``'1 car; 13 slabs (3 bending modes); 130 rail modes'``; the full spec is in
    provenance.json, and the model key identifies it exactly."""
    if isinstance(spec, dict):
        spec = model_spec.from_dict(spec)
    t, sl = spec.train, spec.slab
    parts = [f"{t.n_cars} car{'s' if t.n_cars != 1 else ''}"]
    if t.n_moving_loads:
        parts.append(f"{t.n_moving_loads} moving load{'s' if t.n_moving_loads != 1 else ''}")
    parts += [f"{sl.n_slabs} slabs ({sl.n_bending} bending modes)", f"{spec.rail.n_modes} rail modes"]
    if spec.contact != "hertz":
        parts.append(f"{spec.contact} contact")
    return "; ".join(parts)


def config_cells(cfg: case_config.CaseConfig, key: str | None = None) -> dict:
    """The CONFIG_COLUMNS of a run's row (user units: s, km/h); `key`: cfg.key() if known."""
    return {"key": key or cfg.key(), "model": spec_summary(cfg.spec),
            "model_key": core_model.artefact_key("model", cfg.spec)[:16],
            "duration_s": cfg.run.duration, "speed_kmh": round(cfg.run.speed * 3.6, 9),
            "method": cfg.integrator.method}


def run_row(task: RunTask, rec: dict | None, ref: dict | None = None) -> dict:
    """One table row: the task's inputs, status, configuration, scalar metrics, band levels,
    changes."""
    row = {**task.inputs, "case": task.cfg.case, "seed": task.cfg.seed,
           "status": NOT_RUN if rec is None else rec["status"],
           "error": "" if rec is None else (rec.get("error") or ""),
           **config_cells(task.cfg, task.key)}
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
    """CSV of rows (floats in full precision, NaN and missing as empty cells), written
    atomically (a reader never sees half a table)."""
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return atomic.write_file(path, f.getvalue())


def write_json(path: Path, obj) -> Path:
    """JSON of obj (NumPy values and NaN made JSON-ready), indented, written atomically."""
    return atomic.write_file(path, json.dumps(metrics.jsonable(obj), indent=1, allow_nan=False))


def provenance_lines(prov: dict, configs: dict) -> list[str]:
    """A provenance record in words (the header of a Markdown summary): the fstdyn version,
    commit and dependency versions, the time, and per distinct setup of `configs`
    ({name: run_configuration dict}) the model spec, run and integrator."""
    v = prov["versions"]
    commit = f"commit {prov['commit']}, " if prov.get("commit") else ""
    lines = [f"fstdyn {prov['fstdyn']} ({commit}Python {v['python']}, CasADi {v['casadi']}, "
             f"SymPy {v['sympy']}, NumPy {v['numpy']}), written {prov['created']}"]
    setups: dict[str, list[str]] = {}
    for name, d in configs.items():
        run, integ = d["run"], d["integrator"]
        text = (f"model {spec_summary(d['spec'])} (model key {d['model_key']}); "
                f"{run['duration']:g} s at {run['speed'] * 3.6:g} km/h; integrator "
                f"{integ['method']}")
        setups.setdefault(text, []).append(name)
    for text, names in setups.items():
        lines.append(text if len(setups) == 1 else f"{', '.join(names)}: {text}")
    lines.append("the full configuration of every run is in provenance.json, by the `key` "
                 "column of the tables")
    return lines


def write_timing(path: Path, tasks, records) -> Path:
    cols = ["key", "case", "seed", "status", "worker", "model_load_s", "static_s",
            "integration_s", "post_processing_s", "total_s"]
    rows = []
    for t in tasks:
        r = records.get(t.key)
        if r is None:
            continue
        tm = r.get("timing_s") or {}
        rows.append({"key": t.key, "case": t.cfg.case, "seed": t.cfg.seed,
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
