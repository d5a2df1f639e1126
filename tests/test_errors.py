"""One mapping of exceptions to one-line messages and exit statuses (errors.describe), used
by `fstdyn`: every error a user can cause or meet is one line on stderr with its status, a
stale or damaged artefact included; anything else (a bug) keeps its traceback."""
from __future__ import annotations

import ast
import contextlib
import io
import os
import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from fstdyn.generated import atomic, store
from fstdyn.generated.spec import SpecError
from fstdyn.runtime import cli, errors
from fstdyn.runtime.case.config import RunError
from fstdyn.runtime.commands import simulate as simulate_command
from fstdyn.runtime.errors import FileInputError, InputError, describe
from fstdyn.runtime.optimize.design import OptimizeError

TINY = ("[rail]\nn_modes = 4\n[slab]\nn_slabs = 2\nn_bending = 0\n"
        "[train]\nn_cars = 0\nn_moving_loads = 1\n")


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------------------ real causes
def test_input_error_is_one_line_and_status_2(tmp_path):
    rc, _, err = run_cli(["simulate", "case9", "--out", tmp_path])
    line = one_line(err)
    assert rc == 2 and line.startswith("fstdyn simulate: error: CASE = 'case9'"), line


def test_file_input_error_is_one_line_and_status_2(tmp_path):
    rc, _, err = run_cli(["generate", tmp_path / "nope.toml"])
    line = one_line(err)
    assert rc == 2 and "nope.toml" in line and "no such spec file" in line, line


