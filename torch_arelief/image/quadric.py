"""Principal curvatures from a depth image by an osculating-quadric fit (``method="quadric"``).

The image-space analogue of the mesh path's estimator (libigl's
``principal_curvature``: per vertex, a least-squares quadric
``w = a u^2 + b uv + c v^2 + d u + e v`` through the vertex, in the tangent
frame, over the vertices of a neighbourhood; the curvature of that quadric at
the vertex). Here the samples are the pixels' camera-space positions
``P = d rho`` (orthographic: ``((u - W/2) s, (H/2 - v) s, -d)``), and per pixel
``p`` with unit normal ``n_p``:

- the neighbourhood is the 3-D ball ``|P_q - P_p| <= radius`` (libigl's
  sphere search: ``radius`` = rings x the mean edge length, see
  :func:`~torch_arelief.image.scale.ring_radius`); a ball in 3-D leaves out the
  other side of an occlusion whose depth gap exceeds ``radius`` without any
  depth-jump test;
- the frame is ``(t1, t2, n_p)``, ``u, v, w`` the coordinates of ``P_q - P_p``;
- every foreground pixel in the ball is a sample, weighted by the surface area
  it covers, ``(d_q / f)^2 / max(|n_q . view_q|, MIN_COS)``, so that the
  samples stand for a uniform density on the surface (as a mesh's vertices do),
  not on the screen;
- the fit has no constant term (it passes through ``P_p``, as libigl's through
  the vertex); with ``d, e`` the slopes, ``E = 1 + d^2, F = d e, G = 1 + e^2``,
  ``L, M, N = -(2a, b, 2c) / sqrt(1 + d^2 + e^2)`` (convex positive), and
  ``k1,2 = H +- sqrt(max(H^2 - K, 0))`` from ``S = I^-1 II``.

The window is sampled on a grid of offsets of stride
``max(1, r_med // max_samples)`` pixels, ``r_med`` the ball's radius on screen
at the median foreground depth, so a typical pixel's ball holds about
``pi max_samples^2`` samples however large it is on screen; the fit needs
samples denser than the surface's detail, not every pixel (on the shared real
meshes the agreement with the mesh D changes by less than 0.6 points from 16 to
24 samples per radius, and by up to 2.6 points from 8 to 16).

A pixel gets a curvature when it is foreground, not grazing
(``|n . view| >= grazing``), has at least :data:`MIN_SAMPLES` samples and a
well-conditioned fit; 0 elsewhere. Units: inverse mesh units (inverse pixels
for an orthographic camera without a pixel size, where depth is in pixels).

Two implementations with the same arithmetic: torch ops (autograd, any device;
a loop over the window's offsets, vectorised over the pixels) and a numba
kernel (:mod:`torch_arelief.image._quadric_fast`) for CPU inference. Neither is
exportable to ONNX (the window would unroll into the graph).
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F

from ..checks import check_int, check_positive
from ..errors import ParameterError
from .intrinsics import Intrinsics

__all__ = ["quadric_core", "positions", "window_stride", "MIN_COS", "MIN_SAMPLES", "DEFAULT_MAX_SAMPLES"]

#: Samples per pixel below which a fit of five coefficients is not trusted (libigl: 6).
MIN_SAMPLES = 6
#: Lower bound of ``|n . view|`` in the area weight (a pixel at the silhouette covers at most
#: 20 times its frontal area).
MIN_COS = 0.05
#: Window samples per radius on screen (the stride grid; see the module docstring).
DEFAULT_MAX_SAMPLES = 16
_COND = 1e-10


def check_radius(radius: Any, max_samples: Any) -> tuple[float, int]:
    if radius is None:
        raise ParameterError(
            "radius: method='quadric' needs the fit's radius in mesh units, got None "
            "(for a rasterised mesh: torch_arelief.image.scale.ring_radius(mesh))"
        )
    return check_positive(radius, "radius"), check_int(max_samples, "max_samples", 1)


def positions(depth: torch.Tensor, intr: Intrinsics) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Camera-space positions ``(B, 3, H, W)``, unit view directions towards the eye ``(B or 1, 3, H, W)``
    and the focal length in pixels (the inverse pixel size when orthographic)."""
    H, W = depth.shape[2], depth.shape[3]
    p = intr.resolve(H, W)
    dt, dev = depth.dtype, depth.device
    u = (torch.arange(W, device=dev, dtype=dt) + 0.5).reshape(1, 1, 1, -1)
    v = (torch.arange(H, device=dev, dtype=dt) + 0.5).reshape(1, 1, -1, 1)
    if intr.is_orthographic:
        s = float(p["sy"])
        x = ((u - W * 0.5) * s).expand_as(depth)
        y = ((H * 0.5 - v) * s).expand_as(depth)
        view = torch.zeros(1, 3, H, W, device=dev, dtype=dt)
        view[:, 2] = 1.0
        return torch.cat([x, y, -depth], dim=1), view, 1.0 / s
    a = ((u - p["cx"]) / p["fx"]).expand(1, 1, H, W)
    b = ((p["cy"] - v) / p["fy"]).expand(1, 1, H, W)
    rho = torch.cat([a, b, -torch.ones_like(a)], dim=1)
    view = -rho / rho.norm(dim=1, keepdim=True)
    return depth * rho, view, float(p["fy"])


