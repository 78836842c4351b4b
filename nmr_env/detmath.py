"""Deterministic elementary functions: the same bits on every CPU, compile target and with the JIT off.

Each function is written with ``+ - * /``, IEEE square root, comparisons, conversions between
integers and doubles, and bit manipulation of doubles, nothing else: no C math library, no
vector math library, no fused multiply-add (the package compiles without fast-math flags, so
LLVM never contracts ``a * b + c``). IEEE 754 rounds each of those operations correctly, so a
result depends on the algorithm alone, not on the CPU (AVX-512, AVX2, SSE2 under
``NUMBA_CPU_NAME=generic``, ARM), on whether LLVM vectorised the loop, or on whether the code
runs compiled or as plain Python under ``NUMBA_DISABLE_JIT=1`` (Python's floats are IEEE
doubles; the bit helpers below have a Python twin).

Every function is branch-free (both sides of a choice are computed and one is selected), so a
loop over lanes vectorises. The algorithms, with their sources:

- ``exp``: fdlibm 5.3 ``e_exp.c`` (Sun Microsystems, 1993): ``x = k ln2 + r``, ``|r| <= ln2/2``,
  with ``ln2`` split in two so that ``k ln2_hi`` is exact, and the Remez rational form
  ``exp(r) = 1 + r + r c / (2 - c)``; the scaling by ``2^k`` is two exact multiplications.
- ``expm1``: fdlibm 5.3 ``s_expm1.c``'s rational on ``|x| <= ln2/2``, ``exp(x) - 1`` beyond
  (less accurate there, see its docstring; it only serves Python-side constants).
- ``log``: fdlibm 5.3 ``e_log.c``: ``x = 2^k (1 + f)`` with ``sqrt(2)/2 < 1 + f < sqrt(2)``,
  ``s = f / (2 + f)``, the Remez polynomial ``Lg1 .. Lg7`` of ``s^2``.
- ``sin``/``cos``: fdlibm 5.3 ``k_sin.c``/``k_cos.c`` on ``[-pi/4, pi/4]`` after the
  Cody-Waite reduction of ``e_rem_pio2.c`` with ``pi/2`` in three 33-bit pieces and their tails
  (all three steps always, good to 151 bits), valid for ``|x| <= MAX_TRIG_ARG``.
- ``atan2``: fdlibm 5.3 ``s_atan.c`` (five intervals, ``atan(x) = atan(c) + atan((x - c)/(1 +
  c x))``, the odd polynomial ``aT``) inside ``e_atan2.c``'s quadrant and special-value rules.
- ``tanh``: Cephes 2.8 ``tanh.c`` (S. L. Moshier): the rational ``x + x^3 P(x^2)/Q(x^2)`` for
  ``|x| < 0.625``, ``1 - 2/(exp(2|x|) + 1)`` beyond.

Accuracy against mpmath, 10^6 points a function and the special values, is printed by
``python -m benchmarks.ulp_table`` (table in ``docs/benchmarks/ulp.md``): under 1.5 ulp for every
function here (``expm1`` beyond ``ln2/2``: about 3.3). ``sin`` and ``cos`` beyond
``MAX_TRIG_ARG`` return NaN in compiled code (which the engine reports as a diverged team) and
raise in the array functions: the reduction would no longer be exact there.

Scalar functions (``exp``, ``log``, ``tanh``, ``sin``, ``cos``, ``sincos``, ``atan2``) are
inlined into compiled callers; ``*_array`` functions evaluate numpy arrays for Python callers
(the leader tracks, the worlds, the constants that reach the dynamics).
"""

from __future__ import annotations

import struct

import numpy as np
from numba import config, njit, types
from numba.extending import intrinsic

from .jit import HOT, HOT_INLINE

__all__ = [
    "MAX_TRIG_ARG",
    "atan2",
    "atan2_array",
    "cos",
    "cos_array",
    "exp",
    "exp_array",
    "expm1",
    "hypot_array",
    "log",
    "log_array",
    "sin",
    "sin_array",
    "sincos",
    "tanh",
    "tanh_array",
]

# ---------------------------------------------------------------------------
# Bits of a double, compiled (an LLVM bitcast, free) and in Python (struct)
# ---------------------------------------------------------------------------

if config.DISABLE_JIT:
    def _bits(x):
        return struct.unpack("<q", struct.pack("<d", x))[0]

    def _double(i):
        return struct.unpack("<d", struct.pack("<q", i))[0]
else:
    from llvmlite import ir

    @intrinsic
    def _bits(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.IntType(64))

        return types.int64(types.float64), codegen

    @intrinsic
    def _double(typingctx, i):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], ir.DoubleType())

        return types.float64(types.int64), codegen


_INF = float("inf")
_NAN = float("nan")
# Adding and subtracting 1.5 * 2^52 rounds a double of magnitude below 2^51 to the nearest integer
# (ties to even) with two correctly rounded operations.
_ROUND = 6755399441055744.0
_ROUND_BITS = 0x4338000000000000  # its bits: a sum _ROUND + k (|k| < 2^51) has the bits _ROUND_BITS + k

# ---------------------------------------------------------------------------
# exp (fdlibm e_exp.c)
# ---------------------------------------------------------------------------

_LN2_HI = 6.93147180369123816490e-01  # 0x3FE62E42 FEE00000: 32 bits, so k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10  # 0x3DEA39EF 35793C76
_INV_LN2 = 1.44269504088896338700e00
_O_THRESHOLD = 7.09782712893383973096e02  # exp overflows above
_U_THRESHOLD = -7.45133219101941108420e02  # exp underflows to 0 below
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08


@njit(**HOT_INLINE)
def _pow2(k):
    """``2^k`` for an integer ``-1022 <= k <= 1023``, from its exponent bits."""
    return _double((k + 1023) << 52)


@njit(**HOT_INLINE)
def exp(x):
    """``e^x`` (fdlibm ``e_exp.c``, under 1 ulp): ``inf`` above 709.78, 0 below -745.13, NaN for NaN."""
    # clamped so that k stays in range whatever x is (NaN included); the selects at the end give
    # the out-of-range results
    xc = x if x < 710.0 else 710.0
    xc = xc if xc > -746.0 else -746.0
    tk = xc * _INV_LN2 + _ROUND
    kf = tk - _ROUND
    hi = xc - kf * _LN2_HI
    lo = kf * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    # y * 2^k in two steps, k = k1 + k2 with |k1|, |k2| <= 538 (2^k itself may not be a double):
    # y * 2^k1 is normal, so exact, and the second step rounds once (into the subnormals where the
    # result is one), so any such split gives round(y 2^k). The integers are read from the bits
    # of the rounding sums, not converted: AVX2 has no packed double -> int64 conversion (nor an
    # int64 arithmetic shift), and one per lane made LLVM scalarise the whole loop's exponent step.
    k = _bits(tk) - _ROUND_BITS
    k1 = _bits(kf * 0.5 + _ROUND) - _ROUND_BITS
    y = y * _pow2(k1) * _pow2(k - k1)
    y = _INF if x > _O_THRESHOLD else y
    y = 0.0 if x < _U_THRESHOLD else y
    return y if x == x else x + x


_Q1 = -3.33333333333331316428e-02
_Q2 = 1.58730158725481460165e-03
_Q3 = -7.93650757867487942473e-05
_Q4 = 4.00821782732936239552e-06
_Q5 = -2.01099218183624371326e-07


@njit(**HOT_INLINE)
def expm1(x):
    """``e^x - 1`` without the cancellation near 0: fdlibm ``s_expm1.c``'s primary-range rational
    for ``|x| <= ln2/2`` (under 1 ulp), ``exp(x) - 1`` beyond (up to about 3.3 ulp just past ln2/2:
    the one caller, the dynamic trigger's ``beta dt``, stays far inside)."""
    xs = x if abs(x) <= 0.34657359027997264 else 0.0
    hfx = 0.5 * xs
    hxs = xs * hfx
    r1 = 1.0 + hxs * (_Q1 + hxs * (_Q2 + hxs * (_Q3 + hxs * (_Q4 + hxs * _Q5))))
    t = 3.0 - r1 * hfx
    e = hxs * ((r1 - t) / (6.0 - xs * t))
    small = xs - (xs * e - hxs)
    return small if abs(x) <= 0.34657359027997264 else exp(x) - 1.0


# ---------------------------------------------------------------------------
# log (fdlibm e_log.c)
# ---------------------------------------------------------------------------

_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_TWO54 = 1.80143985094819840000e16
_MIN_NORMAL = 2.2250738585072014e-308


