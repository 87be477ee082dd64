"""The modified Matsuoka neuron (docs/model.md §1.1), as compiled scalar building blocks.

    du/dtau = -u - a * S(kappa (u - u0)) * v + c + d * I_DC + sum_l W[k, l] h(u_l) + inpw * z
    dv/dtau = -gamma * v + b * h(u)

with h = ReLU and S(kappa (u - u0)) = 1 / (1 + exp(kappa (u - u0))), the adaptation gate.

The functions here are ``@njit(inline='always')`` so the network kernels in ``corob.model.cpg``
inline them.  ``exp`` is a vectorisable exponential (range reduction, a degree-13 polynomial
and an exponent built by bit cast, accurate to about 1 ulp) because numba's ``math.exp``
is a libm call that stops LLVM from vectorising the population kernel across networks.
NaN propagates through all of them: a diverging network must show up, not be hidden.
Kernels use ``error_model='numpy'``: Python's ZeroDivisionError check in the gate's division
is a branch that stops vectorisation, and 1/(1+exp(x)) never divides by zero anyway.

Every multiply-add that the speed needs fused is written as :func:`fma` (LLVM's ``llvm.fma``,
one rounding), and no fast-math flag lets LLVM fuse others: the compiler may not choose, so a
kernel gives the same bits on every CPU and numba target (docs/model.md §13).  Where the target
has FMA it is one instruction; where it has not (``NUMBA_CPU_NAME=generic``) it is libm's
correctly rounded ``fma``, slower but the same number.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["fma", "relu", "gate", "exp", "du_dtau", "dv_dtau", "gate_numpy"]

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
# 1/k! for k = 2..13, Horner order from the top.
_C = [1.0 / float(np.prod(np.arange(1, k + 1))) for k in range(14)]
_C13, _C12, _C11, _C10, _C9, _C8, _C7, _C6, _C5, _C4, _C3, _C2 = (_C[k] for k in range(13, 1, -1))


@intrinsic
def _bits_to_float(typingctx, bits):
    """Reinterpret an int64 as a float64 (the IEEE exponent trick for 2**k)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (``llvm.fma.f64``): the same bits whatever the target CPU."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@njit(inline="always", cache=True, error_model="numpy")
def fma(a, b, c):
    """a * b + c with one rounding, for float64 (the kernels' only fused operation)."""
    return _fma(float(a), float(b), float(c))


@njit(inline="always", cache=True, error_model="numpy")
def exp(x):
    """exp(x) for float64, about 1 ulp, vectorisable; inf above 709.78, 0 below -708 (no subnormals)."""
    # Clamp into the range where the exponent trick is valid; NaN fails both tests and stays NaN.
    xc = -708.0 if x < -708.0 else (709.0 if x > 709.0 else x)
    k = np.floor(fma(xc, _LOG2E, 0.5))
    r = fma(k, -_LN2_LO, fma(k, -_LN2_HI, xc))
    p = _C13
    p = fma(p, r, _C12)
    p = fma(p, r, _C11)
    p = fma(p, r, _C10)
    p = fma(p, r, _C9)
    p = fma(p, r, _C8)
    p = fma(p, r, _C7)
    p = fma(p, r, _C6)
    p = fma(p, r, _C5)
    p = fma(p, r, _C4)
    p = fma(p, r, _C3)
    p = fma(p, r, _C2)
    p = fma(p, r, 1.0)
    p = fma(p, r, 1.0)
    # 2**k from its IEEE bits; a float product and fptosi vectorise where an int shift does not.
    scale = _bits_to_float(np.int64((k + 1023.0) * 4503599627370496.0))
    out = p * scale
    # Beyond the clamp the true value overflows, or underflows to (sub)normals we round to 0.
    out = np.inf if x > 709.78 else out
    out = 0.0 if x < -708.0 else out
    return out


@njit(inline="always", cache=True, error_model="numpy")
def relu(x):
    """h(x) = max(x, 0), NaN-preserving (NaN * 0 is NaN) and branch-free.

    A select compiles to a branch in the one-network loop, and filter neurons that a
    stimulus pushes across 0 every few steps then mispredict it (a 2x slowdown measured).
    """
    return x * (x > 0.0)


@njit(inline="always", cache=True, error_model="numpy")
def gate(u, kappa, u0):
    """The adaptation gate S(kappa (u - u0)) = 1 / (1 + exp(kappa (u - u0)))."""
    return 1.0 / (1.0 + exp(kappa * (u - u0)))


@njit(inline="always", cache=True, error_model="numpy")
def du_dtau(u, v, a, kappa, u0, bias):
    """The neuron's own part of du/dtau: -u - a S v + c (coupling and inputs are added by the network)."""
    return bias - fma(a * gate(u, kappa, u0), v, u)


@njit(inline="always", cache=True, error_model="numpy")
def dv_dtau(u, v, b, gamma):
    """dv/dtau = -gamma v + b h(u)."""
    return fma(b, relu(u), -(gamma * v))


def gate_numpy(u, kappa, u0):
    """NumPy reference of :func:`gate` (for tests and the NumPy step)."""
    return 1.0 / (1.0 + np.exp(kappa * (np.asarray(u) - u0)))
