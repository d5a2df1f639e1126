"""The artefact store: generated CasADi models, keyed by what defines them.

One folder per artefact, `<kind>-<key[:16]>`, holding the serialised functions
(`<name>.casadi.gz`, CasADi's serialisation, gzipped), `manifest.json` (generated/manifest.py:
spec, key, versions, names with units, file hashes) and any text files the generator writes
(e.g. `equations.md`). The key is the SHA-256 of the canonical JSON of: schema version, kind,
structural spec, a hash of the source folders that make an artefact (generator/ and this
package), and the SymPy and CasADi versions — one recipe, in `artefact_key`.

The runtime reaches the generator only through `load`, on a miss. An artefact whose manifest
or files do not match, or whose manifest is of another schema or malformed, is never silently
reused: `load` moves it aside (``<folder>.damaged-<time>``, kept for inspection) and generates
it again, with a note; without generation allowed (a study worker) it is refused
(`StaleArtefactError`). Folders are written atomically (generated/atomic.py), and the hidden
temporary folders of interrupted generations are removed by the next generation.
"""
from __future__ import annotations

import gzip
import hashlib
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from collections.abc import Mapping
from typing import Callable

import casadi as ca
import numpy as np

from . import atomic
from .manifest import CompiledLibrary, IsolatorInfo, Manifest, ManifestError, ModelInfo

#: Bump when the layout of manifest.json changes (2: typed manifest, knot vector, C patches).
SCHEMA_VERSION = 3
FUNCTION_SUFFIX = ".casadi.gz"
MANIFEST = "manifest.json"
_PACKAGE_DIR = Path(__file__).resolve().parent
#: The source folders an artefact is made by: the generator, and this package (the spec
#: schema, the manifest records and bind_constants, which the generator uses).
SOURCE_FOLDERS = (_PACKAGE_DIR.parent / "generator", _PACKAGE_DIR)


class StaleArtefactError(RuntimeError):
    """A stored artefact does not match the spec, the generator, the schema or its own files."""


@dataclass
class Artefact:
    """What a generator builder returns and what `load` hands to the runtime."""
    functions: Mapping[str, ca.Function]       # on load: FunctionFiles, read on first use
    info: ModelInfo | IsolatorInfo | None = None          # the kind's part of the manifest
    texts: dict[str, str] = field(default_factory=dict)
    arrays: dict[str, "np.ndarray"] = field(default_factory=dict)
    # compiled code, on write: called with the folder before the other files are written, it
    # returns the library's record, or a function returning it once the build has finished
    # (the compiler then runs while the functions are serialised)
    build_hook: "Callable[[Path], CompiledLibrary | Callable[[], CompiledLibrary]] | None" = None
    # the C units and record of a library compiled on first use (deferred_library), on write
    deferred_hook: "Callable[[], tuple[list[str], CompiledLibrary]] | None" = None
    manifest: Manifest | None = None                      # set by the store (write and load)
    path: Path | None = None

    def __getitem__(self, name: str) -> ca.Function:
        return self.functions[name]


def cpu_id() -> str:
    """The machine and a hash of its CPU flags: what compiled code (-march=native) is tied to."""
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.machine()}-{hashlib.sha256(flags.encode()).hexdigest()[:12]}"


