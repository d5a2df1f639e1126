"""Where a result comes from: the fstdyn version, the git commit, the dependency versions, the time.

Every result fstdyn writes (a case's `summary.json`, an optimisation's `result.json`, a study's
summary and `runs.csv`, a sweep file, a NetCDF export) carries :func:`provenance`, so that a
number can always be traced to the code and the configuration that produced it.
"""
from __future__ import annotations

import functools
import platform
import subprocess
import time
from importlib import metadata
from pathlib import Path

#: The packages whose versions can change a result.
DEPENDENCIES = ("casadi", "sympy", "numpy", "matplotlib")

_ROOT = Path(__file__).resolve().parent.parent


@functools.lru_cache(maxsize=1)
def version() -> str:
    """The installed fstdyn version, e.g. ``'0.2.0'`` ('unknown' when not installed)."""
    try:
        return metadata.version("fstdyn")
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the source tree fstdyn runs from, with ``+dirty`` when it has uncommitted
    changes; None outside a git checkout (an installed wheel) or without git."""
    if not (_ROOT / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """Python and dependency versions, e.g. ``{'python': '3.11.7', 'casadi': '3.7.2', ...}``."""
    out = {"python": platform.python_version()}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def provenance(configuration: dict | None = None) -> dict:
    """The provenance record of a result written now.

    ``configuration`` is the full configuration that produced the result (model spec, run,
    integrator, isolator, irregularity; JSON-ready), stored as given.

    >>> p = provenance({"case": "case4"})
    >>> sorted(p)
    ['commit', 'configuration', 'created', 'fstdyn', 'versions']
    """
    rec = {"fstdyn": version(), "commit": git_commit(), "versions": versions(),
           "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if configuration is not None:
        rec["configuration"] = configuration
    return rec
