"""Executing study tasks: in process (:class:`SerialBackend`) or on ``dask.distributed`` workers
(:class:`DaskBackend`), streaming each finished run to disk so that a restarted study skips
every run already done (:func:`run_study`).
"""
from __future__ import annotations

import logging
import re
import signal
import threading
import time
import traceback
from dataclasses import dataclass
from multiprocessing import resource_tracker
from pathlib import Path

import numpy as np

from fstdyn.generated import atomic
from fstdyn.runtime.case.run import log_stderr
from fstdyn.runtime.core.model import store_location
from fstdyn.runtime.core.threads import one_blas_thread
from fstdyn.runtime.errors import InputError, one_line
from fstdyn.runtime.study.tasks import (
    RunTask,
    execute,
    failed_record,
    prepare_models,
    read_record,
    write_record,
)


# ================================================================================ execution
class SerialBackend:
    """Runs the tasks one after the other in this process, with one BLAS thread like the
    Dask workers (core/threads.py), so that both give the same bits."""

    def __enter__(self):
        self._blas = one_blas_thread().__enter__()
        return self

    def __exit__(self, *exc):
        self._blas.__exit__(*exc)
        return False

    def describe(self) -> str:
        return "this process (serial)"

    def run(self, tasks, log=None):
        for t in tasks:
            yield t, execute(t.cfg)


#: The schemes of a Dask scheduler address that --scheduler accepts.
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)"
                      r":(?P<port>\d{1,5})/?")
#: How long (s) a study waits without a live worker before saying so (and again each time).
NO_WORKERS_WAIT = 60.0
#: How often (s) the number of live workers is asked for.
WORKER_POLL = 2.0
#: The step (s) of the wait for finished runs.
RESULT_POLL = 0.1


def check_scheduler_address(address: str) -> str:
    """The address of a Dask scheduler, as given (InputError, exit 2, unless it reads
    ``[scheme://]host:port`` with a scheme of SCHEDULER_SCHEMES and a port 1-65535).

    >>> check_scheduler_address("tcp://10.0.0.5:8786")
    'tcp://10.0.0.5:8786'
    """
    m = _ADDRESS.fullmatch(str(address).strip())
    if m is None or (m["scheme"] or "tcp") not in SCHEDULER_SCHEMES \
            or not 0 < int(m["port"]) < 65536:
        raise InputError("--scheduler", address, "the address of a Dask scheduler, "
                         "[scheme://]host:port such as tcp://10.0.0.5:8786 (scheme "
                         f"{', '.join(SCHEDULER_SCHEMES)}; port 1-65535)")
    return str(address).strip()


class holding_interrupts:
    """SIGINT blocked while worker processes start, so that they inherit it blocked: Ctrl-C at
    the terminal reaches the whole process group, and only this process must act on it (it
    cancels the work and closes the cluster) rather than every worker printing its traceback.
    Blocked rather than ignored, a Ctrl-C in the meantime is held, not lost: it reaches this
    process when the block ends."""

    def __enter__(self):
        self.held = threading.current_thread() is threading.main_thread()
        if self.held:
            # multiprocessing's resource tracker, started with the workers' first lock, blocks
            # and then unblocks SIGINT around its own start: started before, it leaves ours be
            resource_tracker.ensure_running()
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        return self

    def __exit__(self, *exc):
        if self.held:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        return False


