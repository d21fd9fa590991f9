"""Reproduce the paper's Figure 1 on a real mesh and on the built-in scene.

Fig. 1 of *Shading with Apparent Relief* shows (a) the colour-code ARM, (b) the
descriptor ``S`` of a model seen through it, (c) a "features" ARM (planar
regions filtered out, features revealed) and (d) a "convexity" ARM (concave
white, convex black, planar and saddle-like grey). This script writes, into
``--out``:

- ``fig1a_colorcode_arm.png``: the colour-code ARM itself (k1 left to right,
  k2 bottom to top, as in the paper);
- ``<name>_fig1b_colorcode.png``, ``<name>_fig1c_features.png``,
  ``<name>_fig1d_convexity.png`` for each model (``<name>`` is the mesh file
  stem and ``builtin_scene``).

Run ``python examples/fig1.py --size 512`` (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from torch_arelief import (
    ARM,
    Camera,
    GBuffer,
    apparent_relief,
    arm_lookup,
    cel_shading,
    load_mesh,
)
from torch_arelief.geometry.scene import builtin_scene
from torch_arelief.imageio import save_image
from torch_arelief.pipeline import rasterize
from torch_arelief.relief import DEFAULT_SCALE, DEFAULT_SIGMA
from torch_arelief.relief import auto_scale as _auto_scale

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MESH = ROOT.parent / "shared" / "meshes" / "armadillo.obj"
PANELS = {
    "b": ("colorcode", "fig1b_colorcode"),
    "c": ("features", "fig1c_features"),
    "d": ("convexity", "fig1d_convexity"),
}


def render_gbuffer(mesh, size: int, samples: int, yaw: float, pitch: float) -> tuple[GBuffer, Camera]:
    camera = Camera.fit(mesh, yaw=yaw, pitch=pitch)
    return rasterize(mesh, (size, size), camera, samples=samples), camera  # the mesh's curvature, cached


def auto_scale(g: GBuffer, sigma: float) -> float:
    """Curvedness normalisation ``L0`` for a model: :func:`torch_arelief.relief.auto_scale`."""
    return _auto_scale(g.normal, g.mask, sigma)


def fig1_panels(
    g: GBuffer, arms: dict[str, ARM], sigma: float, scale: float, background: float = 1.0
) -> dict[str, torch.Tensor]:
    """``{"S": S, "b": ..., "c": ..., "d": ...}``: the descriptor and the three shaded panels."""
    s = apparent_relief(g.normal, g.convexity, g.mask, sigma, scale)
    out: dict[str, torch.Tensor] = {"S": s}
    for key, (preset, _) in PANELS.items():
        out[key] = cel_shading(arm_lookup(s, arms[preset]), g.mask, background)
    return out


def run(
    mesh_path: Path | None = DEFAULT_MESH,
    out: Path = ROOT / "examples" / "out",
    size: int = 512,
    *,
    samples: int = 4,
    sigma: float = DEFAULT_SIGMA,
    scale: float | None = None,
    builtin: bool = True,
    yaw: float = 180.0,
    pitch: float = 0.0,
) -> dict[str, Path]:
    """Write the Fig. 1 PNGs; returns ``{file stem: path}``.

    ``sigma`` is in pixels of a 512-pixel image and scales with ``size``, so
    the same features are picked out at every resolution (``L`` is a normal
    change per pixel, so halving the size doubles ``L``: the normalisation
    ``scale`` scales the same way). ``scale=None`` uses :func:`auto_scale`
    for the mesh and ``DEFAULT_SCALE`` for the built-in scene, whose features
    are designed for it. The default ``yaw = 180`` turns the camera to the
    front of the Stanford models, which face -Z.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    k = size / 512.0
    sig = max(0.5, sigma * k)
    arms = {name: ARM.preset(name, size=256) for name in ("colorcode", "features", "convexity")}
    written = {"fig1a_colorcode_arm": arms["colorcode"].save(out / "fig1a_colorcode_arm.png")}
    models = []
    if mesh_path is not None:
        models.append((Path(mesh_path).stem, load_mesh(mesh_path), yaw, pitch, scale))
    if builtin:
        models.append(("builtin_scene", builtin_scene(), 0.0, 0.0, DEFAULT_SCALE if scale is None else scale))
    for name, mesh, yw, pt, model_scale in models:
        g, _ = render_gbuffer(mesh, size, samples, yw, pt)
        sc = auto_scale(g, sig) if model_scale is None else model_scale / k
        panels = fig1_panels(g, arms, sig, sc)
        for key, (_, stem) in PANELS.items():
            written[f"{name}_{stem}"] = save_image(panels[key], out / f"{name}_{stem}.png")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", type=Path, default=DEFAULT_MESH, help="mesh file (default: %(default)s)")
    p.add_argument("--no-mesh", action="store_true", help="render only the built-in scene")
    p.add_argument("--no-builtin", action="store_true", help="skip the built-in scene")
    p.add_argument("--out", type=Path, default=ROOT / "examples" / "out", help="output folder")
    p.add_argument("--size", type=int, default=512, help="image size in pixels (square)")
    p.add_argument(
        "--samples", type=int, default=4, help="supersampling sub-samples per pixel (1 = off, 4, 9, 16, ...)"
    )
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, help="curvedness scale, pixels at 512")
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help="curvedness normalisation L0 at 512 (default: auto for the mesh, %g for the scene)" % DEFAULT_SCALE,
    )
    p.add_argument("--yaw", type=float, default=180.0, help="camera yaw for the mesh, degrees (default: %(default)s)")
    p.add_argument("--pitch", type=float, default=0.0, help="camera pitch for the mesh, degrees")
    a = p.parse_args(argv)
    written = run(
        None if a.no_mesh else a.mesh,
        a.out,
        a.size,
        samples=a.samples,
        sigma=a.sigma,
        scale=a.scale,
        builtin=not a.no_builtin,
        yaw=a.yaw,
        pitch=a.pitch,
    )
    for path in written.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
