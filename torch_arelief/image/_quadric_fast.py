"""The numba kernel of :func:`torch_arelief.image.quadric.quadric_core`: per pixel, the same
window, weights and normal equations as the torch ops (accumulated in float64), solved in the
same Jacobi-scaled form; ``prange`` over rows. CPU inference only (no autograd). Tested equal
to the torch ops up to rounding."""

from __future__ import annotations

import math

import numpy as np
import torch

try:  # numba is the optional ``fast`` extra
    import numba as nb

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover
    nb = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

__all__ = ["quadric_fast"]

_COND = 1e-10


def _kernel(P, n, fg, area, reliable, radius, r, stride, out_c, out_count, out_good):  # pragma: no cover - jitted
    B, H, W = fg.shape
    inv = 1.0 / radius
    lo = -(r // stride) * stride
    for row in nb.prange(B * H):
        bi = row // H
        y = row % H
        A = np.zeros((5, 5))
        rhs = np.zeros(5)
        phi = np.zeros(5)
        s = np.zeros(5)
        As = np.zeros((5, 5))
        for x in range(W):
            if not reliable[bi, y, x]:
                continue
            p0, p1, p2 = P[bi, 0, y, x], P[bi, 1, y, x], P[bi, 2, y, x]
            n0, n1, n2 = n[bi, 0, y, x], n[bi, 1, y, x], n[bi, 2, y, x]
            # t1 = n x a, a = e_x unless n is near it (as quadric._frame); t2 = n x t1
            if abs(n0) < 0.9:
                a0, a1, a2 = 0.0, n2, -n1
            else:
                a0, a1, a2 = -n2, 0.0, n0
            ln = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
            ln = ln if ln > 1e-12 else 1e-12
            t10, t11, t12 = a0 / ln, a1 / ln, a2 / ln
            t20, t21, t22 = n1 * t12 - n2 * t11, n2 * t10 - n0 * t12, n0 * t11 - n1 * t10
            A[:] = 0.0
            rhs[:] = 0.0
            cnt = 0
            for dy in range(lo, r + 1, stride):
                yy = y + dy
                if yy < 0 or yy >= H:
                    continue
                for dx in range(lo, r + 1, stride):
                    if dx * dx + dy * dy > r * r:  # as the torch loop: outside r on screen
                        continue
                    xx = x + dx
                    if xx < 0 or xx >= W or not fg[bi, yy, xx]:
                        continue
                    w = area[bi, yy, xx]
                    if not w > 0:
                        continue
                    e0 = (P[bi, 0, yy, xx] - p0) * inv
                    e1 = (P[bi, 1, yy, xx] - p1) * inv
                    e2 = (P[bi, 2, yy, xx] - p2) * inv
                    if e0 * e0 + e1 * e1 + e2 * e2 > 1.0:
                        continue
                    u = e0 * t10 + e1 * t11 + e2 * t12
                    v = e0 * t20 + e1 * t21 + e2 * t22
                    z = e0 * n0 + e1 * n1 + e2 * n2
                    phi[0] = u * u
                    phi[1] = u * v
                    phi[2] = v * v
                    phi[3] = u
                    phi[4] = v
                    for i in range(5):
                        wi = w * phi[i]
                        rhs[i] += wi * z
                        for j in range(5):
                            A[i, j] += wi * phi[j]
                    cnt += 1
            out_count[bi, y, x] = cnt
            if cnt < 6:
                continue
            for i in range(5):
                s[i] = 1.0 / math.sqrt(A[i, i]) if A[i, i] > 0 else 1.0
            for i in range(5):
                for j in range(5):
                    As[i, j] = A[i, j] * s[i] * s[j]
            if not np.linalg.det(As) > _COND:
                continue
            c = np.linalg.solve(As, rhs * s)
            out_c[bi, y, x, 0] = c[0] * s[0] * inv
            out_c[bi, y, x, 1] = c[1] * s[1] * inv
            out_c[bi, y, x, 2] = c[2] * s[2] * inv
            out_c[bi, y, x, 3] = c[3] * s[3]
            out_c[bi, y, x, 4] = c[4] * s[4]
            out_good[bi, y, x] = True


_jit = None


def quadric_fast(
    P: torch.Tensor,
    n: torch.Tensor,
    fg: torch.Tensor,
    area: torch.Tensor,
    reliable: torch.Tensor,
    radius: float,
    r: int,
    stride: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """As ``quadric._fit_torch``: the fit ``(B, H, W, 5)``, the sample count ``(B, 1, H, W)`` and the
    conditioning test ``(B, 1, H, W)``, in the dtype of ``P``."""
    global _jit
    if _jit is None:
        _jit = nb.njit(parallel=True, cache=True)(_kernel)
    B, _, H, W = P.shape
    c = np.zeros((B, H, W, 5))
    count = np.zeros((B, H, W))
    good = np.zeros((B, H, W), np.bool_)
    f64 = lambda t: np.ascontiguousarray(t.detach().cpu().double().numpy())  # noqa: E731
    _jit(
        f64(P),
        f64(n),
        np.ascontiguousarray(fg[:, 0].cpu().numpy()),
        f64(area[:, 0]),
        np.ascontiguousarray(reliable[:, 0].cpu().numpy()),
        float(radius),
        int(r),
        int(stride),
        c,
        count,
        good,
    )
    dt = P.dtype
    return (torch.from_numpy(c).to(dt), torch.from_numpy(count)[:, None].to(dt), torch.from_numpy(good)[:, None])
