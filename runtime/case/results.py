"""Saved case results: `summary.json`, `timeseries.npz` and the CSV tables, written and read.

A case folder is written once and atomically: the files go into a temporary folder beside the
target, which is then renamed into place, so a folder is either a complete result or absent.
Results of the command line are key-tagged, ``DIR/<case>/<key>/`` with ``DIR/<case>/latest``
pointing at the last one written (:func:`save_tagged`), so a run with another seed, model or
integrator never replaces another's result. Every file carries the configuration key, and
`summary.json` the provenance (fstdyn version, commit, dependency versions, time).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from fstdyn.runtime.case.config import ARRAY_DESCRIPTIONS, ARRAY_UNITS, SCALARS, CaseResult
from fstdyn.runtime.core import metrics
from fstdyn.runtime.provenance import provenance


# ------------------------------------------------------------------------------ files
def _fmt(v) -> str:
    if v is None:
        return "nan"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.12g}"
    return str(v)


def _summary_rows(s: dict) -> list[list]:
    limits = {"max_slab_slab_mm": 0, "max_rail_slab_mm": 1, "wheel_load_reduction": 2}
    safety = s.get("safety", [])
    rows = [["quantity", "value", "unit", "limit", "check", "description"]]
    for key, unit, desc in SCALARS:
        if key not in s:
            continue
        lim, chk = "", ""
        if key in limits and len(safety) == 3:
            rec = safety[limits[key]]
            lim, chk = _fmt(rec["limit"]), ("ok" if rec["ok"] else "EXCEEDED")
        rows.append([key, _fmt(s[key]), unit, lim, chk, desc])
    return rows


def write_files(result: CaseResult, folder: Path) -> None:
    """Write summary.json, timeseries.npz, bands.csv, summary.csv and maxima.csv into `folder`
    (which exists); every file carries the configuration key."""
    s = result.summary
    key = str(s.get("key", ""))
    (folder / "summary.json").write_text(json.dumps(metrics.jsonable(
        {"config": result.config, **s, "provenance": provenance()}), indent=2, allow_nan=False))
    arrays = {**result.outputs, **result.arrays}
    units = {k: ARRAY_UNITS.get(k, "") for k in ["t", *arrays]}
    meta = {**result.meta, "output_names": list(result.outputs), "extra_names": list(result.arrays),
            "descriptions": {k: ARRAY_DESCRIPTIONS.get(k, "") for k in units}}
    np.savez_compressed(folder / "timeseries.npz", t=result.t, units=json.dumps(units),
                        meta=json.dumps(metrics.jsonable(meta)), key=key, **arrays)
    if "VAL_dB" in s:
        b = s["bands"]
        with open(folder / "bands.csv", "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(["band_hz", "centre_hz", "lower_hz", "upper_hz", "n_bins", "VAL_dB",
                         "VLz_band_dB", "isolator_force_rms_N", "slab_support_force_rms_N", "key"])
            for row in zip(b["nominal_hz"], b["centre_hz"], b["lower_hz"], b["upper_hz"],
                           b["n_bins"], s["VAL_dB"], s["VLz_band_dB"],
                           s["isolator_force_band_N"], s["slab_support_force_band_N"]):
                wr.writerow([_fmt(v) for v in row] + [key])
    with open(folder / "summary.csv", "w", newline="") as f:
        rows = _summary_rows(s)
        csv.writer(f).writerows([rows[0] + ["key"]] + [r + [key] for r in rows[1:]])
    if "along_slab" in s:
        a = s["along_slab"]
        with open(folder / "maxima.csv", "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(["x_m", "max_rail_mm", "max_slab_mm", "max_abs_acc_m_s2", "key"])
            for row in zip(a["x_m"], a["max_rail_mm"], a["max_slab_mm"], a["max_abs_acc_m_s2"]):
                wr.writerow([_fmt(v) for v in row] + [key])


def save(result: CaseResult, folder: Path) -> Path:
    """Write the result's files into `folder`, atomically: into a temporary folder beside it,
    then renamed into place (a folder already there is replaced only once the new one is whole).

    >>> save(result, Path("results/case4/mine"))          # doctest: +SKIP
    """
    return write_folder(Path(folder), lambda tmp: write_files(result, tmp))


def write_folder(folder: Path, write) -> Path:
    """Fill `folder` atomically: write(tmp) fills a temporary folder beside it, which is then
    renamed into place (a folder already there is replaced only once the new one is whole)."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        write(tmp)
        os.chmod(tmp, 0o755)
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.old.", dir=folder.parent))
            os.replace(folder, old / folder.name)
            os.replace(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def tagged_folder(root: Path, name: str, key: str) -> Path:
    """Where the command line keeps a case's result: ``root/<name>/<key>/``."""
    return Path(root) / name / key


def save_tagged(result: CaseResult, root: Path) -> Path:
    """Save into ``root/<case>/<key>/`` and point ``root/<case>/latest`` at it; the folder."""
    name, key = str(result.config.get("case", "case")), str(result.summary["key"])
    folder = save(result, tagged_folder(root, name, key))
    point_latest(folder)
    return folder


def point_latest(folder: Path) -> None:
    """Make ``<folder>/../latest`` a symbolic link to `folder` (replaced atomically)."""
    link = folder.parent / "latest"
    tmp = folder.parent / f".latest.{os.getpid()}"
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(folder.name, target_is_directory=True)
        os.replace(tmp, link)
    except OSError:                      # a file system without links: the folders still are
        pass


def load_saved(folder: Path) -> CaseResult | None:
    """A saved case (summary and time series), or None if absent or incomplete."""
    folder = Path(folder)
    try:
        d = json.loads((folder / "summary.json").read_text())
        with np.load(folder / "timeseries.npz") as z:
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            names = meta.get("output_names") or [k for k in z.files if k not in ("t", "units", "meta")]
            extra = meta.get("extra_names", [])
            outputs = {k: z[k] for k in names}
            arrays = {k: z[k] for k in extra if k in z.files}
            t = z["t"]
    except (OSError, ValueError, KeyError, EOFError):
        return None
    config = d.pop("config", {})
    return CaseResult(config=config, t=t, outputs=outputs, summary=d, arrays=arrays, meta=meta)