def test_spec_error_is_one_line_and_status_2(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[rail]\nn_modes = 0\n")
    rc, _, err = run_cli(["generate", f])
    assert rc == 2 and one_line(err) == "fstdyn generate: error: rail.n_modes = 0: must be an " \
                                        "integer > 0"


def test_usage_error_is_one_line_and_status_2():
    rc, _, err = run_cli(["simulate"])
    line = one_line(err)
    assert rc == 2 and line.startswith("fstdyn simulate: error: ") and "--help" in line, line


def test_an_unknown_option_is_reported_by_its_command_with_the_closest_one():
    rc, _, err = run_cli(["simulate", "case4", "--durtion", "1"])
    assert rc == 2 and one_line(err) == (
        "fstdyn simulate: error: unrecognized arguments: --durtion 1; did you mean --duration? "
        "(see 'fstdyn simulate --help')")
    rc, _, err = run_cli(["compare", "case1", "case4", "--bogus"])
    assert rc == 2 and one_line(err) == ("fstdyn compare: error: unrecognized arguments: "
                                         "--bogus (see 'fstdyn compare --help')")
    rc, _, err = run_cli(["--bogus"])
    assert rc == 2 and one_line(err).startswith("fstdyn: error: unrecognized arguments: --bogus")
    rc, _, err = run_cli(["simulat", "case4"])
    assert rc == 2 and "invalid choice: 'simulat'" in err and "did you mean simulate?" in err


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    """A store holding one tiny generated model (4 rail modes, 2 slabs, one moving load)."""
    root = tmp_path_factory.mktemp("tiny")
    (root / "tiny.toml").write_text(TINY)
    mp = pytest.MonkeyPatch()
    mp.setenv("FSTDYN_GENERATED", str(root / "store"))
    try:
        with warnings.catch_warnings():                   # too few rail modes: a note
            warnings.simplefilter("ignore")
            rc, out, err = run_cli(["generate", root / "tiny.toml"])
    finally:
        mp.undo()
    assert rc == 0, err
    return root


@pytest.mark.parametrize("damage, words", [       # each regenerates the tiny model (~7 s)
    ("function", "ode.casadi.gz is missing or was modified"),
    pytest.param("manifest", "malformed manifest", marks=pytest.mark.slow),
    pytest.param("stale", "does not match", marks=pytest.mark.slow),
])
def test_a_damaged_artefact_is_moved_aside_and_generated_again_with_a_note(
        damage, words, tiny_store, tmp_path, monkeypatch):
    store_dir = tmp_path / "store"
    shutil.copytree(tiny_store / "store", store_dir)
    monkeypatch.setenv("FSTDYN_GENERATED", str(store_dir))
    (folder,) = [p for p in store_dir.iterdir() if p.name.startswith("model-")]
    if damage == "function":
        with open(folder / "ode.casadi.gz", "ab") as f:
            f.write(b"damage")
    elif damage == "manifest":
        (folder / "manifest.json").write_text("{")
    else:                                             # the folder of another model's key
        manifest = json.loads((folder / "manifest.json").read_text())
        manifest["key"] = "0" * 64
        (folder / "manifest.json").write_text(json.dumps(manifest))
    spec = store.read_manifest(tiny_store / "store" / folder.name).spec
    with pytest.raises(store.StaleArtefactError) as info:    # a study worker never generates
        store.load("model", spec, generate=False)
    message, status = describe(info.value)
    assert status == 1 and str(folder) in message and words in message, message
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, _, err = run_cli(["generate", tiny_store / "tiny.toml"])
    notes = [ln for ln in err.splitlines() if ln.startswith("note: artefact")]
    assert rc == 0 and "Traceback" not in err and len(notes) == 1, err
    assert str(folder) in notes[0] and words in notes[0] and "generated again" in notes[0]
    (aside,) = [p for p in store_dir.iterdir() if p.name.startswith(folder.name + ".damaged-")]
    assert aside.name in notes[0]
    store.load("model", spec, generate=False)          # whole again
    assert [a.path.name for a in store.list_artefacts() if a.path.name.startswith("model-")] \
        == [folder.name]


def test_an_interrupted_generation_leaves_nothing_a_later_one_keeps(tiny_store, tmp_path,
                                                                     monkeypatch):
    """The temporary folder of a generation whose process is gone is removed by the next
    generation; one of a live process (writing now) is left alone."""
    store_dir = tmp_path / "store"
    shutil.copytree(tiny_store / "store", store_dir)
    monkeypatch.setenv("FSTDYN_GENERATED", str(store_dir))
    (folder,) = [p for p in store_dir.iterdir() if p.name.startswith("model-")]
    shutil.rmtree(folder)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = store_dir / f"{atomic.temporary_prefix(folder).rsplit('-', 2)[0]}-{dead}-x1"
    live = Path(str(atomic.make_temporary(folder)))
    stale.mkdir()
    (stale / "ode.casadi.gz").write_bytes(b"half")
    assert atomic.is_stale_temporary(stale) and not atomic.is_stale_temporary(live)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, _, err = run_cli(["generate", tiny_store / "tiny.toml"])
    assert rc == 0 and "Traceback" not in err, err
    assert not stale.exists() and live.exists() and folder.is_dir()


# ------------------------------------------------------------------------------ each class
@pytest.mark.parametrize("exc, status, text", [
    (InputError("--speed", -1.0, "> 0 km/h"), 2, "error: --speed = -1: allowed > 0 km/h"),
    (FileInputError("x.toml", "cannot be read"), 2, "error: file 'x.toml': cannot be read"),
    (SpecError("rail.n_modes = 0: must be\nan integer > 0"), 2,
     "error: rail.n_modes = 0: must be an integer > 0"),
    (store.StaleArtefactError("artefact /s/model-1: file a is missing or was modified; delete "
                              "the folder to regenerate it"), 1,
     "error: artefact /s/model-1: file a is missing or was modified (a stale or damaged "
     "artefact: delete the folder or run `fstdyn generate`)"),
    (RunError("no static equilibrium:\n snap-through"), 1,
     "error: no static equilibrium: snap-through"),
    (OptimizeError("no feasible start"), 1, "error: no feasible start"),
    (KeyboardInterrupt(), 130, "interrupted"),
    (MemoryError("Unable to allocate 74.5 GiB"), 1, "error: out of memory (Unable to allocate "
     "74.5 GiB): the model or run is too large for this machine; fewer rail modes or slabs, or "
     "a shorter run"),
])
def test_each_class_through_the_cli_is_one_line_with_its_status(exc, status, text, monkeypatch,
                                                                tmp_path):
    def fail(args):
        raise exc
    monkeypatch.setattr(simulate_command, "run_simulate", fail)
    rc, _, err = run_cli(["simulate", "case1", "--out", tmp_path])
    assert rc == status and one_line(err) == f"fstdyn simulate: {text}", err


def _chained_interrupt() -> BaseException:
    """What a Ctrl-C inside a CasADi call raises: a SystemError caused by the interrupt."""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("<function DM.__array__> returned a result with an exception "
                              "set") from ki
    except SystemError as exc:
        return exc


def test_an_error_caused_by_ctrl_c_is_an_interrupt_not_a_bug_or_a_failed_run():
    from fstdyn.runtime.study import tasks
    exc = _chained_interrupt()
    assert describe(exc) == ("interrupted", 130)
    assert describe(SystemError("no interrupt behind it")) is None
    from conftest import reduced_run
    from fstdyn.runtime.case.config import CaseConfig
    spec, run_spec = reduced_run()
    cfg = CaseConfig(case="case1", spec=spec, run=run_spec)

    def interrupted_run(*a, **k):
        raise exc
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tasks.case_run, "run_case", interrupted_run)
        mp.setattr(tasks, "worker_model", lambda spec: (None, 0.0))
        with pytest.raises(KeyboardInterrupt):         # a study stops; no "failed" record
            tasks.execute(cfg)


