"""Independent pieces of work side by side in forked processes, one per usable core.

`compare` simulates its cases this way (they share the model the parent loaded) and draws its
figures this way (Matplotlib draws on one core: seven figures one after the other were most of
a comparison's time after the runs). The dynamic design's full-model check runs its reference
cases in the background (:class:`Background`) while the optimisation uses the other core.
"""
from __future__ import annotations

import multiprocessing
import os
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
    forked processes while the caller goes on; :meth:`results` waits for them. Without fork,
    :meth:`results` runs them then, one after the other. fn must be a module-level function,
    its arguments and result picklable, and it must not start processes of its own (the
    workers are daemons: they end with the caller). Use it as a context manager: leaving the
    block early (an error, Ctrl-C) stops the workers.

    >>> with Background([(pow, (2, 10), {})]) as bg:
    ...     bg.results()
    [1024]
    """

    def __init__(self, jobs: Sequence[Job], workers: int = 1):
        self.jobs = list(jobs)
        self._pool = self._pending = None
        if self.jobs and can_fork():
            n = max(1, min(len(self.jobs), workers))
            self._pool = multiprocessing.get_context("fork").Pool(n)
            self._pending = [self._pool.apply_async(fn, a, k) for fn, a, k in self.jobs]

    def results(self) -> list:
        """The jobs' results, in order (waiting for those still running); an exception in a
        job is raised here."""
        if self._pool is None:
            return [fn(*a, **k) for fn, a, k in self.jobs]
        out = [r.get() for r in self._pending]
        self._pool.close()
        self._pool.join()
        self._pool = None
        self.jobs = []
        return out

    def stop(self) -> None:
        """Stop the jobs that have not finished."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> "Background":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
