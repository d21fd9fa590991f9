"""Where cel's and X-Toon's speckle comes from, measured: candidate fixes side by side (issue #25, item 4).

Every candidate is applied to the same G-buffer (the shipped chain: ``pipeline.rasterize`` at 512²,
``denoise=True``, ``L0`` fitted with ``auto_scale``), so the numbers differ only by the candidate:

- ``shipped``: the library as it is (D = the rasterised per-vertex D, ``L`` at ``sigma = 2`` px);
- ``D_blur``: the convexity direction D filtered in the image with the curvedness's
  mask-normalised Gaussian at ``sigma`` (``G * (m D) / G * m``), not renormalised, before
  ``S = D L_n`` (the candidate "D gets L's level of detail");
- ``D_blur_unit``: the same, renormalised, with the planar ramp on the filtered length
  (``t = 0.3``), so the filter changes D's direction only;
- ``K_blur``: the rasterised principal curvatures ``(k1, k2)`` filtered the same way, D taken
  after (with the mesh's planar threshold);
- ``threshold_x4``: D from the rasterised K with four times the planar threshold (a wider planar ramp);
- ``L_sigma3``: ``sigma = 3`` px for the curvedness (and ``L0`` refitted), D as shipped;
- ``L_sigma3_D_blur1``: both (D filtered at 1 px);
- ``mesh_pass1``: one forced pass of the mesh-space smoothing of curvature and normals (``denoise=1``);
- ``unrefined`` (low-poly meshes only): the mesh's own triangles, without the display refinement
  that ``shipped`` applies to them (``pipeline.rasterize(refine=False)``; the refinement draws a
  low-poly mesh as its Loop limit surface, :func:`torch_arelief.geometry.refine.display_mesh`).

Figures per candidate (the styles without their outline, ``outline=0``, as in ``bench_look``): cel and X-Toon speckle (:func:`torch_arelief.diagnostics.speckle`, the
tone edges of ``bench_look``), exaggerated over Lambert's hard steps, cel's **tone share** (the
share of interior pixels black (< 1/4) or white (> 3/4) in cel: the contrast the convexity ARM
draws; a candidate that greys the picture lowers it), and on the low-poly meshes the **facet
ratio** of cel and of Lambert (:func:`facet_ratio`: the mean neighbour difference across the
mesh's triangle edges over the mean difference within a triangle; 1 for a picture that does not
know where the triangles are, larger where each triangle is drawn as a facet, the "stars"), and
``cause``: cel's facet ratio with ``L_n`` or D held constant (:func:`_facet_cause`).

Meshes: the shared scans (bunny, lucy, armadillo), the synthetic scan, the bunny decimated with
libigl to 1,000 and 3,000 faces (low-poly: the star case), and spot (5,856 faces).

Run: ``python benchmarks/bench_speckle.py [--images DIR]`` (about 4 minutes on 2 cores).
Writes ``benchmarks/speckle_results.json``.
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

from benchmarks.bench_look import RATIO_FLOOR, XTOON_TONE_EDGES  # noqa: E402 (after the path set-up)

CANDIDATES = (
    "shipped",
    "D_blur",
    "D_blur_unit",
    "K_blur",
    "threshold_x4",
    "L_sigma3",
    "L_sigma3_D_blur1",
    "mesh_pass1",
    "unrefined",
)
#: Meshes with fewer faces than this are low-poly: their facet ratio is measured and ``unrefined`` is tried.
LOW_POLY_FACES = 10_000
MESHES = ("bunny.obj", "lucy.obj", "armadillo.obj", "noisy_scan", "bunny_1000", "bunny_3000", "spot.obj")


def _blur(x: torch.Tensor, m: torch.Tensor, sigma: float) -> torch.Tensor:
    """``G * (m x) / G * m`` on foreground pixels (the curvedness's mask-normalised Gaussian), 0 elsewhere."""
    import kornia.filters as KF

    from torch_arelief.filters import gaussian_kernels1d

    g, _ = gaussian_kernels1d(sigma, 3.0, dtype=x.dtype)
    st = KF.filter2d_separable(torch.cat([m, x * m], 1), g[None], g[None], border_type="constant", normalized=False)
    return torch.where(m > 0, st[:, 1:] / st[:, :1].clamp_min(1e-12), torch.zeros_like(x))


def _d_of_k(k: torch.Tensor, threshold: float) -> torch.Tensor:
    from torch_arelief.convexity import planar_ramp

    n = k.norm(dim=1, keepdim=True)
    return torch.where(n > 0, k * planar_ramp(n, threshold) / n.clamp_min(1e-30), torch.zeros_like(k))


def face_ids(mesh: Any, size: int = 512) -> np.ndarray:
    """``(H, W)`` int: which triangle of ``mesh`` each pixel of its default view shows (0: background).

    The mesh as a triangle soup (its vertex normals kept), each face's three corners carrying its
    index + 1, rasterised at one sample per pixel with the camera ``pipeline.rasterize`` picks."""
    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import Mesh
    from torch_arelief.render.rasterizer import rasterize

    f, v = np.asarray(mesh.faces), np.asarray(mesh.vertices)
    soup = Mesh(
        v[f].reshape(-1, 3),
        np.arange(3 * len(f)).reshape(-1, 3),
        vertex_normals=np.asarray(mesh.vertex_normals)[f].reshape(-1, 3),
    )
    ids = np.repeat(np.arange(1, len(f) + 1, dtype=np.float32), 3)[:, None]
    cam = pipeline.view_camera(mesh, (size, size))
    gb = rasterize(soup, size, cam, samples=1, attributes={"face": ids})
    return gb.extras["face"][0, 0].round().long().numpy()  # type: ignore[no-any-return]


def facet_ratio(image: torch.Tensor, faces: np.ndarray, mask: torch.Tensor) -> float:
    """Mean ``|difference|`` of interior neighbour pairs (3 px inside) that straddle a triangle edge
    (``faces`` differ) over that of the pairs within one triangle, horizontal and vertical pairs
    compared separately (a picture's slope differs by direction) and weighted by their crossing
    pairs; 1 when the picture ignores the tessellation."""
    from torch_arelief.diagnostics import interior

    g = image[0].float().mean(0).numpy()
    ins = interior(mask, 3)[0]
    num = den = 0.0
    for a0, a1 in (
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
    ):
        both, d, edge = ins[a0] & ins[a1], np.abs(g[a0] - g[a1]), faces[a0] != faces[a1]
        cross, within = d[both & edge], d[both & ~edge]
        if len(cross) and len(within):
            num += len(cross) * float(cross.mean()) / max(float(within.mean()), 1e-9)
            den += len(cross)
    return num / den if den else float("nan")


def _mesh(name: str) -> Any:
    from benchmarks.bench_look import _mesh as look_mesh
    from torch_arelief import load_mesh
    from torch_arelief.geometry.mesh import Mesh, renderable

    if name.startswith("bunny_"):
        import igl

        m = renderable(load_mesh(SHARED / "bunny.obj"))
        out = igl.decimate(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32), int(name[6:]))
        return Mesh(out[0], out[1], name=name)
    return look_mesh(name)