@njit(**HOT_INLINE)
def log(x):
    """Natural logarithm (fdlibm ``e_log.c``, under 1 ulp): ``-inf`` at 0, NaN below 0, ``inf`` at ``inf``."""
    sub = x < _MIN_NORMAL
    xs = x * _TWO54 if sub else x  # subnormals scaled up exactly
    b = _bits(xs)
    hx = (b >> 32) & 0x7FFFFFFF
    k = (hx >> 20) - 1023 - (54 if sub else 0)
    hx = hx & 0x000FFFFF
    i = (hx + 0x95F64) & 0x100000
    m = _double(((hx | (i ^ 0x3FF00000)) << 32) | (b & 0xFFFFFFFF))  # x / 2^k in [sqrt(2)/2, sqrt(2))
    k = k + (i >> 20)
    f = m - 1.0
    s = f / (2.0 + f)
    dk = float(k)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    # fdlibm's choice of formula (the first is more accurate away from 1 + f = 1); both with
    # dk = 0 reduce to its k = 0 forms exactly
    wide = ((hx - 0x6147A) | (0x6B851 - hx)) > 0
    near = dk * _LN2_HI - ((s * (f - r) - dk * _LN2_LO) - f)
    far = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    y = far if wide else near
    y = -_INF if x == 0.0 else y
    y = _NAN if x < 0.0 else y
    y = x if x == _INF else y
    return y if x == x else x + x


# ---------------------------------------------------------------------------
# sin, cos (fdlibm k_sin.c, k_cos.c, e_rem_pio2.c)
# ---------------------------------------------------------------------------

MAX_TRIG_ARG = 823549.0
"""Largest ``|x|`` [rad] for ``sin``/``cos`` (just below ``2^19 pi/2``, the range of ``e_rem_pio2.c``'s
medium-size reduction, where it is exact)."""

_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - (_PIO2_1 + _PIO2_2)
_PIO2_3 = 2.02226624871116645580e-21  # third 33 bits
_PIO2_3T = 8.47842766036889956997e-32  # pi/2 - (_PIO2_1 + _PIO2_2 + _PIO2_3)
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(**HOT_INLINE)
def _reduce(x):
    """``(n, y0, y1)`` with ``x = n pi/2 + y0 + y1``, ``|y0 + y1| <= pi/4`` (``e_rem_pio2.c``'s
    medium-size reduction, all three steps). Requires ``|x| <= MAX_TRIG_ARG``."""
    tn = x * _INV_PIO2 + _ROUND
    fn = tn - _ROUND
    t = x - fn * _PIO2_1  # fn * _PIO2_1 is exact (|fn| < 2^20) and so is the difference
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w3 = fn * _PIO2_3
    r = t - w3
    w = fn * _PIO2_3T - ((t - r) - w3)
    y0 = r - w
    y1 = (r - y0) - w
    return _bits(tn) - _ROUND_BITS, y0, y1  # n from the bits, as in exp (no int64 conversion)


@njit(**HOT_INLINE)
def _kernel_sin(x, y):
    """``sin(x + y)`` for ``|x + y| <= pi/4``, ``y`` the tail of ``x`` (``k_sin.c``)."""
    z = x * x
    v = z * x
    r = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(**HOT_INLINE)
def _kernel_cos(x, y):
    """``cos(x + y)`` for ``|x + y| <= pi/4`` (``k_cos.c``): ``qx = 0`` below 0.3 gives its
    short form exactly."""
    z = x * x
    r = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    ix = (_bits(x) >> 32) & 0x7FFFFFFF
    qx = _double((ix - 0x00200000) << 32)  # |x| / 4 with its low word cleared
    qx = 0.28125 if ix > 0x3FE90000 else qx
    qx = 0.0 if ix < 0x3FD33333 else qx
    hz = 0.5 * z - qx
    a = 1.0 - qx
    return a - (hz - (z * r - x * y))


@njit(**HOT_INLINE)
def sincos(x):
    """``(sin x, cos x)`` (fdlibm, under 1 ulp) for ``|x| <= MAX_TRIG_ARG``; NaN beyond and for
    ``inf``/NaN."""
    ok = abs(x) <= MAX_TRIG_ARG
    n, y0, y1 = _reduce(x if ok else 0.0)
    s = _kernel_sin(y0, y1)
    c = _kernel_cos(y0, y1)
    q = n & 3
    sn = c if (q & 1) == 1 else s
    cs = s if (q & 1) == 1 else c
    sn = -sn if q >= 2 else sn
    cs = -cs if (q == 1 or q == 2) else cs
    return (sn if ok else _NAN), (cs if ok else _NAN)