class DaskBackend:
    """Runs the tasks on dask.distributed: a LocalCluster of `n_workers` processes with one
    thread each (no dashboard), or the existing cluster at `scheduler`. Results are yielded
    as they finish."""

    #: Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536, to hand freed memory
    #: back to the system at once. Setting it also stops glibc from raising its mmap threshold,
    #: so that each large temporary array comes as fresh pages: nine times the page faults of
    #: a static solve and a second of Zhai here, and the static solve 1.3 times slower in a
    #: worker alone. A run's memory is small and freed at its end: glibc's own rule serves.
    #: And the workers do not sample their threads' stacks every 10 ms for the profile of a
    #: dashboard (there is none here).
    WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                     "distributed.worker.profile.enabled": False}

    def __init__(self, scheduler: str | None = None, n_workers: int = 2):
        self.scheduler, self.n_workers = scheduler, int(n_workers)
        self.cluster = self.client = None

    def __enter__(self):
        import dask
        from distributed import Client, LocalCluster
        # Dask's own log lines (a lost scheduler logs its reconnection tracebacks): the study
        # says in one line what became of each run instead
        self._levels = {n: logging.getLogger(n).level for n in
                        ["distributed", *logging.root.manager.loggerDict]
                        if n.split(".")[0] == "distributed"}
        for n in self._levels:
            logging.getLogger(n).setLevel(logging.CRITICAL)
        if self.scheduler:
            check_scheduler_address(self.scheduler)
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError("--scheduler", self.scheduler, "the address of a running "
                                 f"Dask scheduler (cannot connect: {one_line(exc)})") from None
        else:
            # workers see the same artefact store; one BLAS thread each (one task per core)
            env = {"FSTDYN_GENERATED": str(store_location()), "OMP_NUM_THREADS": "1",
                   "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
            try:
                with dask.config.set(self.WORKER_CONFIG), holding_interrupts():
                    self.cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1,
                                                # any free port: the scheduler's HTTP server
                                                # starts even without a dashboard, and a fixed
                                                # one may be taken
                                                processes=True, dashboard_address=":0",
                                                silence_logs=logging.ERROR, env=env)
                self.client = Client(self.cluster)
            except BaseException:             # a Ctrl-C while the workers started: close them
                self.__exit__(None, None, None)
                raise
        return self

    def __exit__(self, *exc):
        try:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            for n, level in self._levels.items():
                logging.getLogger(n).setLevel(level)
        return False

    def describe(self) -> str:
        if self.scheduler:
            n = len(self.client.scheduler_info().get("workers", {}))
            return f"the Dask cluster at {self.scheduler} ({n} workers)"
        return f"a local Dask cluster ({self.n_workers} worker processes, 1 thread each)"

    def run(self, tasks, log=None):
        """(task, record) as runs finish. A run whose worker it killed (KilledWorker, after
        Dask's retries) is "failed"; one lost with the scheduler or the connection is
        yielded with the record None: not run, so a plain re-run does it."""
        from distributed import as_completed
        futures = {self.client.submit(execute, t.cfg, key=f"fstdyn-run-{t.key}", pure=False): t
                   for t in tasks}
        # Waited for in this thread, in short steps, with the worker check between them: a
        # Ctrl-C (or a callback's KeyboardInterrupt) then acts at once, in whichever thread
        # calls run() (pytest-xdist runs tests outside the main thread, where no SIGINT lands)
        done = as_completed(list(futures))
        watch = _WorkerWatch(self.client, log)
        try:
            while not done.is_empty():
                batch = done.next_batch(block=False)
                if not batch:
                    watch.check()
                    time.sleep(RESULT_POLL)
                for fut in batch:
                    task = futures[fut]
                    rec = self._record(fut, task)
                    if rec is None and self.lost is None:
                        self.lost = self._why_lost(fut)
                    yield task, rec
                    fut.release()
        except (OSError, TimeoutError, RuntimeError) as exc:   # the scheduler is gone
            self.lost = one_line(f"{type(exc).__name__}: {exc}")
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                try:
                    self.client.cancel(pending)
                except Exception:                 # nothing left to cancel them on
                    pass

    lost: str | None = None           # why the connection to the scheduler ended, if it did

    @staticmethod
    def _record(fut, task) -> dict | None:
        if fut.status == "finished":
            return fut.result()
        if fut.status == "error":
            exc = fut.exception()
            if type(exc).__name__ == "KilledWorker":     # the run killed its worker(s)
                return failed_record(task, exc, "".join(traceback.format_tb(fut.traceback())))
        return None                                       # cancelled or lost: not run

    @staticmethod
    def _why_lost(fut) -> str:
        if fut.status == "error":
            exc = fut.exception()
            return one_line(f"{type(exc).__name__}: {exc}")
        return f"a run came back {fut.status}"


class _WorkerWatch:
    """Says so, every NO_WORKERS_WAIT seconds, while the cluster has no live worker; asks the
    scheduler at most every WORKER_POLL seconds."""

    def __init__(self, client, log):
        self.client, self.log = client, log
        self.asked = time.monotonic()
        self.since: float | None = None
        self.gone = False

    def check(self) -> None:
        now = time.monotonic()
        if self.gone or now - self.asked < WORKER_POLL:
            return
        self.asked = now
        try:
            n = len(self.client.nthreads())
        except Exception:                         # the scheduler itself is gone
            self.gone = True
            return
        if n:
            self.since = None
        elif self.since is None:
            self.since = now
        elif now - self.since >= NO_WORKERS_WAIT:
            if self.log:
                self.log(f"study: no live Dask workers for {NO_WORKERS_WAIT:.0f} s; the runs "
                         "wait for workers (start some for the scheduler, or press Ctrl-C: "
                         "finished runs are kept)")
            self.since = now


