"""Read and set the thread count of the OpenBLAS libraries loaded in this process.

What ``threadpoolctl`` does, reduced to OpenBLAS on Linux (the BLAS that the NumPy and SciPy
wheels bundle), so that the benchmark and the sweep's workers need no extra dependency.  A
sweep worker sets one thread (its process imports numpy before its initializer runs, so the
environment variables come too late).  Why the benchmark sets it:
on a shared two-core machine a multi-threaded BLAS call waits for its second thread whenever the
other core is busy, and ``numpy.linalg.pinv`` of the straightforward implementation's 6075 x 12
Jacobian was measured at 1 ms and at 110 ms in the same minute.  With one thread the numbers are
stable (and not slower: the controller's products are small, and that ``pinv`` took 1.0 ms with
one thread against 1.5 ms with two on an idle machine).
"""

from __future__ import annotations

import ctypes

__all__ = ["blas_threads", "set_blas_threads"]

_GET = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)
_SET = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def _libraries() -> list[tuple[str, ctypes.CDLL]]:
    """(path, handle) of every loaded shared library whose file name mentions openblas."""
    paths = set()
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 6 and "openblas" in parts[-1].rsplit("/", 1)[-1].lower():
                    paths.add(parts[-1])
    except OSError:  # no /proc: not Linux
        return []
    out = []
    for path in sorted(paths):
        try:
            out.append((path, ctypes.CDLL(path)))
        except OSError:
            pass
    return out


def _function(lib: ctypes.CDLL, names: tuple[str, ...]):  # type: ignore[no-untyped-def]
    for name in names:
        fn = getattr(lib, name, None)
        if fn is not None:
            return fn
    return None


def blas_threads() -> dict[str, int]:
    """Thread count of each loaded OpenBLAS, by library file name (empty if none is found)."""
    out = {}
    for path, lib in _libraries():
        get = _function(lib, _GET)
        if get is not None:
            get.restype = ctypes.c_int
            out[path.rsplit("/", 1)[-1]] = int(get())
    return out


def set_blas_threads(n: int | dict[str, int]) -> dict[str, int]:
    """Set every loaded OpenBLAS to ``n`` threads and return the counts afterwards.

    ``n`` is a count, or a dict by library file name as :func:`blas_threads` returns them.
    """
    for path, lib in _libraries():
        count = n.get(path.rsplit("/", 1)[-1]) if isinstance(n, dict) else n
        set_ = _function(lib, _SET)
        if set_ is not None and count is not None:
            set_.argtypes = [ctypes.c_int]
            set_(int(count))
    return blas_threads()
