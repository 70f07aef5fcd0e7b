"""A typed wrapper around numba's ``njit`` with on-disk caching.

The plant's hot path is scalar code compiled by numba: per-step numpy overhead alone is two orders
of magnitude too slow for the closed loop (bench/bench_core.py measures both). numba itself is
loaded at a process's first kernel call (:class:`Kernel`), not with the package. Set
``ROBOSALMON_NO_JIT=1`` to run the same functions as plain Python (slow, for debugging).
"""

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from typing import Any, TypeVar, cast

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

    def _njit() -> Callable[[Callable[..., object]], Any]:
        """numba's ``njit`` as the kernels use it, numba loaded at the first call."""
        # numba imports coverage, where it is installed, to report compiled lines to a
        # coverage run in progress: 0.1 s of every node's and command's start. No run is in
        # progress unless coverage was imported already
        with _hidden('coverage'):
            import numba
        # numba's CPU target, at a process's first kernel call, imports numba.np.arraymath,
        # which looks for a BLAS by importing scipy.linalg (0.2-0.3 s of every node's start).
        # No kernel here calls a BLAS: arraymath is imported now with scipy.linalg hidden, so
        # it finds none (a kernel that called np.dot would then fail to compile, saying scipy
        # is needed)
        with _hidden('scipy.linalg'):
            import numba.np.arraymath
        return cast(Callable[[Callable[..., object]], Any],
                    numba.njit(cache=True, fastmath=False, error_model='numpy'))

    class Kernel:
        """A function that numba compiles (or loads from its cache) when it is first called,
        or when a kernel that calls it is compiled: numba is not loaded by a process that
        calls no kernel (a command that refuses its input, the graph tools: 0.25 s each)."""

        def __init__(self, func: Callable[..., object]) -> None:
            self.__wrapped__ = func
            self.__name__ = func.__name__
            self.__qualname__ = func.__qualname__
            self.__module__ = func.__module__
            self.__doc__ = func.__doc__
            self._dispatcher: Any = None

        @property
        def dispatcher(self) -> Any:
            """numba's dispatcher of the function (made at the first use)."""
            if self._dispatcher is None:
                self._dispatcher = _njit()(self.__wrapped__)
            return self._dispatcher

        @property
        def _numba_type_(self) -> Any:
            # what numba's typeof reads: a kernel that calls this one compiles against the
            # dispatcher, as if it were the global
            return self.dispatcher._numba_type_

        def __call__(self, *args: object, **kwargs: object) -> object:
            return self.dispatcher(*args, **kwargs)

        def __reduce__(self) -> tuple[Callable[[str, str], object], tuple[str, str]]:
            return (_by_name, (self.__module__, self.__qualname__))

        def __repr__(self) -> str:
            return f'<kernel {self.__module__}.{self.__qualname__}>'

    def _by_name(module: str, qualname: str) -> object:
        """The kernel ``module.qualname`` (how a pickled kernel loads: by its name)."""
        import importlib

        return getattr(importlib.import_module(module), qualname)

    def jit(func: F) -> F:
        """Compile ``func`` in nopython mode at its first use, caching the machine code next to
        the source."""
        return cast(F, Kernel(func))
