"""NumPy's random streams and CPython's ``math.hypot``, for compiled kernels that must give
the numbers the Python code gives, bit for bit (:mod:`.batch_step`).

* A ``numpy.random.Generator``'s stream drawn inside a kernel: :func:`bit_generator` takes
  the addresses of its bit generator's C state and functions, and :func:`_bitgen_of` makes
  Numba's bit generator of them, on which Numba's ports of NumPy's distributions (the same
  algorithms, ziggurat tables and all) draw. A stream drawn there and one drawn by NumPy are
  one stream: either carries on where the other stopped. (Passing the ``Generator`` itself to
  a kernel does the same but costs about 12 us a call to unbox; this costs nothing.)
* :func:`py_hypot`: CPython's ``math.hypot`` of two floats, whose ``vector_norm`` differs from
  the C library's ``hypot`` (which Numba calls) in the last bit of about 0.5 % of arguments.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.extending import intrinsic
from numba.np.random.distributions import random_standard_normal


# --- random streams ---------------------------------------------------------------------------
@intrinsic
def _bitgen_of(tyctx, addrs):
    """A Numba bit generator over a NumPy one's C state, from its four addresses (the state,
    ``next_uint64``, ``next_uint32``, ``next_double``; :func:`bit_generator`)."""
    bg = types.NumPyRandomBitGeneratorType("bit_generator")
    sig = bg(addrs)

    def codegen(cgctx, builder, sig, llargs):
        arr = cgutils.create_struct_proxy(sig.args[0])(cgctx, builder, value=llargs[0])
        out = cgutils.create_struct_proxy(bg)(cgctx, builder)

        def at(i):
            return builder.load(builder.gep(arr.data, [cgctx.get_constant(types.intp, i)]))

        out.state_address = at(0)
        out.state = at(0)
        out.fnptr_next_uint64 = at(1)
        out.fnptr_next_uint32 = at(2)
        out.fnptr_next_double = at(3)
        out.bit_generator = cgctx.get_constant(types.uintp, 0)
        out.parent = cgctx.get_constant_null(types.pyobject)
        return out._getvalue()

    return sig, codegen


_FUNCTIONS: dict[type, tuple[int, int, int]] = {}
"""A bit generator type's three C functions' addresses (one set per type: each instance
passes them its own state)."""


def bit_generator(rng: np.random.Generator | None) -> list[int]:
    """The four addresses :func:`.batch_step.step_many` draws ``rng``'s stream through
    (zeros: none). The generator must outlive their use (its environment holds it)."""
    if rng is None:
        return [0, 0, 0, 0]
    bits = rng.bit_generator
    c = bits.ctypes
    functions = _FUNCTIONS.get(type(bits))
    if functions is None:
        functions = _FUNCTIONS[type(bits)] = tuple(
            ctypes.cast(f, ctypes.c_void_p).value
            for f in (c.next_uint64, c.next_uint32, c.next_double))
    return [c.state_address, *functions]


@njit(cache=True)
def draw_normals(addrs: np.ndarray, out: np.ndarray) -> None:
    """``out`` filled with standard normals from the stream at ``addrs``, in C order (as
    ``Generator.standard_normal(out.shape)`` fills an array); for tests."""
    bg = _bitgen_of(addrs)
    flat = out.reshape(-1)
    for k in range(flat.size):
        flat[k] = random_standard_normal(bg)


# --- CPython's math.hypot ---------------------------------------------------------------------
@njit(cache=True)
def _two_product(a: float, b: float) -> tuple[float, float]:
    """``a b`` and its exact rounding error (Dekker's product: no fused multiply-add)."""
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True)
def _add_square(v: float, csum: float, frac1: float, frac2: float) -> tuple[float, float,
                                                                             float]:
    """One term of CPython's ``vector_norm``: ``v^2`` added to the running sum without loss
    (the sum, the products' and the sums' lost parts)."""
    hi, lo = _two_product(v, v)
    s = csum + hi
    frac2 += hi - (s - csum)
    return s, frac1 + lo, frac2


@njit(cache=True)
def _norm_of_sum(csum: float, frac1: float, frac2: float) -> float:
    """The end of ``vector_norm``: the root of the sum less one, and its one correction."""
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += hi - (s - csum)
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h


@njit(cache=True)
def _vector_norm(x: float, y: float, z: float, three: bool) -> float:
    """CPython's ``vector_norm`` of ``(x, y)``, or of ``(x, y, z)`` where ``three``."""
    x, y, z = abs(x), abs(y), abs(z)
    if math.isinf(x) or math.isinf(y) or (three and math.isinf(z)):
        return math.inf
    if math.isnan(x) or math.isnan(y) or (three and math.isnan(z)):
        return math.nan
    big = x if x > y else y
    if three and z > big:
        big = z
    if big == 0.0:
        return big
    _, e = math.frexp(big)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = _add_square(x * scale, 1.0, 0.0, 0.0)
    csum, frac1, frac2 = _add_square(y * scale, csum, frac1, frac2)
    if three:
        csum, frac1, frac2 = _add_square(z * scale, csum, frac1, frac2)
    return _norm_of_sum(csum, frac1, frac2) / scale


@njit(cache=True)
def py_hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)`` as CPython computes it (its ``vector_norm``: the squares summed
    without loss, then one differential correction), which is not the C library's ``hypot``
    in the last bit of about 0.5 % of arguments. Finite arguments of normal size."""
    return _vector_norm(x, y, 0.0, False)


@njit(cache=True)
def py_hypot3(x: float, y: float, z: float) -> float:
    """``math.hypot(x, y, z)`` as CPython computes it (:func:`py_hypot`'s method over three
    terms). Finite arguments of normal size."""
    return _vector_norm(x, y, z, True)


@njit(cache=True)
def py_pow(x: float, y: float) -> float:
    """CPython's ``x ** y`` for floats (the C library's ``pow``), which for ``y = 2`` is not
    always ``x * x``: in the last bit of about 0.06 % of arguments. Pass ``y`` as data read
    at run time, not a literal: LLVM turns ``pow(x, 2.0)`` into ``x * x``."""
    return math.pow(x, y)