def measure(name: str, size: int = 512, images: Path | None = None) -> dict[str, Any]:
    from torch_arelief import GBuffer, pipeline
    from torch_arelief.diagnostics import CEL_TONE_EDGES, hard_steps, interior, speckle
    from torch_arelief.geometry.denoise import denoised_mesh
    from torch_arelief.relief import auto_scale

    mesh = _mesh(name)
    _, _, threshold = denoised_mesh(mesh)
    gb0 = pipeline.rasterize(mesh, size, num_scales=4, denoise=True)
    m = gb0.mask
    inside = torch.from_numpy(interior(m, 2))[:, None]
    row: dict[str, Any] = {"mesh": name, "vertices": int(mesh.num_vertices), "faces": int(len(mesh.faces))}
    low_poly = len(mesh.faces) < LOW_POLY_FACES
    fid = face_ids(mesh, size) if low_poly else None
    pics: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
    for cand in CANDIDATES:
        if cand == "unrefined" and not low_poly:
            continue
        gb, sigma = gb0, 2.0
        d = gb0.convexity
        if cand == "D_blur":
            d = _blur(d, m, 2.0)
        elif cand == "D_blur_unit":
            d = _d_of_k(_blur(d, m, 2.0), 0.3)
        elif cand == "K_blur":
            d = _d_of_k(_blur(gb0.extras["curvature"], m, 2.0), threshold)
        elif cand == "threshold_x4":
            d = _d_of_k(gb0.extras["curvature"], 4 * threshold)
        elif cand.startswith("L_sigma3"):
            sigma = 3.0
            if cand.endswith("D_blur1"):
                d = _blur(d, m, 1.0)
        elif cand == "mesh_pass1":
            gb = pipeline.rasterize(mesh, size, num_scales=4, denoise=1)
            d = gb.convexity
        elif cand == "unrefined":
            gb = pipeline.rasterize(mesh, size, num_scales=4, denoise=True, refine=False)
            d = gb.convexity
        gb = GBuffer(
            normal=gb.normal, convexity=d, depth=gb.depth, position=gb.position, mask=gb.mask, extras=gb.extras
        )
        scale = auto_scale(gb.normal, gb.mask, sigma=sigma)
        with torch.no_grad():
            cel = pipeline.build_shader("cel", scale=scale, sigma=sigma, outline=0)(gb)
            xt = pipeline.build_shader("xtoon", scale=scale, sigma=sigma, outline=0)(gb)
            ex = pipeline.build_shader("exaggerated", scale=scale, sigma=sigma, outline=0)(gb)
            lam = pipeline.build_shader("lambert", outline=0)(gb)
        grey = cel[:, :1][inside]
        hl = float(hard_steps(lam, gb.mask))
        row[cand] = {
            "cel_speckle": int(speckle(cel, gb.mask, CEL_TONE_EDGES)),
            "xtoon_speckle": int(speckle(xt, gb.mask, XTOON_TONE_EDGES)),
            "exaggerated_over_lambert": round(float(hard_steps(ex, gb.mask)) / max(hl, RATIO_FLOOR), 3),
            "cel_tone_share": round(float(((grey < 0.25) | (grey > 0.75)).double().mean()), 4),
        }
        if fid is not None:
            row[cand]["cel_facet_ratio"] = round(facet_ratio(cel, fid, gb.mask), 3)
            row[cand]["lambert_facet_ratio"] = round(facet_ratio(lam, fid, gb.mask), 3)
        pics[cand] = (cel, xt)
    if fid is not None:
        row["cause"] = _facet_cause(gb0, fid)
    if images is not None:
        _save(images, Path(name).stem, pics, m)
    return row


