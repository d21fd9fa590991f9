"""Fused CPU kernels (numba) for the curvedness and the cel-shading layer.

They compute what :func:`torch_arelief.relief.curvedness_reference` documents:
the stack ``X = [m, m n]`` on the image grown by one zero pixel, smoothed by a
separable Gaussian (zero padding), ``n~ = F / max(M, eps)``, central
differences, ``L = |J|_F`` gated by the mask, without the dozen intermediate
torch tensors a composition of ops would allocate.

The Gaussian runs two ways, chosen by the kernel radius ``r = ceil(truncate *
sigma)``:

- ``r <= FIR_MAX_RADIUS`` (or an image less than ``4 r`` wide): the exact
  sampled kernel of the reference (an FIR filter), equal to the reference up to
  float rounding;
- larger ``r`` (see :func:`uses_iir`): a recursive (IIR) Gaussian, the third-order filter of Young and
  van Vliet (Signal Processing 44, 1995), run forwards then backwards, with
  ``q`` calibrated so that the impulse response has variance ``sigma^2``. Its
  cost does not depend on ``sigma``. It approximates the Gaussian: measured
  against the reference, ``max |L_iir - L_ref| <= IIR_ERROR_BOUND * max L_ref``
  (tested on analytic and random buffers; see tests/test_fast.py).

Both filters are symmetric linear operators on the (grown) image, so the
backward pass is the same filter applied to the gradient (an exact adjoint, also
for the IIR cascade, whose matrix is ``C^T C``).

:func:`cel_fused` runs the whole inference layer (curvedness, ``tanh``, ``S``,
bilinear ARM lookup with border clamping and ``align_corners=True``, and
compositing) in one pass over the pixels after the smoothing.
"""
from __future__ import annotations

import functools
import math
import os
import threading
from typing import Any, Sequence

import torch

__all__ = [
    "NUMBA_AVAILABLE",
    "FIR_MAX_RADIUS",
    "IIR_ERROR_BOUND",
    "fast_applicable",
    "curvedness_fast",
    "cel_fused",
    "iir_coefficients",
    "uses_iir",
    "gbuffer_split",
]

try:  # numba is the optional ``fast`` extra
    import numba as _nb
    import numpy as _np

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover - exercised by monkeypatching the flag
    _nb = None  # type: ignore[assignment]
    _np = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

#: Kernels with a radius up to this run as the exact FIR filter; larger ones as the IIR Gaussian.
FIR_MAX_RADIUS = 12
#: Tested bound of the IIR path: max |L_iir - L_ref| / max L_ref.
IIR_ERROR_BOUND = 0.08
# Keep NaN/inf semantics (no nnan/ninf): the kernels test finiteness to contain broken normals.
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
_KERNELS: dict[str, Any] = {}