def window_stride(
    radius: float, focal: float, depth: torch.Tensor, fg: torch.Tensor, orthographic: bool, max_samples: int
) -> tuple[int, int]:
    """``(r, stride)``: the window's half-size in pixels (the ball's largest extent on screen,
    at the nearest foreground depth) and the stride of its sample grid (``max_samples`` per
    radius on screen at the median foreground depth: the typical pixel's ball)."""
    H, W = depth.shape[2], depth.shape[3]
    cap = max(H, W)
    if orthographic:
        r = typical = radius * focal
        r = math.ceil(r) + 1
    else:
        d = depth[fg].detach()
        if d.numel() == 0:
            return 1, 1
        near = float(d.min())
        typical = radius * focal / float(d.median())
        # a point of the ball is at depth >= near - radius; the extra 1.5 covers the off-axis rays of a
        # wide field of view (|rho| <= 1.5 up to ~100 degrees)
        r = cap if near <= radius else math.ceil(1.5 * radius * focal / (near - radius)) + 1
    return min(r, cap), max(1, int(typical // max_samples))


def _frame(n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A tangent frame ``(t1, t2)`` of unit normals ``n (B, 3, H, W)`` (``t2 = n x t1``)."""
    ex = torch.zeros_like(n)
    ex[:, 0] = 1.0
    ey = torch.zeros_like(n)
    ey[:, 1] = 1.0
    a = torch.where(n[:, 0:1].abs() < 0.9, ex, ey)
    t1 = torch.cross(n, a, dim=1)
    t1 = t1 / t1.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return t1, torch.cross(n, t1, dim=1)


def curvatures_of_fit(c: torch.Tensor) -> torch.Tensor:
    """``(k1, k2)`` (last dim) of the quadric ``c = (a, b, c, d, e)`` (last dim) at its origin, convex positive."""
    a, b, cc, d, e = c.unbind(-1)
    E, Fm, G = 1.0 + d * d, d * e, 1.0 + e * e
    q = torch.sqrt(1.0 + d * d + e * e)
    L, M, N = -2.0 * a / q, -b / q, -2.0 * cc / q
    det = E * G - Fm * Fm
    h = 0.5 * (E * N - 2.0 * Fm * M + G * L) / det
    k = (L * N - M * M) / det
    root = torch.sqrt((h * h - k).clamp_min(0.0))
    return torch.stack([h + root, h - root], -1)


def quadric_core(
    normal: torch.Tensor,
    mask: torch.Tensor,
    depth: torch.Tensor,
    intr: Intrinsics,
    radius: float,
    grazing: float,
    max_samples: int = DEFAULT_MAX_SAMPLES,
    fast: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(k, ok)``: curvatures ``(B, 2, H, W)`` in inverse mesh units (0 where not ok) and the bool
    ``(B, 1, H, W)`` map of pixels that have one. Inputs already checked (unit normals, depth > 0
    on the foreground)."""
    nlen = normal.norm(dim=1, keepdim=True)
    fg = (mask > 0.5) & torch.isfinite(nlen) & (nlen > 1e-12) & (depth > 0) & torch.isfinite(depth)
    d0 = torch.where(fg, depth, torch.ones_like(depth))
    n = torch.where(fg, normal / torch.where(fg, nlen, torch.ones_like(nlen)), torch.zeros_like(normal))
    P, view, focal = positions(d0, intr)
    cos = (n * view).sum(1, keepdim=True)
    reliable = fg & (cos >= grazing)
    px = d0 / focal  # world units per pixel
    area = torch.where(fg, px * px / cos.abs().clamp_min(MIN_COS), torch.zeros_like(px))
    r, stride = window_stride(radius, focal, d0, fg, intr.is_orthographic, max_samples)
    if fast:
        from ._quadric_fast import quadric_fast

        c, count, good = quadric_fast(P, n, fg, area, reliable, radius, r, stride)
    else:
        c, count, good = _fit_torch(P, n, fg, area, reliable, radius, r, stride)
    ok = reliable & (count >= MIN_SAMPLES) & good
    k = curvatures_of_fit(torch.where(ok[:, 0, ..., None], c, torch.zeros_like(c))).permute(0, 3, 1, 2)
    ok = ok & torch.isfinite(k).all(1, keepdim=True)
    return torch.where(ok, k, torch.zeros_like(k)), ok


def _fit_torch(
    P: torch.Tensor,
    n: torch.Tensor,
    fg: torch.Tensor,
    area: torch.Tensor,
    reliable: torch.Tensor,
    radius: float,
    r: int,
    stride: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The weighted normal equations, one window offset at a time (vectorised over the pixels),
    in coordinates scaled by ``1 / radius`` (well conditioned in float32); returns the fit
    ``(B, H, W, 5)`` in mesh units, the sample count and the conditioning test."""
    B, _, H, W = P.shape
    t1, t2 = _frame(n)
    Pp = F.pad(P, (r, r, r, r))
    wp = F.pad(area * fg, (r, r, r, r))
    A = P.new_zeros(B, 5, 5, H, W)
    rhs = P.new_zeros(B, 5, H, W)
    count = P.new_zeros(B, 1, H, W)
    inv = 1.0 / radius
    for dy in range(-(r // stride) * stride, r + 1, stride):
        for dx in range(-(r // stride) * stride, r + 1, stride):
            if dx * dx + dy * dy > r * r:  # outside every pixel's ball on screen (r bounds it radially)
                continue
            q = Pp[:, :, r + dy : r + dy + H, r + dx : r + dx + W]
            w = wp[:, :, r + dy : r + dy + H, r + dx : r + dx + W]
            dlt = (q - P) * inv
            inside = (w > 0) & ((dlt * dlt).sum(1, keepdim=True) <= 1.0)
            w = torch.where(inside, w, torch.zeros_like(w))
            u = (dlt * t1).sum(1, keepdim=True)
            v = (dlt * t2).sum(1, keepdim=True)
            z = (dlt * n).sum(1, keepdim=True)
            phi = torch.cat([u * u, u * v, v * v, u, v], dim=1)
            wphi = w * phi
            A = A + wphi[:, :, None] * phi[:, None]
            rhs = rhs + wphi * z
            count = count + inside.to(P.dtype)
    return _solve(A, rhs, count, reliable, inv)


def _solve(
    A: torch.Tensor, rhs: torch.Tensor, count: torch.Tensor, reliable: torch.Tensor, inv: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Jacobi-scaled solve of the 5 x 5 systems; a pixel whose scaled system is near singular is not good."""
    A = A.permute(0, 3, 4, 1, 2)  # B, H, W, 5, 5
    rhs = rhs.permute(0, 2, 3, 1)
    diag = torch.diagonal(A, dim1=-2, dim2=-1)
    s = torch.where(diag > 0, diag.clamp_min(1e-300).rsqrt(), torch.ones_like(diag))
    As = A * s[..., :, None] * s[..., None, :]
    det = torch.linalg.det(As)
    good = reliable[:, 0] & (count[:, 0] >= MIN_SAMPLES) & (det > _COND)
    eye = torch.eye(5, dtype=A.dtype, device=A.device)
    As = torch.where(good[..., None, None], As, eye)
    c = torch.linalg.solve(As, (rhs * s)[..., None])[..., 0] * s
    # back to mesh units: w / R = (a R)(u / R)^2 + ... + d (u / R): a, b, c scale by 1 / R, the slopes not
    scale = torch.tensor([inv, inv, inv, 1.0, 1.0], dtype=A.dtype, device=A.device)
    return c * scale, count, good[:, None]
