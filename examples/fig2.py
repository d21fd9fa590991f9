"""Reproduce the paper's Figure 2 on a real mesh and on the built-in scene.

Fig. 2 of *Shading with Apparent Relief* drives three classic shading styles
with the relief value ``r = ARM(S)``. With the "relief" ARM (1 on convex
shapes, 0 on planar, saddle and concave ones) this script writes, into
``--out``, for each model (``<name>`` = the mesh file stem, and ``builtin_scene``):

- ``<name>_fig2_lambert.png``: the plain Lambert reference;
- ``<name>_fig2a_xtoon.png``: X-Toon with detail = ``r``: the "detail" toon
  texture keeps a sharp two-tone on convex features and flattens the rest;
- ``<name>_fig2b_counter.png``: counter-shading, black and white: the diffuse
  shading thresholded at 0.5, inverted where ``r = 1``;
- ``<name>_fig2c_exaggerated.png``: ARM-controlled exaggerated shading with
  object-space multi-scale normals: only convex regions are exaggerated;
- ``<name>_fig2c_exaggerated_everywhere.png``: the same with ``r = 1``
  everywhere (plain Rusinkiewicz et al. 2006), for comparison.

Run ``python examples/fig2.py --size 512`` (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from torch_arelief import ARM, Camera, GBuffer, Light, load_mesh
from torch_arelief.arm import relief_value
from torch_arelief.geometry.scene import builtin_scene
from torch_arelief.geometry.smoothing import smoothed_normals
from torch_arelief.imageio import save_image
from torch_arelief.pipeline import rasterize
from torch_arelief.relief import DEFAULT_SCALE, DEFAULT_SIGMA
from torch_arelief.relief import auto_scale as _auto_scale
from torch_arelief.styles.counter import DEFAULT_SMOOTHING_FACTOR, counter_shading
from torch_arelief.styles.exaggerated import DEFAULT_CONTRAST, DEFAULT_LAMBDA, exaggerated_shading
from torch_arelief.styles.lambert import lambert_shading
from torch_arelief.styles.xtoon import toon_texture, xtoon_shading

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MESH = ROOT.parent / "shared" / "meshes" / "armadillo.obj"
#: From the upper left, fairly low: exaggerated shading reads best with a raking light.
LIGHT = Light.from_angles(-40.0, 35.0)
PANELS = ("fig2_lambert", "fig2a_xtoon", "fig2b_counter", "fig2c_exaggerated", "fig2c_exaggerated_everywhere")


def render_gbuffer(mesh: Any, size: int, samples: int, yaw: float, pitch: float, num_scales: int) -> GBuffer:
    """The G-buffer with the object-space smoothed normals as an extra attribute."""
    camera = Camera.fit(mesh, yaw=yaw, pitch=pitch)
    sn = smoothed_normals(mesh, num_scales)
    return rasterize(
        mesh,
        (size, size),
        camera,
        samples=samples,
        attributes={"smoothed_normals": sn},
        normal_attributes=("smoothed_normals",),
    )


def auto_scale(g: GBuffer, sigma: float) -> float:
    """Curvedness normalisation ``L0`` for a model: :func:`torch_arelief.relief.auto_scale`."""
    return _auto_scale(g.normal, g.mask, sigma)


def fig2_panels(
    g: GBuffer,
    arm: ARM,
    sigma: float,
    scale: float,
    *,
    light: Any = LIGHT,
    contrast: float = DEFAULT_CONTRAST,
    lam: float = DEFAULT_LAMBDA,
    background: float = 1.0,
) -> dict[str, torch.Tensor]:
    """``{"r": r, "base_coat": the r = 0 image, panel name: image}`` for one G-buffer."""
    r = relief_value(g.normal, g.convexity, g.mask, arm, sigma, scale)
    sn = g.extras["smoothed_normals"]
    ex = dict(contrast=contrast, lam=lam, background=background)
    return {
        "r": r,
        "fig2_lambert": lambert_shading(g.normal, g.mask, light, ambient=0.1, background=background),
        "fig2a_xtoon": xtoon_shading(g.normal, g.mask, r, light, toon_texture("detail"), background),
        # the formula at 1.5 sigma, as CounterShading does by default (no speckle)
        "fig2b_counter": counter_shading(
            g.normal, g.mask, r, light, background=background, smoothing=DEFAULT_SMOOTHING_FACTOR * sigma
        ),
        "fig2c_exaggerated": exaggerated_shading(sn, g.mask, r, light, **ex),
        "fig2c_exaggerated_everywhere": exaggerated_shading(sn, g.mask, None, light, **ex),
        "base_coat": exaggerated_shading(sn, g.mask, torch.zeros_like(r), light, **ex),
    }


def run(
    mesh_path: Path | None = DEFAULT_MESH,
    out: Path = ROOT / "examples" / "out",
    size: int = 512,
    *,
    samples: int = 4,
    sigma: float = DEFAULT_SIGMA,
    scale: float | None = None,
    num_scales: int = 4,
    contrast: float = DEFAULT_CONTRAST,
    builtin: bool = True,
    yaw: float = 180.0,
    pitch: float = 10.0,
    return_panels: bool = False,
) -> dict[str, Any]:
    """Write the Fig. 2 PNGs; returns ``{file stem: path}`` (and ``{name: panels}`` under ``"panels"``).

    ``sigma`` and ``scale`` are given for a 512-pixel image and scaled with
    ``size`` as in ``fig1.py``; ``scale=None`` is automatic for the mesh and
    ``DEFAULT_SCALE`` for the built-in scene.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    k = size / 512.0
    sig = max(0.5, sigma * k)
    arm = ARM.preset("relief", size=256)
    models = []
    if mesh_path is not None:
        models.append((Path(mesh_path).stem, load_mesh(mesh_path), yaw, pitch, scale))
    if builtin:
        models.append(("builtin_scene", builtin_scene(), 0.0, 0.0, DEFAULT_SCALE if scale is None else scale))
    written: dict[str, Any] = {}
    panels_by_model: dict[str, dict[str, torch.Tensor]] = {}
    for name, mesh, yw, pt, model_scale in models:
        g = render_gbuffer(mesh, size, samples, yw, pt, num_scales)
        sc = auto_scale(g, sig) if model_scale is None else model_scale / k
        panels = fig2_panels(g, arm, sig, sc, contrast=contrast)
        for stem in PANELS:
            written[f"{name}_{stem}"] = save_image(panels[stem], out / f"{name}_{stem}.png")
        if return_panels:
            panels_by_model[name] = panels
    if return_panels:
        written["panels"] = panels_by_model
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
    p.add_argument("--scale", type=float, default=None, help="curvedness normalisation L0 at 512 (default: auto)")
    p.add_argument("--scales", type=int, default=4, help="exaggerated shading: number of scales b")
    p.add_argument("--contrast", type=float, default=DEFAULT_CONTRAST, help="exaggerated shading: contrast a")
    p.add_argument("--yaw", type=float, default=180.0, help="camera yaw for the mesh, degrees (default: %(default)s)")
    p.add_argument(
        "--pitch", type=float, default=10.0, help="camera pitch for the mesh, degrees (default: %(default)s)"
    )
    a = p.parse_args(argv)
    written = run(
        None if a.no_mesh else a.mesh,
        a.out,
        a.size,
        samples=a.samples,
        sigma=a.sigma,
        scale=a.scale,
        num_scales=a.scales,
        contrast=a.contrast,
        builtin=not a.no_builtin,
        yaw=a.yaw,
        pitch=a.pitch,
    )
    for path in written.values():
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