def _build_kernels() -> dict[str, Any]:  # noqa: C901 - one closure per kernel, compiled once
    """Compile-on-first-call numba kernels (built lazily so importing stays cheap)."""
    if _KERNELS:
        return _KERNELS
    nb = _nb
    np = _np
    pjit = nb.njit(fastmath=_FASTMATH, cache=True, parallel=True, nogil=True, error_model="numpy")

    @pjit
    def prepare(normal, mask, X, gate):  # pragma: no cover - numba
        # X (4, H+2, W+2) zero on the ring; gate (H, W) = contained mask > 0
        H, W = mask.shape
        for i in nb.prange(H):
            for j in range(W):
                nx = normal[0, i, j]
                ny = normal[1, i, j]
                nz = normal[2, i, j]
                mm = mask[i, j]
                if math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz) and math.isfinite(mm):
                    X[0, i + 1, j + 1] = mm
                    X[1, i + 1, j + 1] = mm * nx
                    X[2, i + 1, j + 1] = mm * ny
                    X[3, i + 1, j + 1] = mm * nz
                    gate[i, j] = 1.0 if mm > 0 else 0.0
                else:
                    X[0, i + 1, j + 1] = 0.0
                    X[1, i + 1, j + 1] = 0.0
                    X[2, i + 1, j + 1] = 0.0
                    X[3, i + 1, j + 1] = 0.0
                    gate[i, j] = 0.0

    @pjit
    def fir(X, g, Y):  # pragma: no cover - numba
        # Separable FIR with zero padding outside the (C, Hp, Wp) domain. Strips of S rows:
        # the vertical pass runs in column chunks (the chunk's rows stay in L1) into a
        # padded strip buffer, which the horizontal pass then reads from cache. Inner loops
        # index pre-offset views with the bare loop variable so they vectorise.
        C, Hp, Wp = X.shape
        r = (g.shape[0] - 1) // 2
        S = 32
        CW = 256
        ns = (Hp + S - 1) // S
        for idx in nb.prange(C * ns):
            c = idx // ns
            i0 = (idx % ns) * S
            i1 = min(i0 + S, Hp)
            V = np.zeros((S, Wp + 2 * r), dtype=X.dtype)
            g0 = g[r]
            for j0 in range(0, Wp, CW):
                cw = min(CW, Wp - j0)
                for i in range(i0, i1):
                    acc = V[i - i0, r + j0:r + j0 + cw]
                    src = X[c, i, j0:j0 + cw]
                    for j in range(cw):
                        acc[j] = g0 * src[j]
                    for k in range(1, r + 1):
                        w = g[r + k]
                        if i - k >= 0 and i + k < Hp:
                            a = X[c, i - k, j0:j0 + cw]
                            b = X[c, i + k, j0:j0 + cw]
                            for j in range(cw):
                                acc[j] += w * (a[j] + b[j])
                        elif i - k >= 0:
                            a = X[c, i - k, j0:j0 + cw]
                            for j in range(cw):
                                acc[j] += w * a[j]
                        elif i + k < Hp:
                            b = X[c, i + k, j0:j0 + cw]
                            for j in range(cw):
                                acc[j] += w * b[j]
            for i in range(i0, i1):
                buf = V[i - i0]
                dst = Y[c, i]
                mid = buf[r:r + Wp]
                for j in range(Wp):
                    dst[j] = g0 * mid[j]
                for k in range(1, r + 1):
                    w = g[r + k]
                    left = buf[r - k:r - k + Wp]
                    right = buf[r + k:r + k + Wp]
                    for j in range(Wp):
                        dst[j] += w * (left[j] + right[j])

    @pjit
    def iir(X, coef, ext, Y):  # pragma: no cover - numba
        # Young-van Vliet: causal then anti-causal 3rd-order recursion, vertical (vectorised
        # across columns) then horizontal (vectorised across a block of rows).
        C, Hp, Wp = X.shape
        bb = coef[0]
        a1 = coef[1]
        a2 = coef[2]
        a3 = coef[3]
        CH = 64
        nch = (Wp + CH - 1) // CH
        n = Hp + ext
        for idx in nb.prange(C * nch):
            c = idx // nch
            j0 = (idx % nch) * CH
            cw = min(CH, Wp - j0)
            w = np.zeros((n + 6, CH), dtype=X.dtype)  # 3 rows of zero history on each side
            for i in range(n):
                w0 = w[i + 3]
                w1 = w[i + 2]
                w2 = w[i + 1]
                w3 = w[i]
                if i < Hp:
                    xr = X[c, i, j0:j0 + cw]
                    for jj in range(cw):
                        w0[jj] = bb * xr[jj] + a1 * w1[jj] + a2 * w2[jj] + a3 * w3[jj]
                else:
                    for jj in range(cw):
                        w0[jj] = a1 * w1[jj] + a2 * w2[jj] + a3 * w3[jj]
            for i in range(n - 1, -1, -1):  # in place: row i+3 becomes the output
                w0 = w[i + 3]
                w1 = w[i + 4]
                w2 = w[i + 5]
                w3 = w[i + 6]
                if i < Hp:
                    yr = Y[c, i, j0:j0 + cw]
                    for jj in range(cw):
                        v = bb * w0[jj] + a1 * w1[jj] + a2 * w2[jj] + a3 * w3[jj]
                        w0[jj] = v
                        yr[jj] = v
                else:
                    for jj in range(cw):
                        w0[jj] = bb * w0[jj] + a1 * w1[jj] + a2 * w2[jj] + a3 * w3[jj]
        RB = 16
        nrb = (Hp + RB - 1) // RB
        m = Wp + ext
        for idx in nb.prange(C * nrb):
            c = idx // nrb
            i0 = (idx % nrb) * RB
            nr = min(RB, Hp - i0)
            w = np.zeros((m + 6, RB), dtype=X.dtype)
            for rr in range(nr):  # transpose the block in
                src = Y[c, i0 + rr]
                for j in range(Wp):
                    w[j + 3, rr] = src[j]
            for j in range(m):
                w0 = w[j + 3]
                w1 = w[j + 2]
                w2 = w[j + 1]
                w3 = w[j]
                for rr in range(RB):
                    w0[rr] = bb * w0[rr] + a1 * w1[rr] + a2 * w2[rr] + a3 * w3[rr]
            for j in range(m - 1, -1, -1):
                w0 = w[j + 3]
                w1 = w[j + 4]
                w2 = w[j + 5]
                w3 = w[j + 6]
                for rr in range(RB):
                    w0[rr] = bb * w0[rr] + a1 * w1[rr] + a2 * w2[rr] + a3 * w3[rr]
            for rr in range(nr):  # and back out
                dst = Y[c, i0 + rr]
                for j in range(Wp):
                    dst[j] = w[j + 3, rr]

    @pjit
    def normalise(Y, eps_m, one, N):  # pragma: no cover - numba
        # scalars arrive typed like the arrays: a float64 literal would promote float32 loops
        _, Hp, Wp = Y.shape
        for i in nb.prange(Hp):
            for j in range(Wp):
                m = Y[0, i, j]
                inv = one / (m if m > eps_m else eps_m)
                N[0, i, j] = Y[1, i, j] * inv
                N[1, i, j] = Y[2, i, j] * inv
                N[2, i, j] = Y[3, i, j] * inv

    # The |J|^2 row loop below is written out in both curv and cel on purpose: as a
    # shared helper returning the row, the cel kernel ran 1.5x slower (measured).
    @pjit
    def curv(N, gate, eps2, half, L):  # pragma: no cover - numba
        H, W = gate.shape
        zero = half - half
        for i in nb.prange(H):
            sq = np.zeros(W, dtype=N.dtype)
            for c in range(3):
                rgt = N[c, i + 1, 2:]
                lft = N[c, i + 1, :-2]
                dn = N[c, i + 2, 1:-1]
                up = N[c, i, 1:-1]
                for j in range(W):
                    jx = half * (rgt[j] - lft[j])
                    jy = half * (dn[j] - up[j])
                    sq[j] += jx * jx + jy * jy
            gi = gate[i]
            li = L[i]
            for j in range(W):
                v = sq[j]
                li[j] = math.sqrt(v) if (v > eps2 and gi[j] > zero) else zero

    @pjit
    def curv_backward(Y, N, gate, gL, eps_m, eps2, half, A, GF):  # pragma: no cover - numba
        # A (6, Hp, Wp) zero: dL/dJ scaled by the incoming gradient, on the interior
        H, W = gate.shape
        _, Hp, Wp = Y.shape
        zero = half - half
        one = half + half
        for i in nb.prange(H):
            for j in range(W):
                sq = zero
                for c in range(3):
                    jx = half * (N[c, i + 1, j + 2] - N[c, i + 1, j])
                    jy = half * (N[c, i + 2, j + 1] - N[c, i, j + 1])
                    sq += jx * jx + jy * jy
                if sq > eps2 and gate[i, j] > zero:
                    k = gL[i, j] / math.sqrt(sq)
                    for c in range(3):
                        A[c, i + 1, j + 1] = k * half * (N[c, i + 1, j + 2] - N[c, i + 1, j])
                        A[3 + c, i + 1, j + 1] = k * half * (N[c, i + 2, j + 1] - N[c, i, j + 1])
        for y in nb.prange(Hp):
            for x in range(Wp):
                m = Y[0, y, x]
                big = m > eps_m
                inv = one / (m if big else eps_m)
                gm = zero
                for c in range(3):
                    gn = zero
                    if x >= 1:
                        gn += half * A[c, y, x - 1]
                    if x + 1 < Wp:
                        gn -= half * A[c, y, x + 1]
                    if y >= 1:
                        gn += half * A[3 + c, y - 1, x]
                    if y + 1 < Hp:
                        gn -= half * A[3 + c, y + 1, x]
                    GF[c + 1, y, x] = gn * inv
                    gm -= gn * N[c, y, x] * inv
                GF[0, y, x] = gm if big else zero

    @pjit
    def input_grads(normal, mask, GX, gnormal, gmask):  # pragma: no cover - numba
        H, W = mask.shape
        for i in nb.prange(H):
            for j in range(W):
                nx = normal[0, i, j]
                ny = normal[1, i, j]
                nz = normal[2, i, j]
                mm = mask[i, j]
                if math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz) and math.isfinite(mm):
                    g1 = GX[1, i + 1, j + 1]
                    g2 = GX[2, i + 1, j + 1]
                    g3 = GX[3, i + 1, j + 1]
                    gnormal[0, i, j] = mm * g1
                    gnormal[1, i, j] = mm * g2
                    gnormal[2, i, j] = mm * g3
                    gmask[i, j] = GX[0, i + 1, j + 1] + nx * g1 + ny * g2 + nz * g3
                else:
                    gnormal[0, i, j] = 0.0
                    gnormal[1, i, j] = 0.0
                    gnormal[2, i, j] = 0.0
                    gmask[i, j] = 0.0

    # Rational minimax tanh (as in Eigen): |error| < 4e-7 in float32, 3e-8 in float64, and
    # unlike math.tanh it vectorises (no SVML here).
    TA = (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05, 5.12229709037114e-08,
          -8.60467152213735e-11, 2.00018790482477e-13, -2.76076847742355e-16)
    TB = (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06)

    @nb.njit(fastmath=_FASTMATH, cache=True, nogil=True, error_model="numpy", inline="always")
    def tanh_r(x):  # pragma: no cover - numba
        x = min(max(x, -9.0), 9.0)  # evaluated in float64 (still vectorised), exact enough for both
        x2 = x * x
        p = ((((((TA[6] * x2 + TA[5]) * x2 + TA[4]) * x2 + TA[3]) * x2 + TA[2]) * x2 + TA[1]) * x2 + TA[0]) * x
        q = ((TB[3] * x2 + TB[2]) * x2 + TB[1]) * x2 + TB[0]
        return p / q

    @pjit
    def cel(N, gate, conv, mask, eps2, inv_scale, half, tex, bg, out):  # pragma: no cover - numba
        # L -> tanh -> S -> bilinear ARM (border, align_corners) -> composite, row by row
        zero = half - half
        one = half + half
        H, W = gate.shape
        C, th, tw = tex.shape
        flat = tex.reshape(C, th * tw)
        Co = out.shape[0]
        sx = half * (tw - 1)
        sy = half * (th - 1)
        for i in nb.prange(H):
            sq = np.zeros(W, dtype=N.dtype)
            for c in range(3):
                rgt = N[c, i + 1, 2:]
                lft = N[c, i + 1, :-2]
                dn = N[c, i + 2, 1:-1]
                up = N[c, i, 1:-1]
                for j in range(W):
                    jx = half * (rgt[j] - lft[j])
                    jy = half * (dn[j] - up[j])
                    sq[j] += jx * jx + jy * jy
            gi = gate[i]
            c1 = conv[0, i]
            c2 = conv[1, i]
            mi = mask[i]
            i00 = np.empty(W, dtype=np.int64)
            i01 = np.empty(W, dtype=np.int64)
            i10 = np.empty(W, dtype=np.int64)
            i11 = np.empty(W, dtype=np.int64)
            fxs = np.empty(W, dtype=N.dtype)
            fys = np.empty(W, dtype=N.dtype)
            for j in range(W):
                v = sq[j]
                t = tanh_r(math.sqrt(max(v, zero)) * inv_scale)
                ln = t if (v > eps2 and gi[j] > zero) else zero
                d1 = c1[j]
                d2 = c2[j]
                s1 = d1 * ln if math.isfinite(d1) else zero
                s2 = d2 * ln if math.isfinite(d2) else zero
                x = min(max((s1 + one) * sx, zero), sx + sx)
                y = min(max((one - s2) * sy, zero), sy + sy)
                xf = math.floor(x)
                yf = math.floor(y)
                x0 = int(xf)
                y0 = int(yf)
                x1 = min(x0 + 1, tw - 1)
                y1 = min(y0 + 1, th - 1)
                fxs[j] = x - xf
                fys[j] = y - yf
                i00[j] = y0 * tw + x0
                i01[j] = y0 * tw + x1
                i10[j] = y1 * tw + x0
                i11[j] = y1 * tw + x1
            for c in range(Co):
                t = flat[c if C > 1 else 0]
                b = bg[c]
                o = out[c, i]
                for j in range(W):
                    fx = fxs[j]
                    fy = fys[j]
                    v = (one - fy) * ((one - fx) * t[i00[j]] + fx * t[i01[j]]) \
                        + fy * ((one - fx) * t[i10[j]] + fx * t[i11[j]])
                    m = mi[j]
                    o[j] = v * m + b * (one - m)

    @pjit
    def gbuffer_split(st0, st1, thr, normal, position, depth, k, conv, mask):  # pragma: no cover - numba
        # GL read-back (B, h, w, 4) bottom-up, (n, k1) and (p, k2) -> the GBuffer fields,
        # channels first, row 0 at the top, in one pass (see render/rasterizer.py).
        B, h, w, _ = st0.shape
        for idx in nb.prange(B * h):
            b = idx // h
            y = idx % h
            sy = h - 1 - y
            for x in range(w):
                nx = st0[b, sy, x, 0]
                ny = st0[b, sy, x, 1]
                nz = st0[b, sy, x, 2]
                k1 = st0[b, sy, x, 3]
                k2 = st1[b, sy, x, 3]
                normal[b, 0, y, x] = nx
                normal[b, 1, y, x] = ny
                normal[b, 2, y, x] = nz
                position[b, 0, y, x] = st1[b, sy, x, 0]
                position[b, 1, y, x] = st1[b, sy, x, 1]
                position[b, 2, y, x] = st1[b, sy, x, 2]
                depth[b, 0, y, x] = -st1[b, sy, x, 2]
                k[b, 0, y, x] = k1
                k[b, 1, y, x] = k2
                mask[b, 0, y, x] = 1.0 if (nx != 0.0 or ny != 0.0 or nz != 0.0) else 0.0
                lk = math.sqrt(k1 * k1 + k2 * k2)
                if lk >= thr and lk > 0.0:
                    conv[b, 0, y, x] = k1 / lk
                    conv[b, 1, y, x] = k2 / lk
                else:
                    conv[b, 0, y, x] = 0.0
                    conv[b, 1, y, x] = 0.0

    _KERNELS.update(gbuffer_split=gbuffer_split, prepare=prepare, fir=fir, iir=iir, normalise=normalise, curv=curv,
                    curv_backward=curv_backward, input_grads=input_grads, cel=cel)
    return _KERNELS


