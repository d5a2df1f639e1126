"""One BLAS thread for fstdyn's numerics, whoever starts them.

The dense linear algebra here is small (the static Newton solves, the integrators' matrices on a
few hundred states): a multithreaded OpenBLAS on a shared 2-core machine made those solves up
to 10x slower, and one thread everywhere makes a serial run and a study worker give the same
bits. threadpoolctl sets the limit at run time, so it holds even when NumPy was imported (and
its BLAS started) before fstdyn.
"""
from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits


def one_blas_thread():
    """A context manager limiting every loaded BLAS library to one thread, restored on exit.

    >>> from fstdyn.runtime.core.threads import one_blas_thread
    >>> with one_blas_thread():
    ...     pass                                   # NumPy's BLAS runs single-threaded here
    """
    return threadpool_limits(limits=1, user_api="blas")


def single_blas_thread(func):
    """Decorator: `func` runs under :func:`one_blas_thread` (the entry points of simulations and
    optimisations, so that a script calling the API gets the same numerics as the CLI).

    >>> @single_blas_thread
    ... def solve():
    ...     pass
    """
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with one_blas_thread():
            return func(*args, **kwargs)
    return wrapper
