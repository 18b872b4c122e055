"""The particle filters' numba kernels (:mod:`fusetrack.filters.particle`), compiled on first use.

Written as plain Python and compiled by numba in :func:`compiled` (cached on disk by numba). Every random number
comes from the filter's numpy Generator and is passed in (``eps``, ``r``, ``U``), so a seed reproduces a run
and the kernels are deterministic. This module imports numba when it is imported: only
:func:`fusetrack.filters.particle._kernels` does, on the first filter built.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numba
import numpy as np

from fusetrack._jit import jit_kernels
from fusetrack.filters import models, resampling

_LOG_2PI = math.log(2.0 * math.pi)
_MIN_RANGE2 = models.MIN_RANGE**2
_TINY_VAR = 1e-30  # [m²] floor of a proposal variance before its Cholesky factor (guards round-off only)
_TWO_PI = 2.0 * math.pi


def _wrap(a):  # noqa: ANN001, ANN202 - numba helper, compiled inline below
    """One angle [rad] wrapped to (−π, π]: a branch and one ±2π for |a| < 3π (every angle here), else
    ``np.mod``'s formula π − ((π − a) mod 2π), as :func:`fusetrack.geometry.wrap_angle`."""
    if a > math.pi:
        a -= _TWO_PI
        if a > math.pi:
            a = math.pi - (math.pi - a) % _TWO_PI
    elif a <= -math.pi:
        a += _TWO_PI
        if a <= -math.pi:
            a = math.pi - (math.pi - a) % _TWO_PI
    return a


# fdlibm's kernels (__kernel_sin, __kernel_cos, |r| ≤ π/4, < 1 ulp) and its 33 + 53-bit split of π/2
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_PIO2_1, _PIO2_1T = 1.57079632673412561417e00, 6.07710050650619224932e-11
_TWO_OVER_PI = 2.0 / math.pi
_SINCOS_MAX = 1e5  # [rad] beyond this the two-part reduction loses bits: libm's sin, cos instead


def _sincos(a):  # noqa: ANN001, ANN202 - numba helper, compiled inline below
    """(sin a, cos a) for an angle a [rad], to within ~1 ulp of libm's: a = k·π/2 + r with |r| ≤ π/4 (two-part
    Cody-Waite reduction), fdlibm's polynomials for sin r and cos r, and the quadrant k mod 4 chosen by
    selects, not branches. One polynomial pair instead of two libm calls (each with its own reduction); for
    |a| > 10⁵ (never a heading here) libm's."""
    if not abs(a) <= _SINCOS_MAX:
        return math.sin(a), math.cos(a)
    k = math.floor(a * _TWO_OVER_PI + 0.5)
    r = (a - k * _PIO2_1) - k * _PIO2_1T
    z = r * r
    sr = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    cr = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    q = np.int64(k) & 3
    odd = q & 1
    s = cr if odd else sr
    c = sr if odd else cr
    s = -s if q & 2 else s
    c = -c if (q + 1) & 2 else c
    return s, c


# atan t = t − t³/3 + t⁵/5 − … to t¹⁹ for |t| ≤ 1/8: the first term left out, t²¹/21, is < 10⁻²⁰·|t|
_ATAN_SMALL = 0.125


def _small_angle(y, x):  # noqa: ANN001, ANN202 - numba helper, compiled inline below
    """atan2(y, x) [rad] in (−π, π]: a degree-19 odd polynomial of t = y/x when x > 0 and |t| ≤ 1/8 (an angle
    within ±7°, within the last bits of libm's), libm's ``atan2`` otherwise. For the bearing residuals of
    particles near the measurement, which are nearly all of them."""
    if x > 0.0:
        t = y / x
        if abs(t) <= _ATAN_SMALL:
            z = t * t
            p = (-1.0 / 19.0) * z + 1.0 / 17.0
            p = p * z - 1.0 / 15.0
            p = p * z + 1.0 / 13.0
            p = p * z - 1.0 / 11.0
            p = p * z + 1.0 / 9.0
            p = p * z - 1.0 / 7.0
            p = p * z + 1.0 / 5.0
            p = p * z - 1.0 / 3.0
            return t + t * z * p
    return math.atan2(y, x)


# Compiled here, where the module is defined: numba resolves a kernel's globals when it compiles it, so the
# helpers the kernels call must already be compiled functions (this module is imported on first use only).
_wrap = numba.njit(inline="always", error_model="numpy")(_wrap)
_sincos = numba.njit(inline="always", error_model="numpy")(_sincos)
_small_angle = numba.njit(inline="always", error_model="numpy")(_small_angle)


