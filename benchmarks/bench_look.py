"""The look at the defaults, measured: seams of exaggerated shading and speckle of cel / X-Toon (issue #25).

For every mesh (the procedural ones of :mod:`benchmarks.look_meshes`, which nothing was tuned on,
and the shared scans), rendered at 512² in its default view with ``L0`` fitted (``auto_scale``,
as ``arelief render`` does):

- **hard steps** (:func:`torch_arelief.diagnostics.hard_steps`): the share of interior neighbour
  pairs differing by more than 0.2, for Lambert and exaggerated shading (relief ARM, defaults),
  and their ratio (the issue's target: at most 2.5x Lambert's; Lambert's share floored at
  :data:`RATIO_FLOOR`, since a smooth mesh's Lambert has no hard step at all). ``before`` is the previous
  chain: the renormalised blend ``(k_b n_b.l + r detail) / (k_b + r sum k_i)`` (re-implemented
  here from the shipped terms) on the raw curvature; ``after`` is the shipped style on the
  denoised mesh (:func:`torch_arelief.geometry.denoise.denoised_mesh`).
- **speckle** (:func:`torch_arelief.diagnostics.speckle`): one-tone islands under 20 px in cel
  (convexity ARM; tones split at 1/4 and 3/4) and X-Toon (relief ARM, detail toon; tones split
  half-way between its levels 0.35, 0.675, 1), before (``denoise=False``) and after. The styles are
  shaded without their registry outline (``outline=0``, as the tests do); ``xtoon_outlined_speckle``
  is X-Toon with its default outline, whose short interior pieces at depth jumps add specks.
- **star** (low-poly meshes): the spread (95th - 5th percentile) of cel shading's interior on an
  icosphere, every vertex of which has the same curvature: a uniform cap must be one tone.

Run: ``python benchmarks/bench_look.py`` (about 5 minutes on 2 cores) or ``--quick`` (two
procedural meshes at 256²); ``--images DIR`` writes the before/after pictures. Writes
``benchmarks/look_results.json`` (dated).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import look_meshes  # noqa: E402 (after the path set-up above, for `python benchmarks/bench_look.py`)

#: X-Toon's tone edges: half-way between the "detail" toon's levels 0.35, 0.675 and 1.
XTOON_TONE_EDGES = (0.5125, 0.8375)
#: Lambert's share of hard steps is floored here in the ratio (one pair in 10^4): smooth meshes have none.
RATIO_FLOOR = 1e-4
SCANS = ("bunny.obj", "lucy.obj", "armadillo.obj", "busted.stl")


def _old_exaggerated(sn: torch.Tensor, mask: torch.Tensor, relief: torch.Tensor, light: Any) -> torch.Tensor:
    """The blend exaggerated shading had before issue #25: weights renormalised over the terms present."""
    from torch_arelief.compose import composite
    from torch_arelief.styles.base import light_tensor
    from torch_arelief.styles.exaggerated import (
        DEFAULT_CONTRAST,
        DEFAULT_LAMBDA,
        exaggerated_terms,
        scale_weights,
    )

    b = sn.shape[1] // 3 - 1
    k = scale_weights(b, DEFAULT_LAMBDA)
    base, detail = exaggerated_terms(sn, light_tensor(light, sn.device, sn.dtype, batch=1), DEFAULT_CONTRAST, k)
    r = relief.clamp_min(0.0)
    total = (k[b] * base + r * detail) / (k[b] + r * k[:b].sum())
    return composite((0.5 + 0.5 * total).clamp(0, 1), mask, 1.0)


def _mesh(name: str) -> Any:
    from torch_arelief import load_mesh
    from torch_arelief.geometry.mesh import renderable

    if name in look_meshes.PROCEDURAL:
        return look_meshes.PROCEDURAL[name]()
    if name == "noisy_scan":
        return look_meshes.noisy_scan()
    if name.startswith("icosphere"):
        return look_meshes.low_poly_sphere(int(name[len("icosphere") :]))
    return renderable(load_mesh(SHARED / name))


