"""LLVM's SLP vectorizer for one numba function, and an explicit FMA for code that must not rely on implicit
contraction. numba compiles with SLP off by default (``NUMBA_SLP_VECTORIZE``, 0), and turning it on for the
process would recompile every kernel differently: :func:`compile_with_slp` turns it on for one
dispatcher's own compilations only, under numba's compiler lock (a function it calls is compiled then too;
a caller that links it keeps the vector code)."""

from __future__ import annotations

from typing import Any

import numba
from llvmlite import ir
from numba.core import config
from numba.core.compiler_lock import global_compiler_lock
from numba.extending import intrinsic


def compile_with_slp(dispatcher: Any) -> Any:
    """``dispatcher`` (a ``numba.njit`` function), whose every compilation -- its first call's, or the
    typing of a kernel that calls it -- runs with the SLP vectorizer on. A cached version is loaded as
    it is (it was compiled so)."""
    compile_plain = dispatcher.compile

    def compile_vectorized(sig: Any) -> Any:
        with global_compiler_lock:
            before = config.SLP_VECTORIZE
            config.SLP_VECTORIZE = 1
            try:
                return compile_plain(sig)
            finally:
                config.SLP_VECTORIZE = before

    dispatcher.compile = compile_vectorized
    return dispatcher


@intrinsic
def fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """``fma(a, b, c)``: a * b + c rounded once (LLVM's ``llvm.fma.f64``), for code whose every contraction
    must be the one written: the SLP vectorizer may swap the operands of a sum, and where both are products
    the backend's implicit contraction would then fuse the other one (another rounding)."""
    sig = numba.types.float64(numba.types.float64, numba.types.float64, numba.types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen
