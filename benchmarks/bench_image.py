"""Image-space curvatures (torch_arelief.image): speed against the curvedness layer, and
agreement of the image D with the mesh D on the shared real meshes.

``python -m benchmarks.bench_image [--quick] [--agreement] [--size N]``

Agreement (the README's "Without a mesh" table): each mesh is rasterised by the
library (perspective, 40 degrees, default view), D is computed from the
G-buffer's normals and depth alone and compared with the rasterizer's
per-vertex D. The *filtered* pixels are at least 3 px from the mask and from
depth discontinuities, not grazing, with the mesh's ``|k_i|`` above 10 % of the
image's 95th percentile of ``|k_i|`` (per component for the sign test; ``|K|``
for the cosine). The unfiltered figures use every pixel that has both Ds.
Each mesh is measured with the fixed pre-smoothing :data:`DEFAULT_SIGMA`,
with the sigma matched to its mean edge length on screen
(:func:`torch_arelief.image.scale.footprint_sigma`), and with ``method="quadric"``
(the depth buffer's osculating-quadric fit over a ball of 5 mean edges,
:func:`torch_arelief.image.scale.ring_radius`), and with the 95th
percentile per component (the issue's filter) and pooled over both components
(for comparison).

Diagnostics of why the criterion fails where it does (not the criterion):
``--sphere`` (libigl's metric sphere-search D, at several radii, against its
topological 5-ring D), ``--tessellation`` (each mesh against a copy with one
half midpoint-refined: the same surface and the same images, another
tessellation; ``--figure PNG`` draws it), ``--visibility`` (disagreements near
edges where the visible surface is cut off) and ``--matched`` (mesh D at finer
fit scales).

``python -m benchmarks.bench_image --agreement --sphere --tessellation --visibility --figure
docs/images/tessellation_bunny.png --skip-speed --out benchmarks/image_agreement.json``
(with ``ARELIEF_MESHES`` pointing at the meshes) regenerates the tables' data and the picture.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F

from .harness import interleaved_ms

#: Pre-smoothing of the rasterised normals (pixels, for 512² views): vertex-normal interpolation is only C0
#: across triangle edges, so its differences carry the triangle pattern.
DEFAULT_SIGMA = 4.0

MESHES = (
    "bunny.obj",
    "armadillo.obj",
    "lucy.obj",
    "spot.obj",
    "fandisk.obj",
    "ogre/bs_rest.obj",
    "busted.stl",
    "featuretype.stl",
)


def _bumpy(size: int) -> dict[str, torch.Tensor]:
    from .bench_layers import make_inputs

    return make_inputs(size)


def speed_rows(size: int = 1024, repeats: int = 9) -> list[dict[str, Any]]:
    """Image curvatures (auto backend, and the torch reference) vs the curvedness layer, one process."""
    from torch_arelief.image import Intrinsics, image_curvatures
    from torch_arelief.relief import curvedness

    x = _bumpy(size)
    n, m = x["normal"], x["mask"]
    cam = Intrinsics.perspective(40.0)
    fns = {
        "curvedness layer (sigma 2)": lambda: curvedness(n, m, 2.0),
        "image curvatures": lambda: image_curvatures(n, m, camera=cam),
        "image curvatures (torch reference)": lambda: image_curvatures(n, m, camera=cam, backend="reference"),
    }
    with torch.no_grad():
        ms = interleaved_ms(fns, repeats)
    base = ms["curvedness layer (sigma 2)"]
    rows = [
        {"row": k, "size": size, "sigma": None, "ms": v, "x_curvedness": v / base, "group": "image"}
        for k, v in ms.items()
    ]
    return rows


def quadric_speed_rows(
    root: Path, size: int = 512, repeats: int = 3, mesh_name: str = "bunny.obj"
) -> list[dict[str, Any]]:
    """``method="quadric"`` (numba kernel and torch ops) against the derivative method on a rasterised
    real mesh (the quadric needs depth and a radius: ``ring_radius``), interleaved rounds in one
    process; the torch ops run one round (warm-up skipped), they take tens of seconds on CPU."""
    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.image import Intrinsics, image_curvatures
    from torch_arelief.image.scale import ring_radius

    if not (root / mesh_name).is_file():
        return []
    mesh = load_mesh(str(root / mesh_name))
    gb = pipeline.rasterize(mesh, (size, size))
    fg = gb.mask > 0.5
    n = gb.normal / gb.normal.norm(dim=1, keepdim=True).clamp_min(1e-12) * fg
    kw = dict(depth=gb.depth, camera=Intrinsics.perspective(40.0))
    r = ring_radius(mesh)
    fns = {
        "image curvatures (derivative)": lambda: image_curvatures(n, gb.mask, **kw),
        "image curvatures (quadric)": lambda: image_curvatures(n, gb.mask, method="quadric", radius=r, **kw),
        "image curvatures (quadric, torch reference)": lambda: image_curvatures(
            n, gb.mask, method="quadric", radius=r, backend="reference", **kw
        ),
    }
    fns["image curvatures (quadric)"]()  # numba compile (cached on disk after the first run)
    with torch.no_grad():
        ms = interleaved_ms(fns, repeats, warmup=0, counts={"image curvatures (quadric, torch reference)": 1})
    base = ms["image curvatures (derivative)"]
    return [
        {"row": k, "size": size, "mesh": mesh_name, "ms": v, "x_derivative": v / base, "group": "image-quadric"}
        for k, v in ms.items()
    ]


def _erode(valid: torch.Tensor, r: int) -> torch.Tensor:
    return -F.max_pool2d(-valid.float(), 2 * r + 1, stride=1, padding=r) > 0.5


def _unit_normals(gb: Any) -> torch.Tensor:
    """The G-buffer's normals renormalised, 0 on the background (the image estimators' input)."""
    return gb.normal / gb.normal.norm(dim=1, keepdim=True).clamp_min(1e-12) * (gb.mask > 0.5)


def agreement(
    gb: Any,
    fov: float = 40.0,
    sigma: float | None = DEFAULT_SIGMA,
    percentile: str = "component",
    method: str = "derivative",
    radius: float | None = None,
    other: torch.Tensor | None = None,
    keep: torch.Tensor | None = None,
) -> dict[str, float]:
    """Sign and cosine agreement of the image D with the G-buffer's mesh D (see the module docstring).

    ``percentile="component"`` (the issue's wording, read per component): the sign of ``D_i``
    is judged where the mesh's ``|k_i|`` exceeds 10 % of the 95th percentile of ``|k_i|`` over
    the view, and the cosine where ``|K|`` exceeds 10 % of its 95th percentile; ``"pooled"``: one 95th
    percentile of ``|k1|`` and ``|k2|`` together (a stricter selection for ``k2``, reported
    for comparison only). ``method="quadric"`` with ``radius``: the image D from the quadric fit
    of the depth buffer (``sigma`` must then be ``None``). ``other``: a ``(B, 2, H, W)`` D of the
    same view to judge instead of the image D (another mesh fit, rasterised with the same camera),
    on the non-grazing pixels. ``keep``: a ``(B, 1, H, W)`` bool of the pixels the filtered figures may
    use besides (:func:`away_from_cuts` for the restated criterion).
    """
    from torch_arelief.image import Intrinsics, curvature_validity, image_convexity
    from torch_arelief.image.curvature import _neighbour_ok

    if percentile not in ("component", "pooled"):
        raise ValueError(f"percentile: expected 'component' or 'pooled', got {percentile!r}")
    cam = Intrinsics.perspective(fov)
    n = _unit_normals(gb)
    fit = dict(method=method, radius=radius) if method != "derivative" else {}
    if other is None:
        d_img = image_convexity(n, gb.mask, depth=gb.depth, camera=cam, normalize=True, sigma=sigma, **fit)
        valid = curvature_validity(n, gb.mask, depth=gb.depth, camera=cam, sigma=sigma, **fit)
    else:
        d_img = other
        valid = curvature_validity(n, gb.mask, depth=gb.depth, camera=cam, method="quadric", radius=radius)
    d_mesh = gb.convexity
    k = gb.extras["curvature"]
    fg = gb.mask > 0.5
    both = valid & (d_img.norm(dim=1, keepdim=True) > 0.5) & (d_mesh.norm(dim=1, keepdim=True) > 0.5)
    # 3 px from the silhouette and from depth discontinuities (not grazing: `valid`)
    ok = _neighbour_ok(fg, torch.where(fg, gb.depth, torch.zeros_like(gb.depth)), 0.03)
    smooth = fg & ok[0] & ok[1] & ok[2] & ok[3]
    interior = _erode(smooth, 3)
    unit = lambda v: v / v.norm(dim=1, keepdim=True).clamp_min(1e-12)  # noqa: E731 - interpolated D is not unit
    cos = (unit(d_img) * unit(d_mesh)).sum(1, keepdim=True)
    ka = k.abs()
    if percentile == "component":
        q = [torch.quantile(ka[:, i : i + 1][fg].float(), 0.95) for i in range(2)]
    else:
        pooled = torch.quantile(torch.cat([ka[:, 0:1][fg], ka[:, 1:2][fg]]).float(), 0.95)
        q = [pooled, pooled]
    big = [ka[:, i : i + 1] > 0.1 * q[i] for i in range(2)]
    kn = k.norm(dim=1, keepdim=True)
    big_k = kn > 0.1 * torch.quantile(kn[fg].float(), 0.95)  # the cosine's: |K| against its own percentile
    filt = both & interior if keep is None else both & interior & keep
    out: dict[str, float] = {"pixels": float(fg.sum()), "filtered_pixels": float((filt & big_k).sum())}
    for name, sel in (("filtered", filt), ("all", both)):
        signs = []
        for i in range(2):
            s_i = sel & big[i] if name == "filtered" else sel
            agree = (torch.sign(d_img[:, i : i + 1]) == torch.sign(d_mesh[:, i : i + 1]))[s_i]
            signs.append(float(agree.float().mean()) if agree.numel() else math.nan)
        out[f"{name}_sign_k1"], out[f"{name}_sign_k2"] = signs
        c = cos[sel & big_k] if name == "filtered" else cos[sel]
        out[f"{name}_cos_gt_0.9"] = float((c > 0.9).float().mean()) if c.numel() else math.nan
        out[f"{name}_median_cos"] = float(c.median()) if c.numel() else math.nan
    return out


def agreement_rows(
    root: Path,
    size: int = 512,
    meshes: tuple[str, ...] = MESHES,
    sigma: float | None = DEFAULT_SIGMA,
    footprint: bool = True,
    quadric: bool = True,
) -> list[dict[str, Any]]:
    """One row per mesh and pre-smoothing: the fixed ``sigma``, and (with ``footprint``) the
    sigma matched to the mesh's edge length on screen (:func:`torch_arelief.image.scale.footprint_sigma`),
    and (with ``quadric``) ``method="quadric"`` over a ball of :func:`~torch_arelief.image.scale.ring_radius`;
    each with the per-component and the pooled percentile filter."""
    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.image import Intrinsics
    from torch_arelief.image.scale import footprint_sigma, mean_edge_length, ring_radius

    rows = []
    for name in meshes:
        path = root / name
        if not path.is_file():
            continue
        try:
            mesh = load_mesh(str(path))
            gb = pipeline.rasterize(mesh, (size, size))
        except Exception as exc:  # noqa: BLE001 - a broken mesh is reported, not fatal
            rows.append({"row": f"agreement {name}", "error": f"{type(exc).__name__}: {exc}"})
            continue
        edge = mean_edge_length(mesh)
        fp = footprint_sigma(edge, gb.mask, gb.depth, Intrinsics.perspective(40.0))
        settings = [("fixed", sigma)] + ([("footprint", fp)] if footprint else [])
        for kind, s in settings:
            for pct in ("component", "pooled"):
                rows.append(
                    {
                        "row": f"agreement {name}",
                        "size": size,
                        "sigma_kind": kind,
                        "sigma": s,
                        "edge_px": fp,
                        "percentile": pct,
                        **agreement(gb, sigma=s, percentile=pct),
                        "group": "image-agreement",
                    }
                )
        if quadric:
            radius = ring_radius(mesh)
            for pct in ("component", "pooled"):
                rows.append(
                    {
                        "row": f"agreement {name}",
                        "size": size,
                        "sigma_kind": "quadric",
                        "sigma": None,
                        "radius": radius,
                        "radius_px": 5 * fp,
                        "edge_px": fp,
                        "percentile": pct,
                        **agreement(gb, sigma=None, percentile=pct, method="quadric", radius=radius),
                        "group": "image-agreement",
                    }
                )
    return rows


def sphere_search_rows(
    root: Path, size: int = 512, meshes: tuple[str, ...] = MESHES, radii: tuple[float, ...] = (2, 3, 4, 5, 6, 8)
) -> list[dict[str, Any]]:
    """A diagnostic, not the issue's criterion: ``method="quadric"`` (ball of 5 mean edges) against mesh D
    from libigl's *sphere search* (``principal_curvature(V, F, 5, False)``: the vertices within 5 mean
    edges, the neighbourhood the image fit imitates) instead of its 5-ring (topological: on a mesh whose
    edge lengths vary, its extent varies with the local tessellation, which an image cannot see); and the
    sphere-search mesh D itself, at each of ``radii`` mean edges, against the 5-ring mesh D (what a
    metric neighbourhood can reach with the whole mesh in view: no image, no occlusion)."""
    import igl
    import numpy as np

    from torch_arelief.image.scale import ring_radius

    rows = []
    for name, mesh, cam, rast in _views(root, size, meshes):
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        radius = ring_radius(mesh)
        ring = rast(mesh, cam)
        for rad in radii:
            pv1, pv2 = igl.principal_curvature(v, f, rad, False)[2:4]
            k = np.stack([np.maximum(pv1, pv2), np.minimum(pv1, pv2)], -1).astype(np.float32)
            gb = rast(mesh, cam, curvature=k)
            if rad == 5:
                rows.append(
                    {
                        "row": f"sphere search {name}",
                        "edge_cv": _edge_cv(mesh),
                        **agreement(gb, sigma=None, method="quadric", radius=radius),
                        "group": "image-agreement",
                    }
                )
            # libigl's own sphere-search D judged against its 5-ring D
            rows.append(
                {
                    "row": f"sphere-search mesh D vs 5-ring mesh D {name}",
                    "sphere_radius_edges": rad,
                    **agreement(ring, sigma=None, radius=radius, other=gb.convexity),
                    "group": "image-agreement",
                }
            )
    return rows


def _half(mesh: Any) -> Any:
    """The faces whose centroid lies beyond the median vertex x: the half of the mesh
    :func:`tessellation_rows` refines."""
    import numpy as np

    return mesh.vertices[mesh.faces].mean(1)[:, 0] > np.median(mesh.vertices[:, 0])


def _edge_lengths(mesh: Any) -> Any:
    import numpy as np

    return np.linalg.norm(mesh.vertices[mesh.edges[:, 0]] - mesh.vertices[mesh.edges[:, 1]], axis=1)


def _edge_cv(mesh: Any) -> float:
    """The coefficient of variation of the mesh's (unique) edge lengths."""
    e = _edge_lengths(mesh)
    return float(e.std() / e.mean())