# ----------------------------------------------------------------------------- filters
@functools.lru_cache(maxsize=64)
def iir_coefficients(sigma: float) -> tuple[float, float, float, float, int]:
    """``(B, a1, a2, a3, extension)`` of the Young-van Vliet recursive Gaussian for ``sigma``.

    ``q`` starts from the paper's fit and is calibrated (bisection) so that the
    forward-backward impulse response has variance ``sigma^2`` exactly;
    ``extension`` is how far past the border the causal pass runs so that the
    anti-causal pass starts from a decayed state.
    """
    import numpy as np

    def coef(q: float) -> tuple[float, float, float, float]:
        b0 = 1.57825 + 2.44413 * q + 1.4281 * q**2 + 0.422205 * q**3
        b1 = 2.44413 * q + 2.85619 * q**2 + 1.26661 * q**3
        b2 = -(1.4281 * q**2 + 1.26661 * q**3)
        b3 = 0.422205 * q**3
        return 1.0 - (b1 + b2 + b3) / b0, b1 / b0, b2 / b0, b3 / b0

    ext = int(math.ceil(6 * sigma)) + 8

    def response(q: float) -> np.ndarray:
        bb, a1, a2, a3 = coef(q)
        n = 2 * ext + 1
        x = np.zeros(n + 2 * ext)
        x[ext + ext] = 1.0
        w = np.zeros_like(x)
        for i in range(len(x)):
            w[i] = bb * x[i] + a1 * (w[i - 1] if i >= 1 else 0) + a2 * (w[i - 2] if i >= 2 else 0) \
                + a3 * (w[i - 3] if i >= 3 else 0)
        y = np.zeros_like(x)
        for i in range(len(x) - 1, -1, -1):
            y[i] = bb * w[i] + a1 * (y[i + 1] if i + 1 < len(x) else 0) + a2 * (y[i + 2] if i + 2 < len(x) else 0) \
                + a3 * (y[i + 3] if i + 3 < len(x) else 0)
        return y

    def variance(q: float) -> float:
        y = response(q)
        t = np.arange(len(y)) - 2 * ext
        return float((y * t * t).sum() / y.sum())

    lo, hi = 0.05, 2.0 * sigma + 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if variance(mid) < sigma * sigma:
            lo = mid
        else:
            hi = mid
    bb, a1, a2, a3 = coef(0.5 * (lo + hi))
    return bb, a1, a2, a3, ext


