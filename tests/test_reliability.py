"""Nothing lost, nothing cryptic, on the reduced model (1 car, 13 slabs, 130 rail modes,
1.75 s, Zhai's method): a saved result is never replaced by a failed or half-written one, a
damaged one is simulated again with a note, an unusable results folder is refused before
the work, and an OS error is one line naming the path and the cause."""
from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import fstdyn
from fstdyn.runtime.errors import InputError

from fstdyn.runtime.case import results as case_results
from fstdyn.runtime.case import run as case_run
from fstdyn.runtime.cli import main

SPEC = "[model.rail]\nn_modes = 130\n[model.slab]\nn_slabs = 13\n[model.train]\nn_cars = 1\n"


def run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def opts(work: Path, out: Path, *extra) -> list:
    return ["--spec", work / "reduced.toml", "--duration", "1.75", "--method", "zhai",
            "--out", out, "--quiet", "--no-plots", *extra]


def temporaries(folder: Path) -> list[Path]:
    """Hidden files or folders anywhere below `folder` (an interrupted write's leftovers)."""
    return [p for p in Path(folder).rglob(".*")]


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with the reduced spec and one complete saved result of case1 (res/)."""
    d = tmp_path_factory.mktemp("reliability")
    (d / "reduced.toml").write_text(SPEC)
    rc, _, err = run(["simulate", "case1", *opts(d, d / "res")])
    assert rc == 0, err
    return d


def saved_copy(work: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the saved results (out, the case1 key folder)."""
    out = tmp_path / "res"
    shutil.copytree(work / "res", out, symlinks=True)
    return out, (out / "case1" / "latest").resolve()


# ------------------------------------------------------------------------------ class 1
def _truncate(folder: Path) -> str:
    with open(folder / "timeseries.npz", "r+b") as f:
        f.truncate(1000)
    return "timeseries.npz"


def _cut_summary(folder: Path) -> str:
    (folder / "summary.json").write_text((folder / "summary.json").read_text()[:200])
    return "summary.json"


def _other_key(folder: Path) -> str:
    text = (folder / "maxima.csv").read_text()
    (folder / "maxima.csv").write_text(text.replace(folder.name, "0" * 16))
    return "maxima.csv"


@pytest.mark.parametrize("damage", [_truncate, pytest.param(_cut_summary, marks=pytest.mark.slow),
                                    pytest.param(_other_key, marks=pytest.mark.slow)],
                         ids=["truncated", "cut", "other-key"])
def test_a_damaged_saved_result_is_simulated_again_with_a_note(damage, work, tmp_path):
    out, folder = saved_copy(work, tmp_path)
    with np.load(folder / "timeseries.npz") as z:
        before = z["Z_s"].copy()
    bad = damage(folder)
    rc, stdout, err = run(["simulate", "case1", *opts(work, out)])
    notes = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 0 and "Traceback" not in err and len(notes) == 1, err
    assert notes[0].startswith("note: case1: the saved result in ") and str(folder) in notes[0]
    assert "damaged" in notes[0] and bad in notes[0] and "simulating it again" in notes[0]
    raw, problem = case_results.check_saved(folder, folder.name)
    assert problem is None and np.array_equal(raw.outputs["Z_s"], before)
    assert "reusing" not in stdout and not temporaries(out)
    rc, stdout, err = run(["simulate", "case1", *opts(work, out)])
    assert rc == 0 and "reusing the saved result" in stdout and not err.strip(), err


def test_a_write_that_fails_keeps_the_complete_result(work, tmp_path, monkeypatch):
    """A full disk half way through a re-run: one line naming the file and the cause, the
    saved result as it was, no temporary left."""
    out, folder = saved_copy(work, tmp_path)
    before = files_of(folder)

    def disk_full(result, tmp):
        (tmp / "summary.json").write_text("{")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp / "timeseries.npz"))
    monkeypatch.setattr(case_results, "write_files", disk_full)
    rc, _, err = run(["simulate", "case1", *opts(work, out, "--force")])
    line = one_line(err)
    assert rc == 1 and line.startswith("fstdyn simulate: error: '") and \
        line.endswith("timeseries.npz': No space left on device"), line
    assert files_of(folder) == before and not temporaries(out)


