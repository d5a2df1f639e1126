"""Work side by side in forked processes (runtime/core/processes.py)."""
from __future__ import annotations

import os
import time

import pytest

from fstdyn.runtime.core import processes


def _pid_and_square(x):
    return os.getpid(), x * x


def _fail(x):
    raise ValueError(f"bad {x}")


def test_forked_map_keeps_the_order_and_uses_other_processes():
    jobs = [(_pid_and_square, (i,), {}) for i in range(6)]
    out = processes.forked_map(jobs, workers=2)
    assert [sq for _, sq in out] == [i * i for i in range(6)]
    if processes.can_fork():
        assert os.getpid() not in {pid for pid, _ in out}
    serial = processes.forked_map(jobs, workers=1)
    assert {pid for pid, _ in serial} == {os.getpid()}


def test_forked_map_raises_a_jobs_exception():
    with pytest.raises(ValueError, match="bad 3"):
        processes.forked_map([(_pid_and_square, (1,), {}), (_fail, (3,), {})], workers=2)


def _sleep(seconds):
    time.sleep(seconds)
    return seconds


def test_background_jobs_run_beside_the_caller_and_keep_their_order():
    with processes.Background([(_pid_and_square, (i,), {}) for i in range(3)], workers=1) as bg:
        here = _pid_and_square(5)                       # the caller goes on meanwhile
        out = bg.results()
    assert [sq for _, sq in out] == [0, 1, 4] and here[1] == 25
    if processes.can_fork():
        assert {pid for pid, _ in out} != {os.getpid()} and len({pid for pid, _ in out}) == 1


def test_background_raises_a_jobs_exception_and_stops_on_leaving_early():
    with pytest.raises(ValueError, match="bad 3"):
        with processes.Background([(_fail, (3,), {})]) as bg:
            bg.results()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with processes.Background([(_sleep, (30,), {})]):
            raise KeyboardInterrupt                      # e.g. Ctrl-C during the optimisation
    assert time.perf_counter() - t0 < 10                 # the worker did not sleep its 30 s


def _exit_hard(code):
    os._exit(code)


def _sigint_handler():
    import signal
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN


@pytest.mark.skipif(not processes.can_fork(), reason="needs fork")
def test_background_reports_a_dead_worker_and_its_workers_ignore_ctrl_c():
    """A worker that dies before its results is an error, not a wait for ever; the workers
    leave Ctrl-C to the caller (it reaches the whole process group)."""
    with pytest.raises(RuntimeError, match="exit code 3"):
        with processes.Background([(_exit_hard, (3,), {})]) as bg:
            bg.results()
    with processes.Background([(_sigint_handler, (), {}), (_pid_and_square, (2,), {})],
                              workers=2) as bg:
        ignored, (pid, sq) = bg.results()
    assert ignored and sq == 4 and pid != os.getpid()
