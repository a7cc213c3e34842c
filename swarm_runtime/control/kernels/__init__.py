"""Compiled kernels of the controller (numba, nopython, cached on disk).

Every kernel here is the scalar Python it replaces, compiled as written: no ``fastmath`` (so LLVM keeps
every IEEE operation in the order of the source and never contracts ``a * b + c`` into an FMA), and the
transcendental functions are the C library's (``math.sin`` / ``cos`` / ``atan2`` / ``sqrt`` / ``exp``
compile to calls of the same libm that CPython and numpy call on this platform). The evidence, the
costs (install size, import and start-up) and where the cache lives: ``docs/explanation/compiled-kernels.md``.

``njit`` is numba's ``njit(cache=True, nogil=True)`` when numba imports, else the identity: the kernels
then run as plain Python (the same arithmetic, slowly), so nothing but speed depends on numba.
``SWARM_NO_JIT=1`` in the environment forces the plain-Python path (for a profile of the Python code,
or a check that both give the same bits).

:func:`swarm_runtime.control.kernels.warm.warm_up` loads every kernel from the cache, or compiles them once
under the file lock of :func:`compile_lock`: the first run of a fresh clone starts a dozen processes at once,
and without the lock each would compile the same kernels (a quarter of a minute of CPU each) side by side.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

#: True when the kernels are compiled (numba imported and ``SWARM_NO_JIT`` unset).
COMPILED = False
if os.environ.get("SWARM_NO_JIT", "") in ("", "0"):
    try:
        import numba as _numba
    except ImportError:  # pragma: no cover - numba is a dependency; the fallback keeps the arithmetic
        _numba = None
    else:
        COMPILED = True
else:
    _numba = None


def njit(func: F) -> F:
    """Compile ``func`` in nopython mode with an on-disk cache (or return it as it is without numba)."""
    if _numba is None:
        return func
    return _numba.njit(cache=True, nogil=True)(func)


def cache_dir() -> Path:
    """Where numba keeps the compiled kernels: ``NUMBA_CACHE_DIR`` when set, else this package's
    ``__pycache__`` when writable (numba's in-tree cache), else numba's user-wide cache directory."""
    if _numba is not None and _numba.config.CACHE_DIR:
        return Path(_numba.config.CACHE_DIR)
    here = Path(__file__).resolve().parent / "__pycache__"
    with contextlib.suppress(OSError):
        here.mkdir(exist_ok=True)
    if os.access(here, os.W_OK):
        return here
    try:
        from numba.misc.appdirs import AppDirs

        return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    except Exception:  # pragma: no cover - only where the lock file goes
        return Path(tempfile.gettempdir())


@contextlib.contextmanager
def compile_lock() -> Iterator[None]:
    """An exclusive lock (``flock``) on a file beside the cache, held while the kernels load or compile:
    the first process compiles and writes the cache, the others wait and then load it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no lock, each process may compile
        yield
        return
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        fh = open(path / "swarm-kernels.lock", "a+b")  # noqa: SIM115 - held across the yield
    except OSError:  # pragma: no cover - nowhere to lock: compile unlocked
        yield
        return
    try:
        fcntl.flock(fh, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()
