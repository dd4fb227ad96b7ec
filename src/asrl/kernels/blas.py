"""numpy's own BLAS, callable from compiled kernels: ``sgemm``, ``sgemv`` and ``sdot`` by address.

A numpy kernel that runs many small matrix products (the critic's minibatch Adam steps: ~20
calls on 128 x 64 arrays, each ~80 us of arithmetic) pays numpy's per-call cost on each, several
microseconds. Inside one compiled loop the same products cost only their arithmetic, if the
loop can call BLAS. numba's ``np.dot`` can, but it imports ``scipy.linalg`` to find BLAS
(~0.4 s of a process's start-up, which ``asrl.jit`` avoids), and a kernel that calls a ctypes
function cannot be cached. So this module finds the BLAS library that numpy itself links (the
OpenBLAS a numpy wheel bundles, ``numpy.libs/libscipy_openblas64_*``), takes the addresses of its
CBLAS entry points, and gives ``numba`` intrinsics that call an address passed as an argument:
the compiled kernel is cached as any other, and calls the very routine numpy's ``matmul`` calls,
with the same arguments, so its products are numpy's to the bit
(``tests/test_compiled_critic.py``).

``find()`` returns ``None`` where numpy links another BLAS (MKL, Accelerate, a system library
under other symbol names); the numpy path then runs instead, the same arithmetic.
"""

from __future__ import annotations

import ctypes
import glob
import os
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from llvmlite import ir

from asrl.jit import load_numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)

from numba.core import types  # noqa: E402  (after load_numba)
from numba.extending import intrinsic  # noqa: E402

ROW_MAJOR, NO_TRANS, TRANS = 101, 111, 112
"""CBLAS's enums for the order and the transposition arguments."""

_SYMBOLS = {  # a bundled OpenBLAS's names (64-bit integers) for each routine
    "sgemm": "scipy_cblas_sgemm64_",
    "sgemv": "scipy_cblas_sgemv64_",
    "sdot": "scipy_cblas_sdot64_",
}


@dataclass(frozen=True)
class Blas:
    """The addresses of numpy's ``cblas_sgemm``, ``cblas_sgemv`` and ``cblas_sdot`` (64-bit
    integer arguments), to pass to the compiled kernels."""

    sgemm: int
    sgemv: int
    sdot: int
    path: str


def _candidates() -> list[str]:
    root = os.path.dirname(np.__file__)
    found: list[str] = []
    for pattern in ("numpy.libs/libscipy_openblas64_*", ".dylibs/libscipy_openblas64_*"):
        found += sorted(glob.glob(os.path.join(root, os.pardir, pattern)))
        found += sorted(glob.glob(os.path.join(root, pattern)))
    return found


@cache
def find() -> Blas | None:
    """numpy's bundled OpenBLAS (already loaded by numpy, so the same library and threads), or
    ``None`` where there is none to find."""
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
            addr = {k: ctypes.cast(getattr(lib, s), ctypes.c_void_p).value for k, s in
                    _SYMBOLS.items()}  # fmt: skip
        except (OSError, AttributeError):
            continue
        if all(addr.values()):
            return Blas(path=path, **addr)  # type: ignore[arg-type]
    return None


_I32, _I64, _F32 = ir.IntType(32), ir.IntType(64), ir.FloatType()
_N, _A = types.intp, types.uintp  # a size or flag, an address
_PTR = ir.IntType(8).as_pointer()


def _ptr(builder: ir.IRBuilder, value: ir.Value) -> ir.Value:
    return builder.inttoptr(value, _PTR)


def _sgemm(typingctx, fn, ta, tb, m, n, k, a, lda, b, ldb, c, ldc):  # type: ignore[no-untyped-def]
    """``C <- op(A) op(B)`` (row-major, alpha 1, beta 0) through the routine at address ``fn``;
    ``a``, ``b``, ``c`` the arrays' data addresses (``x.ctypes.data``)."""
    sig = types.void(_N, _N, _N, _N, _N, _N, _A, _N, _A, _N, _A, _N)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fn_, ta_, tb_, m_, n_, k_, a_, lda_, b_, ldb_, c_, ldc_ = args
        fnty = ir.FunctionType(ir.VoidType(), [_I32, _I32, _I32, _I64, _I64, _I64, _F32, _PTR,
                                                _I64, _PTR, _I64, _F32, _PTR, _I64])  # fmt: skip
        f = builder.inttoptr(fn_, fnty.as_pointer())
        builder.call(f, [ir.Constant(_I32, ROW_MAJOR), builder.trunc(ta_, _I32),
                         builder.trunc(tb_, _I32), m_, n_, k_, ir.Constant(_F32, 1.0),
                         _ptr(builder, a_), lda_, _ptr(builder, b_), ldb_,
                         ir.Constant(_F32, 0.0), _ptr(builder, c_), ldc_])  # fmt: skip
        return context.get_dummy_value()

    return sig, codegen


sgemm: Any = intrinsic(_sgemm)


def _sgemv(typingctx, fn, trans, m, n, a, lda, x, y):  # type: ignore[no-untyped-def]
    """``y <- op(A) x`` (row-major A (m, n), unit strides, alpha 1, beta 0) through the routine
    at address ``fn``."""
    sig = types.void(_N, _N, _N, _N, _A, _N, _A, _A)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fn_, t_, m_, n_, a_, lda_, x_, y_ = args
        fnty = ir.FunctionType(ir.VoidType(), [_I32, _I32, _I64, _I64, _F32, _PTR, _I64, _PTR,
                                                _I64, _F32, _PTR, _I64])  # fmt: skip
        f = builder.inttoptr(fn_, fnty.as_pointer())
        one = ir.Constant(_I64, 1)
        builder.call(f, [ir.Constant(_I32, ROW_MAJOR), builder.trunc(t_, _I32), m_, n_,
                         ir.Constant(_F32, 1.0), _ptr(builder, a_), lda_, _ptr(builder, x_), one,
                         ir.Constant(_F32, 0.0), _ptr(builder, y_), one])  # fmt: skip
        return context.get_dummy_value()

    return sig, codegen


sgemv: Any = intrinsic(_sgemv)


def _sdot(typingctx, fn, n, x, y):  # type: ignore[no-untyped-def]
    """``x . y`` (unit strides, float32) through the routine at address ``fn``."""
    sig = types.float32(_N, _N, _A, _A)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fn_, n_, x_, y_ = args
        fnty = ir.FunctionType(_F32, [_I64, _PTR, _I64, _PTR, _I64])
        f = builder.inttoptr(fn_, fnty.as_pointer())
        one = ir.Constant(_I64, 1)
        return builder.call(f, [n_, _ptr(builder, x_), one, _ptr(builder, y_), one])

    return sig, codegen


sdot: Any = intrinsic(_sdot)


def _copy_float(typingctx, src, dst):  # type: ignore[no-untyped-def]
    """``*dst = *src`` for two float32 addresses."""
    sig = types.void(_A, _A)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fp = _F32.as_pointer()
        value = builder.load(builder.inttoptr(args[0], fp))
        builder.store(value, builder.inttoptr(args[1], fp))
        return context.get_dummy_value()

    return sig, codegen


copy_float: Any = intrinsic(_copy_float)
