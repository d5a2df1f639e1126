"""One BLAS thread inside every simulation and dynamic optimisation, whatever the caller set."""
from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from fstdyn.runtime.core.threads import one_blas_thread, single_blas_thread


def _blas_threads() -> list[int]:
    np.ones(2) @ np.ones(2)                          # BLAS loaded
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_the_limit_holds_inside_and_is_restored_after():
    with threadpool_limits(limits=2, user_api="blas"):
        outside = _blas_threads()
        with one_blas_thread():
            assert _blas_threads() == [1] * len(outside)
        assert _blas_threads() == outside

        @single_blas_thread
        def inside():
            return _blas_threads()
        assert inside() == [1] * len(outside) and _blas_threads() == outside


def test_the_entry_points_are_limited():
    from fstdyn.runtime.case.run import run_case
    from fstdyn.runtime.optimize.dynamic import solve_dynamic
    for f in (run_case, solve_dynamic):
        assert getattr(f, "__wrapped__", None) is not None, f.__name__