def measure(name: str, size: int = 512, images: Path | None = None) -> dict[str, Any]:
    """Every figure of one mesh (module docstring), as a JSON-able dict."""
    from torch_arelief import pipeline
    from torch_arelief.arm import ARM, relief_value
    from torch_arelief.diagnostics import CEL_TONE_EDGES, hard_steps, speckle
    from torch_arelief.geometry.denoise import curvature_noise
    from torch_arelief.relief import auto_scale
    from torch_arelief.styles.base import DEFAULT_LIGHT

    mesh = _mesh(name)
    noise = curvature_noise(mesh)
    row: dict[str, Any] = {
        "mesh": name,
        "vertices": int(mesh.num_vertices),
        "correlation": round(noise.correlation, 4),
        "noise_edges": round(noise.noise, 4),
        "noisy": noise.noisy,
        "passes": noise.passes,
    }
    pics: dict[str, torch.Tensor] = {}
    for when, denoise in (("before", False), ("after", True)):
        gb = pipeline.rasterize(mesh, size, num_scales=4, denoise=denoise)
        m = gb.mask
        scale = auto_scale(gb.normal, m)
        with torch.no_grad():
            # the shading alone (outline=0, as tests/test_look_quality.py renders it): an interior
            # outline's short pieces at depth jumps are the outline's, not the shading's speckle
            lam = pipeline.build_shader("lambert", outline=0)(gb)
            if when == "before":
                r = relief_value(gb.normal, gb.convexity, m, ARM.preset("relief"), scale=scale)
                ex = _old_exaggerated(gb.extras["smoothed_normals"], m, r, DEFAULT_LIGHT)
            else:
                ex = pipeline.build_shader("exaggerated", scale=scale, outline=0)(gb)
            cel = pipeline.build_shader("cel", scale=scale, outline=0)(gb)
            xt = pipeline.build_shader("xtoon", scale=scale, outline=0)(gb)
            xt_outlined = pipeline.build_shader("xtoon", scale=scale)(gb)
        hl, he = float(hard_steps(lam, m)), float(hard_steps(ex, m))
        row[when] = {
            "lambert_hard_steps": round(hl, 6),
            "exaggerated_hard_steps": round(he, 6),
            "exaggerated_over_lambert": round(he / max(hl, RATIO_FLOOR), 3),
            "cel_speckle": int(speckle(cel, m, CEL_TONE_EDGES)),
            "xtoon_speckle": int(speckle(xt, m, XTOON_TONE_EDGES)),
            "xtoon_outlined_speckle": int(speckle(xt_outlined, m, XTOON_TONE_EDGES)),
            "lambert_speckle": int(speckle(lam, m, CEL_TONE_EDGES)),
        }
        if name.startswith("icosphere"):
            fg = cel[:, :1][torch.from_numpy(_interior(m))[:, None]]
            q = torch.quantile(fg.double(), torch.tensor([0.05, 0.95], dtype=torch.float64))
            row[when]["cel_interior_spread"] = round(float(q[1] - q[0]), 4)
        pics.update({f"{when}_{k}": v for k, v in (("lambert", lam), ("exaggerated", ex), ("cel", cel), ("xtoon", xt))})
        pics[f"{when}_mask"] = m
    if images is not None:
        _save(images, Path(name).stem, pics)
    return row


def _interior(mask: torch.Tensor) -> np.ndarray:
    from torch_arelief.diagnostics import interior

    return interior(mask, 2)


def _save(folder: Path, stem: str, pics: dict[str, torch.Tensor]) -> None:
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    for key, img in pics.items():
        if key.endswith("_mask"):
            continue
        a = (img[0, :1].clamp(0, 1)[0].numpy() * 255).round().astype(np.uint8)
        Image.fromarray(a).save(folder / f"{stem}_{key}.png")


def run(quick: bool = False, images: Path | None = None) -> dict[str, Any]:
    from benchmarks.harness import machine_info

    if quick:
        names = ["bumpy_sphere", "icosphere2"]
        size = 256
    else:
        names = [
            *look_meshes.PROCEDURAL,
            "noisy_scan",
            "icosphere1",
            "icosphere2",
            *[s for s in SCANS if (SHARED / s).is_file()],
        ]
        size = 512
    rows = []
    for n in names:
        rows.append(measure(n, size, images))
        print(json.dumps(rows[-1]), flush=True)
    return {"size": size, "rows": rows, "machine": machine_info()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="two procedural meshes at 256² (default: all, 512²)")
    ap.add_argument("--images", type=Path, default=None, help="write the pictures into this folder (default: none)")
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "benchmarks" / "look_results.json",
        help="the JSON result (default: benchmarks/look_results.json)",
    )
    args = ap.parse_args(argv)
    from torch_arelief.atomic import atomic_write

    result = run(args.quick, args.images)
    with atomic_write(args.out) as tmp:
        tmp.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