def _evened(mesh: Any, factor: float = 1.5, passes: int = 2) -> Any:
    """``mesh`` with its long edges split: ``passes`` times, the faces whose longest edge exceeds
    ``factor`` times the original's median edge length are midpoint-refined (more even edge
    lengths, the same surface)."""
    import numpy as np

    from torch_arelief.geometry.refine import refine_midpoint

    target = factor * float(np.median(_edge_lengths(mesh)))
    out = mesh
    for _ in range(passes):
        v, f = out.vertices, out.faces
        longest = np.stack([np.linalg.norm(v[f[:, i]] - v[f[:, (i + 1) % 3]], axis=1) for i in range(3)], 1).max(1)
        out = refine_midpoint(out, longest > target)
    return out


def tessellation_rows(
    root: Path, size: int = 512, meshes: tuple[str, ...] = MESHES, sigma: float = DEFAULT_SIGMA
) -> list[dict[str, Any]]:
    """A diagnostic, not the issue's criterion: what the criterion measures of the tessellation.

    Each mesh is rasterised with the same camera as two copies of it, the same surface with the
    same interpolated normals in a new tessellation
    (:func:`torch_arelief.geometry.refine.refine_midpoint`): ``refined``, one half (:func:`_half`)
    midpoint-refined, and ``evened``, its long edges split (:func:`_evened`). Reported, per copy:
    how far its G-buffer is from the original's (the image estimators' only input), how far apart
    the image Ds are, the criterion for each estimator against each mesh's own 5-ring D (the
    estimators' parameters from the original mesh, so the same every time), and the copy's 5-ring D
    judged by the criterion against the original's (two references of one surface)."""
    from torch_arelief.geometry.refine import refine_midpoint
    from torch_arelief.image import Intrinsics, image_convexity
    from torch_arelief.image.scale import ring_radius

    cam_i = Intrinsics.perspective(40.0)
    rows = []
    for name, mesh, cam, rast in _views(root, size, meshes):
        radius = ring_radius(mesh)
        fits = (("quadric", dict(sigma=None, method="quadric", radius=radius)), ("derivative", dict(sigma=sigma)))
        g0 = rast(mesh, cam)
        row: dict[str, Any] = {
            "row": f"tessellation {name}",
            "vertices": mesh.num_vertices,
            "edge_cv": _edge_cv(mesh),
            "group": "image-tessellation",
        }
        d_orig = {}
        for method, fit in fits:
            a = agreement(g0, **fit)
            row.update({f"{method}_original_{k}": v for k, v in a.items() if k.startswith("filtered_")})
            d_orig[method] = image_convexity(
                _unit_normals(g0), g0.mask, depth=g0.depth, camera=cam_i, normalize=True, **fit
            )
        for tag, copy in (("refined", refine_midpoint(mesh, _half(mesh))), ("evened", _evened(mesh))):
            g1 = rast(copy, cam)
            fg = (g0.mask > 0.5) & (g1.mask > 0.5)
            dn = (g0.normal - g1.normal).norm(dim=1, keepdim=True)[fg]
            dd = ((g0.depth - g1.depth).abs() / g0.depth.clamp_min(1e-12))[fg]
            row.update(
                {
                    f"{tag}_vertices": copy.num_vertices,
                    f"{tag}_edge_cv": _edge_cv(copy),
                    f"{tag}_mask_pixels_changed": float((g0.mask != g1.mask).sum()),
                    f"{tag}_normal_diff_max": float(dn.max()),
                    f"{tag}_normal_diff_p999": float(torch.quantile(dn, 0.999)),
                    f"{tag}_depth_rel_diff_max": float(dd.max()),
                }
            )
            for method, fit in fits:
                d1 = image_convexity(_unit_normals(g1), g1.mask, depth=g1.depth, camera=cam_i, normalize=True, **fit)
                row[f"{method}_{tag}_image_D_diff_p999"] = float(
                    torch.quantile((d_orig[method] - d1).norm(dim=1, keepdim=True)[fg], 0.999)
                )
                a = agreement(g1, **fit)
                row.update({f"{method}_{tag}_{k}": v for k, v in a.items() if k.startswith("filtered_")})
            a = agreement(g0, sigma=None, radius=radius, other=g1.convexity)
            row.update({f"{tag}_mesh_D_vs_original_{k}": v for k, v in a.items() if k.startswith("filtered_")})
        rows.append(row)
    return rows