def _smooth(X: Any, sigma: float, truncate: float, g: Any) -> Any:
    """Separable Gaussian of a ``(C, Hp, Wp)`` numpy stack (zero padding outside), new array."""
    Y = _np.empty_like(X)
    _smooth_into(X, Y, sigma, g)
    return Y


def _consts() -> tuple[float, float]:
    from .relief import _MASS_EPS, _NORM_EPS

    return _MASS_EPS, _NORM_EPS * _NORM_EPS


def _tracing() -> bool:
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return True
    if torch.onnx.is_in_onnx_export():
        return True
    compiler = getattr(torch, "compiler", None)
    if compiler is not None:
        if getattr(compiler, "is_compiling", lambda: False)():
            return True
        if getattr(compiler, "is_exporting", lambda: False)():
            return True
    return False


def fast_applicable(normal: torch.Tensor, mask: torch.Tensor) -> bool:
    """Whether ``backend="auto"`` may take the numba path for these (validated) tensors."""
    if not NUMBA_AVAILABLE:
        return False
    if type(normal) is not torch.Tensor or type(mask) is not torch.Tensor:  # fake / functional tensors
        return False
    if normal.device.type != "cpu" or mask.device.type != "cpu":
        return False
    if normal.dtype not in (torch.float32, torch.float64):
        return False
    return not _tracing()


