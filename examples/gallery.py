"""Render the docs' pictures: every style, and the paper's Figures 1 and 2 on two real meshes.

    python examples/gallery.py                       # writes docs/images/ and the figure section of docs/guides/figures.md
    python examples/gallery.py --size 512 --mesh ../shared/meshes/lucy.obj --out /tmp/gallery --no-readme
    python examples/gallery.py --styles lines        # only those styles' pictures (and the ARMs), no figure panels

Each style uses its default ARM (``torch_arelief.pipeline.DEFAULT_ARMS``); the
ARMs themselves are written too (``arm_<preset>.png``, k1 to the right, k2 up).
The figure panels (:data:`FIGURE_MESHES`, :func:`figure_plan`) are rendered with
the library's modules at their defaults, in each mesh's front view; the
parameters of every panel go into ``docs/images/figures.json`` and, printed
under each picture, into the section of ``docs/guides/figures.md`` between the ``figures`` markers
(:data:`FIGURES_PAGE`; the README shows the style strip).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from torch_arelief import pipeline
from torch_arelief.arm import ARM, PRESETS
from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES
from torch_arelief.imageio import save_image
from torch_arelief.relief import DEFAULT_SCALE, DEFAULT_SIGMA, auto_scale

ROOT = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("ARELIEF_MESHES", ROOT.parent / "shared" / "meshes"))
#: The style table's mesh: the armadillo, turned to its front (the Stanford scans face -Z).
STYLE_YAW = 180.0
#: The two meshes of the figure reproductions: (file stem, yaw of its front view).
FIGURE_MESHES = (("armadillo", 180.0), ("lucy", 0.0))
#: Size of the figure panels (square) and of the style table's pictures.
FIGURE_SIZE = 256
STYLE_SIZE = 320
#: The panels: (figure, panel id, title, module, its parameters beyond sigma and L0).
PANELS: tuple[tuple[str, str, str, str, dict[str, Any]], ...] = (
    ("1", "fig1b", "(b) descriptor S through the colour-code ARM", "CelShading", {"arm": "colorcode"}),
    ("1", "fig1c", "(c) features ARM", "CelShading", {"arm": "features"}),
    ("1", "fig1d", "(d) convexity ARM", "CelShading", {"arm": "convexity"}),
    ("2", "fig2_lambert", "Lambert (reference)", "LambertShading", {}),
    ("2", "fig2a", "(a) X-Toon, detail = r", "XToonShading", {"arm": "relief", "toon": "detail"}),
    ("2", "fig2b", "(b) counter-shading", "CounterShading", {"arm": "relief"}),
    ("2", "fig2c", "(c) exaggerated shading, relief ARM", "ExaggeratedShading", {"arm": "relief"}),
    ("2", "fig2c_everywhere", "(c) exaggerated everywhere (r = 1)", "ExaggeratedShading", {"arm": None}),
)
BEGIN, END = "<!-- figures:begin (written by examples/gallery.py) -->", "<!-- figures:end -->"
#: The docs page holding the figure section, and the pictures' folder as that page links it.
FIGURES_PAGE = ROOT / "docs" / "guides" / "figures.md"
PAGE_IMAGES = "../images"


def render_all(
    mesh: str | None, size: int, yaw: float, out: Path, name: str, styles: Sequence[str] | None = None
) -> list[Path]:
    """Every style (or those of ``styles``) at its defaults: the style table of the figures page."""
    g = pipeline.rasterize(mesh, (size, size), yaw=yaw, samples=4, num_scales=DEFAULT_NUM_SCALES)
    sigma = DEFAULT_SIGMA * size / 512
    scale = DEFAULT_SCALE * 512 / size if mesh is None else auto_scale(g.normal, g.mask, sigma)
    written = []
    with torch.no_grad():
        for style in styles or pipeline.SHADING_STYLES:
            shader = pipeline.build_shader(style, sigma=sigma, scale=scale)
            written.append(save_image(shader(g), out / f"{name}_{style}.png"))
    return written


def figure_plan(size: int = FIGURE_SIZE) -> list[dict[str, Any]]:
    """The figure panels the gallery writes: file name, size, mesh, view and module (no pixels)."""
    plan = []
    for stem, yaw in FIGURE_MESHES:
        for fig, pid, title, module, params in PANELS:
            plan.append(
                {
                    "file": f"{stem}_{pid}.png",
                    "figure": fig,
                    "title": title,
                    "mesh": stem,
                    "yaw": yaw,
                    "pitch": pipeline.MESH_PITCH,
                    "size": [size, size],
                    "module": module,
                    "params": dict(params),
                }
            )
    return plan


def _module(entry: dict[str, Any]) -> torch.nn.Module:
    from torch_arelief import styles

    kw = dict(entry["params"])
    if "arm" in kw and kw["arm"] is not None:
        kw["arm"] = ARM.preset(kw["arm"])
    if entry["module"] != "LambertShading":
        kw["sigma"], kw["scale"] = entry["sigma"], entry["L0"]
    return getattr(styles, entry["module"])(**kw)


def render_figures(
    out: Path, size: int = FIGURE_SIZE, meshes: Path = MESHES, only: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Render the planned panels (of the meshes in ``only``, default all) into ``out``; returns the
    plan with each panel's ``sigma`` and ``L0``."""
    plan = [e for e in figure_plan(size) if only is None or e["mesh"] in only]
    sigma = DEFAULT_SIGMA * size / 512  # 2 px at 512², as fig1.py and fig2.py
    done: dict[str, Any] = {}
    for entry in plan:
        stem = entry["mesh"]
        if stem not in done:
            g = pipeline.rasterize(
                meshes / f"{stem}.obj", (size, size), yaw=entry["yaw"], samples=4, num_scales=DEFAULT_NUM_SCALES
            )
            # L0 fitted to the view, rounded so that the printed value is the one used
            done[stem] = (g, float(f"{auto_scale(g.normal, g.mask, sigma):.3g}"))
        g, scale = done[stem]
        entry["sigma"], entry["L0"] = sigma, scale
        with torch.no_grad():
            image = _module(entry)(g)
        save_image(image, out / entry["file"])
    return plan


