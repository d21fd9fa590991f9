"""Ray-cast analytic surfaces: normal, depth and true principal curvatures per pixel (float64).

Used by tests/test_image_curvature.py and benchmarks/bench_image.py. Camera
space as the library's (looks down -Z, +Y up, pixel centres at j + 0.5).
Orthographic views are in pixel units (one pixel = one unit); perspective
views use ``Intrinsics.perspective(fov)`` with the principal point at the centre.
"""

from __future__ import annotations

import math

import numpy as np

SURFACES = ("sphere", "ellipsoid", "cylinder", "saddle", "eggcrate")


def _rays(size: int, fov: float | None):
    j = np.arange(size) + 0.5
    u, v = np.meshgrid(j, j, indexing="xy")
    if fov is None:
        o = np.stack([u - size / 2, size / 2 - v, np.zeros_like(u)], -1)
        w = np.broadcast_to(np.array([0.0, 0.0, -1.0]), o.shape).copy()
    else:
        f = (size / 2) / math.tan(math.radians(fov) / 2)
        w = np.stack([(u - size / 2) / f, (size / 2 - v) / f, -np.ones_like(u)], -1)
        o = np.zeros_like(w)
    return o, w  # P = o + t w, t = depth


def _params(name: str, size: int, fov: float | None):
    """Scene scale: orthographic in pixels (object ~ 0.8 of the frame), perspective at depth 10."""
    if fov is None:
        s, zc = size * 0.4, -3.0 * size
    else:
        half = 10.0 * math.tan(math.radians(fov) / 2)  # half the frame height at depth 10
        s, zc = half * 0.8, -10.0
    return s, zc


def _quadric(o, w, q, c):
    oc = o - c
    A = np.einsum("...i,i,...i->...", w, q, w)
    Bq = 2 * np.einsum("...i,i,...i->...", w, q, oc)
    C = np.einsum("...i,i,...i->...", oc, q, oc) - 1.0
    disc = Bq * Bq - 4 * A * C
    hit = disc > 0
    sq = np.sqrt(np.where(hit, disc, 0))
    t = np.where(hit, (-Bq - sq) / (2 * np.where(A > 0, A, 1)), 0)
    P = o + t[..., None] * w
    grad = 2 * q * (P - c)
    hess = np.broadcast_to(np.diag(2 * q), P.shape + (3,)).copy()
    return hit & (t > 0), t, P, grad, hess


def _height(o, w, z0, h, hx, hy, hxx, hxy, hyy):
    # f(P) = z - z0 - h(x, y) = 0 along the ray, Newton on t.
    t = (z0 - o[..., 2]) / w[..., 2]
    for _ in range(50):
        P = o + t[..., None] * w
        g = P[..., 2] - z0 - h(P[..., 0], P[..., 1])
        dg = w[..., 2] - hx(P[..., 0], P[..., 1]) * w[..., 0] - hy(P[..., 0], P[..., 1]) * w[..., 1]
        t = t - g / dg
    P = o + t[..., None] * w
    x, y = P[..., 0], P[..., 1]
    grad = np.stack([-hx(x, y), -hy(x, y), np.ones_like(x)], -1)
    hess = np.zeros(P.shape + (3,))
    hess[..., 0, 0], hess[..., 0, 1], hess[..., 1, 0], hess[..., 1, 1] = -hxx(x, y), -hxy(x, y), -hxy(x, y), -hyy(x, y)
    return np.ones(x.shape, bool), t, P, grad, hess


def _curvatures(grad, hess):
    """k1 >= k2 of an implicit surface whose gradient points outward (convex positive)."""
    gl = np.linalg.norm(grad, axis=-1, keepdims=True)
    n = grad / gl
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    T = np.stack([t1, t2], -1)  # (..., 3, 2)
    S = np.einsum("...ia,...ij,...jb->...ab", T, hess, T) / gl[..., None]
    ev = np.linalg.eigvalsh(S)
    return n, ev[..., 1], ev[..., 0]


def raycast(name: str, size: int = 256, fov: float | None = None):
    """``(normal (3,H,W), depth (1,H,W), mask (1,H,W), k (2,H,W))`` float64 numpy; k in inverse
    pixels (orthographic) or inverse scene units (perspective)."""
    o, w = _rays(size, fov)
    s, zc = _params(name, size, fov)
    c = np.array([0.0, 0.0, zc])
    if name == "sphere":
        res = _quadric(o, w, np.array([1, 1, 1]) / s**2, c)
    elif name == "ellipsoid":
        res = _quadric(o, w, 1 / np.array([s, 0.7 * s, 0.5 * s]) ** 2, c)
    elif name == "cylinder":
        res = _quadric(o, w, np.array([1 / (0.8 * s) ** 2, 0.0, 1 / (0.8 * s) ** 2]), c)
    elif name == "saddle":
        a = 0.6 / s
        res = _height(
            o,
            w,
            zc + s,
            lambda x, y: 0.5 * a * (x * x - y * y),
            lambda x, y: a * x,
            lambda x, y: -a * y,
            lambda x, y: a + 0 * x,
            lambda x, y: 0 * x,
            lambda x, y: -a + 0 * x,
        )
    elif name == "eggcrate":
        A, om = 0.08 * s, 2.5 / s
        res = _height(
            o,
            w,
            zc + s,
            lambda x, y: A * np.sin(om * x) * np.sin(om * y),
            lambda x, y: A * om * np.cos(om * x) * np.sin(om * y),
            lambda x, y: A * om * np.sin(om * x) * np.cos(om * y),
            lambda x, y: -A * om**2 * np.sin(om * x) * np.sin(om * y),
            lambda x, y: A * om**2 * np.cos(om * x) * np.cos(om * y),
            lambda x, y: -A * om**2 * np.sin(om * x) * np.sin(om * y),
        )
    else:
        raise ValueError(name)
    hit, t, P, grad, hess = res
    n, k1, k2 = _curvatures(grad, hess)
    if name in ("saddle", "eggcrate"):  # a square patch of the height field
        hit = hit & (np.abs(P[..., 0]) < s) & (np.abs(P[..., 1]) < s)
    m = hit.astype(np.float64)
    n = np.where(hit[..., None], n, 0)
    depth = np.where(hit, t, 0)
    k = np.stack([np.where(hit, k1, 0), np.where(hit, k2, 0)])
    return n.transpose(2, 0, 1), depth[None], m[None], k