def _gaussian(sigma: float, truncate: float, dtype: torch.dtype) -> Any:
    from .relief import gaussian_kernels1d

    return gaussian_kernels1d(sigma, truncate, dtype=dtype)[0].numpy()


_WORKSPACE = threading.local()


def _workspace(H: int, W: int, dtype: Any) -> dict[str, Any]:
    """Scratch arrays reused across calls of one shape (fresh multi-MB allocations cost
    more in page faults than the kernels themselves); one set per thread."""
    np = _np
    key = (H, W, np.dtype(dtype).str)
    ws = getattr(_WORKSPACE, "buffers", None)
    if ws is None or ws.get("key") != key:
        shp = (H + 2, W + 2)
        ws = {
            "key": key,
            "X": np.zeros((4, *shp), dtype=dtype),  # its one-pixel ring stays 0
            "Y": np.empty((4, *shp), dtype=dtype),
            "N": np.empty((3, *shp), dtype=dtype),
            "gate": np.empty((H, W), dtype=dtype),
        }
        _WORKSPACE.buffers = ws
    return ws


def uses_iir(radius: int, height: int, width: int) -> bool:
    """Whether the recursive Gaussian replaces the FIR kernel of this radius on this image.

    Only for long kernels on images several kernels wide: on small images the
    exact FIR is cheap, and the recursive filter's infinite tails differ most
    from the reference's kernel truncated at ``radius``.
    """
    return radius > FIR_MAX_RADIUS and min(height, width) > 4 * radius