def backend_for(serial: bool = False, scheduler: str | None = None, workers: int = 2):
    return SerialBackend() if serial else DaskBackend(scheduler, workers)


@dataclass
class Outcome:
    """What a study has on disk after a call of :func:`run_study`."""
    records: dict                     # run key -> record (finished runs only)
    executed: int = 0                 # runs simulated by this call
    reused: int = 0                   # runs found on disk
    remaining: int = 0                # runs neither on disk nor simulated (max_runs, interrupt)
    interrupted: bool = False
    lost: str | None = None           # why the scheduler was lost, if it was (runs not run)

    @property
    def failed(self) -> int:
        return sum(1 for r in self.records.values() if r["status"] != "ok")


def _duration(s: float) -> str:
    if not np.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def unique_tasks(tasks) -> list[RunTask]:
    out: dict[str, RunTask] = {}
    for t in tasks:
        out.setdefault(t.key, t)
    return list(out.values())


def earlier_record(others: Path, folder: Path, task: RunTask) -> dict | None:
    """A finished (ok) record of `task` in a study folder under `others` other than `folder`
    (out/<name>/<other key>/runs/), or None. A run's key covers everything that defines it
    (configuration and seed), so an ensemble asked for more seeds, or a sweep for more points,
    reuses the runs it shares with the earlier one instead of simulating them again."""
    try:
        others = sorted(d for d in others.iterdir()
                        if d.is_dir() and not d.is_symlink() and d != folder)
    except OSError:                                   # no earlier study of this name
        return None
    for d in others:
        rec = read_record(d / "runs" / task.filename, task.key)
        if rec is not None and rec["status"] == "ok":
            return rec
    return None


def run_study(tasks, folder: Path, backend, *, max_runs: int | None = None,
              retry_failed: bool = False, others: Path | None = None,
              log=log_stderr) -> Outcome:
    """Run the tasks not yet on disk under folder/runs/ (each record written as it finishes;
    with `others`, the folder of the other studies of this name, a run finished in one of them
    is copied in: earlier_record) and return every record of the tasks. Failed runs on disk are kept (a snap-through design
    fails again) unless `retry_failed`. `max_runs` caps the runs simulated by this call.
    A KeyboardInterrupt stops the study; what finished is on disk (Outcome.interrupted)."""
    log = log or (lambda m: None)
    runs = Path(folder) / "runs"
    for where in (runs, Path(folder)):            # what a killed study left half written
        atomic.clean_stale_temporaries(where)
    tasks = unique_tasks(tasks)
    records, pending, copied = {}, [], 0
    for t in tasks:
        rec = read_record(runs / t.filename, t.key)
        if rec is None and others is not None and \
                (rec := earlier_record(Path(others), Path(folder), t)) is not None:
            write_record(runs / t.filename, rec)      # this study's folder stays whole alone
            copied += 1
        if rec is not None and (rec["status"] == "ok" or not retry_failed):
            records[t.key] = rec
        else:
            pending.append(t)
    if copied:
        log(f"study: {copied} runs taken from other studies of the same name in "
            f"{others}/ (same run keys)")
    out = Outcome(records=records, reused=len(records))
    todo = pending if max_runs is None else pending[:max(0, int(max_runs))]
    out.remaining = len(pending)
    if not todo:
        log(f"study: all {len(records)} of {len(tasks)} runs on disk in {runs}"
            if not pending else f"study: {len(pending)} runs left, none started (--max-runs 0)")
        return out
    prepare_models({t.key: t.cfg.spec for t in todo}.values(), log)
    with backend as be:
        log(f"study: {len(tasks)} runs, {len(records)} on disk, {len(todo)} to simulate on "
            f"{be.describe()}; results in {runs}/")
        t0 = time.perf_counter()
        finished = be.run(todo, log)
        try:
            for task, rec in finished:
                if rec is None:                   # lost with the scheduler: not run
                    continue
                write_record(runs / task.filename, rec)
                records[task.key] = rec
                out.executed += 1
                out.remaining -= 1
                el = time.perf_counter() - t0
                left = len(todo) - out.executed
                msg = (f"  {len(records)}/{len(tasks)} done, {out.failed} failed, "
                       f"{out.remaining} remaining; {out.executed / el * 60:.1f} runs/min, "
                       f"ETA {_duration(el / out.executed * left)}")
                if rec["status"] != "ok":
                    msg += f"  [{task.cfg.case} seed {task.cfg.seed} FAILED: {rec['error']}]"
                log(msg)
        except KeyboardInterrupt:
            out.interrupted = True
        finally:
            finished.close()                      # cancels what is still queued
        out.lost = getattr(be, "lost", None)
    return out
