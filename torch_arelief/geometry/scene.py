"""The built-in procedural scene: a closed tile carrying every class of the descriptor.

The tile is a solid slab, ``x`` in ``[-1.5, 1.5]``, ``y`` in ``[-1, 1]``, its top
face at ``z = 0`` and its bottom at ``z = -THICKNESS``. The top face is a height
field ``z = h(x, y)`` with six well separated features on a 2 x 3 layout:

======  ===========  ==========================================  ==============
row     x = -1       x = 0                                       x = +1
======  ===========  ==========================================  ==============
y=+0.5  cap (bump)   cup (dimple)                                saddle
y=-0.5  ridge        valley (groove)                             plane (flat)
======  ===========  ==========================================  ==============

Every feature is blended to the flat top with a C2 window, so between features
the top is exactly planar. The relief faces +Z, so a camera looking down -Z
(the project's convention) sees the top face-on, +Y up the image.

The mesh is closed and wound outward, so with libigl the signs come out as the
descriptor expects: convex positive.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..checks import check_int
from .mesh import Mesh

__all__ = ["builtin_scene", "builtin_scene_features", "HALF_WIDTH", "HALF_DEPTH", "THICKNESS"]

HALF_WIDTH = 1.5
HALF_DEPTH = 1.0
THICKNESS = 0.3

# Feature parameters (mesh units). Bumps: Gaussian of height A and width S, so
# the centre curvature is A / S**2; saddle: (dx^2 - dy^2) / (2 R).
_BUMP_A, _BUMP_S = 0.08, 0.13
_RIDGE_A, _RIDGE_S = 0.05, 0.14
_SADDLE_R = 1.0
# Windows: exactly 1 inside _W_IN (so the centre is the pure analytic shape),
# exactly 0 beyond _W_OUT (so features never overlap and the rest is flat).
_W_IN, _W_OUT = 0.2, 0.4

# A Gaussian's curvature across its profile changes sign at one width S from
# the centre; 0.7 S keeps a clear margin. The saddle is exact inside _W_IN but
# its window bends harder than the saddle just outside, and a 5-ring fit
# (~0.09 at the default resolution) sees that early. The plane's neighbours end
# 0.6 away.
_CLASS_RADIUS = {
    "cap": 0.7 * _BUMP_S,
    "cup": 0.7 * _BUMP_S,
    "saddle": _W_IN - 0.08,
    "ridge": 0.7 * _RIDGE_S,
    "valley": 0.7 * _RIDGE_S,
    "plane": 0.4,
}

_LAYOUT: dict[str, tuple[float, float]] = {
    "cap": (-1.0, 0.5),
    "cup": (0.0, 0.5),
    "saddle": (1.0, 0.5),
    "ridge": (-1.0, -0.5),
    "valley": (0.0, -0.5),
    "plane": (1.0, -0.5),
}


def _window(r: np.ndarray, inner: float = _W_IN, outer: float = _W_OUT) -> np.ndarray:
    """C2 falloff: 1 for r <= inner, 0 for r >= outer (quintic smoothstep)."""
    t = np.clip((r - inner) / (outer - inner), 0.0, 1.0)
    return 1.0 - t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def _height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    z = np.zeros_like(x)
    for name, (cx, cy) in _LAYOUT.items():
        dx, dy = x - cx, y - cy
        r = np.hypot(dx, dy)
        if name in ("cap", "cup"):
            sign = 1.0 if name == "cap" else -1.0
            z += sign * _BUMP_A * np.exp(-(r**2) / (2 * _BUMP_S**2)) * _window(r)
        elif name == "saddle":
            z += (dx**2 - dy**2) / (2 * _SADDLE_R) * _window(r)
        elif name in ("ridge", "valley"):
            # Straight, running along y: curved across x, flat along y near the centre.
            sign = 1.0 if name == "ridge" else -1.0
            profile = np.exp(-(dx**2) / (2 * _RIDGE_S**2)) * _window(np.abs(dx))
            z += sign * _RIDGE_A * profile * _window(np.abs(dy))
    return z


def builtin_scene(resolution: int = 168) -> Mesh:
    """The procedural test tile (see the module docstring for the layout).

    Args:
        resolution: grid cells across the tile's width (x), rounded up to a
            multiple of 6 so that every feature centre is a vertex; the depth
            gets the same spacing. 168 (default) gives about 41k vertices,
            whose curvature libigl computes in about half a second; the sign
            pattern of every feature is tested at the default. Minimum 48.

    Returns:
        A closed, outward-wound :class:`~torch_arelief.geometry.mesh.Mesh` named
        ``"builtin_scene"``, top face towards +Z.

    Raises:
        DTypeError: ``resolution`` is not an int.
        ParameterError: ``resolution < 48``.

    Example:
        >>> m = builtin_scene(64)
        >>> m.name, bool(m.to_trimesh().is_watertight)
        ('builtin_scene', True)
    """
    n = check_int(resolution, "resolution", minimum=48)
    n = -(-n // 6) * 6  # feature centres sit on multiples of 0.5 = width / 6
    nx = n + 1
    ny = n * 2 // 3 + 1
    xs = np.linspace(-HALF_WIDTH, HALF_WIDTH, nx)
    ys = np.linspace(-HALF_DEPTH, HALF_DEPTH, ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    top = np.stack([gx, gy, _height(gx, gy)], -1).reshape(-1, 3)
    bottom = np.stack([gx, gy, np.full_like(gx, -THICKNESS)], -1).reshape(-1, 3)

    tid = np.arange(nx * ny).reshape(nx, ny)
    bid = tid + nx * ny
    a, b = tid[:-1, :-1].ravel(), tid[1:, :-1].ravel()
    c, d = tid[1:, 1:].ravel(), tid[:-1, 1:].ravel()
    # Counter-clockwise seen from +z on top; reversed on the bottom (seen from -z).
    top_f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    bot_f = top_f[:, ::-1] + nx * ny

    def loop(ids: np.ndarray) -> np.ndarray:
        # Border, counter-clockwise seen from +z, each corner once.
        return np.concatenate([ids[:-1, 0], ids[-1, :-1], ids[:0:-1, -1], ids[0, :0:-1]])

    top_loop, bot_loop = loop(tid), loop(bid)
    verts = [top, bottom]
    spacing = 2 * HALF_WIDTH / n
    rows = max(1, int(math.ceil(THICKNESS / (3 * spacing))))  # wall quads at most ~3:1
    rings = [top_loop]
    next_id = 2 * nx * ny
    for k in range(1, rows):
        t = k / rows
        ring_v = (1 - t) * top[top_loop] + t * bottom[bot_loop - nx * ny]
        verts.append(ring_v)
        rings.append(np.arange(next_id, next_id + len(top_loop)))
        next_id += len(top_loop)
    rings.append(bot_loop)
    wall = []
    for up, lo in zip(rings[:-1], rings[1:]):
        u0, u1 = up, np.roll(up, -1)
        l0, l1 = lo, np.roll(lo, -1)
        # Along the loop x outward-down gives the outward normal.
        wall += [np.stack([l0, l1, u1], 1), np.stack([l0, u1, u0], 1)]
    faces = np.concatenate([top_f, bot_f] + wall)
    return Mesh(np.concatenate(verts), faces, name="builtin_scene")


def builtin_scene_features() -> dict[str, dict[str, Any]]:
    """Where each feature of :func:`builtin_scene` is and what it should read as.

    Returns:
        ``{name: info}`` for ``"cap", "cup", "saddle", "ridge", "valley",
        "plane"``, each ``info`` holding:

        - ``"center"``: ``(3,)`` tuple, the feature's centre on the surface, in
          object coordinates;
        - ``"class"``: the feature name as a descriptor class;
        - ``"signs"``: expected ``(sign k1, sign k2)`` at the centre, each in
          ``{-1, 0, +1}`` (0: below the planar threshold);
        - ``"k1", "k2"``: the analytic principal curvatures at the centre;
        - ``"direction"``: the expected convexity direction D there;
        - ``"radius"``: radius (in x-y) of a disc around the centre where the
          analytic surface has the class's sign pattern everywhere (inside
          the Gaussians' inflection circle, the saddle's unit window, or the
          flat gap between neighbours for the plane).

    Example:
        >>> f = builtin_scene_features()
        >>> f["saddle"]["signs"], sorted(f)[:2]
        ((1, -1), ['cap', 'cup'])
    """
    bump = _BUMP_A / _BUMP_S**2
    ridge = _RIDGE_A / _RIDGE_S**2
    sad = 1.0 / _SADDLE_R
    s = 1.0 / math.sqrt(2.0)
    table = {
        "cap": ((1, 1), bump, bump, (s, s)),
        "cup": ((-1, -1), -bump, -bump, (-s, -s)),
        "saddle": ((1, -1), sad, -sad, (s, -s)),
        "ridge": ((1, 0), ridge, 0.0, (1.0, 0.0)),
        "valley": ((0, -1), 0.0, -ridge, (0.0, -1.0)),
        "plane": ((0, 0), 0.0, 0.0, (0.0, 0.0)),
    }
    out: dict[str, dict[str, Any]] = {}
    for name, (cx, cy) in _LAYOUT.items():
        signs, k1, k2, d = table[name]
        cz = float(_height(np.array([cx]), np.array([cy]))[0])
        out[name] = {
            "center": (cx, cy, cz),
            "class": name,
            "signs": signs,
            "k1": k1,
            "k2": k2,
            "direction": d,
            "radius": _CLASS_RADIUS[name],
        }
    return out