def test_an_incomplete_run_goes_beside_and_leaves_latest_alone(work, tmp_path):
    out, folder = saved_copy(work, tmp_path)
    rc, _, err = run(["simulate", "case1", *opts(work, out, "--dt", "5e-4")])
    assert rc == 1 and "incomplete" in err and "Traceback" not in err
    failed = [p for p in (out / "case1").iterdir() if p.name.endswith(".failed")]
    assert len(failed) == 1 and (out / "case1" / "latest").resolve() == folder
    assert json.loads((failed[0] / "summary.json").read_text())["complete"] is False


# ------------------------------------------------------------------------------ class 2
def _a_file(out: Path) -> tuple[Path, list[str]]:
    out.write_text("not a folder")
    return out, [f"'{out}/case1'", f"{out} is a file, not a folder"]


def _case_folder_a_file(out: Path) -> tuple[Path, list[str]]:
    out.mkdir()
    (out / "case1").write_text("not a folder")
    return out, [f"'{out}/case1'", "it is a file, not a folder"]


def _no_space(out: Path, monkeypatch) -> tuple[Path, list[str]]:
    monkeypatch.setattr(case_results, "FIGURE_BYTES", 10 ** 18)
    return out, [f"'{out}/case1'", "needs about", "MB free on its disk"]


def _unwritable(out: Path) -> tuple[Path, list[str]]:
    if os.geteuid() == 0:
        pytest.skip("root may write anywhere")
    out.mkdir(mode=0o500)
    return out / "sub", [f"cannot write into {out} (permission denied)"]


@pytest.mark.parametrize("make", [_a_file, _case_folder_a_file, _no_space, _unwritable],
                         ids=["out-a-file", "case-folder-a-file", "no-space", "unwritable"])
def test_an_unusable_results_folder_is_refused_before_the_work(make, work, tmp_path, monkeypatch):
    def never(*a, **k):
        raise AssertionError("simulated although the results folder cannot be used")
    monkeypatch.setattr(case_run, "run_case", never)
    args = (tmp_path / "out", monkeypatch) if make is _no_space else (tmp_path / "out",)
    out, needles = make(*args)
    rc, _, err = run(["simulate", "case1", *opts(work, out)])
    line = one_line(err)
    assert rc == 2 and line.startswith("fstdyn simulate: error: results folder "), line
    for n in needles:
        assert n in line, (n, line)


def test_a_train_longer_than_the_track_is_refused_by_generate(tmp_path):
    (tmp_path / "short.toml").write_text("[slab]\nn_slabs = 4\n[train]\nn_cars = 4\n")
    rc, _, err = run(["generate", tmp_path / "short.toml"])
    line = one_line(err)
    assert rc == 2 and "the train is longer than the track" in line and "24.0 m" in line, line


def test_a_partial_profile_and_unusual_values_are_noted_not_refused(tmp_path):
    from fstdyn.runtime.case import files as case_files
    (tmp_path / "p.csv").write_text("x_m,eta_mm\n" + "".join(
        f"{30 + 0.5 * i},{0.1 * (i % 3)}\n" for i in range(40)))
    (tmp_path / "c.toml").write_text('[isolator]\nKv_kN_per_mm = 200\nalpha = 0\n[run]\n'
                                     'speed_kmh = 400\n[irregularity]\nprofile = "p.csv"\n')
    cfg, notes = case_files.to_config(case_files.from_file(str(tmp_path / "c.toml")))
    assert cfg.run.speed == pytest.approx(400 / 3.6) and len(notes) == 3, notes
    assert "covers 30.0-49.5 m, 8 % of the wheels' path 10.0-241.0 m" in notes[0]   # 144 m run
    assert "speed_kmh = 400 km/h" in notes[1] and "Kv_kN_per_mm = 200 kN/mm" in notes[2]
    # a loose tolerance is noted for the methods it steers, not for Zhai's fixed step
    for method, n in (("cvodes", 1), ("zhai", 0)):
        (tmp_path / "t.toml").write_text(f'[isolator]\nKv_kN_per_mm = 20\nalpha = 0\n'
                                         f'[integrator]\nmethod = "{method}"\nrtol = 0.05\n')
        notes = case_files.to_config(case_files.from_file(str(tmp_path / "t.toml")))[1]
        assert sum(n.startswith("rtol = 0.05 is outside the usual") for n in notes) == n, notes