def tessellation_figure(root: Path, out: Path, mesh_name: str = "bunny.obj", size: int = 384) -> Path:
    """The README's picture of :func:`tessellation_rows`: the descriptor (cel shading through the
    colour-code ARM) with the 5-ring mesh D of ``mesh_name``, with that of its half-refined copy,
    and with the image D (``method="quadric"``) of the original's G-buffer, side by side."""
    import dataclasses

    import numpy as np
    from PIL import Image

    from torch_arelief import ARM, CelShading
    from torch_arelief.geometry.refine import refine_midpoint
    from torch_arelief.image import Intrinsics, image_convexity
    from torch_arelief.image.scale import ring_radius

    for _, mesh, cam, rast in _views(root, size, (mesh_name,)):
        g0, g1 = rast(mesh, cam), rast(refine_midpoint(mesh, _half(mesh)), cam)
        d_img = image_convexity(
            _unit_normals(g0),
            g0.mask,
            depth=g0.depth,
            camera=Intrinsics.perspective(40.0),
            normalize=True,
            method="quadric",
            radius=ring_radius(mesh),
        )
        cel = CelShading(arm=ARM.preset("colorcode"))
        panels = [cel(g) for g in (g0, g1, dataclasses.replace(g0, convexity=d_img))]
        rgb = [(p[0, :3].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8) for p in panels]
        Image.fromarray(np.concatenate(rgb, 1)).save(out)
        return out
    raise FileNotFoundError(f"{mesh_name} not found under {root}")