def _lik_constants(kinds, zs, Rs, tl, sym):  # noqa: ANN001, ANN202 - numba helper
    """What log p(Z | X) (:func:`_add_loglik`) needs of the measurements only: (any range-bearing, R⁻¹'s
    entries ia, ib, ic (M,) = (R00, R01, R11)/det, the measured bearings' world directions ca, sa (M,) =
    (cos, sin)(z_b + θ_L), the sum of the normalising constants)."""
    m = kinds.shape[0]
    rb = False
    ia = np.empty(m)
    ib = np.empty(m)
    ic = np.empty(m)
    ca = np.empty(m)
    sa = np.empty(m)
    const = 0.0
    for j in range(m):
        rb = rb or kinds[j] == 0
        ca[j] = math.cos(zs[j, 1] + tl)
        sa[j] = math.sin(zs[j, 1] + tl)
        a = Rs[j, 0, 0]
        b = 0.5 * (Rs[j, 0, 1] + Rs[j, 1, 0]) if sym else Rs[j, 0, 1]
        c = Rs[j, 1, 1]
        det = a * c - b * b
        ia[j] = a / det
        ib[j] = b / det
        ic[j] = c / det
        const += -0.5 * math.log(det) - _LOG_2PI
    return rb, ia, ib, ic, ca, sa, const


def _lik_quad(dx, dy, px, py, rb, kinds, zs, ia, ib, ic, ca, sa):  # noqa: ANN001, ANN202 - numba helper
    """Σ_j y_jᵀ R_j⁻¹ y_j for one particle at (px, py) [m], (dx, dy) [m] from the laser; constants from
    :func:`_lik_constants`. The bearing residual wrap(z_b − (atan2(dy, dx) − θ_L)) is the angle from the
    particle's direction to the measured one: atan2 of their cross and dot products, a small angle for every
    particle near the measurement (a polynomial, :func:`_small_angle`, not libm's atan2)."""
    nr = math.sqrt(dx * dx + dy * dy) if rb else 0.0
    quad = 0.0
    for j in range(kinds.shape[0]):
        if kinds[j] == 0:
            d0 = zs[j, 0] - nr
            d1 = _small_angle(sa[j] * dx - ca[j] * dy, ca[j] * dx + sa[j] * dy)
        else:
            d0 = zs[j, 0] - px
            d1 = zs[j, 1] - py
        quad += ic[j] * d0 * d0 - 2.0 * ib[j] * d0 * d1 + ia[j] * d1 * d1
    return quad


_lik_constants = numba.njit(error_model="numpy")(_lik_constants)
_lik_quad = numba.njit(inline="always", error_model="numpy")(_lik_quad)
#: The systematic / stratified merge of :mod:`fusetrack.filters.resampling` (compiled), so that
#: :func:`_resample_into` draws exactly the indices ``resampling`` would.
_strata_merge = resampling._kernels().strata_merge


#: The ziggurat of :func:`_fill_normals` (Marsaglia & Tsang 2000, "The ziggurat method for generating random
#: variables", J. Stat. Softw. 5(8)): 256 layers of equal area ZIG_V under f(x) = exp(−x²/2), the base layer with
#: the tail beyond ZIG_R. Each normal takes 32 random bits: 8 for the layer, 1 for the sign, 23 for the
#: magnitude (a float32's mantissa; the values' granularity is ≤ 4·10⁻⁷).
ZIG_R = 3.6541528853610088
ZIG_V = 0.00492867323399
_ZIG_M = float(1 << 23)


def ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kn (256,) int64 acceptance thresholds, wn (256,) layer widths / 2²³, fn (256,) f at the layer edges),
    Marsaglia & Tsang's ``zigset`` for 256 layers and 23 magnitude bits: layer i ≥ 1 spans x ∈ [0, x_i] and
    y ∈ [f(x_i), f(x_{i−1})] (x_255 = ZIG_R, x_0 = 0), layer 0 is the base strip plus the tail."""
    kn = np.zeros(256, dtype=np.int64)
    wn = np.zeros(256)
    fn = np.zeros(256)
    dn = tn = ZIG_R
    q = ZIG_V / math.exp(-0.5 * dn * dn)
    kn[0] = int(dn / q * _ZIG_M)
    wn[0] = q / _ZIG_M
    wn[255] = dn / _ZIG_M
    fn[0] = 1.0
    fn[255] = math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(ZIG_V / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = int(dn / tn * _ZIG_M)
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / _ZIG_M
    return kn, wn, fn


_ZIG_KN, _ZIG_WN, _ZIG_FN = ziggurat_tables()
_U53 = 1.0 / 9007199254740992.0  # 2⁻⁵³


def _zig_slow(b, raw, spare, kn, wn, fn):  # noqa: ANN001, ANN202 - numba helper
    """The ziggurat's rare path for a rejected 32-bit candidate b: a wedge test or the tail beyond ZIG_R, then new
    candidates (Marsaglia & Tsang's ``nfix``), one word of ``raw`` from index ``spare`` on for each uniform and
    each new candidate. Returns (x, next spare), or (NaN, spare) when ``raw`` ran out."""
    nraw = raw.shape[0]
    i = np.int64(b & np.uint64(255))
    neg = (b >> np.uint64(8)) & np.uint64(1)
    u = np.int64(b >> np.uint64(9))
    while True:
        if i == 0:  # the tail x > R: Marsaglia's exponential rejection
            while True:
                if spare + 2 > nraw:
                    return math.nan, spare
                u1 = (np.float64(raw[spare] >> np.uint64(11)) + 0.5) * _U53
                u2 = (np.float64(raw[spare + 1] >> np.uint64(11)) + 0.5) * _U53
                spare += 2
                xx = -math.log(u1) / ZIG_R
                yy = -math.log(u2)
                if yy + yy > xx * xx:
                    break
            x = ZIG_R + xx
            break
        x = u * wn[i]
        if spare + 2 > nraw:
            return math.nan, spare
        u1 = (np.float64(raw[spare] >> np.uint64(11)) + 0.5) * _U53
        if fn[i] + u1 * (fn[i - 1] - fn[i]) < math.exp(-0.5 * x * x):
            spare += 1
            break
        b = raw[spare + 1] & np.uint64(0xFFFFFFFF)  # a new candidate
        spare += 2
        i = np.int64(b & np.uint64(255))
        neg = (b >> np.uint64(8)) & np.uint64(1)
        u = np.int64(b >> np.uint64(9))
        if u < kn[i]:
            x = u * wn[i]
            break
    return (-x if neg else x), spare


_zig_slow = numba.njit(error_model="numpy")(_zig_slow)


def _fill_normals(raw, out, k0, kn, wn, fn):  # noqa: ANN001 - numba kernel
    """Standard normals out[k0:] (float64, flat) from the raw 64-bit words ``raw`` (uint64) of a bit generator,
    by the ziggurat (tables from :func:`ziggurat_tables`). Returns the index reached: len(out) when done, less
    when ``raw`` ran out (then call again from there with fresh words).

    Normal k0 + j takes the 32-bit half j % 2 of raw[j // 2]; the main pass (≈ 98.5 % of the candidates
    accepted: a table look-up, a compare and a multiply) writes them all and lists the rejected ones, which
    are then resolved in order (:func:`_zig_slow`) from the words after the first ⌈(len(out) − k0)/2⌉.
    """
    n = out.shape[0]
    main = (n - k0 + 1) // 2
    if main > raw.shape[0]:
        return k0
    rej = np.empty(n - k0, dtype=np.int64)
    nrej = 0
    lo = np.uint64(0xFFFFFFFF)
    for j in range(main):
        word = raw[j]
        for h in range(2):
            k = k0 + 2 * j + h
            if k < n:
                b = (word & lo) if h == 0 else (word >> np.uint64(32))
                i = b & np.uint64(255)
                u = np.int64(b >> np.uint64(9))
                x = u * wn[i]
                # the sign without a branch (a coin flip mispredicts half the time): x·(1 − 2·bit 8)
                out[k] = x - 2.0 * np.float64((b >> np.uint64(8)) & np.uint64(1)) * x
                if u >= kn[i]:
                    rej[nrej] = k
                    nrej += 1
    spare = main
    for r in range(nrej):
        k = rej[r]
        j = k - k0
        word = raw[j >> 1]
        b = (word >> np.uint64(32)) if j & 1 else (word & lo)
        x, spare = _zig_slow(b, raw, spare, kn, wn, fn)
        if x != x:
            return k
        out[k] = x
    return n


def _motion_offsets(X, dt, xl, yl, fxy, dxy):  # noqa: ANN001 - numba kernel
    """The deterministic motion f (Eq. 10) of the positions and their offsets from the laser.

    X (N, 4); dt [s]; the laser position xl, yl [m]. Writes fxy (2, N) = f's position [m] and dxy (2, N)
    = f's position − the laser's [m] (rows contiguous).
    """
    for i in range(X.shape[0]):
        vdt = X[i, 2] * dt
        sn, cs = _sincos(X[i, 3])
        fx = X[i, 0] + vdt * cs
        fy = X[i, 1] + vdt * sn
        fxy[0, i] = fx
        fxy[1, i] = fy
        dxy[0, i] = fx - xl
        dxy[1, i] = fy - yl


def _fpf_move(X, dt, q2, kinds, zs, Rs, xl, yl, tl, eps, ratio, fxy, dxy, out, logw):  # noqa: ANN001 - numba kernel
    """Draw every particle from the linearised optimal proposal and add its log weight increment.

    X (N, 4) at t−1; dt [s]; q2 (4,) process variances per second (Σ_P(dt) = diag(q2)·dt); kinds (M,),
    zs (M, 2), Rs (M, 2, 2) (validated SPD); the laser pose xl, yl [m], tl [rad] (world frame); the (N, 4)
    standard normals ε ``eps`` (from :func:`fusetrack.filters.particle.standard_normals`); ratio:
    True = p(Z|X)p(X|X′)/q(X), False = N(Z; H(f), S); fxy, dxy (2, N) from :func:`_motion_offsets` at X.
    The bearing residual z_b − H_b(f) is the angle from f's direction to the measured one (as in
    :func:`_add_loglik`), so no atan2 of f's bearing is needed. Writes out (N, 4) (must not alias X; its v
    folded to ≥ 0 as in :func:`_bf_move`, which leaves every weight unchanged: they depend on the position
    only) and adds to logw (N,): the predictive weight, or, for ratio, log p(X|X′) − log q(X) only —
    :func:`_add_loglik` then adds log p(Z|X) at the drawn particles, whose offsets from the laser this
    kernel writes into dxy.

    Every range-bearing measurement of one update is seen from the same laser pose and linearised at
    the same f(X′), so H(f) and its Jacobian are computed once a particle; everything that depends on
    the measurements only is hoisted out of the particle loop.
    """
    n = X.shape[0]
    m = kinds.shape[0]
    q0 = q2[0] * dt
    q1 = q2[1] * dt
    sv = math.sqrt(q2[2] * dt)
    sp = math.sqrt(q2[3] * dt)
    iq0 = 1.0 / q0
    iq1 = 1.0 / q1
    rb = False
    r00 = np.empty(m)
    r01 = np.empty(m)
    r11 = np.empty(m)
    ca = np.empty(m)  # the measured bearing's direction in the world, (cos, sin)(z_b + θ_L)
    sa = np.empty(m)
    for j in range(m):
        rb = rb or kinds[j] == 0
        ca[j] = math.cos(zs[j, 1] + tl)
        sa[j] = math.sin(zs[j, 1] + tl)
        r00[j] = Rs[j, 0, 0]
        r01[j] = 0.5 * (Rs[j, 0, 1] + Rs[j, 1, 0])
        r11[j] = Rs[j, 1, 1]
    # log p(X|X′) − log q(X) = −½|δ|²/q + ½|e|² + log(l00 l11) − ½ log(q0 q1): the 2π terms cancel
    half_log_q = 0.5 * math.log(q0 * q1)
    h0 = 0.0
    dx = 0.0
    dy = 0.0
    a00 = 1.0
    a01 = 0.0
    a10 = 0.0
    a11 = 1.0
    for i in range(n):
        v = X[i, 2]
        phi = X[i, 3]
        fx = fxy[0, i]
        fy = fxy[1, i]
        if rb:  # H(f) and A = ∂H/∂p at f, shared by every range-bearing measurement
            dx = dxy[0, i]
            dy = dxy[1, i]
            r2 = max(dx * dx + dy * dy, _MIN_RANGE2)
            r = math.sqrt(r2)
            h0 = r
            a00 = dx / r
            a01 = dy / r
            a10 = -dy / r2
            a11 = dx / r2
        p00 = q0
        p01 = 0.0
        p11 = q1
        mx = fx
        my = fy
        lpred = 0.0
        for j in range(m):
            if kinds[j] == 0:
                c00 = a00
                c01 = a01
                c10 = a10
                c11 = a11
                g0 = h0
                g1 = 0.0
                z1 = _small_angle(sa[j] * dx - ca[j] * dy, ca[j] * dx + sa[j] * dy)  # wrap(z_b − H_b(f))
            else:
                c00 = 1.0
                c01 = 0.0
                c10 = 0.0
                c11 = 1.0
                g0 = fx
                g1 = fy
                z1 = zs[j, 1]
            # the linearised model at the fixed point f: z ≈ H(f) + A (p − f)
            ex = mx - fx
            ey = my - fy
            y0 = zs[j, 0] - (g0 + c00 * ex + c01 * ey)
            y1 = z1 - (g1 + c10 * ex + c11 * ey)
            if kinds[j] == 0:
                y1 = _wrap(y1)
            b00 = p00 * c00 + p01 * c01  # B = P Aᵀ
            b10 = p01 * c00 + p11 * c01
            b01 = p00 * c10 + p01 * c11
            b11 = p01 * c10 + p11 * c11
            s00 = c00 * b00 + c01 * b10 + r00[j]  # S = A P Aᵀ + R
            s01 = 0.5 * (c00 * b01 + c01 * b11 + c10 * b00 + c11 * b10) + r01[j]
            s11 = c10 * b01 + c11 * b11 + r11[j]
            det = s00 * s11 - s01 * s01
            i00 = s11 / det
            i01 = -s01 / det
            i11 = s00 / det
            if not ratio:
                quad = y0 * (i00 * y0 + i01 * y1) + y1 * (i01 * y0 + i11 * y1)
                lpred += -0.5 * quad - 0.5 * math.log(det) - _LOG_2PI
            k00 = b00 * i00 + b01 * i01  # K = B S⁻¹
            k01 = b00 * i01 + b01 * i11
            k10 = b10 * i00 + b11 * i01
            k11 = b10 * i01 + b11 * i11
            mx += k00 * y0 + k01 * y1
            my += k10 * y0 + k11 * y1
            p00 -= k00 * b00 + k01 * b01  # P −= K Bᵀ (= B S⁻¹ Bᵀ, symmetric)
            p01 -= k00 * b10 + k01 * b11
            p11 -= k10 * b10 + k11 * b11
        l00 = math.sqrt(max(p00, _TINY_VAR))
        l10 = p01 / l00
        l11sq = max(p11 - l10 * l10, _TINY_VAR)
        l11 = math.sqrt(l11sq)
        e0 = eps[i, 0]
        e1 = eps[i, 1]
        e2 = eps[i, 2]
        e3 = eps[i, 3]
        nx = mx + l00 * e0
        ny = my + l10 * e0 + l11 * e1
        out[i, 0] = nx
        out[i, 1] = ny
        nv = v + sv * e2
        nphi = phi + sp * e3
        if nv < 0.0:  # fold: f(x, y, v, φ) = f(x, y, −v, φ + π); keep v ≥ 0 (one mode, not two mirrored)
            nv = -nv
            nphi += math.pi
        out[i, 2] = nv
        out[i, 3] = _wrap(nphi)
        if not ratio:
            logw[i] += lpred
            continue
        if rb:
            dxy[0, i] = nx - xl
            dxy[1, i] = ny - yl
        dx = nx - fx
        dy = ny - fy
        lratio = 0.5 * (e0 * e0 + e1 * e1 - dx * dx * iq0 - dy * dy * iq1)
        lratio += 0.5 * math.log(p00 * l11sq if p00 > _TINY_VAR else _TINY_VAR * l11sq)
        logw[i] += lratio - half_log_q


def _bf_move(X, dt, q2, xl, yl, eps, out, dxy):  # noqa: ANN001 - numba kernel
    """Bootstrap move: out = f(X) + √(q2·dt)·ε, a draw from the motion prior (Eq. 10), heading wrapped,
    v folded to ≥ 0 ((v, φ) → (−v, φ + π) for v < 0, the same motion).

    X (N, 4) at t−1; dt [s]; q2 (4,) process variances per second; the laser position xl, yl [m]; ε the
    standard normals ``eps`` (N, 4) (from :func:`fusetrack.filters.particle.standard_normals`). Writes out (N, 4)
    and dxy (2, N) = out's position − the laser's [m] (for :func:`_add_loglik`).
    """
    s0 = math.sqrt(q2[0] * dt)
    s1 = math.sqrt(q2[1] * dt)
    s2 = math.sqrt(q2[2] * dt)
    s3 = math.sqrt(q2[3] * dt)
    for i in range(X.shape[0]):
        e0 = eps[i, 0]
        e1 = eps[i, 1]
        e2 = eps[i, 2]
        e3 = eps[i, 3]
        v = X[i, 2]
        phi = X[i, 3]
        vdt = v * dt
        sn, cs = _sincos(phi)
        nx = X[i, 0] + vdt * cs + s0 * e0
        ny = X[i, 1] + vdt * sn + s1 * e1
        out[i, 0] = nx
        out[i, 1] = ny
        nv = v + s2 * e2
        nphi = phi + s3 * e3
        if nv < 0.0:  # fold (see _fpf_move)
            nv = -nv
            nphi += math.pi
        out[i, 2] = nv
        out[i, 3] = _wrap(nphi)
        dxy[0, i] = nx - xl
        dxy[1, i] = ny - yl


def _bf_step(X, dt, q2, xl, yl, eps, out, kinds, zs, Rs, tl, w, logw):  # noqa: ANN001 - numba kernel
    """The bootstrap filter's step in one pass: :func:`_bf_move` (the same draws and arithmetic), the log
    likelihood of :func:`_add_loglik` (sym=False) added to logw (N,), and the moved cloud's position moments
    under the weights w (N,) (normalised) that :func:`_gate_test` takes.

    Arguments as :func:`_bf_move` and :func:`_add_loglik` (kinds (M ≥ 1,), zs, Rs, tl). Returns (the largest log
    weight (NaN → −inf), mean x, mean y [m], covariance c00, c01, c11 [m²]). The moments are accumulated about
    the first particle (one pass; the cloud's spread is centimetres about metres).
    """
    s0 = math.sqrt(q2[0] * dt)
    s1 = math.sqrt(q2[1] * dt)
    s2 = math.sqrt(q2[2] * dt)
    s3 = math.sqrt(q2[3] * dt)
    rb, ia, ib, ic, ca, sa, const = _lik_constants(kinds, zs, Rs, tl, False)
    top = -np.inf
    ox = 0.0
    oy = 0.0
    sx = 0.0
    sy = 0.0
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for i in range(X.shape[0]):
        v = X[i, 2]
        phi = X[i, 3]
        vdt = v * dt
        sn, cs = _sincos(phi)
        nx = X[i, 0] + vdt * cs + s0 * eps[i, 0]
        ny = X[i, 1] + vdt * sn + s1 * eps[i, 1]
        out[i, 0] = nx
        out[i, 1] = ny
        nv = v + s2 * eps[i, 2]
        nphi = phi + s3 * eps[i, 3]
        if nv < 0.0:  # fold (see _fpf_move)
            nv = -nv
            nphi += math.pi
        out[i, 2] = nv
        out[i, 3] = _wrap(nphi)
        if i == 0:
            ox = nx
            oy = ny
        wi = w[i]
        ex = nx - ox
        ey = ny - oy
        sx += wi * ex
        sy += wi * ey
        sxx += wi * ex * ex
        sxy += wi * ex * ey
        syy += wi * ey * ey
        lw = logw[i] + (const - 0.5 * _lik_quad(nx - xl, ny - yl, nx, ny, rb, kinds, zs, ia, ib, ic, ca, sa))
        if lw != lw:
            lw = -np.inf
        elif lw > top:
            top = lw
        logw[i] = lw
    return top, ox + sx, oy + sy, sxx - sx * sx, sxy - sx * sy, syy - sy * sy


def _gate(px, py, w, c0, c1, q0, q1, kinds, zs, Rs, xl, yl, tl):  # noqa: ANN001 - numba kernel
    """The innovation test of the recovery and the proposal spread of the diversity step's floor.

    px, py (N,) the predicted positions [m] (f(X′) for the FPF, the moved particles for the BF) with
    normalised weights w (N,); c0, c1 [m²] variances added to the cloud's (Σ_P(dt) when px, py are f(X′),
    0 when the samples already hold the noise); q0, q1 [m²] the prior variances Σ_P(dt) of the proposal;
    kinds (M,), zs (M, 2), Rs (M, 2, 2) (validated SPD); the laser pose xl, yl [m], tl [rad]. The cloud's
    position moments are m = Σ w p and P = Σ w (p − m)(p − m)ᵀ + diag(c0, c1); each measurement j is
    linearised at m (z ≈ H(m) + A (p − m)) and its squared Mahalanobis innovation
    d_j² = yᵀ (A P Aᵀ + R_j)⁻¹ y (bearing wrapped) is the predictive-likelihood test (χ² with 2 dof when the
    filter holds the target).

    Returns (min_j d_j², var_x, var_y): var_* the diagonal of the optimal proposal's covariance
    (I − K J) diag(q0, q1) at m with every measurement [m²] — the one-step posterior spread.
    """
    n = px.shape[0]
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += w[i] * px[i]
        my += w[i] * py[i]
    c00 = c0
    c01 = 0.0
    c11 = c1
    for i in range(n):
        ex = px[i] - mx
        ey = py[i] - my
        c00 += w[i] * ex * ex
        c01 += w[i] * ex * ey
        c11 += w[i] * ey * ey
    return _gate_test(mx, my, c00, c01, c11, q0, q1, kinds, zs, Rs, xl, yl, tl)


def _gate_test(mx, my, c00, c01, c11, q0, q1, kinds, zs, Rs, xl, yl, tl):  # noqa: ANN001, ANN202 - numba kernel
    """The innovation test of :func:`_gate` from the cloud's position mean (mx, my) [m] and covariance
    (c00, c01, c11) [m²] (its added variances included); the other arguments and the result as there."""
    dx = mx - xl
    dy = my - yl
    r2 = max(dx * dx + dy * dy, _MIN_RANGE2)
    r = math.sqrt(r2)
    best = np.inf
    p00 = q0  # the proposal covariance, updated by every measurement in turn
    p01 = 0.0
    p11 = q1
    for j in range(kinds.shape[0]):
        if kinds[j] == 0:
            a00 = dx / r
            a01 = dy / r
            a10 = -dy / r2
            a11 = dx / r2
            y0 = zs[j, 0] - r
            y1 = _wrap(zs[j, 1] - (math.atan2(dy, dx) - tl))
        else:
            a00 = 1.0
            a01 = 0.0
            a10 = 0.0
            a11 = 1.0
            y0 = zs[j, 0] - mx
            y1 = zs[j, 1] - my
        r00 = Rs[j, 0, 0]
        r01 = 0.5 * (Rs[j, 0, 1] + Rs[j, 1, 0])
        r11 = Rs[j, 1, 1]
        # S = A C Aᵀ + R for the cloud's innovation
        b00 = c00 * a00 + c01 * a01
        b10 = c01 * a00 + c11 * a01
        b01 = c00 * a10 + c01 * a11
        b11 = c01 * a10 + c11 * a11
        s00 = a00 * b00 + a01 * b10 + r00
        s01 = 0.5 * (a00 * b01 + a01 * b11 + a10 * b00 + a11 * b10) + r01
        s11 = a10 * b01 + a11 * b11 + r11
        det = s00 * s11 - s01 * s01
        d2 = (y0 * (s11 * y0 - s01 * y1) + y1 * (s00 * y1 - s01 * y0)) / det
        if d2 < best:
            best = d2
        # the proposal: P −= P Aᵀ (A P Aᵀ + R)⁻¹ A P
        b00 = p00 * a00 + p01 * a01
        b10 = p01 * a00 + p11 * a01
        b01 = p00 * a10 + p01 * a11
        b11 = p01 * a10 + p11 * a11
        s00 = a00 * b00 + a01 * b10 + r00
        s01 = 0.5 * (a00 * b01 + a01 * b11 + a10 * b00 + a11 * b10) + r01
        s11 = a10 * b01 + a11 * b11 + r11
        det = s00 * s11 - s01 * s01
        i00 = s11 / det
        i01 = -s01 / det
        i11 = s00 / det
        k00 = b00 * i00 + b01 * i01
        k01 = b00 * i01 + b01 * i11
        k10 = b10 * i00 + b11 * i01
        k11 = b10 * i01 + b11 * i11
        p00 -= k00 * b00 + k01 * b01
        p01 -= k00 * b10 + k01 * b11
        p11 -= k10 * b10 + k11 * b11
    return best, p00, p11


_gate_test = numba.njit(cache=True, error_model="numpy")(_gate_test)


def _add_loglik(P, dxy, kinds, zs, Rs, tl, sym, logw):  # noqa: ANN001 - numba kernel
    """logw (N,) += log p(Z | P) = Σ_j log N(z_j; H_j(P), R_j) (Eq. 1, 11), as
    :func:`models.measurement_log_likelihood` computes it, in one pass; returns the largest log weight
    (a NaN log weight becomes −inf, as in :func:`_colour_top`, so that without colour evidence that pass is
    not needed).

    P (N, 4) states; dxy (2, N) their position − the laser's [m] (the bearing residual comes from it without an
    atan2 of the bearing, :func:`_lik_quad`); kinds (M,), zs (M, 2), Rs (M, 2, 2); tl [rad] the laser heading. sym: the
    off-diagonal of R is ½(R01 + R10) (the FPF's convention) rather than R01
    (:func:`models.gaussian_logpdf_2d`'s); the two agree on a symmetric R.
    """
    m = kinds.shape[0]
    top = -np.inf
    if m == 0:
        for i in range(logw.shape[0]):
            lw = logw[i]
            if lw != lw:
                logw[i] = -np.inf
            elif lw > top:
                top = lw
        return top
    rb, ia, ib, ic, ca, sa, const = _lik_constants(kinds, zs, Rs, tl, sym)
    for i in range(P.shape[0]):
        lw = logw[i] + (const - 0.5 * _lik_quad(dxy[0, i], dxy[1, i], P[i, 0], P[i, 1], rb, kinds, zs, ia, ib, ic,
                                                ca, sa))
        if lw != lw:
            lw = -np.inf
        elif lw > top:
            top = lw
        logw[i] = lw
    return top


def _colour_top(logw, d, sigma_b, cnorm):  # noqa: ANN001 - numba kernel
    """Add the colour log likelihood (if d is not empty) to logw (N,) and return (max logw, non-finite d count).

    d (N,) Bhattacharyya distances or (0,) for none: logw += −½(d/σ_B)² − cnorm (Eq. 17, cnorm =
    log(√(2π)σ_B), :func:`models.colour_log_likelihood`), a non-finite d taken as 1 (no match). A NaN
    log weight becomes −inf.
    """
    colour = d.shape[0] > 0
    bad = 0
    top = -np.inf
    for i in range(logw.shape[0]):
        lw = logw[i]
        if colour:
            di = d[i]
            if not math.isfinite(di):
                di = 1.0
                bad += 1
            t = di / sigma_b
            lw += -0.5 * (t * t) - cnorm
        if lw != lw:
            lw = -np.inf
        elif lw > top:
            top = lw
        logw[i] = lw
    return top, bad


def _normalise(logw, w, top, s):  # noqa: ANN001 - numba kernel
    """Normalise the log weights logw (N,) (max top, finite) in place by log-sum-exp; write the weights to
    w (N,); return N_eff = 1/Σw².

    s > 0: w already holds exp(logw − top) and s its sum (numpy's vectorised ``exp`` for large N);
    otherwise both are computed here.
    """
    n = logw.shape[0]
    if not s > 0.0:
        s = 0.0
        for i in range(n):
            e = math.exp(logw[i] - top)
            w[i] = e
            s += e
    lse = top + math.log(s)
    s2 = 0.0
    for i in range(n):
        logw[i] -= lse
        wi = w[i] / s
        w[i] = wi
        s2 += wi * wi
    return 1.0 / s2


#: numba's fastmath flags of the move kernels (:func:`compiled`): without "nnan"/"ninf", since the kernels test
#: for NaN and ±inf, and without "reassoc": with it a run whose kernels were just compiled and one that loaded them
#: from numba's disk cache gave different last bits for the same seed (FPF and the bootstrap filter, N = 100 and
#: 1000, 300 steps: tests/test_filters_reproducible.py), so the first run after an install disagreed with every later
#: one. Without it they agree, at the same speed (benchmarks/filters.py, paired: within the runs' noise).
_FAST = {"nsz", "arcp", "contract", "afn"}
# compiled forms of kernels that the fused kernel below calls, with the flags they have on their own (no fastmath),
# so that a fused call computes what the separate calls do. (Fusing kernels compiled with fastmath, the move's,
# was tried and not kept: depending on numba's compile state the fused form's last bits differed.)
_colour_top_nb = numba.njit(error_model="numpy")(_colour_top)
_normalise_nb = numba.njit(error_model="numpy")(_normalise)




def _colour_normalise(logw, d, sigma_b, cnorm, w):  # noqa: ANN001, ANN202 - numba kernel
    """:func:`_colour_top` then, if the largest log weight is finite, :func:`_normalise` (s = 0) in one call
    (the same arithmetic): returns (max logw, non-finite d count, N_eff or NaN when the max is not finite)."""
    top, bad = _colour_top_nb(logw, d, sigma_b, cnorm)
    if not top > -np.inf or top == np.inf:
        return top, bad, np.nan
    return top, bad, _normalise_nb(logw, w, top, 0.0)


def _resample_into(X, w, r, idx, have_idx, U, k, min_spread, out, V, vout):  # noqa: ANN001 - numba kernel
    """Resample X (N, 4) into out (N, 4) (must not alias X), optionally with the paper's diversity step, and
    V (N, 2) into vout (N, 2) (must not alias V; V of shape (0, 2): nothing) by the same indices.

    w (N,) normalised weights; r (1,) systematic offset or (N,) stratified draws, turned into indices
    idx (N,) by the merge of :mod:`~fusetrack.filters.resampling` — unless have_idx (idx given, from
    another scheme). U (N, 2) uniforms in [0, 1) for the diversity step, or (0, 2) for none: then every
    particle keeps its resampled v, φ and gets the position lo + (hi − lo)·U, lo/hi = μ ∓ kσ with μ, σ the
    per-axis mean and (population) standard deviation of the resampled positions, σ floored at
    min_spread [m] — what ``rng.uniform(μ − kσ, μ + kσ)`` computes from the same draws. V: any (N, 2) rows to
    take by the same indices in the same pass (the filter passes none: it gathers the report's (v′, φ′) only
    when an estimate asks for them, :func:`_gather_rows`).
    """
    n = X.shape[0]
    if not have_idx:
        _strata_merge(w, r, idx)
    if V.shape[0] > 0:
        for i in range(n):
            j = idx[i]
            vout[i, 0] = V[j, 0]
            vout[i, 1] = V[j, 1]
    if U.shape[0] == 0:
        for i in range(n):
            j = idx[i]
            out[i, 0] = X[j, 0]
            out[i, 1] = X[j, 1]
            out[i, 2] = X[j, 2]
            out[i, 3] = X[j, 3]
        return
    sx = 0.0
    sy = 0.0
    for i in range(n):
        j = idx[i]
        sx += X[j, 0]
        sy += X[j, 1]
        out[i, 2] = X[j, 2]
        out[i, 3] = X[j, 3]
    mx = sx / n
    my = sy / n
    vx = 0.0
    vy = 0.0
    for i in range(n):
        j = idx[i]
        dx = X[j, 0] - mx
        dy = X[j, 1] - my
        vx += dx * dx
        vy += dy * dy
    sdx = max(math.sqrt(vx / n), min_spread)
    sdy = max(math.sqrt(vy / n), min_spread)
    lox = mx - k * sdx
    loy = my - k * sdy
    wx = (mx + k * sdx) - lox
    wy = (my + k * sdy) - loy
    for i in range(n):
        out[i, 0] = lox + wx * U[i, 0]
        out[i, 1] = loy + wy * U[i, 1]


def _gather_rows(V, idx, out):  # noqa: ANN001 - numba kernel
    """out[i] = V[idx[i]] for V (N, 2) (any strides, e.g. a column view of an (N, 4) array), idx (N,) int64,
    out (N, 2) (must not alias V): the resampled rows without numpy's fancy index of a strided view (≈ 13 ns a
    row)."""
    for i in range(idx.shape[0]):
        j = idx[i]
        out[i, 0] = V[j, 0]
        out[i, 1] = V[j, 1]




@functools.cache
def compiled() -> SimpleNamespace:
    """The compiled kernels, by name without the underscore (``compiled().fpf_move``, …).

    error_model="numpy": no Python ZeroDivisionError checks on every division (the divisors are validated SPD
    determinants and floored ranges); fastmath without "nnan"/"ninf", since the kernels test for NaN and ±inf.
    The normalisation and resampling kernels without fastmath: they reproduce numpy's colour log likelihood, its
    weights and rng.uniform's arithmetic operation for operation.
    """
    fast = {"fastmath": _FAST}
    return SimpleNamespace(
        **vars(jit_kernels("the particle filters", fast, motion_offsets=_motion_offsets, fpf_move=_fpf_move,
                           bf_move=_bf_move, bf_step=_bf_step, gate=_gate)),
        gate_test=_gate_test,
        **vars(jit_kernels("the particle filters", fill_normals=_fill_normals, add_loglik=_add_loglik,
                           colour_top=_colour_top, colour_normalise=_colour_normalise,
                           normalise=_normalise, resample_into=_resample_into,
                           gather_rows=_gather_rows)),
    )