def test_a_bug_keeps_its_traceback(monkeypatch, tmp_path):
    def fail(args):
        raise TypeError("a bug")
    monkeypatch.setattr(simulate_command, "run_simulate", fail)
    assert describe(TypeError("a bug")) is None
    with pytest.raises(TypeError, match="a bug"):
        run_cli(["simulate", "case1", "--out", tmp_path])


def test_classes_from_generated_are_known_by_module_and_name_only():
    """A class of the same name elsewhere is not taken for the store's."""
    same_name = type("StaleArtefactError", (RuntimeError,), {"__module__": "elsewhere"})
    assert describe(same_name("x")) is None
    sub = type("Mine", (store.StaleArtefactError,), {})
    assert describe(sub("artefact /s: broken"))[1] == 1
    assert describe(SpecError("x")) == ("x", 2)


def test_errors_module_imports_no_runtime_module_nor_the_store():
    tree = ast.parse(Path(errors.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [m for m in names if m.startswith("fstdyn")], names


def test_ctrl_c_in_an_integration_mutes_the_solvers_own_failure_lines(capfd):
    """After the Ctrl-C, what CasADi and SUNDIALS print on the way out (fd 2) is hidden; the
    command's own line after the block is not."""
    import os
    import signal
    import threading

    from fstdyn.runtime.case.run import interrupts_noted
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are set in the main thread only (pytest-xdist)")
    os.write(2, b"before\n")
    with pytest.raises(KeyboardInterrupt):
        with interrupts_noted() as ctrl_c:
            signal.raise_signal(signal.SIGINT)
    assert ctrl_c.seen
    with interrupts_noted() as ctrl_c:
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            os.write(2, b"rhs failed: KeyboardInterrupt\n")
    os.write(2, b"after\n")
    err = capfd.readouterr().err
    assert err == "before\nafter\n", err


def test_a_weak_spec_is_one_note_line_not_a_python_warning(tmp_path, monkeypatch):
    """Too few rail modes: `fstdyn generate` says so once, as a note; the generation does not
    warn it again (its raw form shows a source line)."""
    monkeypatch.setenv("FSTDYN_GENERATED", str(tmp_path / "store"))
    (tmp_path / "tiny.toml").write_text(TINY)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, _, err = run_cli(["generate", tmp_path / "tiny.toml"])
    notes = [ln for ln in err.splitlines() if "resolves half-wavelengths" in ln]
    assert rc == 0 and len(notes) == 1 and notes[0].startswith("note: rail.n_modes = 4 "), err
    assert not [w for w in caught if "half-wavelengths" in str(w.message)]


def test_a_closed_output_pipe_ends_quietly(monkeypatch, tmp_path):
    def fail(args):
        raise BrokenPipeError(32, "Broken pipe")
    monkeypatch.setattr(simulate_command, "run_simulate", fail)
    monkeypatch.setattr(os, "dup2", lambda *a: None)          # keep pytest's own stdout
    rc, _, err = run_cli(["simulate", "case1", "--out", tmp_path])
    assert rc == 141 and err == ""
