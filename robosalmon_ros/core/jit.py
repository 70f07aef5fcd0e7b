"""A typed wrapper around numba's ``njit`` with on-disk caching.

The plant's hot path is scalar code compiled by numba: per-step numpy overhead alone is two orders
of magnitude too slow for the closed loop (bench/bench_core.py measures both). Set
``ROBOSALMON_NO_JIT=1`` to run the same functions as plain Python (slow, for debugging).
"""

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from typing import TypeVar, cast

F = TypeVar('F', bound=Callable[..., object])

_DISABLED = os.environ.get('ROBOSALMON_NO_JIT', '') not in ('', '0')

if _DISABLED:

    def jit(func: F) -> F:
        """Return ``func`` unchanged (JIT disabled by ROBOSALMON_NO_JIT)."""
        return func

else:
    @contextlib.contextmanager
    def _hidden(module: str) -> Iterator[None]:
        """``module`` cannot be imported inside the block, unless it is imported already; it
        stays importable after it."""
        hide = module not in sys.modules
        if hide:
            sys.modules[module] = None  # type: ignore[assignment]
        try:
            yield
        finally:
            if hide:
                sys.modules.pop(module, None)

    # numba imports coverage, where it is installed, to report compiled lines to a coverage
    # run in progress: 0.1 s of every node's and command's start. No run is in progress unless
    # coverage was imported already
    with _hidden('coverage'):
        import numba
    # numba's CPU target, at a process's first kernel call, imports numba.np.arraymath, which
    # looks for a BLAS by importing scipy.linalg (0.2-0.3 s of every node's start). No kernel
    # here calls a BLAS: arraymath is imported now with scipy.linalg hidden, so it finds none
    # (a kernel that called np.dot would then fail to compile, saying scipy is needed)
    with _hidden('scipy.linalg'):
        import numba.np.arraymath

    def jit(func: F) -> F:
        """Compile ``func`` in nopython mode, caching the machine code next to the source."""
        return cast(F, numba.njit(cache=True, fastmath=False, error_model='numpy')(func))