@pytest.mark.parametrize("argv", [
    ["ensemble", "case1", "case4", "--seeds", "2", "--serial"],
    ["optimize", "runtime/data/optimize_static_light.toml"],
], ids=["ensemble", "optimize"])
def test_studies_and_optimisations_refuse_a_file_for_a_folder(argv, work, tmp_path):
    root = Path(__file__).resolve().parent.parent
    argv = [str(root / a) if a.startswith("runtime/") else a for a in argv]
    out = tmp_path / "file"
    out.write_text("x")
    extra = ["--spec", work / "reduced.toml", "--duration", "1.75", "--method", "zhai"] \
        if argv[0] == "ensemble" else []
    rc, _, err = run([*argv, *extra, "--out", out, "--quiet", "--no-plots"])
    line = one_line(err)
    assert rc == 2 and f"{out} is a file, not a folder" in line, line


# ------------------------------------------------------------------------------ slow
def _cli(work: Path, out: Path, *extra) -> list[str]:
    return [sys.executable, "-m", "fstdyn.runtime.cli", "simulate", "case1",
            *map(str, opts(work, out, *extra))]


@pytest.mark.slow
def test_concurrent_runs_into_one_folder_leave_consistent_results(work, tmp_path):
    """Four runs at once into one --out, two of them of the same configuration: every key
    folder whole, `latest` at one of them, nothing hidden left."""
    out = tmp_path / "res"
    seeds = ["1981", "1981", "7", "8"]
    procs = [subprocess.Popen(_cli(work, out, "--seed", s), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for s in seeds]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0 and "Traceback" not in err, err
    folders = [p for p in (out / "case1").iterdir() if not p.is_symlink()]
    assert len(folders) == 3 and not temporaries(out)
    for f in folders:
        raw, problem = case_results.check_saved(f, f.name)
        assert problem is None and raw.complete, (f, problem)
    assert (out / "case1" / "latest").resolve() in [f.resolve() for f in folders]


FULL_DISK = textwrap.dedent("""
    import errno, json, os, shutil, subprocess, sys
    mnt, work, res, size_before = sys.argv[1], sys.argv[2], sys.argv[3], None
    os.makedirs(f"{mnt}/res/case1", exist_ok=True)
    shutil.copytree(res, f"{mnt}/res", symlinks=True, dirs_exist_ok=True)
    folder = os.path.realpath(f"{mnt}/res/case1/latest")
    before = {n: open(f"{folder}/{n}", "rb").read() for n in sorted(os.listdir(folder))}
    base = [sys.executable, "-c", "import sys; from fstdyn.runtime.case import results as r; "
            "from fstdyn.runtime import cli; r.expected_case_bytes = lambda cfg: EXPECT; "
            "sys.exit(cli.main(sys.argv[1:]))", "simulate", "case1", "--spec",
            f"{work}/reduced.toml", "--duration", "1.75", "--method", "zhai", "--quiet",
            "--out", f"{mnt}/res", "--force"]
    found = {}
    # 1: the pre-check refuses (the estimate exceeds the free space)
    p = subprocess.run([a.replace("EXPECT", "10**12") for a in base], capture_output=True, text=True)
    found["refused"] = [p.returncode, p.stderr]
    # 2: the disk fills while writing (the estimate said it would fit)
    free = shutil.disk_usage(mnt).free
    with open(f"{mnt}/filler", "wb") as f:
        f.write(b"0" * (free - 200_000))
    p = subprocess.run([a.replace("EXPECT", "0") for a in base], capture_output=True, text=True)
    found["full"] = [p.returncode, p.stderr]
    found["kept"] = before == {n: open(f"{folder}/{n}", "rb").read()
                               for n in sorted(os.listdir(folder))}
    found["hidden"] = [os.path.join(d, n) for d, ds, fs in os.walk(f"{mnt}/res")
                       for n in ds + fs if n.startswith(".")]
    print(json.dumps(found))
""")


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_keeps_the_saved_result(work, tmp_path):
    """On a 4 MB tmpfs in a user namespace (no root needed): refused before the work when the
    estimate does not fit, one line (exit 1) when the disk fills while writing; the saved
    result untouched either way. Skips where user namespaces are not allowed."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    (tmp_path / "full_disk.py").write_text(FULL_DISK)
    probe = subprocess.run(["unshare", "-r", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("unshare -r -m is not allowed here")
    p = subprocess.run(["unshare", "-r", "-m", "sh", "-c",
                        f'mount -t tmpfs -o size=4m tmpfs "{mnt}" && exec "{sys.executable}" '
                        f'"{tmp_path / "full_disk.py"}" "{mnt}" "{work}" "{work / "res"}"'],
                       capture_output=True, text=True, env={**os.environ}, timeout=900)
    assert p.returncode == 0, p.stderr
    found = json.loads(p.stdout.strip().splitlines()[-1])
    rc, err = found["refused"]
    assert rc == 2 and "needs about" in one_line(err) and "MB free on its disk" in err, err
    rc, err = found["full"]
    assert rc == 1 and one_line(err).endswith("No space left on device"), err
    assert found["kept"] and found["hidden"] == []


# ------------------------------------------------------------------------------ class 6
def _tasks(n: int):
    from dataclasses import replace as _replace

    from conftest import reduced_run
    from fstdyn.runtime.case.config import CaseConfig
    from fstdyn.runtime.core import integrate
    from fstdyn.runtime.study import ensemble as study_ensemble
    spec, run_spec = reduced_run()
    cfg = _replace(CaseConfig(case="case1", spec=spec, run=run_spec),
                   integrator=integrate.Options(method="zhai", progress=False))
    return study_ensemble.ensemble_tasks({"case1": cfg}, list(range(31, 31 + n)))


class _LosingBackend:
    """Finishes the first run, then loses the scheduler: the rest come back without record."""

    lost = None

    def __init__(self):
        self.calls = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def describe(self):
        return "a cluster that goes away"

    def run(self, tasks, log=None):
        for i, t in enumerate(tasks):
            self.calls += 1
            yield t, ({"record_version": 1, "key": t.key, "case": t.cfg.case,
                       "seed": t.cfg.seed, "status": "ok", "metrics": {}, "bands": {}}
                      if i == 0 else None)
        self.lost = "CommClosedError: in <TCP (closed)>: Stream is closed"


def test_runs_lost_with_the_scheduler_are_not_run_and_a_plain_rerun_does_them(tmp_path, work):
    from fstdyn.runtime.study import execution as study_execution
    tasks = _tasks(3)
    out = study_execution.run_study(tasks, tmp_path, _LosingBackend(), log=None)
    assert out.executed == 1 and out.remaining == 2 and out.failed == 0
    assert out.lost.startswith("CommClosedError")
    assert [f.name for f in (tmp_path / "runs").iterdir()] == [tasks[0].filename]
    again = _LosingBackend()
    out = study_execution.run_study(tasks, tmp_path, again, log=None)
    assert again.calls == 2 and out.reused == 1               # only the two not run


def test_a_lost_or_cancelled_run_has_no_record_and_a_killed_worker_is_a_failure():
    from fstdyn.runtime.study import execution as study_execution
    (task,) = _tasks(1)

    class Fut:
        def __init__(self, status, exc=None):
            self.status, self._exc = status, exc

        def exception(self):
            return self._exc

        def traceback(self):
            return None

    killed = type("KilledWorker", (Exception,), {})("attempted to run task 3 times")
    assert study_execution.DaskBackend._record(Fut("cancelled"), task) is None
    assert study_execution.DaskBackend._record(Fut("lost"), task) is None
    assert study_execution.DaskBackend._record(Fut("error", OSError("closed")), task) is None
    rec = study_execution.DaskBackend._record(Fut("error", killed), task)
    assert rec["status"] == "failed" and "KilledWorker" in rec["error"]


@pytest.mark.parametrize("address", ["foo", "tcp://host", "http://h:1", "tcp://h:99999",
                                     "tcp://h:80:1"])
def test_a_malformed_scheduler_address_is_one_line_exit_2(address, work, tmp_path):
    rc, _, err = run(["ensemble", "case1", "--seeds", "2", "--scheduler", address,
                      *opts(work, tmp_path)[:-1]])
    line = one_line(err)
    assert rc == 2 and f"--scheduler = '{address}'" in line and "host:port" in line, line


def test_no_live_workers_for_a_while_gives_a_message(work, tmp_path, monkeypatch):
    """A cluster without workers: the study says so after NO_WORKERS_WAIT, and Ctrl-C then
    stops it with what finished kept (nothing here)."""
    from distributed import LocalCluster

    from fstdyn.runtime.study import execution as study_execution
    monkeypatch.setattr(study_execution, "NO_WORKERS_WAIT", 1.0)
    monkeypatch.setattr(study_execution, "WORKER_POLL", 0.2)
    lines = []

    def log(msg):
        lines.append(msg)
        if "no live Dask workers" in msg:
            raise KeyboardInterrupt      # what Ctrl-C raises in the thread that waits
    with LocalCluster(n_workers=0, processes=False, protocol="tcp://", dashboard_address=":0",
                      silence_logs=40) as cluster:
        backend = study_execution.DaskBackend(scheduler=cluster.scheduler_address)
        out = study_execution.run_study(_tasks(1), tmp_path, backend, log=log)
    assert out.interrupted and out.executed == 0 and out.remaining == 1
    assert any("no live Dask workers for 1 s" in ln and "Ctrl-C" in ln for ln in lines), lines


#: The run records of the studies below res/ (the key folders, not the `latest` links to them).
RECORDS = "res/*/[0-9a-f]*/runs/*.json"


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cluster(port: int) -> list[subprocess.Popen]:
    """A Dask scheduler on `port` and one worker process (one thread), in processes of their own."""
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                              "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                             env=env, **quiet)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                               f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--nworkers", "1",
                               "--no-dashboard"], env=env, **quiet)
    return [sched, worker]


def _stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait()


@pytest.mark.slow
def test_a_dead_scheduler_leaves_runs_not_run_that_a_plain_rerun_does(work, tmp_path):
    """The scheduler killed after the first run: the study ends with exit 1, says the runs
    were not run, records none as failed; the same command, with a scheduler back at that
    address, does only the rest."""
    import time
    port = _free_port()
    argv = [sys.executable, "-m", "fstdyn.runtime.cli", "ensemble", "case1", "--seeds", "6",
            "--scheduler", f"tcp://127.0.0.1:{port}", *map(str, opts(work, tmp_path / "res"))]
    procs = _cluster(port)
    try:
        study = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.monotonic()
        while not list(tmp_path.glob(RECORDS)) and time.monotonic() - t0 < 300:
            time.sleep(0.5)
        procs[0].kill()                                  # the scheduler dies
        _, err = study.communicate(timeout=600)
    finally:
        _stop(procs)
    records = [json.loads(f.read_text()) for f in tmp_path.glob(RECORDS)]
    assert study.returncode == 1 and "Traceback" not in err, err
    assert records and all(r["status"] == "ok" for r in records) and len(records) < 6
    assert "runs not run: run the same command again" in err, err
    procs = _cluster(port)
    try:
        again = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    finally:
        _stop(procs)
    assert again.returncode == 0 and "Traceback" not in again.stderr, again.stderr
    done = [json.loads(f.read_text()) for f in tmp_path.glob(RECORDS)]
    assert len(done) == 6 and all(r["status"] == "ok" for r in done)


# ------------------------------------------------------------------------------ the scripts
@pytest.mark.slow
def test_no_bad_input_of_the_suite_writes_a_traceback(work, tmp_path, capsys):
    import traceback_check
    assert traceback_check.main([str(tmp_path)]) == 0, capsys.readouterr().out


@pytest.mark.slow
def test_kill_9_at_random_moments_leaves_nothing_a_later_run_trips_on(work, tmp_path, capsys):
    """tests/kill_check.py: 20 kills each of simulate, ensemble and generate (half an hour)."""
    import kill_check
    rc = kill_check.main([str(tmp_path), "--n", "20"])
    out = capsys.readouterr().out
    reports = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert [r["command"] for r in reports] == ["simulate", "ensemble", "generate"], out
    assert all(r["problems"] == [] and r["while_running"] > 0 for r in reports), out
    assert rc == 0, out                     # the problems found, in the report, when it fails


@pytest.mark.slow
@pytest.mark.parametrize("execution", [["--serial"], ["--workers", "2"]], ids=["serial", "dask"])
def test_ctrl_c_stops_a_study_with_one_line_and_exit_130(execution, work, tmp_path):
    """SIGINT to the whole process group, as Ctrl-C at a terminal sends it, once a run is on
    disk: one line, exit 130, the finished runs kept."""
    import signal
    import time
    argv = [sys.executable, "-m", "fstdyn.runtime.cli", "ensemble", "case1", "case4", "--seeds",
            "4", *execution, *map(str, opts(work, tmp_path / "res"))]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    t0 = time.monotonic()
    while not list(tmp_path.glob(RECORDS)) and time.monotonic() - t0 < 300:
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    line = one_line(err)
    done = list(tmp_path.glob(RECORDS))
    assert p.returncode == 130 and line.startswith("fstdyn ensemble: interrupted; "), err
    assert f"{len(done)} finished runs are kept" in line and 0 < len(done) < 8, line


HELD_CTRL_C = """
import os, signal, subprocess, sys
from fstdyn.runtime.study.execution import holding_interrupts
signal.signal(signal.SIGINT, signal.default_int_handler)  # as at a terminal, whatever started us
def blocked(pid):                      # SIGINT (2) in the SigBlk mask of /proc/<pid>/status
    line = next(l for l in open(f"/proc/{pid}/status") if l.startswith("SigBlk:"))
    return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
try:
    with holding_interrupts():
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        os.kill(os.getpid(), signal.SIGINT)            # a Ctrl-C while the workers start
        print("held", flush=True)
    print("lost", flush=True)
except KeyboardInterrupt:
    print("delivered", blocked(child.pid), blocked(os.getpid()), flush=True)
child.kill()
"""


def test_a_ctrl_c_while_study_workers_start_is_held_for_the_study_and_not_passed_on():
    """Study workers start with SIGINT blocked (inherited: Ctrl-C is the study's to act on), and
    a Ctrl-C meanwhile reaches the study when they are up, instead of being lost (the cluster
    start-up once swallowed it: the study ran on to the end)."""
    p = subprocess.run([sys.executable, "-c", HELD_CTRL_C], capture_output=True, text=True,
                       timeout=60)
    assert p.stdout.split("\n")[:2] == ["held", "delivered True False"], p.stdout + p.stderr


def test_another_speed_keeps_the_runs_distance_unless_a_duration_is_given(tmp_path):
    import argparse
    from fstdyn.runtime.case import files as case_files
    f = tmp_path / "c.toml"
    f.write_text('[isolator]\nKv_kN_per_mm = 20\nalpha = 0\n[run]\nspeed_kmh = 80\n'
                 'duration_s = 6.5\n')

    def run(**flags):
        args = argparse.Namespace(**{"speed": None, "duration": None, "reduced": False, **flags})
        return case_files.to_config(case_files.apply_flags(case_files.from_file(str(f)), args))
    cfg, notes = run(speed=100.0)
    assert cfg.run.duration == pytest.approx(5.2) and cfg.run.speed == pytest.approx(100 / 3.6)
    assert any("covers the file's distance, 5.2 s instead of its duration_s = 6.5 s" in n
               for n in notes), notes
    assert run(speed=100.0, duration=4.0)[0].run.duration == 4.0          # as given
    assert run(speed=100.0, reduced=True)[0].run.duration == pytest.approx(1.75 * 0.8)
    assert fstdyn.Case.table4("case1").with_run(speed_kmh=120.0).config.run.duration == \
        pytest.approx(6.5 * 80 / 120)
    assert fstdyn.Case.table4("case1").reduced().with_run(speed_kmh=100.0).config.run.duration \
        == pytest.approx(1.4)                                  # the reduced run's distance
    # too long for the rail: the message gives the longest run at that speed
    from fstdyn.generated import spec as model_spec
    cfg = run(speed=100.0, duration=7.0)[0]
    with pytest.raises(model_spec.SpecError, match=r"at 100 km/h at most 5.45 s\)$"):
        model_spec.validate_run(cfg.spec, cfg.run)


def test_a_parameter_far_from_its_default_is_refused_and_one_farther_than_tenfold_noted(tmp_path):
    from fstdyn.runtime.case import files as case_files
    f = tmp_path / "c.toml"
    for text, outcome in (("M_c = 25.44", "refused"), ("E_s = 35.0", "refused"),
                          ("zeta_s = 2.0", "refused"), ("Cv = 1.0", "refused"),
                          ("K_f = 1e9", "noted"), ("C_f = 0.0", "quiet"), ("t_s = 0.3", "quiet")):
        f.write_text(f"[isolator]\nKv_kN_per_mm = 20\nalpha = 0\n[parameters]\n{text}\n")
        name = text.split()[0]
        if outcome == "refused":
            with pytest.raises(InputError, match=rf"\[parameters\] {name} = .*(another unit|"
                                                 rf"0.02 for 2 %)"):
                case_files.from_file(str(f))
            continue
        notes = case_files.to_config(case_files.from_file(str(f)))[1]
        assert any(n.startswith(f"[parameters] {name}") for n in notes) == (outcome == "noted")