def store_dir() -> Path:
    """Where artefacts live, in this order:

    1. ``$FSTDYN_GENERATED``, when set (a store shared by a Dask cluster, a test's store);
    2. this package's folder, ``generated/``, when fstdyn runs from its source tree (a checkout
       or an editable install, ``make setup``). The source tree is recognised by the package
       folder's parent holding both the ``generator/`` folder and a ``pyproject.toml`` with
       ``name = "fstdyn"``; an installed wheel has no ``pyproject.toml`` beside its packages;
    3. else the user's cache, ``$XDG_CACHE_HOME/fstdyn/generated`` (``~/.cache/fstdyn/generated``
       when XDG_CACHE_HOME is unset or empty): an installed package's folder may be read-only
       and must not change at run time (~70 MB of generated models would land in
       site-packages).

    The folder is created on the first write, not here.
    """
    env = os.environ.get("FSTDYN_GENERATED")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    try:
        pyproject = (here.parent / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        pyproject = ""
    if (here.parent / "generator").is_dir() and 'name = "fstdyn"' in pyproject:
        return here
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "fstdyn" / "generated"


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def generator_hash(folders: tuple[Path, ...] = SOURCE_FOLDERS) -> str:
    """SHA-256 over every `.py` file below `folders` (paths relative to the folders' parent,
    and contents, in sorted order): a new or edited module is covered without a file list.

    The same hash serves every kind: the isolator law (a small SymPy derivation, about 2 s)
    then regenerates after any generator change, which is cheaper than keeping per-kind lists."""
    h = hashlib.sha256()
    for base in folders:
        for p in sorted(base.rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            h.update(p.relative_to(base.parent).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def versions() -> dict[str, str]:
    return {"sympy": metadata.version("sympy"), "casadi": metadata.version("casadi")}


def key_inputs(kind: str, spec: dict) -> dict:
    return {"schema": SCHEMA_VERSION, "kind": kind, "spec": spec,
            "generator": generator_hash(), **versions()}


def artefact_key(kind: str, spec: dict) -> str:
    """The one recipe for an artefact's key (hash only what defines the model)."""
    return hashlib.sha256(canonical_json(key_inputs(kind, spec)).encode()).hexdigest()


def artefact_path(kind: str, spec: dict) -> Path:
    return store_dir() / f"{kind}-{artefact_key(kind, spec)[:16]}"


def _sha256_file(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _write(art: Artefact, kind: str, spec: dict, key: str, seconds: float, final: Path) -> None:
    """Write into a temporary folder beside `final`, then rename it into place (atomic)."""
    atomic.clean_stale_temporaries(final.parent)
    tmp = atomic.make_temporary(final)
    try:
        files = {}
        library = art.build_hook(tmp) if art.build_hook is not None else None
        deferred = _write_deferred(art, tmp, files)
        for name, fn in art.functions.items():
            f = tmp / f"{name}{FUNCTION_SUFFIX}"
            f.write_bytes(gzip.compress(fn.serialize().encode(), 6))   # CasADi's text form is ~20× compressible
            files[f.name] = _sha256_file(f)
        if art.arrays:
            np.savez_compressed(tmp / "constants.npz", **art.arrays)
            files["constants.npz"] = _sha256_file(tmp / "constants.npz")
        for name, text in art.texts.items():
            (tmp / name).write_text(text)
            files[name] = _sha256_file(tmp / name)
        if callable(library):
            library = library()
        if library is not None and library.library:
            files[library.library] = _sha256_file(tmp / library.library)
        manifest = Manifest(
            **key_inputs(kind, spec), key=key, functions=tuple(sorted(art.functions)),
            files=files, generation_seconds=round(seconds, 3),
            generated_at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            model=art.info if isinstance(art.info, ModelInfo) else None,
            isolator=art.info if isinstance(art.info, IsolatorInfo) else None, library=library,
            deferred=deferred)
        (tmp / MANIFEST).write_text(manifest.to_json())
        os.chmod(tmp, 0o755)
        atomic.publish(tmp, final)            # another process won the race: keep theirs
    except BaseException:
        atomic.remove(tmp)
        raise


def _write_deferred(art: Artefact, tmp: Path, files: dict) -> CompiledLibrary | None:
    """The deferred library's C units as <stem>_<i>.c.gz (hashed like every file); its record."""
    if art.deferred_hook is None:
        return None
    units, rec = art.deferred_hook()
    names = []
    for i, unit in enumerate(units):
        f = tmp / f"{Path(rec.library).stem}_{i}.c.gz"
        f.write_bytes(gzip.compress(unit.encode(), 6))
        files[f.name] = _sha256_file(f)
        names.append(f.name)
    return replace(rec, sources=tuple(names))


def deferred_library(art: Artefact, note: Callable[[str], None] | None = None) -> Path:
    """The path of the artefact's deferred library (the IDAS and CVODES functions), compiled
    from its stored C units on first use, in about 7 s on the default model (a note says so);
    LookupError saying why if it cannot be had (none recorded, another CPU, no compiler, gcc's
    error).

    The library links the model's compiled.so by its absolute path, and is written beside a
    stamp <library>.json (its SHA-256, the CPU and that path), each atomically: a library
    without a matching stamp (interrupted, damaged, another CPU's, a moved folder's) is compiled
    again. Processes that compile it at the same time write the same file.

    >>> deferred_library(model.artefact)      # doctest: +SKIP
    PosixPath('.../model-e4cff7c10c35ea6d/derivatives.so')
    """
    rec = art.manifest.deferred
    if rec is None or not rec.library:
        raise LookupError("the artefact has no deferred library")
    so, stamp = art.path / rec.library, art.path / f"{rec.library}.json"
    core = art.manifest.library
    links = str((art.path / core.library).resolve()) if core is not None and core.library else ""
    if _stamp_ok(so, stamp, links):
        return so
    if rec.cpu != cpu_id():
        raise LookupError(f"its C was generated for another CPU ({rec.cpu}, this is {cpu_id()})")
    if not links:
        raise LookupError(f"it links the model's compiled library, and there is none "
                          f"({core.error if core is not None else 'not built'})")
    from fstdyn.generator.compile import compile_sources   # the store's door into the generator
    (note or note_stderr)(f"compiling {rec.library} of {art.path.name} on first use (the IDAS "
                          f"and CVODES functions) ...")
    t0 = time.perf_counter()
    try:
        atomic.clean_stale_temporaries(art.path)          # what an interrupted build left
        units = [gzip.decompress((art.path / s).read_bytes()).decode() for s in rec.sources]
        tmp = atomic.make_temporary(so)
        try:
            failed = compile_sources(units, tmp, Path(rec.library).stem, art.path / core.library)
            if failed is not None:
                raise LookupError(failed)
            os.replace(tmp / rec.library, so)
        finally:
            atomic.remove(tmp)
        atomic.write_file(stamp, json.dumps({"sha256": _sha256_file(so), "cpu": cpu_id(),
                                             "links": links,
                                             "compile_seconds": round(time.perf_counter() - t0, 2)}))
    except OSError as exc:
        raise LookupError(f"cannot build {so}: {exc}") from None
    return so


def _stamp_ok(so: Path, stamp: Path, links: str) -> bool:
    try:
        s = json.loads(stamp.read_text())
        return s["cpu"] == cpu_id() and s["links"] == links and _sha256_file(so) == s["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return False


def read_manifest(path: Path) -> Manifest:
    """The manifest of the artefact folder `path`; StaleArtefactError if it is missing,
    malformed or of another schema (an artefact written by another version of fstdyn)."""
    hint = "delete the folder to regenerate it"
    try:
        text = (path / MANIFEST).read_text()
    except OSError as exc:
        raise StaleArtefactError(f"artefact {path} has no readable manifest ({exc}); {hint}") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise StaleArtefactError(f"artefact {path} has a malformed manifest (not JSON: {exc}); "
                                 f"{hint}") from None
    schema = data.get("schema") if isinstance(data, dict) else None
    if schema != SCHEMA_VERSION:
        raise StaleArtefactError(f"artefact {path} has a manifest of schema {schema!r}, not "
                                 f"{SCHEMA_VERSION} (another version of fstdyn wrote it); {hint}")
    try:
        return Manifest.from_data(data)
    except ManifestError as exc:
        raise StaleArtefactError(f"artefact {path} has a malformed manifest ({exc}); {hint}") from None


def _check(path: Path, kind: str, spec: dict, key: str) -> Manifest:
    """Read and verify a stored manifest; raise StaleArtefactError on any mismatch."""
    manifest = read_manifest(path)
    expected = {**key_inputs(kind, spec), "key": key}
    found = {**manifest.key_inputs(), "key": manifest.key}
    for name, value in expected.items():
        if found[name] != value:
            raise StaleArtefactError(
                f"artefact {path} does not match: manifest field '{name}' differs from the "
                f"requested model; delete the folder to regenerate it")
    for name, digest in manifest.files.items():
        f = path / name
        if not f.is_file() or _sha256_file(f) != digest:
            raise StaleArtefactError(f"artefact {path}: file {name} is missing or was modified; "
                                     f"delete the folder to regenerate it")
    return manifest


def note_stderr(message: str) -> None:
    """The default way the store tells the user what it did: a `note:` line on stderr."""
    print(f"note: {message}", file=sys.stderr, flush=True)


def _generate(kind: str, spec: dict, key: str, path: Path) -> None:
    from fstdyn.generator.emit import build  # the runtime's only door into the generator
    t0 = time.perf_counter()
    art = build(kind, spec)
    _write(art, kind, spec, key, time.perf_counter() - t0, path)


def load(kind: str, spec: dict, generate: bool = True,
         note: Callable[[str], None] = note_stderr) -> Artefact:
    """Load the artefact for (kind, spec); generate it on a miss (unless generate=False).

    A damaged or stale artefact (StaleArtefactError) is moved aside and generated again, with
    a `note`; with generate=False it is raised."""
    key = artefact_key(kind, spec)
    path = store_dir() / f"{kind}-{key[:16]}"
    atomic.clean_stale_temporaries(path.parent)      # what interrupted generations left
    if not path.exists():
        if not generate:
            raise FileNotFoundError(f"no generated {kind} artefact for this spec at {path}")
        _generate(kind, spec, key, path)
    try:
        manifest = _check(path, kind, spec, key)
    except StaleArtefactError as exc:
        if not generate:
            raise
        moved = atomic.set_aside(path, "damaged")
        note(f"{' '.join(str(exc).split()).removesuffix('; delete the folder to regenerate it')}"
             f"; moved aside to {moved.name if moved else '(gone)'} and generated again")
        if not path.exists():
            _generate(kind, spec, key, path)
        manifest = _check(path, kind, spec, key)
    arrays = {}
    if (path / "constants.npz").exists():
        with np.load(path / "constants.npz") as npz:
            arrays = {n: npz[n] for n in npz.files}
    functions = FunctionFiles(path, manifest.functions, arrays)
    texts = {n: (path / n).read_text() for n in manifest.files
             if not n.endswith((FUNCTION_SUFFIX, ".npz", ".so", ".gz"))}
    return Artefact(functions=functions, info=manifest.model or manifest.isolator, texts=texts,
                    arrays=arrays, manifest=manifest, path=path)


@dataclass(frozen=True)
class StoredArtefact:
    """One folder of the store: its manifest, or why it cannot be used."""
    path: Path
    manifest: Manifest | None
    problem: str = ""          # "" when current; else stale (why) or outdated


def list_artefacts() -> list[StoredArtefact]:
    """Every artefact folder in the store, by name, each with its manifest or the
    reason it is not usable now (unreadable manifest, another schema, outdated generator or
    SymPy/CasADi versions). File hashes are not checked here (`load` does)."""
    root = store_dir()
    out = []
    if not root.is_dir():
        return out
    now = {"generator": generator_hash(), **versions()}
    for path in sorted(p for p in root.iterdir() if p.is_dir() and (p / MANIFEST).exists()
                       and "." not in p.name):       # not those moved aside
        try:
            m = read_manifest(path)
        except StaleArtefactError as exc:
            out.append(StoredArtefact(path, None, f"stale: {exc}"))
            continue
        old = [n for n, v in now.items() if getattr(m, n) != v]
        out.append(StoredArtefact(path, m, f"outdated ({', '.join(old)} changed)" if old else ""))
    return out


class FunctionFiles(Mapping):
    """An artefact's stored functions by name, each read and bound to the artefact's constant
    matrices (bind_constants) on first use: a run with the compiled library needs few of them,
    and reading all five took 1.7 s of every load of the default model. The files' hashes are
    checked when the artefact is loaded, before any is read.

    >>> FunctionFiles(path, ("ode",), arrays)["ode"]      # doctest: +SKIP
    """

    def __init__(self, path: Path, names, arrays: dict):
        self._path, self._names, self._arrays = path, tuple(names), arrays
        self._loaded: dict[str, ca.Function] = {}

    def __getitem__(self, name: str) -> ca.Function:
        if name not in self._names:
            raise KeyError(name)
        if name not in self._loaded:
            f = _read_function(self._path / f"{name}{FUNCTION_SUFFIX}")
            self._loaded[name] = bind_constants(f, self._arrays) if self._arrays else f
        return self._loaded[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def _read_function(f: Path) -> ca.Function:
    return ca.Function.deserialize(gzip.decompress(f.read_bytes()).decode())


def _dm_on(sparsity: ca.Sparsity, dense: np.ndarray) -> ca.DM:
    """`dense` restricted to the nonzero pattern `sparsity` (the pattern the function was built on)."""
    rows, cols = sparsity.get_triplet()
    return ca.DM(sparsity, dense[np.asarray(rows, int), np.asarray(cols, int)])


def bind_constants(fn: ca.Function, arrays: dict[str, np.ndarray], plain: bool = False) -> ca.Function:
    """Wrap fn so that its constant-matrix inputs are fixed: callers see (t, x, ..., p) only.

    plain=True inlines fn's graph (one flat function, e.g. for code generation) instead of
    wrapping a call to it."""
    names = fn.name_in()
    free = [i for i, n in enumerate(names) if n not in arrays]
    if len(free) == len(names):
        return fn
    syms = [ca.MX.sym(names[i], fn.sparsity_in(i)) for i in free]
    args, it = [], iter(syms)
    for i, n in enumerate(names):
        args.append(_dm_on(fn.sparsity_in(i), arrays[n]) if n in arrays else next(it))
    out = fn.call(args, True, False) if plain else fn.call(args)
    return ca.Function(fn.name(), syms, out, [names[i] for i in free], fn.name_out())
