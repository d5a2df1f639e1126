"""Saved case results: `summary.json`, `timeseries.npz` and the CSV tables, written and read.

A case folder is written once and atomically: the files go into a temporary folder beside the
target, which is then renamed into place, so a folder is either a complete result or absent
(generated/atomic.py). Results of the command line are key-tagged, ``DIR/<case>/<key>/`` with
``DIR/<case>/latest`` pointing at the last complete one written (:func:`save_tagged`), so a
run with another seed, model or integrator never replaces another's result, and a key's folder,
once written, is never replaced; an incomplete run goes beside it, ``<key>.failed/``. Every
file carries the configuration key, so :func:`check_saved` tells a whole folder from a damaged
one, and `summary.json` the provenance (fstdyn version, commit, dependency versions, time).
"""
from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np

from fstdyn.generated import atomic
from fstdyn.runtime.case.config import ARRAY_DESCRIPTIONS, ARRAY_UNITS, SCALARS, CaseResult
from fstdyn.runtime.core import metrics
from fstdyn.runtime.errors import OutputError, one_line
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


#: The suffix of the folder that keeps an incomplete run (a failed integration) beside the
#: key's folder: ``DIR/<case>/<key>.failed/``. It may be replaced; the key's folder never is.
FAILED_SUFFIX = ".failed"


def save(result: CaseResult, folder: Path, replace: bool = True) -> Path:
    """Write the result's files into `folder`, atomically: into a temporary folder beside it,
    then renamed into place, so `folder` is either absent or whole.

    With replace=True a folder already there is replaced once the new one is whole (the user
    named the folder). With replace=False (the key-tagged folders of the command line) a
    complete result already there is kept and the new one dropped: the same key is the same
    configuration, so it is the same result (two runs of one case at the same time); only a
    damaged one is replaced. Returns `folder`.

    >>> save(result, Path("results/case4-mine"))          # doctest: +SKIP
    """
    keep = None if replace else str(result.summary.get("key", ""))
    return write_folder(Path(folder), lambda tmp: write_files(result, tmp), keep)


def write_folder(folder: Path, write, keep: str | None = None) -> Path:
    """Fill `folder` atomically: write(tmp) fills a temporary folder beside it, which is then
    renamed into place. A folder already there is replaced once the new one is whole, unless
    `keep` is a case key and the folder holds a whole case result of that key (then it stays
    and the new one is dropped: see :func:`save`)."""
    folder = Path(folder)
    atomic.clean_stale_temporaries(folder.parent)
    tmp = atomic.make_temporary(folder)
    try:
        write(tmp)
        os.chmod(tmp, 0o755)
        if folder.exists() and (keep is None or check_saved(folder, keep)[0] is None):
            _swap(tmp, folder)
        else:
            atomic.publish(tmp, folder)              # another run came first: theirs is kept
    except BaseException:
        atomic.remove(tmp)
        raise
    return folder


def _swap(tmp: Path, folder: Path) -> None:
    """Put the whole folder `tmp` in the place of `folder` (moved away under a temporary name
    of this process first, removed after)."""
    old = atomic.make_temporary(folder)
    try:
        os.replace(folder, old / folder.name)
    except FileNotFoundError:
        pass
    atomic.publish(tmp, folder)
    atomic.remove(old)


# ------------------------------------------------------------------------------ the output
#: What the figures of one case take on disk, at most (B): ten PNG and PDF files.
FIGURE_BYTES = 4_000_000


def expected_case_bytes(cfg) -> int:
    """An upper estimate of one case folder's size (B): its time series uncompressed (the
    slab points, isolators and wheels of the observed slab, about 45 + 12 per car columns of
    8-byte floats at every output step) plus the figures."""
    samples = cfg.run.duration / cfg.integrator.dt_out + 1
    columns = 45 + 12 * max(1, cfg.spec.train.n_cars)
    return int(8 * samples * columns) + FIGURE_BYTES


def check_output(folder: Path, need_bytes: int = 0) -> None:
    """Refuse a results folder that cannot be used, before any work starts (OutputError, one
    line naming the folder and the cause): it, or the nearest of its parents that exists, must
    be a folder this process can write into, on a disk with `need_bytes` free. Nothing is
    created here.

    >>> check_output(Path("results/case1"), 20_000_000)      # doctest: +SKIP
    """
    folder = Path(folder)
    there = folder
    while not there.exists() and there != there.parent:
        if there.is_symlink():
            raise OutputError(folder, f"{there} is a broken symbolic link")
        there = there.parent
    if not there.is_dir():
        raise OutputError(folder, "it is a file, not a folder" if there == folder else
                          f"{there} is a file, not a folder")
    if not os.access(there, os.W_OK | os.X_OK):
        raise OutputError(folder, "cannot write into it (permission denied)" if there == folder
                          else f"cannot create it: cannot write into {there} (permission denied)")
    try:
        free = shutil.disk_usage(there).free
    except OSError as exc:
        raise OutputError(folder, f"cannot read its free space ({exc.strerror})") from None
    if free < need_bytes:
        raise OutputError(folder, f"needs about {need_bytes / 1e6:.1f} MB, only "
                          f"{free / 1e6:.1f} MB free on its disk")


#: The files of a saved case folder (write_files), beside its figures (fig*.png, .pdf, .csv).
RESULT_FILES = frozenset({"summary.json", "timeseries.npz", "bands.csv", "summary.csv",
                          "maxima.csv"})


