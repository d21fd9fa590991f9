"""Files as other renderers write them, for the tests: Blender 5's multilayer EXR (channel names exactly as
Blender writes them), multi-part EXRs, and an analytic perspective sphere to fill them with."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: Blender 5's default multilayer EXR channel names (View Layer "ViewLayer", passes Combined, Depth, Normal).
BLENDER_CHANNELS = (
    "ViewLayer.Combined.R",
    "ViewLayer.Combined.G",
    "ViewLayer.Combined.B",
    "ViewLayer.Combined.A",
    "ViewLayer.Depth.Z",
    "ViewLayer.Normal.X",
    "ViewLayer.Normal.Y",
    "ViewLayer.Normal.Z",
)


def sphere(
    size: int = 64, fov: float = 40.0, radius: float = 1.0, distance: float = 3.0, supersample: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sphere of ``radius`` at ``distance`` on the view axis, perspective ``fov``: camera-space
    ``normal (3, H, W)``, planar ``depth (H, W)`` (0 on the background) and ``coverage (H, W)``, each the
    mean over ``supersample``² sub-pixel rays (the normal coverage-weighted, as a renderer filters it)."""
    f = 0.5 / math.tan(math.radians(fov) / 2) * size
    s = supersample
    sub = (np.arange(size * s) + 0.5) / s
    u, v = np.meshgrid(sub, sub)
    ray = np.stack([(u - size / 2) / f, (size / 2 - v) / f, -np.ones_like(u)])
    c = np.array([0.0, 0.0, -distance])[:, None, None]
    # |t ray - c|^2 = r^2
    a = (ray * ray).sum(0)
    b = -2 * (ray * c).sum(0)
    disc = b * b - 4 * a * (distance**2 - radius**2)
    hit = disc > 0
    t = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    p = t * ray
    n = np.where(hit, (p - c) / radius, 0.0)
    d = np.where(hit, t, 0.0)  # planar depth: ray has z = -1

    def down(x: np.ndarray) -> np.ndarray:
        return x.reshape(*x.shape[:-2], size, s, size, s).mean((-3, -1))

    cov = down(hit.astype(np.float64))
    # depth: the mean over the covered sub-samples (a renderer's Z at an edge is one of its surfaces')
    depth = np.where(cov > 0, down(d) / np.maximum(cov, 1e-12), 0.0)
    return down(n), depth, cov


def rotation(axis: tuple[float, float, float], degrees: float) -> np.ndarray:
    """The 3x3 rotation of ``degrees`` about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = math.radians(degrees)
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def write_blender_exr(
    path: Path,
    normal: np.ndarray,
    depth: np.ndarray,
    alpha: np.ndarray,
    *,
    half: bool = True,
    multipart: bool = False,
    background_depth: float = 1e10,
    layer: str = "ViewLayer",
) -> Path:
    """A multilayer EXR with Blender 5's channel names: ``normal (3, H, W)`` (any space; Blender's is
    world), ``depth (H, W)`` (``background_depth`` where ``alpha == 0``, as Cycles writes it),
    ``alpha (H, W)``. ``half``: the Combined and Normal passes in half floats (Blender's default
    "Half" colour depth; Depth stays float32, as Blender keeps it). ``multipart``: one part per
    pass, named ``ViewLayer.Combined`` etc., with bare channel names (the layout of a multi-part file)."""
    import OpenEXR

    ht = np.float16 if half else np.float32
    shade = np.clip(normal[2], 0, 1)  # a stand-in for the beauty pass
    passes = {
        "Combined": {"R": shade.astype(ht), "G": shade.astype(ht), "B": shade.astype(ht), "A": alpha.astype(ht)},
        "Depth": {"Z": np.where(alpha > 0, depth, background_depth).astype(np.float32)},
        "Normal": {c: normal[i].astype(ht) for i, c in enumerate("XYZ")},
    }
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if multipart:
        parts = [
            OpenEXR.Part(dict(hdr), {k: np.ascontiguousarray(v) for k, v in chans.items()}, f"{layer}.{name}")
            for name, chans in passes.items()
        ]
        with OpenEXR.File(parts) as f:
            f.write(str(path))
    else:
        channels = {
            f"{layer}.{name}.{c}": np.ascontiguousarray(v) for name, chans in passes.items() for c, v in chans.items()
        }
        with OpenEXR.File(hdr, channels) as f:
            f.write(str(path))
    return path
