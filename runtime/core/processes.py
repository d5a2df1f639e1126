"""Independent pieces of work side by side in forked processes, one per usable core.

`compare` simulates its cases this way (they share the model the parent loaded) and draws its
figures this way (Matplotlib draws on one core: seven figures one after the other were most of
a comparison's time after the runs). The dynamic design's full-model check runs its reference
cases in the background (:class:`Background`) while the optimisation uses the other core.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Sequence

Job = tuple[Callable[..., Any], tuple, dict]


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it).

    >>> usable_cores() >= 1
    True
    """
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def can_fork() -> bool:
    """True where processes can be forked (Linux, macOS): the children inherit what the parent
    has loaded."""
    return "fork" in multiprocessing.get_all_start_methods()


def in_new_process(fn: Callable[..., Any], *args):
    """fn(*args) in a new (spawned) Python process, its result returned here: a timing or a
    large model starts from a clean process, and its memory is gone with it. fn must be a
    module-level function.

    >>> in_new_process(pow, 2, 10)
    1024
    """
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(fn, args)


def forked_map(jobs: Sequence[Job], workers: int | None = None) -> list:
    """The results of fn(*args, **kwargs) for each (fn, args, kwargs) in `jobs`, in order: in up
    to `workers` forked processes (default: usable_cores()), or one after the other when there
    is one job, one worker, or no fork. fn must be a module-level function and its arguments
    and result picklable; an exception in a job is raised here.

    >>> forked_map([(pow, (2, 10), {}), (pow, (3, 2), {})])
    [1024, 9]
    """
    n = min(len(jobs), workers or usable_cores())
    if n <= 1 or not can_fork():
        return [fn(*a, **k) for fn, a, k in jobs]
    with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("fork")) as pool:
        futures = [pool.submit(fn, *a, **k) for fn, a, k in jobs]
        return [f.result() for f in futures]


class Background:
    """fn(*args, **kwargs) of each (fn, args, kwargs) in `jobs`, started now in up to `workers`
    forked processes while the caller goes on (job i in worker i mod workers, in order);
    :meth:`results` waits for them. Without fork, :meth:`results` runs them then, one after
    the other. fn must be a module-level function, its arguments and result picklable, and it
    must not start processes of its own (the workers are daemons: they end with the caller).

    The workers ignore Ctrl-C (SIGINT goes to the whole process group): the caller decides.
    Use it as a context manager: leaving the block early (an error, Ctrl-C) stops them. A
    worker that dies before sending its results (killed, out of memory) is reported, never
    waited for.

    >>> with Background([(pow, (2, 10), {})]) as bg:
    ...     bg.results()
    [1024]
    """

    def __init__(self, jobs: Sequence[Job], workers: int = 1):
        self.jobs = list(jobs)
        self._workers: list[tuple[Any, Any, list[int]]] = []     # (process, pipe end, job indices)
        if not self.jobs or not can_fork():
            return
        ctx = multiprocessing.get_context("fork")
        n = max(1, min(len(self.jobs), workers))
        for g in range(n):
            mine = list(range(g, len(self.jobs), n))
            reader, writer = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_run_jobs, args=(writer, [(i, self.jobs[i]) for i in mine]),
                               daemon=True)
            proc.start()
            writer.close()
            self._workers.append((proc, reader, mine))

    def results(self) -> list:
        """The jobs' results, in order (waiting for those still running); an exception in a
        job is raised here, and so is a RuntimeError if a worker died before its results."""
        if not self._workers:
            return [fn(*a, **k) for fn, a, k in self.jobs]
        got: dict[int, Any] = {}
        try:
            for proc, reader, mine in self._workers:
                while not all(i in got for i in mine):
                    try:
                        i, ok, value = reader.recv()
                    except EOFError:
                        proc.join()
                        raise RuntimeError(f"a background worker ended (exit code "
                                           f"{proc.exitcode}) before the results of its jobs") from None
                    if not ok:
                        raise value
                    got[i] = value
        finally:
            self.stop()
        return [got[i] for i in range(len(self.jobs))]

    def stop(self) -> None:
        """Stop the jobs that have not finished."""
        for proc, reader, _ in self._workers:
            if proc.is_alive():
                proc.terminate()
            proc.join()
            reader.close()
        self._workers = []

    def __enter__(self) -> "Background":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _run_jobs(conn, items: list) -> None:
    """A Background worker: each (index, (fn, args, kwargs)) in turn, its (index, ok, result or
    exception) sent back."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        for i, (fn, a, k) in items:
            try:
                msg = (i, True, fn(*a, **k))
            except Exception as exc:                       # the caller raises it
                msg = (i, False, exc)
            try:
                conn.send(msg)
            except Exception as exc:                       # an unpicklable result or exception
                conn.send((i, False, RuntimeError(f"background job {i}: {exc!r}")))
    finally:
        conn.close()