def away_from_cuts(gb: Any, radius: float, facing: float = 0.3, fov: float = 40.0) -> torch.Tensor:
    """``(1, 1, H, W)`` bool: the foreground pixels farther than one ball (``radius`` mesh units, on
    screen at the median depth) from a *cut* edge, a foreground pixel next to the background or to a
    surface more than 3 % farther, where ``|n . view| >= facing`` (the visible surface ends while
    still facing the camera, and the mesh's neighbourhood goes on beyond what the image shows)."""
    import numpy as np
    from scipy import ndimage

    from torch_arelief.image import Intrinsics
    from torch_arelief.image.quadric import positions

    n = _unit_normals(gb)
    fgt = gb.mask > 0.5
    fg, d = fgt[0, 0].numpy(), gb.depth[0, 0].numpy()
    _, view, focal = positions(torch.where(fgt, gb.depth, torch.ones_like(gb.depth)), Intrinsics.perspective(fov))
    facing_px = ((n * view).sum(1)[0].abs() >= facing).numpy()
    cut = np.zeros_like(fg)
    for shift in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        fq, dq = np.roll(fg, shift, (0, 1)), np.roll(d, shift, (0, 1))
        cut |= fg & (~fq | (dq > 1.03 * d))
    near = ndimage.distance_transform_edt(~(cut & facing_px)) < radius * focal / float(np.median(d[fg]))
    return torch.from_numpy(fg & ~near)[None, None]


