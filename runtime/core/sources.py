"""Hashes of the runtime's own sources, for cache keys of saved results.

A saved result is reused only if the code that produced it is unchanged. The hash covers whole
source folders (every `.py` and `.toml` below them, in sorted order, with their relative paths),
so a new module is covered without anyone keeping a file list.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

RUNTIME = Path(__file__).resolve().parent.parent


def source_hash(*folders: str) -> str:
    """SHA-256 (hex) over the `.py` and `.toml` files below the given runtime sub-folders.

    Example: ``source_hash("core", "case", "data")`` changes whenever any file of the core
    numerics, the case layer or the shipped data changes.
    """
    h = hashlib.sha256()
    for folder in folders:
        base = RUNTIME / folder
        for path in sorted(p for p in base.rglob("*") if p.suffix in (".py", ".toml")):
            if "__pycache__" in path.parts:
                continue
            h.update(path.relative_to(RUNTIME).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()
