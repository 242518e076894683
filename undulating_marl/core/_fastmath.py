"""exp, sin/cos, asin, atan and tanh for the compiled kernels, in the argument's dtype.

The C library's float32 functions are scalar calls, which keep a loop from vectorising:
in a loop over points they cost 3-10 ns each, against about 0.6 ns for these, which are
written in arithmetic only (range reduction and polynomials, Cephes' float32
coefficients; Moshier, *Methods and Programs for Mathematical Functions*, 1989), so that
LLVM vectorises the loops that call them. Over their domains (``tests/core/test_fastmath.py``)
they are within 4 ulp of numpy's float32 functions.

For float64 arguments each name is the C library's function: the float64 state is the
accurate one, and its speed is not the point.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic, overload

__all__ = ["fexp", "fsincos", "fasin", "fatan", "ftanh"]

_f = np.float32


@intrinsic
def _bits_as_f32(typingctx: Any, x: Any) -> Any:  # pragma: no cover
    """An int32's bits read as a float32 (to build 2^n)."""
    sig = types.float32(types.int32)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.FloatType())

    return sig, codegen


# Python bodies: what the overloads below compile to for float64 (and what the names
# mean when called outside a kernel).
def fexp(x: Any) -> Any:
    return math.exp(x)


def fsincos(x: Any) -> tuple[Any, Any]:
    return math.sin(x), math.cos(x)


def fasin(x: Any) -> Any:
    return math.asin(x)


def fatan(x: Any) -> Any:
    return math.atan(x)


def ftanh(x: Any) -> Any:
    return math.tanh(x)


def _exp32(x: Any) -> Any:  # pragma: no cover
    x = min(max(x, _f(-87.0)), _f(88.0))
    n = np.floor(x * _f(1.4426950408889634) + _f(0.5))
    r = (x - n * _f(0.693359375)) + n * _f(2.12194440e-4)
    p = _f(1.9875691500e-4)
    p = p * r + _f(1.3981999507e-3)
    p = p * r + _f(8.3334519073e-3)
    p = p * r + _f(4.1665795894e-2)
    p = p * r + _f(1.6666665459e-1)
    p = p * r + _f(5.0000001201e-1)
    p = (p * r) * r + r + _f(1.0)
    return p * _bits_as_f32((np.int32(n) + np.int32(127)) << np.int32(23))


def _sincos32(x: Any) -> tuple[Any, Any]:  # pragma: no cover
    q = np.floor(x * _f(0.6366197723675814) + _f(0.5))  # nearest multiple of pi / 2
    r = ((x - q * _f(1.5703125)) - q * _f(4.837512969970703125e-4)) - q * _f(7.54978995489188216e-8)
    z = r * r
    s = ((_f(-1.9515295891e-4) * z + _f(8.3321608736e-3)) * z - _f(1.6666654611e-1)) * z * r + r
    c = ((_f(2.443315711809948e-5) * z - _f(1.388731625493765e-3)) * z + _f(4.166664568298827e-2)) * z * z \
        - _f(0.5) * z + _f(1.0)
    k = np.int32(q)  # quadrant: (sin, cos) of x are (s, c), (c, -s), (-s, -c), (-c, s)
    odd = (k & np.int32(1)) == 1
    sin = c if odd else s
    cos = s if odd else c
    sin = -sin if (k & np.int32(2)) == 2 else sin
    cos = -cos if ((k + np.int32(1)) & np.int32(2)) == 2 else cos
    return sin, cos


def _asin32(x: Any) -> Any:  # pragma: no cover
    a = abs(x)
    big = a > _f(0.5)
    z = _f(0.5) * (_f(1.0) - a) if big else a * a
    w = math.sqrt(z) if big else a
    p = ((((_f(4.2163199048e-2) * z + _f(2.4181311049e-2)) * z + _f(4.5470025998e-2)) * z
          + _f(7.4953002686e-2)) * z + _f(1.6666752422e-1)) * z * w + w
    p = _f(1.5707963267948966) - (p + p) if big else p
    return -p if x < 0 else p


def _atan32(x: Any) -> Any:  # pragma: no cover
    a = abs(x)
    far = a > _f(2.414213562373095)
    mid = a > _f(0.4142135623730950)
    t_far = _f(-1.0) / max(a, _f(1e-30))  # every branch computed: selects, so that loops vectorise
    t_mid = (a - _f(1.0)) / (a + _f(1.0))
    t = t_mid if mid else a
    t = t_far if far else t
    y = _f(0.7853981633974483) if mid else _f(0.0)
    y = _f(1.5707963267948966) if far else y
    z = t * t
    y = y + (((_f(8.05374449538e-2) * z - _f(1.38776856032e-1)) * z + _f(1.99777106478e-1)) * z
             - _f(3.33329491539e-1)) * z * t + t
    return -y if x < 0 else y


def _tanh32(x: Any) -> Any:  # pragma: no cover
    a = abs(x)
    s = fexp(a + a)
    big = _f(1.0) - _f(2.0) / (s + _f(1.0))
    z = x * x
    small = ((((_f(-5.70498872745e-3) * z + _f(2.06390887954e-2)) * z - _f(5.37397155531e-2)) * z
              + _f(1.33314422036e-1)) * z - _f(3.33332819422e-1)) * z * x + x
    big = -big if x < 0 else big
    return big if a > _f(0.625) else small


def _pick(f32: Any, f64: Any) -> Any:
    def chooser(x: Any) -> Any:
        return f32 if x == types.float32 else f64
    return chooser


def _exp64(x: Any) -> Any:  # pragma: no cover
    return math.exp(x)


def _asin64(x: Any) -> Any:  # pragma: no cover
    return math.asin(x)


def _atan64(x: Any) -> Any:  # pragma: no cover
    return math.atan(x)


def _tanh64(x: Any) -> Any:  # pragma: no cover
    return math.tanh(x)


def _sincos64(x: Any) -> tuple[Any, Any]:  # pragma: no cover
    return math.sin(x), math.cos(x)


for _name, _f32, _f64 in ((fexp, _exp32, _exp64), (fasin, _asin32, _asin64), (fatan, _atan32, _atan64),
                          (ftanh, _tanh32, _tanh64), (fsincos, _sincos32, _sincos64)):
    overload(_name)(_pick(_f32, _f64))
