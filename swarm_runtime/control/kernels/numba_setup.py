"""numba's BLAS check answered without importing scipy.linalg (0.1-0.35 s of an agent's start-up).

When numba loads its first kernel in a process it imports its implementation registries, among them
``numba.np.arraymath``, whose import asks once whether a BLAS is there for ``np.dot`` and its kin
(``_HAVE_BLAS = _check_blas()``, i.e. ``numba.np.linalg.ensure_blas()``: ``import scipy.linalg.cython_blas``
and a check that scipy's Fortran integers are numba's width). Importing it imports all of ``scipy.linalg``,
which nothing else in an agent needs (before numba the agent never imported it). No kernel here calls BLAS
(no ``np.dot``, ``@`` or ``np.linalg``; tests/test_kernels.py), and the answer only decides how numba
*compiles* ``np.dot``-like calls, never anything loaded from the cache.

:func:`deferred_blas_check` answers that one question the same way without the import: scipy's
``cython_blas`` extension module is a file in scipy's ``linalg`` directory, and numba's integer-width check
(``_check_lapack_int_width``, which reads ``scipy.__config__``) runs as it would. While it is active, and only
for ``arraymath``'s check (``numba.np.linalg`` is imported just before ``arraymath`` in numba's registry
loading; when it is not, nothing is changed), ``ensure_blas`` is this file check; afterwards numba's own
``ensure_blas`` is back in both modules, so a kernel that does use BLAS still imports scipy.linalg when it
compiles.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def scipy_has_cython_blas() -> bool:
    """Whether scipy's ``scipy.linalg.cython_blas`` extension module is installed (a file beside
    ``scipy/linalg/__init__.py``), found without importing ``scipy.linalg``."""
    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        return False
    return any(
        (Path(loc) / "linalg" / f"cython_blas{suffix}").is_file()
        for loc in spec.submodule_search_locations
        for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def _ensure_blas_by_file(linalg: Any) -> Any:
    def ensure_blas() -> None:
        if not scipy_has_cython_blas():
            raise ImportError("scipy 0.16+ is required for linear algebra")
        check = getattr(linalg, "_check_lapack_int_width", None)
        if check is not None:
            check()

    return ensure_blas


class _BeforeArraymath(importlib.abc.MetaPathFinder):
    """Swaps ``numba.np.linalg.ensure_blas`` for the file check when ``numba.np.arraymath`` is about to be
    imported (and finds nothing itself: the import goes on as usual)."""

    def __init__(self) -> None:
        self.original: Any = None

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> None:
        if name == "numba.np.arraymath" and self.original is None:
            linalg = sys.modules.get("numba.np.linalg")
            if linalg is not None and callable(getattr(linalg, "ensure_blas", None)):
                self.original = linalg.ensure_blas
                linalg.ensure_blas = _ensure_blas_by_file(linalg)
        return None


@contextlib.contextmanager
def deferred_blas_check() -> Iterator[None]:
    """While active, numba's registry loading (the first kernel of a process) answers ``arraymath``'s BLAS
    check by :func:`scipy_has_cython_blas` instead of importing scipy.linalg. A no-op once numba's
    ``arraymath`` was imported."""
    if "numba.np.arraymath" in sys.modules:
        yield
        return
    finder = _BeforeArraymath()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)
        if finder.original is not None:
            for module in ("numba.np.linalg", "numba.np.arraymath"):
                mod = sys.modules.get(module)
                if mod is not None and getattr(mod, "ensure_blas", None) is not finder.original:
                    mod.ensure_blas = finder.original