def visibility_rows(
    root: Path, size: int = 512, meshes: tuple[str, ...] = MESHES, facing: float = 0.3
) -> list[dict[str, Any]]:
    """A diagnostic, not the issue's criterion: where ``method="quadric"``'s sign disagreements with the
    5-ring D lie relative to *cut* edges, foreground pixels next to the background or to a surface more
    than 3 % farther whose ``|n . view|`` is at least ``facing`` (the visible surface ends while still
    facing the camera: a crease at the silhouette, or an occluded surface), beyond which the mesh's
    neighbourhood goes on and the image's does not. Per component: the share of the filtered pixels, and
    of their disagreements, within one ball radius on screen (at the median depth) of a cut edge, and the
    medians of the mesh's and the image's ``k_i`` at the disagreements."""
    import numpy as np

    from torch_arelief.image import Intrinsics, image_convexity, image_curvatures
    from torch_arelief.image.quadric import positions
    from torch_arelief.image.scale import ring_radius

    cam_i = Intrinsics.perspective(40.0)
    rows = []
    for name, mesh, cam, rast in _views(root, size, meshes):
        gb = rast(mesh, cam)
        radius = ring_radius(mesh)
        n = _unit_normals(gb)
        k_img = image_curvatures(
            n, gb.mask, depth=gb.depth, camera=cam_i, method="quadric", radius=radius, normalize=True
        )
        d_img = image_convexity(
            n, gb.mask, depth=gb.depth, camera=cam_i, normalize=True, method="quadric", radius=radius
        )
        fgt = gb.mask > 0.5
        fg, d = fgt[0, 0].numpy(), gb.depth[0, 0].numpy()
        near = ~away_from_cuts(gb, radius, facing)[0, 0].numpy()
        focal = positions(torch.where(fgt, gb.depth, torch.ones_like(gb.depth)), cam_i)[2]
        km = gb.extras["curvature"]
        both = (d_img.norm(dim=1, keepdim=True) > 0.5) & (gb.convexity.norm(dim=1, keepdim=True) > 0.5)
        row: dict[str, Any] = {
            "row": f"visibility {name}",
            "ball_px": radius * focal / float(np.median(d[fg])),
            "group": "image-agreement",
        }
        for i in range(2):
            big = km[:, i : i + 1].abs() > 0.1 * torch.quantile(km[:, i : i + 1][fgt].abs(), 0.95)
            sel = (fgt & big & both)[0, 0].numpy()
            dis = sel & (np.sign(d_img[0, i].numpy()) != np.sign(gb.convexity[0, i].numpy()))
            row[f"k{i + 1}_disagree"] = float(dis.sum() / max(sel.sum(), 1))
            row[f"k{i + 1}_near_cut_share_of_pixels"] = float((sel & near).sum() / max(sel.sum(), 1))
            row[f"k{i + 1}_near_cut_share_of_disagreements"] = float((dis & near).sum() / max(dis.sum(), 1))
            row[f"k{i + 1}_agree_away_from_cuts"] = float(1 - (dis & ~near).sum() / max((sel & ~near).sum(), 1))
            if dis.any():
                row[f"k{i + 1}_mesh_median_at_disagreements"] = float(np.median(km[0, i].numpy()[dis]))
                row[f"k{i + 1}_image_median_at_disagreements"] = float(np.median(k_img[0, i].numpy()[dis]))
        rows.append(row)
    return rows