def _facet_cause(gb: Any, fid: np.ndarray) -> dict[str, float]:
    """Cel's facet ratio with one term of ``S = D L_n`` taken out at a time: ``L_const`` (``L_n``
    replaced by its median), ``D_cap`` (D replaced by the cap direction where it is not 0),
    ``D_blur``; facets that stay when a term is constant are not that term's."""
    from torch_arelief.arm import ARM, arm_lookup
    from torch_arelief.compose import composite
    from torch_arelief.relief import auto_scale, curvedness

    m, d = gb.mask, gb.convexity
    ln = torch.tanh(curvedness(gb.normal, m, 2.0) / auto_scale(gb.normal, m))
    cap = torch.full_like(d, 2**-0.5) * (d.norm(dim=1, keepdim=True) > 0)
    arm = ARM.preset("convexity")
    out = {}
    with torch.no_grad():
        for key, dd, ll in (
            ("cel", d, ln),
            ("L_const", d, torch.full_like(ln, float(ln[m > 0.5].median()))),
            ("D_cap", cap, ln),
            ("D_blur", _blur(d, m, 2.0), ln),
        ):
            out[key] = round(facet_ratio(composite(arm_lookup(dd * ll * (m > 0), arm), m, 1.0), fid, m), 3)
    return out


def _save(folder: Path, stem: str, pics: dict[str, tuple[torch.Tensor, torch.Tensor]], mask: torch.Tensor) -> None:
    """One PNG per mesh: rows cel / X-Toon, columns the candidates, specks in red."""
    from PIL import Image

    from torch_arelief.diagnostics import CEL_TONE_EDGES, speckle_map

    rows = []
    for i, edges in enumerate((CEL_TONE_EDGES, XTOON_TONE_EDGES)):
        cols = []
        for img in (p[i] for p in pics.values()):
            g = img[0].float().mean(0).clamp(0, 1).numpy()
            a = np.stack([g, g, g], -1)
            a[speckle_map(img, mask, edges)[0, 0].numpy()] = (1.0, 0.0, 0.0)
            cols.append(a)
        rows.append(np.concatenate(cols, 1))
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray((np.concatenate(rows, 0) * 255).round().astype(np.uint8)).save(folder / f"{stem}_candidates.png")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=Path, default=None, help="write one picture per mesh into this folder")
    ap.add_argument("--meshes", nargs="*", default=list(MESHES), help=f"default: {' '.join(MESHES)}")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "speckle_results.json")
    args = ap.parse_args(argv)
    from benchmarks.harness import machine_info
    from torch_arelief.atomic import atomic_write

    rows = []
    for n in args.meshes:
        if n.endswith((".obj", ".stl")) or n.startswith("bunny_"):
            if not (SHARED / ("bunny.obj" if n.startswith("bunny_") else n)).is_file():
                continue
        rows.append(measure(n, 512, args.images))
        print(json.dumps(rows[-1]), flush=True)
    result = {"size": 512, "candidates": list(CANDIDATES), "rows": rows, "machine": machine_info()}
    with atomic_write(args.out) as tmp:
        tmp.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
