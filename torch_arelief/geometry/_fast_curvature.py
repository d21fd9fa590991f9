"""The numba kernel of :class:`~torch_arelief.geometry.dynamic_curvature.CurvatureOperator`.

The same osculating-quadric fit as the torch code (``_compute`` with no
tensor smoothing), one vertex per loop iteration over its whole k-ring held
as CSR rows: the 17 sums of the normal equations stay in registers, so a
5-ring (about 90 neighbours per vertex) costs one read of each neighbour's
position and normal instead of the torch path's ~40 full passes over a
``(K, V)`` table. For CPU inference (no autograd); tested equal to the torch
path up to rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

try:  # numba is the optional ``fast`` extra
    import numba as nb

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover
    nb = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

__all__ = ["NUMBA_AVAILABLE", "fit_frames"]

#: Fast-math without the no-NaN/no-Inf assumptions (a failed fit must still be seen as non-finite):
#: reassociation lets the neighbour sums vectorise.
_FASTMATH = {"reassoc", "contract", "arcp", "nsz", "afn"}

if NUMBA_AVAILABLE:
    _njit_parallel = nb.njit(parallel=True, cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)
    _njit_inline = nb.njit(inline="always", cache=True, nogil=True, error_model="numpy", fastmath=_FASTMATH)
    _prange = nb.prange
else:  # pragma: no cover

    def _njit_parallel(f: Any) -> Any:
        return f

    _njit_inline = _njit_parallel
    _prange = range


#: Vertices per parallel work item.
_BLOCK = 256


@_njit_parallel
def _normals(x, faces, vf_ptr, vf_idx, nrm, area):  # pragma: no cover - jitted
    """Area-weighted unit vertex normals ``(V, 3)`` (0 where undefined) and vertex areas ``(V,)``
    (a third of the incident triangles' areas), as the torch ``_normals``."""
    V = x.shape[0]
    zero = x.dtype.type(0.0)
    for i in _prange(V):
        s0 = s1 = s2 = sa = zero
        for q in range(vf_ptr[i], vf_ptr[i + 1]):
            f = vf_idx[q]
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            e0, e1, e2 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
            g0, g1, g2 = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
            c0, c1, c2 = e1 * g2 - e2 * g1, e2 * g0 - e0 * g2, e0 * g1 - e1 * g0
            s0 += c0
            s1 += c1
            s2 += c2
            sa += np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        ln = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        if ln > zero:
            nrm[i, 0], nrm[i, 1], nrm[i, 2] = s0 / ln, s1 / ln, s2 / ln
        else:
            nrm[i, 0] = nrm[i, 1] = nrm[i, 2] = zero
        area[i] = sa / 6


@_njit_parallel
def _fit(x, nrm, area, indptr, indices, ptr1, ring1, referenced, same_side, k1, k2, bad):  # pragma: no cover - jitted
    """Fill ``k1, k2, bad`` ``(V,)`` of one frame from positions ``x`` and unit normals ``nrm`` ``(V, 3)``."""
    V = x.shape[0]
    nblk = (V + _BLOCK - 1) // _BLOCK
    for blk in _prange(nblk):
        # The small solve arrays once per block: an allocation per vertex costs more than the fit.
        A = np.empty((5, 5))
        b = np.empty(5)
        Lm = np.empty((5, 5))
        y = np.empty(5)
        sol = np.empty(5)
        for i in range(blk * _BLOCK, min(V, (blk + 1) * _BLOCK)):
            k1[i], k2[i], bad[i] = _vertex(
                x,
                nrm,
                area[i],
                indptr[i],
                indptr[i + 1],
                indices,
                ptr1[i],
                ptr1[i + 1],
                ring1,
                referenced[i],
                same_side,
                i,
                A,
                b,
                Lm,
                y,
                sol,
            )


@_njit_inline
def _sums(x, nrm, lo, hi, indices, p0, p1, p2, n0, n1, n2, a0, a1, a2, c0, c1, c2, inv_s, filt):  # pragma: no cover
    """The 17 sums of the normal equations of ``w = a u^2 + b uv + c v^2 + d u + e v`` over
    ``indices[lo:hi]``, and the number of neighbours facing the vertex's side.

    Branch-free, so that it vectorises: with ``filt`` a neighbour facing away gets a zero
    offset, which adds nothing to the normal equations.
    """
    zero32 = x.dtype.type(0.0)
    u4 = u3v = u2v2 = uv3 = v4 = u3 = u2v = uv2 = v3 = u2 = uv = v2 = zero32
    bu2 = buv = bv2 = bu = bv = zero32
    kept = 0
    for q in range(lo, hi):
        j = indices[q]
        facing = nrm[j, 0] * n0 + nrm[j, 1] * n1 + nrm[j, 2] * n2 > zero32
        kept += facing
        kp = inv_s if (facing or not filt) else zero32
        d0 = (x[j, 0] - p0) * kp
        d1 = (x[j, 1] - p1) * kp
        d2 = (x[j, 2] - p2) * kp
        u = d0 * a0 + d1 * a1 + d2 * a2
        v = d0 * c0 + d1 * c1 + d2 * c2
        w = d0 * n0 + d1 * n1 + d2 * n2
        uu = u * u
        uvp = u * v
        vv = v * v
        u4 += uu * uu
        u3v += uu * uvp
        u2v2 += uu * vv
        uv3 += uvp * vv
        v4 += vv * vv
        u3 += uu * u
        u2v += uu * v
        uv2 += vv * u
        v3 += vv * v
        u2 += uu
        uv += uvp
        v2 += vv
        bu2 += w * uu
        buv += w * uvp
        bv2 += w * vv
        bu += w * u
        bv += w * v
    return (u4, u3v, u2v2, uv3, v4, u3, u2v, uv2, v3, u2, uv, v2, bu2, buv, bv2, bu, bv, kept)


@_njit_inline
def _vertex(
    x, nrm, area, lo, hi, indices, lo1, hi1, ring1, referenced, same_side, i, A, b, Lm, y, sol
):  # pragma: no cover
    """``(k1, k2, bad)`` of vertex ``i`` from its ring ``indices[lo:hi]`` (see the torch ``_compute``)."""
    zero32 = x.dtype.type(0.0)
    one32 = x.dtype.type(1.0)
    cnt = hi - lo
    n0, n1, n2 = nrm[i, 0], nrm[i, 1], nrm[i, 2]
    p0, p1, p2 = x[i, 0], x[i, 1], x[i, 2]
    # Duff et al. 2017 tangent frame, as in the torch code.
    sg = one32 if n2 >= zero32 else -one32
    ia = -one32 / (sg + n2)
    bb = n0 * n1 * ia
    a0, a1, a2 = one32 + sg * n0 * n0 * ia, sg * bb, -sg * n0
    c0, c1, c2 = bb, sg + n1 * n1 * ia, -n1
    # The fit's length unit: the mean one-ring edge length (any unit gives the same fit; this one
    # keeps every sum of order one in float32 and the ridge below relative).
    s = zero32
    for q in range(lo1, hi1):
        j = ring1[q]
        d0 = x[j, 0] - p0
        d1 = x[j, 1] - p1
        d2 = x[j, 2] - p2
        s += np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    s = s / max(hi1 - lo1, 1)
    if cnt < 3 or not referenced or not s > zero32 or not area > zero32:
        return 0.0, 0.0, True
    inv_s = one32 / s
    m = _sums(x, nrm, lo, hi, indices, p0, p1, p2, n0, n1, n2, a0, a1, a2, c0, c1, c2, inv_s, same_side)
    if same_side and m[17] < 5:
        # Fewer than 5 neighbours face our side (a sliver): fit them all, as libigl does.
        m = _sums(x, nrm, lo, hi, indices, p0, p1, p2, n0, n1, n2, a0, a1, a2, c0, c1, c2, inv_s, False)
    u4, u3v, u2v2, uv3, v4, u3, u2v, uv2, v3, u2, uv, v2, bu2, buv, bv2, bu, bv = m[:17]
    # The 5x5 system in float64, upper triangle (A[r, c], r <= c).
    A[0, 0], A[0, 1], A[0, 2], A[0, 3], A[0, 4] = u4, u3v, u2v2, u3, u2v
    A[1, 1], A[1, 2], A[1, 3], A[1, 4] = u2v2, uv3, u2v, uv2
    A[2, 2], A[2, 3], A[2, 4] = v4, uv2, v3
    A[3, 3], A[3, 4] = u2, uv
    A[4, 4] = v2
    b[0], b[1], b[2], b[3], b[4] = bu2, buv, bv2, bu, bv
    if cnt < 5:
        # Boundary vertices: keep the estimated normal, fit the quadratic terms only.
        for r in range(3, 5):
            for c in range(5):
                A[min(r, c), max(r, c)] = 0.0
            A[r, r] = 1.0
            b[r] = 0.0
    ridge = 1e-7 * (A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4])
    for r in range(5):
        A[r, r] += ridge
    ok = True
    for c in range(5):
        sd = A[c, c]
        for k in range(c):
            sd -= Lm[c, k] * Lm[c, k]
        if not sd > 1e-30:
            ok = False
            sd = 1e-30
        Lm[c, c] = np.sqrt(sd)
        for r in range(c + 1, 5):
            sr = A[c, r]
            for k in range(c):
                sr -= Lm[r, k] * Lm[c, k]
            Lm[r, c] = sr / Lm[c, c]
    for r in range(5):
        sr = b[r]
        for k in range(r):
            sr -= Lm[r, k] * y[k]
        y[r] = sr / Lm[r, r]
    for r in range(4, -1, -1):
        sr = y[r]
        for k in range(r + 1, 5):
            sr -= Lm[k, r] * sol[k]
        sol[r] = sr / Lm[r, r]
    qa, qb, qc, qd, qe = sol[0], sol[1], sol[2], sol[3], sol[4]
    inv_s64 = 1.0 / np.float64(s)
    m0, m1, m2 = np.float64(n0), np.float64(n1), np.float64(n2)
    fuu, fuv, fvv = 2.0 * qa * inv_s64, qb * inv_s64, 2.0 * qc * inv_s64
    E, F, G = 1.0 + qd * qd, qd * qe, 1.0 + qe * qe
    rg = 1.0 / np.sqrt(1.0 + qd * qd + qe * qe)
    L, M, N = -fuu * rg, -fuv * rg, -fvv * rg
    idet = 1.0 / (E * G - F * F)
    iE, iF, iG = G * idet, -F * idet, E * idet
    p11, p12, p21, p22 = iE * L + iF * M, iE * M + iF * N, iF * L + iG * M, iF * M + iG * N
    q11 = p11 * iE + p12 * iF
    q12 = p11 * iF + p12 * iG
    q22 = p21 * iF + p22 * iG
    xu0, xu1, xu2 = a0 + qd * m0, a1 + qd * m1, a2 + qd * m2
    xv0, xv1, xv2 = c0 + qe * m0, c1 + qe * m1, c2 + qe * m2
    f0, f1, f2 = m0 - qd * a0 - qe * c0, m1 - qd * a1 - qe * c1, m2 - qd * a2 - qe * c2
    fl = 1.0 / np.sqrt(max(f0 * f0 + f1 * f1 + f2 * f2, 1e-30))
    f0, f1, f2 = f0 * fl, f1 * fl, f2 * fl
    el = 1.0 / np.sqrt(max(xu0 * xu0 + xu1 * xu1 + xu2 * xu2, 1e-30))
    e10, e11, e12 = xu0 * el, xu1 * el, xu2 * el
    e20, e21, e22 = f1 * e12 - f2 * e11, f2 * e10 - f0 * e12, f0 * e11 - f1 * e10
    ca1 = xu0 * e10 + xu1 * e11 + xu2 * e12
    ca2 = xv0 * e10 + xv1 * e11 + xv2 * e12
    cb2 = xv0 * e20 + xv1 * e21 + xv2 * e22
    m11 = q11 * ca1 * ca1 + 2.0 * q12 * ca1 * ca2 + q22 * ca2 * ca2
    m12 = q12 * ca1 * cb2 + q22 * ca2 * cb2
    m22 = q22 * cb2 * cb2
    mean = 0.5 * (m11 + m22)
    half = 0.5 * (m11 - m22)
    disc = np.sqrt(half * half + m12 * m12)
    r1 = mean + disc
    r2 = mean - disc
    if ok and np.isfinite(r1) and np.isfinite(r2):
        return r1, r2, False
    return 0.0, 0.0, True