def _views(root: Path, size: int, meshes: tuple[str, ...]) -> Iterator[tuple[str, Any, Any, Any]]:
    """``(name, mesh, camera, rasterizer)`` for each of ``meshes`` present under ``root``: the
    front view at 40 degrees the agreement tables use."""
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.pipeline import view_camera
    from torch_arelief.render.rasterizer import GLRasterizer

    with GLRasterizer((size, size), samples=1) as gl:  # one sample: the measured numbers predate the 2x2 default

        def rast(mesh: Any, cam: Any, **kw: Any) -> Any:  # the mesh's own D unless told otherwise
            kw.setdefault("curvature", principal_curvatures(mesh))
            return gl(mesh, cam, **kw)

        for name in meshes:
            if (root / name).is_file():
                mesh = load_mesh(str(root / name))
                yield name, mesh, view_camera(mesh, (size, size), 0.0, None, "perspective", up="y", builtin=False), rast


def _evened_to(mesh: Any, cv: float = 0.35, max_passes: int = 8, max_vertices: int = 400_000) -> Any:
    """``mesh`` with its long edges split (midpoint refinement, the same surface) until the edge-length
    coefficient of variation is at most ``cv``: each pass splits the faces whose longest edge exceeds
    ``factor`` times the original's median edge, ``factor`` 1.5 and lowered by 0.25 (down to 1) when no
    face exceeds it; it stops after ``max_passes`` or past ``max_vertices`` (the row records the CV reached)."""
    import numpy as np

    from torch_arelief.geometry.refine import refine_midpoint

    median = float(np.median(_edge_lengths(mesh)))
    out, factor = mesh, 1.5
    for _ in range(max_passes):
        if _edge_cv(out) <= cv or out.num_vertices > max_vertices:
            break
        v, f = out.vertices, out.faces
        longest = np.stack([np.linalg.norm(v[f[:, i]] - v[f[:, (i + 1) % 3]], axis=1) for i in range(3)], 1).max(1)
        while factor > 1.0 and not (longest > factor * median).any():
            factor -= 0.25
        sel = longest > factor * median
        if not sel.any():
            break
        out = refine_midpoint(out, sel)
    return out


def crease_share(mesh: Any, angle: float = 30.0) -> float:
    """The share of interior edges whose dihedral angle exceeds ``angle`` degrees (a crease measure,
    reported beside :data:`SMOOTH_MESHES`)."""
    import numpy as np
    import trimesh

    t = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    a = t.face_adjacency_angles
    return float((a > math.radians(angle)).mean()) if len(a) else 0.0


#: The restated criterion (issue 29): the share thresholds for sign k1, sign k2 and ``cos > 0.9``.
RESTATED_TARGETS = (0.95, 0.95, 0.90)
#: The smooth shared meshes of the 5-ring k1 test: the scanned and sculpted surfaces (the meshes' README);
#: fandisk is a CAD part with sharp creases, busted.stl and featuretype.stl are faceted soups.
SMOOTH_MESHES = ("bunny.obj", "armadillo.obj", "lucy.obj", "spot.obj", "ogre/bs_rest.obj")