def _smooth_into(X: Any, Y: Any, sigma: float, g: Any) -> None:
    k = _build_kernels()
    r = (g.shape[0] - 1) // 2
    if not uses_iir(r, X.shape[1] - 2, X.shape[2] - 2):
        k["fir"](X, g, Y)
    else:
        bb, a1, a2, a3, ext = iir_coefficients(float(sigma))
        k["iir"](X, _np.array([bb, a1, a2, a3], dtype=X.dtype), ext, Y)


def _forward_item(normal: Any, mask: Any, sigma: float, truncate: float, g: Any) -> tuple[Any, Any, Any, Any]:
    """Smoothed stack Y, normalised normals N and the gate for one image (numpy, workspace views)."""
    k = _build_kernels()
    H, W = mask.shape
    ws = _workspace(H, W, normal.dtype)
    X, Y, N, gate = ws["X"], ws["Y"], ws["N"], ws["gate"]
    k["prepare"](normal, mask, X, gate)
    _smooth_into(X, Y, sigma, g)
    k["normalise"](Y, Y.dtype.type(_consts()[0]), Y.dtype.type(1.0), N)
    return Y, N, gate, X


class _CurvednessFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
        k = _build_kernels()
        normal_c = normal.detach().contiguous()
        mask_c = mask.detach().to(normal.dtype).contiguous()
        B, _, H, W = normal_c.shape
        g = _gaussian(sigma, truncate, normal.dtype)
        out = torch.empty((B, 1, H, W), dtype=normal.dtype)
        _, eps2 = _consts()
        nn_, mm_, oo = normal_c.numpy(), mask_c.numpy(), out.numpy()
        for b in range(B):
            _, N, gate, _ = _forward_item(nn_[b], mm_[b, 0], sigma, truncate, g)
            k["curv"](N, gate, N.dtype.type(eps2), N.dtype.type(0.5), oo[b, 0])
        ctx.save_for_backward(normal_c, mask_c)
        ctx.params = (sigma, truncate, mask.dtype)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, gout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        normal_c, mask_c = ctx.saved_tensors
        sigma, truncate, mask_dtype = ctx.params
        k = _build_kernels()
        np = _np
        B, _, H, W = normal_c.shape
        g = _gaussian(sigma, truncate, normal_c.dtype)
        eps_m, eps2 = _consts()
        gout_c = gout.detach().to(normal_c.dtype).contiguous().numpy()
        gnormal = torch.empty_like(normal_c)
        gmask = torch.empty_like(mask_c)
        nn_, mm_ = normal_c.numpy(), mask_c.numpy()
        for b in range(B):
            Y, N, gate, _ = _forward_item(nn_[b], mm_[b, 0], sigma, truncate, g)
            A = np.zeros((6, H + 2, W + 2), dtype=Y.dtype)
            GF = np.empty_like(Y)
            t = Y.dtype.type
            k["curv_backward"](Y, N, gate, gout_c[b, 0], t(eps_m), t(eps2), t(0.5), A, GF)
            GX = _smooth(GF, sigma, truncate, g)
            k["input_grads"](nn_[b], mm_[b, 0], GX, gnormal.numpy()[b], gmask.numpy()[b, 0])
        gn = gnormal if ctx.needs_input_grad[0] else None
        gm = gmask.to(mask_dtype) if ctx.needs_input_grad[1] else None
        return gn, gm, None, None


