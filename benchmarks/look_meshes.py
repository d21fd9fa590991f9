"""Procedural meshes for the look-quality measurements (issue #25, items 3 and 4).

None of these comes from ``../shared``: they are the "meshes you have not tuned on" of the
issue, generated from formulas with a fixed seed, so every number measured on them is
reproducible. Each function returns a :class:`torch_arelief.Mesh` of about unit size.

- :func:`bumpy_sphere`: a sphere with smooth radial bumps (convex caps, concave dimples, saddles).
- :func:`torus_knot`: a (2, 3) torus knot tube (long convex cylinders, a concave inner side).
- :func:`noisy_capsule`: a capsule with small normal-direction noise (an elongated scan).
- :func:`displaced_plane`: a height field of ridges and valleys (planar regions between features).
- :func:`noisy_scan`: the bumpy sphere with scanner-like noise along the normals (the synthetic scan).
- :func:`low_poly_sphere`: an icosphere of 80-320 faces (the low-poly star-artefact case).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "PROCEDURAL",
    "bumpy_sphere",
    "displaced_plane",
    "low_poly_sphere",
    "noisy_capsule",
    "noisy_scan",
    "torus_knot",
]


def _mesh(v: np.ndarray, f: np.ndarray, name: str) -> Any:
    from torch_arelief import Mesh

    return Mesh(v, f, name=name)


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def _bumps(v: np.ndarray) -> np.ndarray:
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return 0.06 * np.sin(5.0 * x + 1.0) * np.sin(4.0 * y + 0.5) * np.sin(5.0 * z + 2.0) + 0.03 * np.sin(9.0 * y)


def bumpy_sphere(subdivisions: int = 5) -> Any:
    """A unit sphere displaced radially by smooth bumps (10k vertices at ``subdivisions=5``)."""
    v, f = _icosphere(subdivisions)
    return _mesh(v * (1.0 + _bumps(v))[:, None], f, "bumpy_sphere")


def noisy_scan(subdivisions: int = 5, noise: float = 0.3, seed: int = 0) -> Any:
    """The bumpy sphere with Gaussian noise of ``noise`` mean edge lengths along each vertex's
    radial direction: what a range scanner's depth noise does to a smooth surface."""
    v, f = _icosphere(subdivisions)
    v = v * (1.0 + _bumps(v))[:, None]
    edge = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    rng = np.random.default_rng(seed)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    return _mesh(v + n * (noise * edge * rng.standard_normal(len(v)))[:, None], f, "noisy_scan")


