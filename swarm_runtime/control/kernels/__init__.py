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
"""

from __future__ import annotations

import os
from collections.abc import Callable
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