def restated_rows(
    root: Path, size: int = 384, meshes: tuple[str, ...] = MESHES, sigma: float = DEFAULT_SIGMA, cv: float = 0.35
) -> list[dict[str, Any]]:
    """The mesh-free criterion against references that do not depend on tessellation (issue 29).

    Per mesh, the image D (``method="quadric"`` over the ball of :func:`ring_radius`, and the derivative
    method at ``sigma``) against (a) the mesh's 5-ring D, (b) the 5-ring D of an evened copy
    (:func:`_evened_to`: edge-length CV at most ``cv``) and (c) libigl's sphere-search D at the quadric's
    radius (5 mean edges), on the filtered pixels of :func:`agreement` that are also away from cut edges
    (:func:`away_from_cuts`). ``passes_b_or_c``: the whole criterion holds against (b) or (c);
    ``k1_against_a``: the k1 sign holds against (a)."""
    import igl
    import numpy as np

    from torch_arelief.image.scale import ring_radius

    rows = []
    for name, mesh, cam, rast in _views(root, size, meshes):
        radius = ring_radius(mesh)
        g_a = rast(mesh, cam)
        keep = away_from_cuts(g_a, radius)
        even = _evened_to(mesh, cv)
        g_b = rast(even, cam)
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        pv1, pv2 = igl.principal_curvature(v, f, 5, False)[2:4]
        k = np.stack([np.maximum(pv1, pv2), np.minimum(pv1, pv2)], -1).astype(np.float32)
        g_c = rast(mesh, cam, curvature=k)
        crease = crease_share(mesh)
        row: dict[str, Any] = {
            "row": f"restated {name}",
            "size": size,
            "vertices": mesh.num_vertices,
            "edge_cv": _edge_cv(mesh),
            "evened_vertices": even.num_vertices,
            "evened_edge_cv": _edge_cv(even),
            "crease_share": crease,
            "smooth": name in SMOOTH_MESHES,
            "away_from_cuts_share": float(keep.sum() / (g_a.mask > 0.5).sum()),
            "group": "image-restated",
        }
        for method, fit in (
            ("quadric", dict(sigma=None, method="quadric", radius=radius)),
            ("derivative", dict(sigma=sigma)),
        ):
            ok_bc = False
            for ref, g in (("a", g_a), ("b", g_b), ("c", g_c)):
                a = agreement(g, keep=keep, **fit)
                vals = (a["filtered_sign_k1"], a["filtered_sign_k2"], a["filtered_cos_gt_0.9"])
                row.update({f"{method}_{ref}_{k}": x for k, x in a.items() if k.startswith("filtered_")})
                if ref in ("b", "c"):
                    ok_bc |= all(x >= t for x, t in zip(vals, RESTATED_TARGETS))
                else:
                    row[f"{method}_k1_against_a"] = vals[0] >= RESTATED_TARGETS[0]
            row[f"{method}_passes_b_or_c"] = ok_bc
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def restated_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per image method: how many meshes pass against (b) or (c) (the issue asks for 6 of 8) and
    whether every smooth mesh's k1 sign holds against (a)."""
    import datetime

    out: dict[str, Any] = {
        "row": "restated summary",
        "group": "image-restated",
        "meshes": len(rows),
        "date": datetime.date.today().isoformat(),
    }
    for method in ("quadric", "derivative"):
        out[f"{method}_meshes_passing_b_or_c"] = sum(bool(r.get(f"{method}_passes_b_or_c")) for r in rows)
        smooth = [r for r in rows if r.get("smooth")]
        out[f"{method}_smooth_meshes"] = [r["row"].split(" ", 1)[1] for r in smooth]
        out[f"{method}_k1_against_a_on_every_smooth_mesh"] = all(r[f"{method}_k1_against_a"] for r in smooth)
    return out


def restated_figure(
    root: Path,
    out: Path,
    meshes: tuple[str, ...] = ("bunny.obj", "lucy.obj", "ogre/bs_rest.obj", "fandisk.obj"),
    size: int = 256,
) -> Path:
    """The docs' picture of :func:`restated_rows`: per mesh (rows), the descriptor (cel shading through the
    colour-code ARM) with the image D (``method="quadric"``), with (c) libigl's sphere-search D at the
    quadric's radius, and with (a) the 5-ring D; the pixels near cut edges, which the criterion leaves
    out, greyed in the first panel."""
    import dataclasses

    import igl
    import numpy as np
    from PIL import Image

    from torch_arelief import ARM, CelShading
    from torch_arelief.image import Intrinsics, image_convexity
    from torch_arelief.image.scale import ring_radius

    cel = CelShading(arm=ARM.preset("colorcode"))
    rows = []
    for _, mesh, cam, rast in _views(root, size, meshes):
        radius = ring_radius(mesh)
        g_a = rast(mesh, cam)
        v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        pv1, pv2 = igl.principal_curvature(v, f, 5, False)[2:4]
        g_c = rast(mesh, cam, curvature=np.stack([np.maximum(pv1, pv2), np.minimum(pv1, pv2)], -1).astype(np.float32))
        d_img = image_convexity(
            _unit_normals(g_a),
            g_a.mask,
            depth=g_a.depth,
            camera=Intrinsics.perspective(40.0),
            normalize=True,
            method="quadric",
            radius=radius,
        )
        keep = away_from_cuts(g_a, radius)
        panels = [cel(g) for g in (dataclasses.replace(g_a, convexity=d_img), g_c, g_a)]
        rgb = [p[0, :3].permute(1, 2, 0).clamp(0, 1).numpy() for p in panels]
        grey = ((g_a.mask > 0.5) & ~keep)[0, 0].numpy()[..., None]
        rgb[0] = np.where(grey, 0.55 * rgb[0] + 0.45 * 0.85, rgb[0])
        rows.append(np.concatenate(rgb, 1))
    Image.fromarray((np.concatenate(rows, 0) * 255).round().astype(np.uint8)).save(out)
    return out


