"""The cost of the look's defaults (issue #25): 2x2 supersampling and the outline.

Rows, each measured in interleaved rounds (:func:`benchmarks.harness.interleaved_ms`) so
their ratios hold on a shared machine:

- **rasterise, samples 1 vs 4** at 512² (the default render size): the G-buffer pass
  (:class:`~torch_arelief.render.rasterizer.GLRasterizer`, one context, the mesh's
  buffers kept) and the whole ``arelief render`` of a mesh whose curvature is cached
  (rasterise + cel shading);
- **the outline**: X-Toon with and without its default outline (silhouette + depth
  edges) on the same 512² G-buffer, and the ``lines`` style.

Run: ``python benchmarks/bench_look_cost.py`` (bunny, 512², 7 rounds; writes
``benchmarks/look_cost_results.json``) or ``--quick`` (an icosphere at 128²).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.harness import interleaved_ms, machine_info, set_threads  # noqa: E402

BUNNY = ROOT.parent / "shared" / "meshes" / "bunny.obj"


def _mesh(quick: bool, path: Path) -> Any:
    import trimesh

    from torch_arelief.geometry.mesh import Mesh, load_mesh, renderable

    if quick or not path.is_file():
        s = trimesh.creation.icosphere(subdivisions=4)
        return Mesh(s.vertices, s.faces, name="icosphere4")
    return renderable(load_mesh(path))


def bench_look_cost(size: int = 512, repeats: int = 7, *, quick: bool = False, mesh_path: Path | str = BUNNY) -> dict:
    from torch_arelief import pipeline
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.relief import DEFAULT_SIGMA, auto_scale
    from torch_arelief.render.rasterizer import GLRasterizer

    if quick:
        size, repeats = 128, 3
    mesh = _mesh(quick, Path(mesh_path))
    curv = principal_curvatures(mesh)
    cam = pipeline.view_camera(mesh, (size, size), None)
    rows: list[dict[str, Any]] = []
    with GLRasterizer((size, size), samples=1) as r1, GLRasterizer((size, size), samples=4) as r4:
        gb = r4(mesh, cam, curvature=curv)
        scale = auto_scale(gb.normal, gb.mask, DEFAULT_SIGMA)
        cel = pipeline.build_shader("cel", scale=scale)

        def render(r: Any) -> Any:
            with torch.no_grad():
                return cel(r(mesh, cam, curvature=curv))

        t = interleaved_ms(
            {
                "raster_1": lambda: r1(mesh, cam, curvature=curv),
                "raster_4": lambda: r4(mesh, cam, curvature=curv),
                "render_1": lambda: render(r1),
                "render_4": lambda: render(r4),
            },
            repeats=repeats,
        )
    rows.append({"row": "G-buffer pass, samples 1", "size": size, "ms": t["raster_1"]})
    rows.append(
        {
            "row": "G-buffer pass, samples 4 (the default)",
            "size": size,
            "ms": t["raster_4"],
            "ratio_vs_samples_1": t["raster_4"] / t["raster_1"],
        }
    )
    rows.append({"row": "render (raster + cel), samples 1", "size": size, "ms": t["render_1"]})
    rows.append(
        {
            "row": "render (raster + cel), samples 4 (the default)",
            "size": size,
            "ms": t["render_4"],
            "ratio_vs_samples_1": t["render_4"] / t["render_1"],
        }
    )
    plain = pipeline.build_shader("xtoon", scale=scale, outline=0)
    lined = pipeline.build_shader("xtoon", scale=scale)
    lines = pipeline.build_shader("lines", scale=scale)

    def shade(m: Any) -> Any:
        with torch.no_grad():
            return m(gb)

    t = interleaved_ms(
        {"plain": lambda: shade(plain), "lined": lambda: shade(lined), "lines": lambda: shade(lines)}, repeats=repeats
    )
    rows.append({"row": "xtoon, outline none", "size": size, "ms": t["plain"]})
    rows.append(
        {
            "row": f"xtoon, outline {lined.outline:g} px (the default)",
            "size": size,
            "ms": t["lined"],
            "ratio_vs_no_outline": t["lined"] / t["plain"],
        }
    )
    rows.append(
        {
            "row": "lines (iso-contours + outline)",
            "size": size,
            "ms": t["lines"],
            "ratio_vs_xtoon_no_outline": t["lines"] / t["plain"],
        }
    )
    return {
        "date": datetime.date.today().isoformat(),
        "mesh": getattr(mesh, "name", "?"),
        "faces": int(mesh.num_faces),
        "quick": quick,
        "machine": machine_info(),
        "rows": rows,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "look_cost_results.json")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    res = bench_look_cost(args.size, args.repeats, quick=args.quick)
    for r in res["rows"]:
        extra = " ".join(f"{k} {v:.2f}" for k, v in r.items() if k.startswith("ratio"))
        print(f"{r['row']:48s} {r['size']}² {r['ms']:8.1f} ms {extra}")
    if not args.quick:
        args.out.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
