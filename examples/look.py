"""Measure the look at the defaults on procedural meshes no default was tuned on (issue #25).

    python examples/look.py --size 256 --out /tmp/look          # JSON + a contact sheet per mesh
    python examples/look.py --meshes capsule,knot --styles lines,counter
    python examples/look.py --styles lines --meshes ../shared/meshes/bunny.obj,../shared/meshes/lucy.obj

For each mesh (:func:`procedural_meshes`: a 2 x 2 x 3 capsule, a torus-knot tube, a
noisy "scanned" sphere, a superquadric CAD-like block, a head with an ear in front of
it, a sphere with a regular pattern of bumps and dimples; ``--meshes random:0,random:1``
adds shapes drawn at random by a seed, :func:`random_shape`) and each style of the
registry, rendered as ``arelief render`` does (the default view, ``L0`` fitted to the
view, each style's registry defaults: its ARM, its outline, the default supersampling),
it measures:

- ``silhouette``: the share of silhouette pixels (foreground, ``m >= 1/2``, with a
  4-neighbour of the background) whose value differs from the background by at
  least 1/4 (the issue's measure; it asks >= 95 % for every style);
- ``fractional``: the share of silhouette-band pixels with fractional coverage
  (antialiasing: 0 without supersampling);
- ``ink``: the share of the foreground (``m >= 1/2``) drawn at 1/2 or darker; for ``lines``,
  the outline and the interior lines (the issue asks 2-40 % for ``lines``);
- ``interior_dark``: the same share over the interior (foreground pixels farther than
  4 pixels from the background): for ``lines``, the interior lines alone
  (``interior_lines`` in the JSON).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import trimesh

from torch_arelief import pipeline
from torch_arelief.geometry.mesh import Mesh, renderable
from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES
from torch_arelief.imageio import save_image
from torch_arelief.relief import DEFAULT_SIGMA, auto_scale
from torch_arelief.styles import STYLES


# ------------------------------------------------------------------ meshes
def _grid_faces(nu: int, nv: int, wrap_u: bool = True) -> np.ndarray:
    """Two triangles per cell of a ``nu x nv`` vertex grid, ``v`` wrapping (and ``u`` with ``wrap_u``)."""
    f = []
    for i in range(nu if wrap_u else nu - 1):
        for j in range(nv):
            a, b = i * nv + j, i * nv + (j + 1) % nv
            c, d = ((i + 1) % nu) * nv + j, ((i + 1) % nu) * nv + (j + 1) % nv
            f += [(a, c, b), (b, c, d)]
    return np.array(f, dtype=np.int64)


def capsule() -> Mesh:
    """A capsule of extents 2 x 2 x 3, its long axis along Z (seen end-on from the old default view)."""
    import trimesh

    return Mesh.from_trimesh(trimesh.creation.capsule(height=1.0, radius=1.0, count=[48, 48]), name="capsule")


def torus_knot(p: int = 2, q: int = 3, tube: float = 0.28, nu: int = 480, nv: int = 24) -> Mesh:
    """A (p, q) torus-knot tube (parallel-transported frames, so the tube does not twist)."""
    t = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    r = 1.0 + 0.45 * np.cos(q * t)
    c = np.stack([r * np.cos(p * t), r * np.sin(p * t), 0.45 * np.sin(q * t)], -1)
    tang = np.roll(c, -1, 0) - np.roll(c, 1, 0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    n0 = np.cross(tang[0], [0.0, 0.0, 1.0])
    n0 /= np.linalg.norm(n0)
    normals = [n0]
    for i in range(1, nu):
        n = normals[-1] - np.dot(normals[-1], tang[i]) * tang[i]
        normals.append(n / np.linalg.norm(n))
    nrm = np.array(normals)
    bin_ = np.cross(tang, nrm)
    # close the frame: spread the holonomy angle along the curve
    ang = math.atan2(np.dot(np.cross(nrm[-1], n0), tang[0]), np.dot(nrm[-1], n0))
    s = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    verts = []
    for i in range(nu):
        a = s[:, None] + ang * i / nu
        ring = c[i] + tube * (np.cos(a) * nrm[i] + np.sin(a) * bin_[i])
        verts.append(ring)
    return Mesh(np.concatenate(verts), _grid_faces(nu, nv)[:, ::-1].copy(), name="torus_knot")  # outward


def noisy_sphere(seed: int = 0) -> Mesh:
    """A sphere with scanner-like noise: 0.4 % radial jitter per vertex plus a few low bumps."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(m.vertices, dtype=np.float64)
    rng = np.random.default_rng(seed)
    bumps = 0.03 * np.sin(3 * v[:, 0] + 1.0) * np.cos(2 * v[:, 1] - 0.5)
    v = v * (1.0 + bumps + 0.004 * rng.standard_normal(len(v)))[:, None]
    return Mesh(v, np.asarray(m.faces), name="noisy_sphere")


