"""Compare two saved results, physical values only: the refactor proof.

    python tests/compare_results.py OLD_DIR NEW_DIR [--rtol 1e-10]

Each DIR holds case folders (`summary.json`, `timeseries.npz`), found recursively and paired by
their relative path with any key-tagged level dropped. Every number in `summary.json` and every
array in `timeseries.npz` is compared; timings, keys, code hashes and provenance are excluded.
Prints one line per case and exits 1 if any pair differs by more than --rtol (0: bit-identical).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# Summary entries that describe the run rather than its physics (the static solve's Newton
# residual is round-off, about 4e-11 m/s^2, not a result).
EXCLUDED = {"residual_m_s2", "timing", "timings", "timing_s", "code", "commit", "fstdyn", "created", "elapsed_s", "wall_s", "key", "config_key", "code_hash",
            "provenance", "created", "artefact", "model_key", "versions", "path", "stats",
            "integrator_stats", "spec_hash", "manifest"}


def _numbers(obj, prefix=""):
    """Flatten a JSON tree into {path: value}, skipping excluded keys."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k in EXCLUDED or k.endswith("_s_wall") or "time_s" == k:
                continue
            out.update(_numbers(v, f"{prefix}/{k}"))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = obj
    return out


def _case_dirs(root: Path) -> dict[str, Path]:
    found = {}
    for s in sorted(root.rglob("summary.json")):
        d = s.parent
        if not (d / "timeseries.npz").exists():
            continue
        rel = d.relative_to(root).parts
        # <case>/ or <case>/<key>/: the case name leads; DIR may be one case folder itself
        found[rel[0] if rel else "."] = d
    return found


def _rel(a, b) -> float:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return np.inf
    if a.size == 0:
        return 0.0
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.where(both_nan, 0.0, np.abs(a - b))
    scale = max(np.nanmax(np.abs(a)) if np.any(np.isfinite(a)) else 0.0, 1e-300)
    return float(np.max(diff) / scale)


def compare_case(old: Path, new: Path) -> tuple[float, bool, list[str]]:
    worst, identical, notes = 0.0, True, []
    so = _numbers(json.loads((old / "summary.json").read_text()))
    sn = _numbers(json.loads((new / "summary.json").read_text()))
    for k in sorted(set(so) | set(sn)):
        if k not in so or k not in sn:
            notes.append(f"summary {k}: only in {'old' if k in so else 'new'}")
            continue
        a, b = so[k], sn[k]
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            if a != b and not (a != a and b != b):
                identical = False
                r = _rel(a, b)
                worst = max(worst, r)
                notes.append(f"summary {k}: {a!r} -> {b!r} (rel {r:.2e})")
        elif a != b:
            identical = False
            worst = np.inf
            notes.append(f"summary {k}: {a!r} -> {b!r}")
    with np.load(old / "timeseries.npz") as zo, np.load(new / "timeseries.npz") as zn:
        names = set(zo.files) | set(zn.files)
        for k in sorted(names):
            if k in EXCLUDED:
                continue
            if k not in zo.files or k not in zn.files:
                notes.append(f"array {k}: only in {'old' if k in zo.files else 'new'}")
                continue
            a, b = zo[k], zn[k]
            if a.dtype.kind in "fiucb" and b.dtype.kind in "fiucb":
                if not (a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")):
                    identical = False
                    r = _rel(a, b)
                    worst = max(worst, r)
                    notes.append(f"array {k}: rel {r:.2e}")
            elif not np.array_equal(a, b):
                notes.append(f"array {k} (non-numeric) differs")
    return worst, identical, notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rtol", type=float, default=0.0, help="0: bit-identical (default)")
    args = ap.parse_args(argv)
    old, new = _case_dirs(args.old), _case_dirs(args.new)
    if not old or set(old) != set(new):
        print(f"case folders differ: {sorted(old)} vs {sorted(new)}")
        return 1
    bad = 0
    for name in sorted(old):
        worst, identical, notes = compare_case(old[name], new[name])
        ok = identical if args.rtol == 0 else worst <= args.rtol
        verdict = "bit-identical" if identical else f"max rel diff {worst:.2e}"
        print(f"{name}: {verdict} ({'ok' if ok else 'FAIL'})")
        def rel_of(note: str) -> float:
            return float(note.rsplit("rel ", 1)[1].rstrip(")")) if "rel " in note else 0.0
        arrays = [n for n in notes if n.startswith("array")]
        summary = sorted((n for n in notes if n.startswith("summary")), key=rel_of, reverse=True)
        for n in arrays + summary[:3] + [n for n in notes if "only in" in n][:5]:
            print(f"    {n}")
        bad += not ok
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
