"""The C library's ``pow`` inside a kernel, for the ``x ** 0.5`` of the Python the kernels replace.

CPython computes ``x ** y`` of two floats with libm's ``pow``. numba compiles both ``x ** y`` and
``math.pow`` to LLVM's ``llvm.pow`` intrinsic, and LLVM rewrites ``pow(x, 0.5)`` as ``sqrt(x)`` (with the
fix-ups for ``-0`` and ``-inf``) even without fast-math, since ``llvm.pow`` is known not to touch ``errno``.
``sqrt`` is correctly rounded; glibc's ``pow(x, 0.5)`` is not always: on this machine 1,577 of 2,000,000
values of ``x * x + y * y`` (x, y uniform on [-10, 10]) differ in their last bit. So a kernel that wrote
``(x * x + y * y) ** 0.5`` would not reproduce the Python's ``||p||`` bit for bit.

:func:`libm_pow` declares the C function ``pow`` (resolved from the process, where CPython's libm is loaded,
when the kernel is loaded from numba's cache) and calls it: a library call that may set ``errno``, which LLVM
leaves alone unless it can prove the base is never infinite. ``tests/test_kernels_cbf.py`` checks it
against CPython's ``**`` on random values, bit for bit. Without numba (or with ``SWARM_NO_JIT=1``) it is
Python's ``**``.
"""

from __future__ import annotations

from swarm_runtime.control.kernels import COMPILED

__all__ = ["libm_pow"]


def _python_pow(x: float, y: float) -> float:
    """``x ** y``, CPython's (libm's ``pow``)."""
    return x**y


if COMPILED:
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def libm_pow(typingctx, x, y):  # noqa: ARG001 - numba's intrinsic signature
        """``pow(x, y)`` of the C library, called as a function (not LLVM's ``llvm.pow``)."""
        sig = types.float64(types.float64, types.float64)

        def codegen(context, builder, signature, args):  # noqa: ARG001
            double = ir.DoubleType()
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(double, [double, double]), "pow"
            )
            return builder.call(fn, args)

        return sig, codegen

else:
    libm_pow = _python_pow
