"""Installing fstdyn: where the artefact store lives (source tree, user cache, override),
`fstdyn --version`, and a built wheel that runs from another folder without writing into its
site-packages (slow: builds the wheel and a virtual environment)."""
from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import shutil
import site
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from fstdyn.generated import store
from fstdyn.runtime import cli, provenance

ROOT = Path(__file__).resolve().parent.parent


def _store_copy(package_root: Path):
    """generated/store.py imported from a copy below `package_root`/fstdyn/generated/ (the
    layout of an installed wheel, or of a source tree if `package_root` looks like one)."""
    folder = package_root / "fstdyn" / "generated"
    folder.mkdir(parents=True)
    for f in ("__init__.py", "store.py", "manifest.py", "atomic.py"):
        shutil.copy(ROOT / "generated" / f, folder / f)
    package = f"generated_copy_{abs(hash(str(folder)))}"
    spec = importlib.util.spec_from_file_location(package, folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    sys.modules[package] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sys.modules[package])
    name = f"{package}.store"
    spec = importlib.util.spec_from_file_location(name, folder / "store.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module                   # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------------------ the store
def test_store_is_the_source_trees_generated_folder_in_a_checkout(monkeypatch):
    monkeypatch.delenv("FSTDYN_GENERATED", raising=False)
    assert store.store_dir() == ROOT / "generated"
    monkeypatch.setenv("FSTDYN_GENERATED", "/some/shared/store")
    assert store.store_dir() == Path("/some/shared/store")


def test_installed_store_is_the_users_cache(tmp_path, monkeypatch):
    installed = _store_copy(tmp_path / "site-packages")
    monkeypatch.delenv("FSTDYN_GENERATED", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert installed.store_dir() == tmp_path / "xdg" / "fstdyn" / "generated"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert installed.store_dir() == tmp_path / "home" / ".cache" / "fstdyn" / "generated"
    monkeypatch.setenv("FSTDYN_GENERATED", str(tmp_path / "mine"))
    assert installed.store_dir() == tmp_path / "mine"


def test_only_fstdyns_own_source_tree_keeps_its_store(tmp_path, monkeypatch):
    monkeypatch.delenv("FSTDYN_GENERATED", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    ours = tmp_path / "ours"
    (ours / "fstdyn" / "generator").mkdir(parents=True)
    (ours / "fstdyn" / "pyproject.toml").write_text('[project]\nname = "fstdyn"\n')
    assert _store_copy(ours).store_dir() == ours / "fstdyn" / "generated"
    other = tmp_path / "other"
    (other / "fstdyn" / "generator").mkdir(parents=True)
    (other / "fstdyn" / "pyproject.toml").write_text('[project]\nname = "something-else"\n')
    assert _store_copy(other).store_dir() == tmp_path / "xdg" / "fstdyn" / "generated"


# ------------------------------------------------------------------------------ --version
def test_version_names_fstdyn_commit_and_dependencies():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(["--version"]) == 0
    line = out.getvalue().strip()
    v = provenance.versions()
    assert line.startswith(f"fstdyn {metadata.version('fstdyn')} (")
    assert metadata.version("fstdyn") == "0.2.0"
    for name in ("python", "casadi", "sympy", "numpy"):
        assert v[name] in line
    commit = provenance.git_commit()
    assert (commit is None) == ("commit" not in line)
    if commit:
        assert f"commit {commit[:12]}" in line


# ------------------------------------------------------------------------------ the wheel
def _ignore(folder, names):
    """What a wheel is not built from: environments, caches, results, generated models."""
    skip = {".venv", ".git", "build", "results", "__pycache__", ".pytest_cache", ".hypothesis"}
    out = {n for n in names if n in skip or n.endswith(".egg-info")}
    if Path(folder).name == "generated":
        out |= {n for n in names if (Path(folder) / n).is_dir()}
    return out


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file()}


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=900, **kw)
    assert res.returncode == 0, f"{cmd}\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}"
    return res


@pytest.mark.slow
def test_wheel_runs_from_another_folder_and_writes_nothing_into_site_packages(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=_ignore)
    _run([sys.executable, "-m", "pip", "wheel", src, "-w", tmp_path / "wheels", "--no-deps",
          "-q"])
    wheel = next((tmp_path / "wheels").glob("fstdyn-*.whl"))
    env_dir = tmp_path / "env"
    _run([sys.executable, "-m", "venv", "--system-site-packages", env_dir])
    python = env_dir / "bin" / "python"
    purelib = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()"
                                       "['purelib'])"]).stdout.strip())
    # this interpreter's packages (casadi, sympy, ...): --system-site-packages of a venv made
    # from a venv reaches only the base interpreter's; a path line (not its .pth files, so
    # not this checkout's editable install) adds them
    (purelib / "_test_parent_env.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run([python, "-m", "pip", "install", "--no-deps", "-q", wheel])
    assert (purelib / "fstdyn" / "runtime" / "data" / "groups.toml").is_file()
    before = _files(purelib)

    home, work = tmp_path / "home", tmp_path / "work"
    home.mkdir()
    work.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("FSTDYN_GENERATED", "FSTDYN_CACHE", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(home), MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    fstdyn = env_dir / "bin" / "fstdyn"
    version = _run([fstdyn, "--version"], cwd=work, env=env).stdout.strip()
    assert version.startswith(f"fstdyn {metadata.version('fstdyn')} (Python ")   # no git here
    _run([fstdyn, "qzs", "case4", "--out", "q"], cwd=work, env=env)

    assert _files(purelib) == before
    located = _run([python, "-c", "import fstdyn.runtime.cli as c; print(c.__file__)"],
                   cwd=work, env=env).stdout.strip()
    assert Path(located).is_relative_to(purelib)                # the wheel, not this checkout
    assert list((home / ".cache" / "fstdyn" / "generated").glob("isolator-*/manifest.json"))
    assert (work / "q" / "qzs" / "latest" / "qzs_groups.csv").is_file()