def superquadric(e: float = 0.25, nu: int = 96, nv: int = 192) -> Mesh:
    """A rounded block |x|^(2/e) + |y|^(2/e) + |z|^(2/e) = 1 scaled to 1.6 x 1 x 0.7 (a CAD-like part)."""

    def f(w: np.ndarray, m: float) -> np.ndarray:
        return np.sign(w) * np.abs(w) ** m

    eta = np.linspace(-np.pi / 2, np.pi / 2, nu)[1:-1]
    om = np.linspace(-np.pi, np.pi, nv, endpoint=False)
    E, O = np.meshgrid(eta, om, indexing="ij")
    x = f(np.cos(E), e) * f(np.cos(O), e) * 1.6
    y = f(np.cos(E), e) * f(np.sin(O), e) * 0.7
    z = f(np.sin(E), e)
    v = np.stack([x, z, y], -1).reshape(-1, 3)
    k = len(eta)
    faces = _grid_faces(k, nv, wrap_u=False)
    south, north = len(v), len(v) + 1
    v = np.concatenate([v, [[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]])
    ring0, ringk = np.arange(nv), (k - 1) * nv + np.arange(nv)
    cap_s = np.stack([np.full(nv, south), ring0, np.roll(ring0, -1)], 1)
    cap_n = np.stack([np.full(nv, north), np.roll(ringk, -1), ringk], 1)
    return Mesh(v, np.concatenate([faces, cap_s, cap_n]), name="superquadric")


def head_with_ear() -> Mesh:
    """A head (a sphere) with an ear (a flattened sphere) in front of its side: a depth edge inside."""
    import trimesh

    head = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    ear = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    ear.apply_scale([0.5, 1.0, 1.0])
    ear.apply_translation([0.75, 0.35, 0.75])
    both = trimesh.util.concatenate([head, ear])
    return Mesh(np.asarray(both.vertices), np.asarray(both.faces), name="head_with_ear")


def low_poly_torus() -> Mesh:
    """A torus of 256 faces (16 x 8 sections): the low-poly case of the display refinement."""
    t = trimesh.creation.torus(1.0, 0.4, major_sections=16, minor_sections=8)
    return Mesh(t.vertices, t.faces, name="low_poly_torus")


def low_poly_sphere() -> Mesh:
    """An icosphere of 80 faces."""
    t = trimesh.creation.icosphere(subdivisions=1)
    return Mesh(t.vertices, t.faces, name="low_poly_sphere")


def bumpy_sphere(n: int = 5, amp: float = 0.08) -> Mesh:
    """A sphere with a regular pattern of bumps and dimples (features, not noise): r = 1 + a sin(n u) sin(n v)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(m.vertices, dtype=np.float64)
    u, w = np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1, 1))
    return Mesh(v * (1.0 + amp * np.sin(n * u) * np.sin(n * w))[:, None], np.asarray(m.faces), name="bumpy_sphere")


def _rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (a random unit quaternion)."""
    w, x, y, z = (q := rng.standard_normal(4)) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_shape(seed: int) -> Mesh:
    """A shape drawn by ``seed``, so that no default can have been tuned on it, in a random orientation.

    ``seed % 3`` picks the kind: 0 a blob (a sphere pushed out and in by 3-8 Gaussian bumps and
    dents of random place, width and height, then scaled by 0.6-1.6 per axis), 1 the same with
    scanner noise (0.3 mean edge lengths along the normals), 2 a CAD primitive, by ``seed // 3 % 3``: a
    cylinder, a cone or a box of random proportions (flat faces and sharp rims, finely tessellated)."""
    rng = np.random.default_rng(seed)
    if seed % 3 == 2:
        kind = ("cylinder", "cone", "box")[seed // 3 % 3]
        if kind == "cylinder":
            t = trimesh.creation.cylinder(radius=rng.uniform(0.3, 1.0), height=rng.uniform(0.5, 3.0), sections=64)
        elif kind == "cone":
            t = trimesh.creation.cone(radius=rng.uniform(0.4, 1.0), height=rng.uniform(0.8, 2.5), sections=64)
        else:
            t = trimesh.creation.box(extents=rng.uniform(0.5, 2.0, 3))
        t = t.subdivide_to_size(0.05)
        v, f = np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces)
    else:
        kind = ("blob", "scanned_blob")[seed % 3]
        t = trimesh.creation.icosphere(subdivisions=5)
        u, f = np.asarray(t.vertices, dtype=np.float64), np.asarray(t.faces)
        k = int(rng.integers(3, 9))
        c = rng.standard_normal((k, 3))
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        amp, width = rng.uniform(-0.25, 0.35, k), rng.uniform(0.25, 0.7, k)
        d2 = ((u[:, None, :] - c[None]) ** 2).sum(-1)
        v = u * (1.0 + (amp * np.exp(-d2 / (2 * width**2))).sum(1))[:, None] * rng.uniform(0.6, 1.6, 3)
        if kind == "scanned_blob":
            edge = float(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean())
            n = trimesh.Trimesh(v, f, process=False).vertex_normals
            v = v + 0.3 * edge * rng.standard_normal(len(v))[:, None] * n
    return Mesh(v @ _rotation(rng).T, f, name=f"{kind}_{seed}")


MESHES = {
    "capsule": capsule,
    "knot": torus_knot,
    "scan": noisy_sphere,
    "cad": superquadric,
    "head": head_with_ear,
    "bumps": bumpy_sphere,
}


def procedural_meshes(names: Sequence[str] | None = None) -> dict[str, Mesh]:
    """The measured meshes, by short name (``random:N`` is :func:`random_shape` of seed N, keyed by its
    name; a name that is neither is a mesh file, keyed by its stem: ``--meshes ../shared/meshes/bunny.obj``)."""
    from torch_arelief import load_mesh

    out: dict[str, Mesh] = {}
    for n in names or MESHES:
        if n.startswith("random:"):
            m = random_shape(int(n[7:]))
            out[str(m.name)] = m
        else:
            out[n if n in MESHES else Path(n).stem] = MESHES[n]() if n in MESHES else renderable(load_mesh(n))
    return out


# ------------------------------------------------------------------ measures
def silhouette_band(mask: np.ndarray) -> np.ndarray:
    """Foreground pixels (m >= 1/2) with a 4-neighbour in the background (m < 1/2)."""
    fg = mask >= 0.5
    p = np.pad(fg, 1, mode="edge")
    nb_bg = ~p[:-2, 1:-1] | ~p[2:, 1:-1] | ~p[1:-1, :-2] | ~p[1:-1, 2:]
    return fg & nb_bg


def interior(mask: np.ndarray, margin: int = 4) -> np.ndarray:
    from scipy import ndimage

    return ndimage.binary_erosion(mask >= 0.5, iterations=margin, border_value=1)


#: The overrides of :func:`render_style` that choose the view (the rest go to the style).
_VIEW_KEYS = ("samples", "yaw", "zoom", "refine")


def _rasterize(mesh: Mesh, size: int, smoothed: bool, overrides: dict[str, Any]) -> Any:
    return pipeline.rasterize(
        renderable(mesh),
        (size, size),
        num_scales=DEFAULT_NUM_SCALES if smoothed else None,
        **{k: v for k, v in overrides.items() if k in _VIEW_KEYS},
    )


def _shade(gb: Any, style: str, smoothed: bool, overrides: dict[str, Any]) -> torch.Tensor:
    kw = {k: v for k, v in overrides.items() if k not in _VIEW_KEYS}
    scale = kw.pop("scale", None) or auto_scale(gb.normal, gb.mask, DEFAULT_SIGMA)
    shader = pipeline.build_shader(
        style, scale=scale, num_scales=DEFAULT_NUM_SCALES if smoothed else None, source="gbuffer", **kw
    )
    with torch.no_grad():
        return shader(gb)


def render_style(mesh: Mesh, style: str, size: int, **overrides: Any) -> tuple[torch.Tensor, Any]:
    """``arelief render MESH --style STYLE`` at its defaults (in process): the image and the G-buffer."""
    smoothed = "smoothed_normals" in STYLES[style].reads
    gb = _rasterize(mesh, size, smoothed, overrides)
    return _shade(gb, style, smoothed, overrides), gb


def render_styles(
    mesh: Mesh, styles: Sequence[str], size: int, **overrides: Any
) -> dict[str, tuple[torch.Tensor, Any]]:
    """:func:`render_style` for each of ``styles``, the mesh rasterised once per kind of G-buffer
    (with or without the smoothed normals exaggerated shading reads): the same pictures."""
    gbs: dict[bool, Any] = {}
    out = {}
    for style in styles:
        smoothed = "smoothed_normals" in STYLES[style].reads
        if smoothed not in gbs:
            gbs[smoothed] = _rasterize(mesh, size, smoothed, overrides)
        out[style] = (_shade(gbs[smoothed], style, smoothed, overrides), gbs[smoothed])
    return out


def measure(image: torch.Tensor, gb: Any, background: float = 1.0) -> dict[str, float]:
    m = gb.mask[0, 0].numpy()
    img = image[0].numpy()
    band = silhouette_band(m)
    diff = np.abs(img - background).max(axis=0)
    out = {
        "silhouette": float((diff[band] >= 0.25).mean()),
        "fractional": float(((m > 0.02) & (m < 0.98))[band | silhouette_band(1.0 - m)].mean()),
    }
    dark = img.min(axis=0) <= 0.5
    out["ink"] = float(dark[m >= 0.5].mean())
    out["interior_dark"] = float(dark[interior(m)].mean())
    return out


def turntable_coherence(
    mesh: Mesh,
    style: str,
    size: int = 128,
    frames: int = 24,
    degrees: float = 12.0,
    origins: Sequence[float] = (0.0, 5.0),
    steps: Sequence[float] = (0.25, 0.5, 1.0),
) -> dict:
    """Temporal coherence of ``style`` on a turntable (:mod:`torch_arelief.animation.coherence`):
    ``pops`` (largest frame-to-frame change over the median, ``frames`` frames over ``degrees``) and
    ``slope`` (the continuity slope over yaw steps of ``steps`` degrees: 1 continuous, 0 popping),
    with ``L0`` fitted on the first frame and kept, as ``arelief animate`` does."""
    from torch_arelief.animation import coherence as co
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.render.rasterizer import GLRasterizer

    mesh = renderable(mesh)
    curv = principal_curvatures(mesh)
    cam0 = pipeline.view_camera(mesh, (size, size), None)
    shader: list[Any] = []

    def render(yaws: Sequence[float]) -> torch.Tensor:
        out = []
        with GLRasterizer((size, size)) as rast:
            for y in yaws:
                gb = rast(mesh, cam0.orbit(yaw=float(y)), curvature=curv)
                if not shader:
                    shader.append(pipeline.build_shader(style, scale=auto_scale(gb.normal, gb.mask, DEFAULT_SIGMA)))
                with torch.no_grad():
                    out.append(shader[0](gb))
        return torch.cat(out)

    turn = render([degrees * i / frames for i in range(frames)])
    return {"pops": co.pops_ratio(turn), "slope": co.measure_continuity(render, origins, steps)}


def _grey3(x: torch.Tensor) -> torch.Tensor:
    return x[:1] if x.shape[1] == 3 else x[:1, :1].expand(1, 3, -1, -1)


def figures(out: Path, size: int = 256, only: Sequence[str] | None = None) -> list[Path]:
    """The pictures of ``docs/guides/styles.md`` (each a row of panels, left to right); ``only``: those
    of these names (``look_lines``, ...)."""
    import torch.nn.functional as F

    from torch_arelief import ARM

    out.mkdir(parents=True, exist_ok=True)
    knot, cap = torus_knot(), capsule()
    written = []

    def want(name: str) -> bool:
        return only is None or name in only

    if want("look_outline"):
        row = []
        for style in ("counter", "xtoon", "lambert"):
            for outline in (0.0, None):
                kw = {} if outline is None else {"outline": outline}
                row.append(_grey3(render_style(knot, style, size, **kw)[0]))
        written.append(save_image(torch.cat(row, 3), out / "look_outline.png"))
    if want("look_default_view"):
        old = render_style(cap, "lambert", size, yaw=0.0)[0]
        new = render_style(cap, "lambert", size)[0]
        far = render_style(cap, "lambert", size, zoom=0.25)[0]
        written.append(save_image(torch.cat([_grey3(old), _grey3(new), _grey3(far)], 3), out / "look_default_view.png"))
    if want("look_antialiasing"):
        one = render_style(knot, "xtoon", size, samples=1, outline=0.0)[0]
        four = render_style(knot, "xtoon", size, samples=4, outline=0.0)[0]
        lined = render_style(knot, "xtoon", size)[0]

        def crop(x):
            return F.interpolate(
                _grey3(x)[..., size // 8 : size // 8 + size // 4, size // 8 : size // 8 + size // 4],
                scale_factor=4,
                mode="nearest",
            )

        written.append(save_image(torch.cat([crop(one), crop(four), crop(lined)], 3), out / "look_antialiasing.png"))
    if want("look_lines"):
        tex = ARM.preset("cylinders", size=64).texture.clone()
        tex[:, 40:, 40:] = 0.9  # paint the strong saddles (lower right) light: new lines where r crosses 3/4 there
        row = [_grey3(render_style(m, "lines", size)[0]) for m in (cap, knot, superquadric())]
        row.append(_grey3(render_style(knot, "lines", size, arm=ARM(tex))[0]))
        written.append(save_image(torch.cat(row, 3), out / "look_lines.png"))
    if want("look_display_refine"):
        # low-poly meshes in cel and Lambert, their own triangles (refine=False) and the default
        # display refinement (their Loop limit surface)
        row = []
        for make in (low_poly_torus, low_poly_sphere):
            m = make()
            for style in ("cel", "lambert"):
                for refine in (False, True):
                    row.append(_grey3(render_style(m, style, size, refine=refine)[0]))
        written.append(save_image(torch.cat(row, 3), out / "look_display_refine.png"))
    if want("look_styles_knot"):
        row = [_grey3(render_style(knot, st, size)[0]) for st in STYLES]
        written.append(save_image(torch.cat(row, 3), out / "look_styles_knot.png"))
    if want("look_random"):
        # four of the shapes drawn at random (a blob, a scanned blob, a cone, a box): a row each, every style
        rows = [
            torch.cat([_grey3(render_style(random_shape(seed), st, size)[0]) for st in STYLES], 3)
            for seed in (3, 4, 5, 8)
        ]
        written.append(save_image(torch.cat(rows, 2), out / "look_random.png"))
    if want("look_flat_view"):
        # a box: cel, descriptor and lines with L0 fitted over every pixel (the old rule: float
        # rounding, the faces being most of the view), then as fitted now (the curved pixels only)
        from torch_arelief.relief import MIN_SCALE, curvedness

        box = random_shape(8)
        gb = pipeline.rasterize(box, (size, size))
        lval = curvedness(gb.normal, gb.mask, DEFAULT_SIGMA)
        old = max(MIN_SCALE, 2.0 * float(torch.quantile(lval[gb.mask > 0.5].float(), 0.5)))
        row = [
            _grey3(render_style(box, st, size, **kw)[0])
            for kw in ({"scale": old}, {})
            for st in ("cel", "descriptor", "lines")
        ]
        written.append(save_image(torch.cat(row, 3), out / "look_flat_view.png"))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--out", type=Path, default=Path("/tmp/arelief-look"))
    ap.add_argument("--meshes", default=",".join(MESHES))
    ap.add_argument("--styles", default=",".join(STYLES))
    ap.add_argument("--outline", default=None, help="override every style's outline (a width, or 0)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here (default: OUT/look.json)")
    ap.add_argument("--figures", type=Path, default=None, help="only write the guide's pictures into this folder")
    ap.add_argument("--only", default=None, help="with --figures: only these pictures (comma-separated, look_lines)")
    args = ap.parse_args(argv)
    if args.figures is not None:
        for p in figures(args.figures, args.size, None if args.only is None else args.only.split(",")):
            print(p)
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    meshes = procedural_meshes([s for s in args.meshes.split(",") if s])
    styles = [s for s in args.styles.split(",") if s]
    results: dict[str, Any] = {}
    for name, mesh in meshes.items():
        row = []
        for style in styles:
            kw = {} if args.outline is None else {"outline": float(args.outline)}
            image, gb = render_style(mesh, style, args.size, **kw)
            res = measure(image, gb)
            if style == "lines":
                res["interior_lines"] = res["interior_dark"]
            results.setdefault(name, {})[style] = res
            row.append(image[:1] if image.shape[1] == 3 else image[:1, :1].expand(1, 3, -1, -1))
            print(f"{name:8s} {style:12s} " + " ".join(f"{k} {v:.3f}" for k, v in res.items()), flush=True)
        save_image(torch.cat(row, dim=3), args.out / f"look_{name}.png")
    doc = {
        "date": datetime.date.today().isoformat(),
        "size": args.size,
        "styles": styles,
        "results": results,
        "outline": args.outline,
    }
    (args.json or args.out / "look.json").write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
