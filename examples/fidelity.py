"""Measure how the stylised pictures read, as a user looks at them (issue 17's figures).

For each mesh and view, at the styles' defaults (the ``arelief render`` path:
``pipeline.rasterize`` then ``pipeline.build_shader``, ``L0`` fitted to the view):

- the foreground 5-95 % intensity spread of Lambert, of the half-Lambert
  ``1/2 + 1/2 n.l``, of exaggerated shading everywhere (no ARM: ``r = 1``) and
  with the relief ARM;
- for counter-shading, the connected black and white regions (4-connected,
  inside the foreground), how many are under 20 pixels, and the black
  fraction, at the defaults and with the per-pixel formula (``smoothing=0``).

    python examples/fidelity.py                      # armadillo, lucy, bunny, spot, fandisk at 512²
    python examples/fidelity.py --mesh lucy --yaw 0 --size 512 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_arelief import pipeline
from torch_arelief.relief import DEFAULT_SIGMA, auto_scale
from torch_arelief.styles.lambert import DEFAULT_LIGHT, light_tensor

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("ARELIEF_MESHES", ROOT.parent / "shared" / "meshes"))
#: Mesh stem -> the yaw of its front view (the Stanford armadillo and bunny face -Z, lucy +Z).
FRONT_YAW = {"armadillo": 180.0, "bunny": 180.0, "lucy": 0.0, "spot": 0.0, "fandisk": 0.0}


def spread(image: torch.Tensor, mask: torch.Tensor) -> float:
    """The 5th-95th percentile range of the foreground intensity."""
    v = image[:, :1][mask > 0.5].double()
    q = torch.quantile(v, torch.tensor([0.05, 0.95], dtype=torch.float64))
    return float(q[1] - q[0])


def regions(image: torch.Tensor, mask: torch.Tensor, small: int = 20) -> dict[str, float]:
    """Connected black and white regions of a thresholded picture inside the foreground."""
    from scipy import ndimage

    fg = (mask[0, 0] > 0.5).numpy()
    white = (image[0, 0] > 0.5).numpy()
    counts, tiny = 0, 0
    for sel in (fg & ~white, fg & white):
        lab, k = ndimage.label(sel)
        sizes = np.bincount(lab.ravel())[1:]
        counts += int(k)
        tiny += int((sizes < small).sum())
    return {"regions": counts, "small_regions": tiny, "black_fraction": float((fg & ~white).sum() / max(1, fg.sum()))}


def measure(mesh: Path, yaw: float, size: int = 512, pitch: float | None = None) -> dict[str, Any]:
    from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES

    g = pipeline.rasterize(mesh, (size, size), yaw=yaw, pitch=pitch, num_scales=DEFAULT_NUM_SCALES)
    sigma = DEFAULT_SIGMA
    scale = auto_scale(g.normal, g.mask, sigma)
    n, m = g.normal, g.mask
    nl = (n * light_tensor(DEFAULT_LIGHT, n.device, n.dtype)).sum(dim=1, keepdim=True)
    out: dict[str, Any] = {"mesh": mesh.stem, "yaw": yaw, "size": size, "L0": scale}
    with torch.no_grad():
        out["lambert"] = spread(pipeline.build_shader("lambert")(g), m)
        out["half_lambert"] = spread(0.5 + 0.5 * nl, m)
        from torch_arelief.styles import CounterShading, ExaggeratedShading

        out["exaggerated_everywhere"] = spread(ExaggeratedShading(None, sigma=sigma, scale=scale)(g), m)
        out["exaggerated_relief"] = spread(pipeline.build_shader("exaggerated", sigma=sigma, scale=scale)(g), m)
        counter = pipeline.build_shader("counter", sigma=sigma, scale=scale)
        out["counter"] = regions(counter(g), m)
        raw = CounterShading(counter.arm, sigma=sigma, scale=scale, smoothing=0.0)
        out["counter_per_pixel"] = regions(raw(g), m)
    b0, b1 = out["counter_per_pixel"]["black_fraction"], out["counter"]["black_fraction"]
    out["counter"]["black_change"] = b1 / b0 - 1.0 if b0 > 0 else float("nan")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", action="append", help="mesh stem in ../shared/meshes or a path (repeatable)")
    p.add_argument("--yaw", type=float, default=None, help="yaw for every mesh (default: each one's front)")
    p.add_argument("--pitch", type=float, default=None, help="pitch (default: the mesh view's, 10 degrees)")
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--json", type=Path, default=None, help="also write the figures to this file")
    a = p.parse_args(argv)
    names = a.mesh or list(FRONT_YAW)
    rows = []
    for name in names:
        path = Path(name) if Path(name).suffix else MESHES / f"{name}.obj"
        yaw = a.yaw if a.yaw is not None else FRONT_YAW.get(path.stem, 0.0)
        r = measure(path, yaw, a.size, a.pitch)
        rows.append(r)
        c, c0 = r["counter"], r["counter_per_pixel"]
        print(
            f"{r['mesh']:>10} yaw {yaw:5.0f}: spread lambert {r['lambert']:.3f} half-lambert {r['half_lambert']:.3f} "
            f"exaggerated everywhere {r['exaggerated_everywhere']:.3f} relief {r['exaggerated_relief']:.3f} | "
            f"counter small {c['small_regions']}/{c['regions']} (per pixel {c0['small_regions']}/{c0['regions']}) "
            f"black {c['black_fraction']:.3f} ({c['black_change']:+.1%})",
            flush=True,
        )
    if a.json is not None:
        a.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