def fit_frames(
    x: torch.Tensor,
    faces: np.ndarray,
    vf: tuple[np.ndarray, np.ndarray],
    ring: tuple[np.ndarray, np.ndarray],
    ring1: tuple[np.ndarray, np.ndarray],
    referenced: np.ndarray,
    same_side: bool,
) -> tuple[torch.Tensor, ...]:
    """``k1, k2, bad`` ``(T, V)`` and the unit vertex normals ``(T, V, 3)`` of frames ``x`` ``(T, V, 3)`` (CPU).

    ``vf`` are the faces around each vertex, ``ring`` the fit neighbourhoods and ``ring1`` the
    one-rings, each as CSR rows ``(indptr, indices)``.
    """
    xs = np.ascontiguousarray(x.detach().cpu().numpy())
    T, V = xs.shape[:2]
    k1 = np.empty((T, V), dtype=xs.dtype)
    k2 = np.empty((T, V), dtype=xs.dtype)
    bad = np.empty((T, V), dtype=np.bool_)
    nrm = np.empty((T, V, 3), dtype=xs.dtype)
    area = np.empty(V, dtype=xs.dtype)
    for t in range(T):
        _normals(xs[t], faces, vf[0], vf[1], nrm[t], area)
        _fit(
            xs[t], nrm[t], area, ring[0], ring[1], ring1[0], ring1[1], referenced, bool(same_side), k1[t], k2[t], bad[t]
        )
    return torch.from_numpy(k1), torch.from_numpy(k2), torch.from_numpy(bad), torch.from_numpy(nrm)
