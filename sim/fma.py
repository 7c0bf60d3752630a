"""Fused multiply-add for compiled code: a * b + c rounded once (LLVM's llvm.fma, exact on every CPU)."""

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (float64)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        double = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [double], ir.FunctionType(double, [double] * 3))
        return builder.call(fn, [context.cast(builder, v, t, types.float64) for v, t in zip(args, signature.args)])

    return sig, codegen


@njit(cache=True)
def transposed_times(m, v):
    """m^T v for a 3 x 3 m and a 3-vector v, each component m[0, j] v[0], then + m[1, j] v[1] and + m[2, j] v[2]
    fused: the bits numba's `m.T @ v` had with OpenBLAS's Haswell gemv (checked on 3 million products), without
    its BLAS call (160 ns each)."""
    out = np.empty(3)
    for j in range(3):
        out[j] = fma(m[2, j], v[2], fma(m[1, j], v[1], m[0, j] * v[0]))
    return out