def matched_scale_rows(
    root: Path,
    size: int = 512,
    meshes: tuple[str, ...] = MESHES,
    rings: tuple[int, ...] = (5, 2, 1),
    sigmas: tuple[float, ...] = (2.0, 4.0),
) -> list[dict[str, Any]]:
    """A diagnostic, not the issue's criterion: the same agreement against mesh D rasterised from
    the per-frame fit at other scales (``CurvatureOperator(rings=...)``; 5 is libigl's default,
    what the criterion uses), with the image path at each pre-smoothing ``sigmas``."""
    import numpy as np

    from torch_arelief.geometry.dynamic_curvature import CurvatureOperator

    rows = []
    for name, mesh, cam, rast in _views(root, size, meshes):
        x = torch.tensor(mesh.vertices, dtype=torch.float32)
        for r in rings:
            op = CurvatureOperator(mesh.faces, mesh.num_vertices, rings=r, smoothing=1 if r == 1 else 0)
            pc = op(x)
            k = torch.stack([pc.k1, pc.k2], -1).numpy().astype(np.float32)
            gb = rast(mesh, cam, curvature=k)
            for s in sigmas:
                rows.append(
                    {
                        "row": f"matched scale {name}",
                        "rings": r,
                        "sigma": s,
                        **agreement(gb, sigma=s),
                        "group": "image-agreement",
                    }
                )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--agreement", action="store_true", help="also the real-mesh agreement table (needs GL)")
    ap.add_argument(
        "--matched", action="store_true", help="also the diagnostic against mesh D at other fit scales (needs GL)"
    )
    ap.add_argument(
        "--sphere",
        action="store_true",
        help="also the diagnostic of method='quadric' against libigl's sphere-search D (needs GL)",
    )
    ap.add_argument(
        "--tessellation",
        action="store_true",
        help="also the diagnostic of each mesh against its half-refined copy (needs GL)",
    )
    ap.add_argument(
        "--figure",
        default=None,
        help="also write the tessellation picture (tessellation_figure) to this PNG (needs GL)",
    )
    ap.add_argument(
        "--visibility",
        action="store_true",
        help="also the diagnostic of the quadric's disagreements near cut edges (needs GL)",
    )
    ap.add_argument(
        "--quadric-speed",
        action="store_true",
        help="also method='quadric' against the derivative method on a rasterised mesh (needs GL)",
    )
    ap.add_argument(
        "--restated",
        action="store_true",
        help="also the restated mesh-free criterion against tessellation-free references (needs GL)",
    )
    ap.add_argument("--restated-figure", default=None, help="also write the restated criterion's picture (needs GL)")
    ap.add_argument("--size", type=int, default=None)
    ap.add_argument("--skip-speed", action="store_true", help="only the agreement table")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    root = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
    rows = [] if a.skip_speed else speed_rows(a.size or (256 if a.quick else 1024), 3 if a.quick else 9)
    if a.agreement:
        rows += agreement_rows(root, 512 if not a.quick else 256)
    if a.matched:
        rows += matched_scale_rows(root, 512 if not a.quick else 256)
    if a.sphere:
        rows += sphere_search_rows(root, 512 if not a.quick else 256)
    if a.tessellation:
        rows += tessellation_rows(root, 512 if not a.quick else 256)
    if a.figure:
        tessellation_figure(root, Path(a.figure))
    if a.visibility:
        rows += visibility_rows(root, 512 if not a.quick else 256)
    if a.restated:
        r = restated_rows(root, a.size or (384 if not a.quick else 192))
        rows += r + [restated_summary(r)]
    if a.restated_figure:
        restated_figure(root, Path(a.restated_figure))
    if a.quadric_speed:
        rows += quadric_speed_rows(root, 512 if not a.quick else 256, 1 if a.quick else 3)
    text = json.dumps(rows, indent=1)
    if a.out:
        tmp = Path(a.out).with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(a.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