def caption(entry: dict[str, Any]) -> str:
    """The parameters printed under a panel."""
    p = entry["params"]
    args = []
    if "arm" in p:
        args.append("arm=None" if p["arm"] is None else f'arm="{p["arm"]}"')
    args += [f'{k}="{v}"' for k, v in p.items() if k != "arm"]
    if entry["module"] != "LambertShading":
        args += [f"sigma={entry['sigma']:g}", f"scale={entry['L0']:g}"]
    view = f"{entry['size'][1]}², yaw {entry['yaw']:g}, pitch {entry['pitch']:g}"
    return f"`{entry['module']}({', '.join(args)})`, other parameters at their defaults; {view}"


def figures_markdown(plan: list[dict[str, Any]], images: str = "docs/images") -> str:
    """The figure section: per figure and mesh, a row of panels with the parameters under each."""
    lines = [BEGIN]
    for fig, label in (("1", "Figure 1"), ("2", "Figure 2")):
        for stem, _ in FIGURE_MESHES:
            row = [e for e in plan if e["figure"] == fig and e["mesh"] == stem]
            lines += [
                "",
                f"**{label}, {stem}**",
                "",
                "| " + " | ".join(e["title"] for e in row) + " |",
                "|" + "---|" * len(row),
                "| " + " | ".join(f"![]({images}/{e['file']})" for e in row) + " |",
                "| " + " | ".join(caption(e) for e in row) + " |",
            ]
    lines += ["", END]
    return "\n".join(lines)


def update_readme(plan: list[dict[str, Any]], readme: Path | None = None) -> bool:
    """Replace the figure section of :data:`FIGURES_PAGE` (between the markers) with :func:`figures_markdown`."""
    readme = FIGURES_PAGE if readme is None else readme
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        print(f"{readme}: no figure markers; the section is not updated", file=sys.stderr)
        return False
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    readme.write_text(head + figures_markdown(plan, images=PAGE_IMAGES) + tail)
    return True


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    p.add_argument("--size", type=int, default=STYLE_SIZE, help="size of the style table's pictures")
    p.add_argument("--figure-size", type=int, default=FIGURE_SIZE, help="size of the figure panels")
    p.add_argument("--mesh", default=str(MESHES / "armadillo.obj"))
    p.add_argument("--yaw", type=float, default=STYLE_YAW, help="yaw for the mesh (the Stanford scans face -Z)")
    p.add_argument(
        "--no-readme", action="store_true", help="do not rewrite the figure section of docs/guides/figures.md"
    )
    p.add_argument("--styles", default=None, help="comma-separated styles: only their pictures, no figure panels")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    styles = None if a.styles is None else [s for s in a.styles.split(",") if s]
    paths = render_all(None, a.size, 0.0, a.out, "scene", styles)
    if a.mesh and Path(a.mesh).is_file():
        paths += render_all(a.mesh, a.size, a.yaw, a.out, Path(a.mesh).stem, styles)
    else:
        print(f"mesh {a.mesh} not found: only the built-in scene is rendered", file=sys.stderr)
    for preset in PRESETS:
        paths.append(ARM.preset(preset, size=128).save(a.out / f"arm_{preset}.png"))
    if styles is None and all((MESHES / f"{stem}.obj").is_file() for stem, _ in FIGURE_MESHES):
        plan = render_figures(a.out, a.figure_size)
        paths += [a.out / e["file"] for e in plan]
        (a.out / "figures.json").write_text(json.dumps(plan, indent=1) + "\n")
        if not a.no_readme:
            update_readme(plan)
    elif styles is None:
        print(f"meshes {[s for s, _ in FIGURE_MESHES]} not all in {MESHES}: no figure panels", file=sys.stderr)
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
