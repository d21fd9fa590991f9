"""Render every style on the built-in scene and on a real mesh: the README's pictures.

    python examples/gallery.py                       # writes docs/images/
    python examples/gallery.py --size 512 --mesh ../shared/meshes/lucy.obj --out /tmp/gallery

Each style uses its default ARM (``torch_arelief.pipeline.DEFAULT_ARMS``); the
ARMs themselves are written too (``arm_<preset>.png``, k1 to the right, k2 up).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from torch_arelief import pipeline
from torch_arelief.arm import ARM
from torch_arelief.imageio import save_image
from torch_arelief.relief import DEFAULT_SCALE, DEFAULT_SIGMA, auto_scale
from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES

ROOT = Path(__file__).resolve().parents[1]


def render_all(mesh: str | None, size: int, yaw: float, out: Path, name: str) -> list[Path]:
    g = pipeline.rasterize(mesh, (size, size), yaw=yaw, pitch=None if mesh is None else 0.0,
                           samples=4, num_scales=DEFAULT_NUM_SCALES)
    sigma = DEFAULT_SIGMA * size / 512
    scale = DEFAULT_SCALE * 512 / size if mesh is None else auto_scale(g.normal, g.mask, sigma)
    written = []
    with torch.no_grad():
        for style in pipeline.SHADING_STYLES:
            shader = pipeline.build_shader(style, sigma=sigma, scale=scale)
            written.append(save_image(shader(g), out / f"{name}_{style}.png"))
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    p.add_argument("--size", type=int, default=320)
    p.add_argument("--mesh", default=str(ROOT.parent / "shared" / "meshes" / "armadillo.obj"))
    p.add_argument("--yaw", type=float, default=180.0, help="yaw for the mesh (the Stanford scans face -Z)")
    a = p.parse_args(argv)
    paths = render_all(None, a.size, 0.0, a.out, "scene")
    if a.mesh and Path(a.mesh).is_file():
        paths += render_all(a.mesh, a.size, a.yaw, a.out, Path(a.mesh).stem)
    else:
        print(f"mesh {a.mesh} not found: only the built-in scene is rendered", file=sys.stderr)
    for preset in ("colorcode", "features", "convexity", "relief"):
        paths.append(ARM.preset(preset, size=128).save(a.out / f"arm_{preset}.png"))
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