@njit(**HOT_INLINE)
def sin(x):
    """``sin x`` (:func:`sincos`)."""
    return sincos(x)[0]


@njit(**HOT_INLINE)
def cos(x):
    """``cos x`` (:func:`sincos`)."""
    return sincos(x)[1]


# ---------------------------------------------------------------------------
# atan2 (fdlibm s_atan.c, e_atan2.c)
# ---------------------------------------------------------------------------

_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e00)
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)
_AT0 = 3.33333333333329318027e-01
_AT1 = -1.99999999998764832476e-01
_AT2 = 1.42857142725034663711e-01
_AT3 = -1.11111104054623557880e-01
_AT4 = 9.09088713343650656196e-02
_AT5 = -7.69187620504482999495e-02
_AT6 = 6.66107313738753120669e-02
_AT7 = -5.83357013379057348645e-02
_AT8 = 4.97687799461593236017e-02
_AT9 = -3.65315727442169155270e-02
_AT10 = 1.62858201153657823623e-02
_PI = 3.14159265358979311600e00
_PI_LO = 1.22464679914735317720e-16
_PIO2 = 1.57079632679489655800e00
_PIO4 = 7.85398163397448278999e-01


@njit(**HOT_INLINE)
def _atan_pos(q):
    """``atan q`` for ``0 <= q < 1e300`` (``s_atan.c``): the interval's reduction ``(a q + b) /
    (c q + d)`` with its ``(a, b, c, d)`` selected, so one division serves all five."""
    i0 = q >= 0.4375
    i1 = q >= 0.6875
    i2 = q >= 1.1875
    i3 = q >= 2.4375
    # intervals: [0, 7/16) q / 1; [7/16, 11/16) (2q - 1)/(q + 2); [11/16, 19/16) (q - 1)/(q + 1);
    # [19/16, 39/16) (q - 1.5)/(1.5 q + 1); [39/16, inf) -1 / q
    a = 0.0 if i3 else (2.0 if (i0 and not i1) else 1.0)
    b = -1.0 if i0 else 0.0
    b = -1.5 if (i2 and not i3) else b
    c = 1.0 if i0 else 0.0
    c = 1.5 if (i2 and not i3) else c
    d = 2.0 if (i0 and not i1) else 1.0
    d = 0.0 if i3 else d
    hi = _ATAN_HI[3] if i3 else (_ATAN_HI[2] if i2 else (_ATAN_HI[1] if i1 else (_ATAN_HI[0] if i0 else 0.0)))
    lo = _ATAN_LO[3] if i3 else (_ATAN_LO[2] if i2 else (_ATAN_LO[1] if i1 else (_ATAN_LO[0] if i0 else 0.0)))
    x = (a * q + b) / (c * q + d)
    z = x * x
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    return hi - ((x * (s1 + s2) - lo) - x)


@njit(**HOT_INLINE)
def atan2(y, x):
    """``atan2(y, x)`` in ``[-pi, pi]`` (fdlibm ``e_atan2.c`` with ``s_atan.c``, under 1 ulp),
    with its signed zeros, infinities and NaN."""
    ax = abs(x)
    ay = abs(y)
    # no division by zero (callers may compile with Python's error model, and plain Python raises);
    # x = 0 and the NaN of inf/inf are selected away below
    q = ay / (ax if ax != 0.0 else 1.0)
    q = q if q < 1e300 else 1e300
    z = _atan_pos(q)
    neg_y = _bits(y) < 0  # the sign bits: -0.0 counts as negative
    neg_x = _bits(x) < 0
    r = (_PI - (z - _PI_LO)) if neg_x else z
    r = -r if neg_y else r
    # special values: y = +-0; x = +-0; both infinite; y infinite
    r0 = _PI if neg_x else 0.0
    r = (-r0 if neg_y else r0) if ay == 0.0 else r
    r = (-_PIO2 if neg_y else _PIO2) if (ax == 0.0 and ay != 0.0) else r
    rinf = 3.0 * _PIO4 if neg_x else _PIO4
    r = (-rinf if neg_y else rinf) if (ax == _INF and ay == _INF) else r
    r = (-_PIO2 if neg_y else _PIO2) if (ay == _INF and ax != _INF) else r
    return r if (x == x and y == y) else x + y


