"""Writing folders and files so that a reader never sees half of one: the one implementation
used by the artefact store and by the runtime's result folders.

Everything is first written under a hidden temporary name in the folder of its target,
``.<name>.tmp-<host>-<pid>-<random>``, and then renamed into place. A folder is renamed only
onto a name that is absent (POSIX refuses to rename onto a folder that is not empty), so a
complete folder is never replaced. A process killed half way leaves only its temporary; the
temporary names say which process made them, so a later process removes those of processes
that no longer run (:func:`clean_stale_temporaries`), and only those: a temporary of a live
process (another run writing at the same time) is left alone.

>>> tmp = make_temporary(Path("results/case1/0123abcd"))        # doctest: +SKIP
>>> publish(tmp, Path("results/case1/0123abcd"))                # doctest: +SKIP
"""
from __future__ import annotations

import os
import re
import shutil
import socket
import tempfile
import time
from pathlib import Path

#: A temporary's name: .<name>.tmp-<host>-<pid>-<random>
_TEMP = re.compile(r"^\.(?P<name>.+)\.tmp-(?P<host>[^-]*)-(?P<pid>\d+)-[^-]+$")
#: A temporary of another machine (a store shared by a cluster) is removed only after this
#: long (s): its process cannot be asked whether it still runs.
FOREIGN_TEMPORARY_AGE = 24 * 3600.0


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname())[:40]


def temporary_prefix(target: Path) -> str:
    """The prefix of this process's temporaries for `target` (its folder holds them)."""
    return f".{Path(target).name}.tmp-{_host()}-{os.getpid()}-"


def make_temporary(target: Path, folder: bool = True) -> Path:
    """A new, empty temporary folder (or file) beside `target`, named for this process; the
    folder of `target` is created if needed."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    if folder:
        return Path(tempfile.mkdtemp(prefix=temporary_prefix(target), dir=target.parent))
    fd, name = tempfile.mkstemp(prefix=temporary_prefix(target), dir=target.parent)
    os.close(fd)
    return Path(name)


def publish(tmp: Path, target: Path) -> bool:
    """Rename the complete temporary folder `tmp` to `target`; False (and `tmp` removed) if
    `target` exists already and is not empty: a folder written once is never replaced."""
    try:
        os.rename(tmp, target)
        return True
    except OSError:
        if not (Path(target).is_dir() and any(Path(target).iterdir())):
            raise
        remove(tmp)
        return False


def write_file(path: Path, data: str | bytes) -> Path:
    """Write a file atomically (a temporary beside it, flushed to disk, then renamed)."""
    path = Path(path)
    tmp = make_temporary(path, folder=False)
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def set_aside(path: Path, why: str) -> Path | None:
    """Rename `path` to ``<name>.<why>-<UTC time>`` beside it (kept for inspection); the new
    name, or None if another process moved or removed it first."""
    path = Path(path)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    new = path.with_name(f"{path.name}.{why}-{stamp}-{os.getpid()}")
    try:
        os.rename(path, new)
    except FileNotFoundError:
        return None
    return new


def remove(path: Path) -> None:
    """Remove a file or folder, if it is still there."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                  # another user's process: it exists
        return True
    return True


def is_stale_temporary(path: Path, now: float | None = None) -> bool:
    """True for a temporary whose process no longer runs (on this machine), or one of another
    machine older than FOREIGN_TEMPORARY_AGE."""
    m = _TEMP.match(Path(path).name)
    if m is None:
        return False
    if m["host"] == _host():
        return int(m["pid"]) != os.getpid() and not _alive(int(m["pid"]))
    try:
        age = (time.time() if now is None else now) - Path(path).lstat().st_mtime
    except OSError:
        return False
    return age > FOREIGN_TEMPORARY_AGE


def clean_stale_temporaries(folder: Path) -> list[Path]:
    """Remove the stale temporaries directly in `folder` (an interrupted write's leftovers);
    the paths removed."""
    folder = Path(folder)
    try:
        names = [p for p in folder.iterdir() if p.name.startswith(".")]
    except OSError:
        return []
    gone = [p for p in names if is_stale_temporary(p)]
    for p in gone:
        remove(p)
    return gone
