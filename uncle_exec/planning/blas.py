"""Single-threaded BLAS for the planner's small matrix products.

The planner's numpy work is many small products ((K, 3) @ (3, M) and the like). OpenBLAS splits those
over all cores; on a machine whose cores are busy with other work, the threads' hand-offs cost far more
than the product (measured here: a (6800, 3) @ (3, 48) product 0.3 ms single-threaded, 7 ms with two
threads on two busy cores). :func:`single_threaded_blas` limits the *calling thread's* OpenBLAS to one
thread for the duration of a planning call and restores the previous setting afterwards; the numbers
computed are the same either way. Without an OpenBLAS that offers ``openblas_set_num_threads_local``
it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import logging
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable)


@functools.cache
def _setter() -> Callable[[int], int] | None:
    """``openblas_set_num_threads_local`` of the OpenBLAS numpy links against, or None."""
    import numpy as np

    base = os.path.dirname(os.path.dirname(np.__file__))
    for path in sorted(glob.glob(os.path.join(base, "numpy.libs", "*openblas*")) +
                       glob.glob(os.path.join(os.path.dirname(np.__file__), ".libs", "*openblas*"))):
        try:
            lib = ctypes.CDLL(path)
            fn = lib.openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
        return fn
    log.debug("no OpenBLAS with a thread-local thread count found; BLAS threads left as they are")
    return None


_DEPTH = threading.local()


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the body with the calling thread's OpenBLAS limited to one thread (re-entrant).

    On leaving the outermost block the thread goes back to OpenBLAS's process-wide thread count (a
    thread-local count of 0); the value the setter returns is not a reliable "previous" setting."""
    fn = _setter()
    if fn is None:
        yield
        return
    depth = getattr(_DEPTH, "n", 0)
    if depth == 0:
        fn(1)
    _DEPTH.n = depth + 1
    try:
        yield
    finally:
        _DEPTH.n = depth
        if depth == 0:
            fn(0)


def blas_single_threaded(func: F) -> F:
    """Decorator form of :func:`single_threaded_blas`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with single_threaded_blas():
            return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