# ---------------------------------------------------------------------------
# tanh (Cephes tanh.c)
# ---------------------------------------------------------------------------

_TP0 = -9.64399179425052238628e-1
_TP1 = -9.92877231001918586564e1
_TP2 = -1.61468768441708447952e3
_TQ0 = 1.12811678491632931402e2
_TQ1 = 2.23548839060100448583e3
_TQ2 = 4.84406305325125486048e3


@njit(**HOT_INLINE)
def tanh(x):
    """``tanh x`` (Cephes ``tanh.c``, under 1 ulp)."""
    s = x * x
    small = abs(x) < 0.625
    e = exp(2.0 * abs(x))
    # both branches' quotients as one division (the slowest operation here; the same operands,
    # so the same bits as two): x + x s P(s) / Q(s) below 0.625, 1 - 2 / (e^2|x| + 1) above
    num = x * s * ((_TP0 * s + _TP1) * s + _TP2) if small else 2.0
    den = (((s + _TQ0) * s + _TQ1) * s + _TQ2) if small else e + 1.0
    q = num / den
    big = 1.0 - q
    big = -big if x < 0.0 else big
    r = x + q if small else big
    return x if x == 0.0 else r


# ---------------------------------------------------------------------------
# Whole arrays, for Python callers
# ---------------------------------------------------------------------------


@njit(**HOT)
def _exp_flat(a, out):
    for i in range(a.size):
        out[i] = exp(a[i])


@njit(**HOT)
def _log_flat(a, out):
    for i in range(a.size):
        out[i] = log(a[i])


@njit(**HOT)
def _tanh_flat(a, out):
    for i in range(a.size):
        out[i] = tanh(a[i])


@njit(**HOT)
def _sin_flat(a, out):
    for i in range(a.size):
        out[i] = sin(a[i])


@njit(**HOT)
def _cos_flat(a, out):
    for i in range(a.size):
        out[i] = cos(a[i])


@njit(**HOT)
def _atan2_flat(y, x, out):
    for i in range(y.size):
        out[i] = atan2(y[i], x[i])


def _unary(kernel, x, name: str, limit: float | None = None):
    a = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(a).reshape(-1)
    if limit is not None:
        finite = flat[np.isfinite(flat)]
        if finite.size and float(np.max(np.abs(finite))) > limit:
            raise ValueError(f"nmr_env.detmath.{name}: |x| = {float(np.max(np.abs(finite))):.6g} is beyond "
                             f"{limit:.6g}, the range where the argument reduction is exact")
    out = np.empty(flat.size)
    kernel(flat, out)
    return float(out[0]) if a.ndim == 0 else out.reshape(a.shape)


def exp_array(x):
    """``e^x`` of an array or a number (:func:`exp`), shape kept; a float for a number."""
    return _unary(_exp_flat, x, "exp_array")


def log_array(x):
    """Natural logarithm of an array or a number (:func:`log`)."""
    return _unary(_log_flat, x, "log_array")


def tanh_array(x):
    """``tanh`` of an array or a number (:func:`tanh`)."""
    return _unary(_tanh_flat, x, "tanh_array")


def sin_array(x):
    """``sin`` of an array or a number (:func:`sin`); a finite ``|x| > MAX_TRIG_ARG`` is an error."""
    return _unary(_sin_flat, x, "sin_array", MAX_TRIG_ARG)


def cos_array(x):
    """``cos`` of an array or a number (:func:`cos`); a finite ``|x| > MAX_TRIG_ARG`` is an error."""
    return _unary(_cos_flat, x, "cos_array", MAX_TRIG_ARG)


def atan2_array(y, x):
    """``atan2(y, x)`` of broadcast arrays or numbers (:func:`atan2`)."""
    yb, xb = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    fy = np.ascontiguousarray(yb).reshape(-1)
    fx = np.ascontiguousarray(xb).reshape(-1)
    out = np.empty(fy.size)
    _atan2_flat(fy, fx, out)
    return float(out[0]) if yb.ndim == 0 else out.reshape(yb.shape)


def hypot_array(x, y):
    """``sqrt(x^2 + y^2)`` elementwise: the squares, their sum and IEEE's correctly rounded square
    root (a C library's ``hypot`` differs between libraries). For the moderate magnitudes of
    velocities and distances, not near the overflow threshold."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return np.sqrt(x * x + y * y)
