"""How ``core`` compiles its kernels: numba's ``njit`` with the on-disk cache and IEEE-exact arithmetic.

Every kernel of ``core.kernels`` is a plain Python function under one of these decorators, so
``NUMBA_DISABLE_JIT=1`` runs the very same source in the interpreter (slowly, for debugging). ``fastmath``
stays off: results must be reproducible to the last bit across runs, thread counts and batch splits.
``cache=True`` keeps the machine code on disk; a fresh clone compiles once (tens of seconds), later processes
load it. numba checks only the source file of the function it loads, not those of the kernels it calls, so
the cache lives in ``core/kernels/__pycache__/numba-<digest>/``, keyed by a digest of every kernel source
and of the modules whose constants the kernels bake in: any change to any of them compiles afresh instead
of loading a stale kernel. ``NUMBA_CACHE_DIR``, when set, is used as it is.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Generic, TypeVar, cast

import numba
from numba.core import config as numba_config

F = TypeVar("F", bound=Callable[..., Any])

_KERNELS = Path(__file__).resolve().parent
#: Modules outside ``core/kernels`` whose values the kernels compile in (bands, windows, field order).
_BAKED_IN = ("metrics.py", "params.py")


def kernel_cache_dir() -> Path:
    """Where the compiled kernels of this source tree are cached (see the module docstring)."""
    digest = hashlib.sha256()
    for path in [*sorted(_KERNELS.glob("*.py")), *(_KERNELS.parent / name for name in _BAKED_IN)]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return _KERNELS / "__pycache__" / f"numba-{digest.hexdigest()[:16]}"


if not os.environ.get("NUMBA_CACHE_DIR"):
    setattr(numba_config, "CACHE_DIR", str(kernel_cache_dir()))  # noqa: B010 - not in numba's stubs

#: ``range`` that the batch kernel spreads over the cores (plain ``range`` when the JIT is disabled).
prange = numba.prange


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached, no fastmath); the type of ``fn`` is kept for pyright."""
    return cast(F, numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")(fn))


def inline_kernel(fn: F) -> F:
    """Like ``kernel``, inlined into its callers by numba (``inline="always"``): for the small functions of
    the per-tick path, whose calls would otherwise pass tuples through memory and count array references."""
    return cast(
        F, numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", inline="always")(fn)
    )


def tick_kernel(fn: F) -> F:
    """Like ``kernel``, compiled without numba's reference counting (``_nrt=False``): for the functions of
    the per-tick path that take arrays but neither allocate nor return one. numba counts a reference to each
    array argument on entry and drops it on every return, two atomic operations per argument and call that
    its pruning cannot remove across the callee's branches: 38 a tick, a third of a station tick's time,
    before these (``perf``). A function compiled so that tried to allocate would not compile; the compiler
    inlines these calls as it sees fit."""
    options: dict[str, Any] = {"_nrt": False}  # numba's own option, not in its stubs
    return cast(F, numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy", **options)(fn))


def parallel_kernel(fn: F) -> F:
    """Like ``kernel``, with ``prange`` loops run on numba's thread pool (only the batch loop uses it)."""
    return cast(F, numba.njit(cache=True, fastmath=False, nogil=True, parallel=True, error_model="numpy")(fn))


def jit_enabled() -> bool:
    """False when ``NUMBA_DISABLE_JIT=1`` (kernels are then plain Python functions)."""
    return not getattr(numba_config, "DISABLE_JIT", False)


@contextlib.contextmanager
def thread_count(threads: int | None) -> Iterator[None]:
    """Run the ``prange`` loops inside with ``threads`` threads (capped at numba's pool; None: all)."""
    if threads is None:
        yield
        return
    if threads < 1:
        raise ValueError(f"threads must be at least 1, got {threads}")
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, int(getattr(numba_config, "NUMBA_NUM_THREADS", 1))))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


class FastCall(Generic[F]):
    """A kernel called from Python at control rate, through its compiled entry point.

    numba's dispatcher resolves the argument types on every call (about 1 us for a law's forty floats); the
    entry point of the compiled overload skips that and only converts the arguments. The overload is the one
    for the types of ``example`` (given once, with the argument types the wrapper always passes), compiled
    or loaded from the cache on the first call. With the JIT disabled this is the plain function.
    """

    __slots__ = ("_call", "_example", "_fn")

    def __init__(self, fn: F, *example: Any) -> None:
        self._fn = fn
        self._example = example
        self._call: Callable[..., Any] | None = None

    def _resolve(self) -> Callable[..., Any]:
        fn = self._fn
        overloads = getattr(fn, "overloads", None)
        if overloads is None:  # NUMBA_DISABLE_JIT
            return fn
        fn(*self._example)
        key = tuple(numba.typeof(a) for a in self._example)
        compiled = overloads.get(key)
        return fn if compiled is None else compiled.entry_point

    def __call__(self, *args: Any) -> Any:
        call = self._call
        if call is None:
            call = self._call = self._resolve()
        return call(*args)

    @property
    def __wrapped__(self) -> F:
        return self._fn