def curvedness_fast(normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float) -> torch.Tensor:
    """Curvedness on the numba path; inputs already validated (CPU, float32/float64).

    Equal to :func:`torch_arelief.relief.curvedness_reference` up to rounding for
    kernel radii ``<= FIR_MAX_RADIUS`` and within ``IIR_ERROR_BOUND`` above;
    differentiable w.r.t. ``normal`` and ``mask`` (no double backward).
    """
    return _CurvednessFn.apply(normal, mask, float(sigma), float(truncate))


def cel_fused(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    texture: torch.Tensor,
    sigma: float,
    scale: float,
    truncate: float,
    background: float | Sequence[float],
) -> torch.Tensor | None:
    """The whole cel-shading layer in one fused pass (inference: no autograd).

    Returns ``None`` when this configuration is not covered (the caller then
    composes the torch ops): textures of 1 or 3 channels, a grey or colour
    background (not RGBA output).
    """
    np = _np
    C = int(texture.shape[0])
    bg = torch.as_tensor(background, dtype=torch.float64).flatten()
    if C not in (1, 3) or bg.numel() not in (1, 3) or not bool(torch.isfinite(bg).all()):
        return None
    co = max(C, int(bg.numel()))
    if bg.numel() == 1:
        bg = bg.expand(co)
    elif C == 3 and bg.numel() != 3:
        return None
    dtype = normal.dtype
    k = _build_kernels()
    B, _, H, W = normal.shape
    nn_ = normal.detach().contiguous().numpy()
    mm_ = mask.detach().to(dtype).contiguous().numpy()
    cc_ = convexity.detach().to(dtype).contiguous().numpy()
    tex = texture.detach().to(dtype).contiguous().numpy()
    bgn = bg.to(dtype).contiguous().numpy()
    g = _gaussian(sigma, truncate, dtype)
    _, eps2 = _consts()
    out = torch.empty((B, co, H, W), dtype=dtype)
    oo = out.numpy()
    for b in range(B):
        _, N, gate, _ = _forward_item(nn_[b], mm_[b, 0], sigma, truncate, g)
        t = N.dtype.type
        k["cel"](N, gate, cc_[b], mm_[b, 0], t(eps2), t(1.0 / scale), t(0.5), tex, bgn, oo[b])
    return out


def gbuffer_split(st0: Any, st1: Any, planar_threshold: float) -> dict[str, torch.Tensor]:
    """The rasterizer's two float32 read-backs -> GBuffer fields in one fused pass (no supersampling)."""
    B, h, w, _ = st0.shape
    out = {name: torch.empty((B, c, h, w), dtype=torch.float32)
           for name, c in (("normal", 3), ("position", 3), ("depth", 1), ("curvature", 2), ("convexity", 2), ("mask", 1))}
    _build_kernels()["gbuffer_split"](
        st0, st1, _np.float32(planar_threshold), *(out[n].numpy() for n in ("normal", "position", "depth", "curvature", "convexity", "mask"))
    )
    return out


def _cpu_threads() -> int:
    return max(1, os.cpu_count() or 1)