def _tube(centre: np.ndarray, radius: float | np.ndarray, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube around the periodic polyline ``centre (N, 3)`` (rotation-minimising frames)."""
    n = len(centre)
    t = np.roll(centre, -1, axis=0) - np.roll(centre, 1, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    a = np.cross(t[0], [0.0, 0.0, 1.0] if abs(t[0][2]) < 0.9 else [1.0, 0.0, 0.0])
    normals = np.zeros_like(centre)
    normals[0] = a / np.linalg.norm(a)
    for i in range(1, n):  # parallel transport of the first normal
        u = normals[i - 1] - t[i] * (normals[i - 1] @ t[i])
        normals[i] = u / np.linalg.norm(u)
    binormals = np.cross(t, normals)
    # close the frame: spread the transport's holonomy angle along the loop
    u = normals[-1] - t[0] * (normals[-1] @ t[0])
    u /= np.linalg.norm(u)
    twist = np.arctan2(t[0] @ np.cross(normals[0], u), normals[0] @ u)
    phi0 = -np.linspace(0.0, 1.0, n, endpoint=False) * twist
    ang = 2.0 * np.pi * np.arange(sides) / sides
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    cos = np.cos(ang[None, :] - phi0[:, None])
    sin = np.sin(ang[None, :] - phi0[:, None])
    v = centre[:, None] + r[:, None, None] * (cos[..., None] * normals[:, None] + sin[..., None] * binormals[:, None])
    i, j = np.meshgrid(np.arange(n), np.arange(sides), indexing="ij")
    a0 = i * sides + j
    a1 = ((i + 1) % n) * sides + j
    b0 = i * sides + (j + 1) % sides
    b1 = ((i + 1) % n) * sides + (j + 1) % sides
    f = np.concatenate([np.stack([a0, a1, b1], -1).reshape(-1, 3), np.stack([a0, b1, b0], -1).reshape(-1, 3)])
    return v.reshape(-1, 3), f


def torus_knot(p: int = 2, q: int = 3, samples: int = 400, sides: int = 32) -> Any:
    """A ``(p, q)`` torus knot tube (tube radius 0.12 on a knot of radius about 1)."""
    s = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    r = 0.5 * (2.0 + np.cos(q * s))
    centre = np.stack([r * np.cos(p * s), r * np.sin(p * s), -0.5 * np.sin(q * s)], axis=1)
    v, f = _tube(centre, 0.12, sides)
    m = _mesh(v, f, "torus_knot")
    return _outward(m)


def _outward(m: Any) -> Any:
    """``m`` with faces wound outwards (positive signed volume)."""
    tri = m.vertices[m.faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    return m if vol > 0 else _mesh(m.vertices, m.faces[:, ::-1].copy(), m.name)


def noisy_capsule(noise: float = 0.15, seed: int = 1) -> Any:
    """A capsule (radius 0.5, length 1.5 along Y) with ``noise`` edge lengths of normal noise."""
    import trimesh

    # the profile (radius, height) sampled uniformly in arc length: cap, side, cap
    r, h = 0.5, 0.75
    arc = np.pi * r / 2
    total = 2 * arc + 2 * h
    s = np.linspace(0.0, total, 80)
    prof = np.empty((len(s), 2))
    for k, t in enumerate(s):
        if t < arc:
            a = t / r
            prof[k] = (r * np.sin(a), -h - r * np.cos(a))
        elif t < arc + 2 * h:
            prof[k] = (r, -h + (t - arc))
        else:
            a = (t - arc - 2 * h) / r
            prof[k] = (r * np.cos(a), h + r * np.sin(a))
    prof[0, 0] = prof[-1, 0] = 0.0
    c = trimesh.creation.revolve(prof, sections=96)
    c.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    c.merge_vertices()
    v = np.asarray(c.vertices, dtype=np.float64)
    f = np.asarray(c.faces, dtype=np.int64)
    n = np.asarray(c.vertex_normals, dtype=np.float64)
    edge = float(np.asarray(c.edges_unique_length).mean())
    rng = np.random.default_rng(seed)
    return _outward(_mesh(v + n * (noise * edge * rng.standard_normal(len(v)))[:, None], f, "noisy_capsule"))


def displaced_plane(n: int = 120) -> Any:
    """A square ``[-1, 1]^2`` grid of ``n x n`` vertices lifted by ridges, a bump and a dent,
    seen from +Z (its normal faces the default camera)."""
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n), indexing="xy")
    z = (
        0.08 * np.exp(-((x - 0.4) ** 2 + (y - 0.3) ** 2) / 0.05)
        - 0.08 * np.exp(-((x + 0.4) ** 2 + (y + 0.3) ** 2) / 0.05)
        + 0.03 * np.sin(6.0 * x) * (np.abs(y) > 0.5)
    )
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = i * n + j
    f = np.concatenate(
        [np.stack([a, a + 1, a + n + 1], -1).reshape(-1, 3), np.stack([a, a + n + 1, a + n], -1).reshape(-1, 3)]
    )
    return _mesh(v, f, "displaced_plane")


def low_poly_sphere(subdivisions: int = 2) -> Any:
    """An icosphere: 80 faces at ``subdivisions=1``, 320 at 2 (the star-artefact case)."""
    v, f = _icosphere(subdivisions)
    return _mesh(v, f, f"icosphere{len(f)}")


#: The procedural meshes of the seam measurement, by name.
PROCEDURAL = {
    "bumpy_sphere": bumpy_sphere,
    "torus_knot": torus_knot,
    "noisy_capsule": noisy_capsule,
    "displaced_plane": displaced_plane,
}