def _result_entry(p: Path) -> bool:
    return p.is_file() and not p.is_symlink() and (
        p.name in RESULT_FILES or p.name.startswith("fig") and p.suffix in (".png", ".pdf", ".csv"))


def check_replaceable(folder: Path, key: str) -> None:
    """Refuse (OutputError) to replace a folder the user named unless it is absent, empty, or a
    saved case folder of the same configuration `key` (or a damaged one) and nothing else: a
    folder holding anything else (other files, other results, subfolders, another key's result)
    is never deleted, nor is a link (`latest`) or the current folder.

    >>> check_replaceable(Path("results/case4-mine"), result.summary["key"])   # doctest: +SKIP
    """
    folder = Path(folder)
    if folder.is_symlink():
        raise OutputError(folder, "is a link (such as latest): not replaced (save into a "
                                  "folder of its own)")
    check_output(folder)
    if not folder.exists():
        return
    if folder.resolve() == Path.cwd().resolve():
        raise OutputError(folder, "is the current folder: not replaced (save into a subfolder)")
    entries = sorted(folder.iterdir())
    saved, damage = check_saved(folder)
    if saved is not None and str(saved.summary.get("key")) != key:
        raise OutputError(folder, f"holds the saved result of another configuration (key "
                                  f"{saved.summary.get('key')}): not replaced (save into a new "
                                  f"or empty folder)")
    if not entries or (saved is not None or damage) and all(map(_result_entry, entries)):
        return
    other = [p.name + ("/" if p.is_dir() else "") for p in entries if not _result_entry(p)]
    shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
    raise OutputError(folder, f"holds {shown or 'files'}, not only a saved result: not replaced "
                              f"(save into a new or empty folder)")


def tagged_folder(root: Path, name: str, key: str) -> Path:
    """Where the command line keeps a case's result: ``root/<name>/<key>/``."""
    return Path(root) / name / key


def failed_folder(root: Path, name: str, key: str) -> Path:
    """Where an incomplete run of that key is kept: ``root/<name>/<key>.failed/``."""
    return Path(root) / name / f"{key}{FAILED_SUFFIX}"


def save_tagged(result: CaseResult, root: Path) -> Path:
    """Save a complete result into ``root/<case>/<key>/`` (written once, never replaced) and
    point ``root/<case>/latest`` at it; an incomplete one (a failed integration) into
    ``root/<case>/<key>.failed/``, which leaves the key's folder and `latest` alone. The
    folder."""
    name, key = str(result.config.get("case", "case")), str(result.summary["key"])
    if not result.complete:
        return save(result, failed_folder(root, name, key), replace=True)
    folder = save(result, tagged_folder(root, name, key), replace=False)
    point_latest(folder)
    return folder


def point_latest(folder: Path) -> None:
    """Make ``<folder>/../latest`` a symbolic link to `folder` (replaced atomically)."""
    link = folder.parent / "latest"
    atomic.clean_stale_temporaries(folder.parent)
    tmp = folder.parent / f"{atomic.temporary_prefix(link)}link"
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(folder.name, target_is_directory=True)
        os.replace(tmp, link)
    except OSError:                      # a file system without links: the folders still are
        pass


def load_saved(folder: Path) -> CaseResult | None:
    """A saved case (summary and time series), or None if absent, incomplete or damaged."""
    return check_saved(folder)[0]


def _csv_keys(path: Path) -> set[str]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][-1:] != ["key"] or any(len(r) != len(rows[0]) for r in rows):
        raise ValueError("not a whole table with a key column")
    return {r[-1] for r in rows[1:]}


def check_saved(folder: Path, key: str | None = None) -> tuple[CaseResult | None, str | None]:
    """(the saved case, None) if `folder` holds a whole result (of `key`, when given);
    (None, None) if there is none; (None, what is wrong) if it is damaged: a file that cannot
    be read, or whose key is not the folder's (each file carries the key)."""
    folder = Path(folder)
    if not (folder / "summary.json").exists() and not (folder / "timeseries.npz").exists():
        return None, None
    where = "summary.json"
    try:
        d = json.loads((folder / "summary.json").read_text())
        want = str(d.get("key", "")) if key is None else key
        if d.get("key") != want:
            raise ValueError(f"key {d.get('key')!r}, not {want!r}")
        where = "timeseries.npz"
        # opened here: np.load leaves the file open when it is not a whole zip
        with open(folder / "timeseries.npz", "rb") as fh, np.load(fh) as z:
            if str(z["key"]) != want:
                raise ValueError(f"key {str(z['key'])!r}, not {want!r}")
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
            names = meta.get("output_names") or [k for k in z.files
                                                 if k not in ("t", "units", "meta", "key")]
            extra = meta.get("extra_names", [])
            outputs = {k: z[k] for k in names}
            arrays = {k: z[k] for k in extra if k in z.files}
            t = z["t"]
        for where in ("bands.csv", "summary.csv", "maxima.csv"):
            if (folder / where).exists() and _csv_keys(folder / where) - {want}:
                raise ValueError(f"rows of another key than {want!r}")
    except Exception as exc:                 # any damage: truncated, zip or JSON errors, keys
        return None, one_line(f"{where}: {type(exc).__name__}: {exc}")
    config = d.pop("config", {})
    return CaseResult(config=config, t=t, outputs=outputs, summary=d, arrays=arrays,
                      meta=meta), None
