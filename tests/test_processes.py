"""Work side by side in forked processes (runtime/core/processes.py)."""
from __future__ import annotations

import os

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
