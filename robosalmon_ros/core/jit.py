"""A typed wrapper around numba's ``njit`` with on-disk caching.

The plant's hot path is scalar code compiled by numba: per-step numpy overhead alone is two orders
of magnitude too slow for the closed loop (bench/bench_core.py measures both). Set
``ROBOSALMON_NO_JIT=1`` to run the same functions as plain Python (slow, for debugging).
"""

import os
from collections.abc import Callable
from typing import TypeVar, cast

F = TypeVar('F', bound=Callable[..., object])

_DISABLED = os.environ.get('ROBOSALMON_NO_JIT', '') not in ('', '0')

if _DISABLED:

    def jit(func: F) -> F:
        """Return ``func`` unchanged (JIT disabled by ROBOSALMON_NO_JIT)."""
        return func

else:
    import numba

    def jit(func: F) -> F:
        """Compile ``func`` in nopython mode, caching the machine code next to the source."""
        return cast(F, numba.njit(cache=True, fastmath=False, error_model='numpy')(func))

