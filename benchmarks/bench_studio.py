"""`arelief studio` latency, in the real browser (headless chromium, SwiftShader WebGL2).

    python -m benchmarks.bench_studio [--quick]

- **paint-to-frame**: ``studio.benchPaint`` times, with ``performance.now()``,
  one brush dab from the call to the updated frame: the dab into the ARM,
  the upload of the texels it touched, the full-screen lookup-and-style pass
  and a one-pixel read-back (which waits for the GPU). Style cel, view
  ``size x size``.
- **floor**: ``studio.benchFloor`` in the same page and canvas: a bare
  full-screen pass that samples one texture, with the same one-pixel
  read-back. The two are measured in interleaved rounds (the machine is shared).
- **whole frame** (``studio.stats().frameMs``, ``studio.benchFrame``): a new view computed in
  the page - the G-buffer pass, the two separable Gaussian passes of the curvedness, S, the ARM
  lookup and the style, then a one-pixel read-back - for the built-in scene and a 100k-triangle
  mesh (the yaw changes every frame; the mesh is uploaded once, not timed), interleaved with the
  floor in the same canvas. No request reaches the server.

Results go to ``benchmarks/results_studio.json`` with the date (ratios to the floor from one run
are the comparable figures; the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

__all__ = ["bench_studio"]

_MESHES = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
MESH = _MESHES / "armadillo.obj"


#: Brush radii (descriptor units; the ARM spans 2): a typical brush, and one covering most of S.
RADII = (0.08, 0.6)


def _paint_rows(page: Any, sizes: list[int], rounds: int, per_round: int) -> list[dict[str, Any]]:
    rows = []
    for size in sizes:
        page.evaluate(f"studio.setView({{width: {size}, height: {size}}})")
        page.evaluate("studio.setStyle('cel')")
        page.evaluate("studio.benchPaint(5)")  # warm-up: shaders, texture sizes
        page.evaluate("studio.benchFloor(5)")
        paint: dict[float, list[float]] = {r: [] for r in RADII}
        redrawn: dict[float, list[float]] = {r: [] for r in RADII}
        floor: list[float] = []
        for _ in range(rounds):
            for r in RADII:
                res = page.evaluate(f"studio.benchPaint({per_round}, {{radius: {r}, rho: {0.45 if r < 0.3 else 0.2}}})")
                paint[r] += res["times"]
                redrawn[r].append(res["redrawn"])
            floor += page.evaluate(f"studio.benchFloor({per_round}).times")
        # The worst case: the object fills the view (zoomed in) and the brush covers most of S,
        # so the whole canvas is shaded again.
        page.evaluate("studio.setView({zoom: 4})")
        full, full_floor, full_redrawn = [], [], []
        for _ in range(rounds):
            res = page.evaluate(f"studio.benchPaint({per_round}, {{radius: 0.6, rho: 0.2}})")
            full += res["times"]
            full_redrawn.append(res["redrawn"])
            full_floor += page.evaluate(f"studio.benchFloor({per_round}).times")
        page.evaluate("studio.setView({zoom: 1})")
        f = statistics.median(floor)
        for r in RADII:
            p = statistics.median(paint[r])
            rows.append(
                {
                    "size": size,
                    "radius": r,
                    "zoom": 1,
                    "paint_ms": p,
                    "floor_ms": f,
                    "x_floor": p / f,
                    "redrawn": statistics.median(redrawn[r]),
                    "samples": len(paint[r]),
                }
            )
        p, f = statistics.median(full), statistics.median(full_floor)
        rows.append(
            {
                "size": size,
                "radius": 0.6,
                "zoom": 4,
                "paint_ms": p,
                "floor_ms": f,
                "x_floor": p / f,
                "redrawn": statistics.median(full_redrawn),
                "samples": len(full),
            }
        )
    return rows


def _frame_rows(page: Any, meshes: list[str], sizes: list[int], rounds: int, per_round: int) -> list[dict[str, Any]]:
    rows = []
    for mesh in meshes:
        for size in sizes:
            page.evaluate(f"studio.setView({{mesh: {json.dumps(mesh)}, width: {size}, height: {size}, yaw: 0}})")
            page.evaluate("studio.setStyle('cel')")
            page.evaluate("studio.benchFrame(3)")  # warm-up: shaders, targets
            frame: list[float] = []
            floor: list[float] = []
            for _ in range(rounds):
                frame += page.evaluate(f"studio.benchFrame({per_round}).times")
                floor += page.evaluate(f"studio.benchFloor({per_round}).times")
            st = page.evaluate("studio.stats()")
            # one frame with the GPU waited for after each pass: where the time goes (the second of two
            # in one call: the first would also wait for the browser's compositing of the last call's frame)
            passes = [
                page.evaluate("(() => { studio.profileFrame(); return studio.profileFrame(); })()") for _ in range(3)
            ]
            passes_ms = {k: statistics.median(p.get(k, 0.0) for p in passes) for k in passes[0]}
            f, fl = statistics.median(frame), statistics.median(floor)
            rows.append(
                {
                    "mesh": mesh,
                    "triangles": page.evaluate("studio.meshInfo().faces"),
                    "size": size,
                    "frame_ms": f,
                    "floor_ms": fl,
                    "x_floor": f / fl,
                    "inputs_ms": st["inputsMs"],
                    "visibility": st.get("visibility"),
                    "passes_ms": passes_ms,
                    "samples": len(frame),
                }
            )
    return rows


def bench_studio(quick: bool = False, repeats: int = 7) -> dict[str, Any]:
    from torch_arelief.studio.browser import CHROMIUM, launch_chromium

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"ms": None, "status": "not available: playwright is not installed"}
    if not Path(CHROMIUM).exists():
        return {"ms": None, "status": f"not available: no chromium at {CHROMIUM}"}
    from torch_arelief.studio.server import StudioServer, StudioState

    sizes = [128, 256] if quick else [512, 1024]
    load_before = os.getloadavg() if hasattr(os, "getloadavg") else None
    mesh_dir = MESH.parent if MESH.is_file() else None
    state = StudioState(meshes=mesh_dir, size=(sizes[0], sizes[0]))
    with StudioServer(state) as server, sync_playwright() as pw:
        browser = launch_chromium(pw)
        try:
            page = browser.new_page(viewport={"width": 1800, "height": 1200})
            page.goto(server.page_url)
            page.evaluate("studio.ready()")
            renderer = page.evaluate("studio.stats().renderer")
            meshes = ["builtin"] + ([MESH.name] if mesh_dir else [])
            frames = _frame_rows(page, meshes, sizes, rounds=max(2, repeats), per_round=3 if quick else 5)
            page.evaluate("studio.setView({mesh: 'builtin'})")
            paint = _paint_rows(page, sizes, rounds=max(2, repeats), per_round=5 if quick else 10)
        finally:
            browser.close()
    f0 = frames[0]
    return {
        "ms": f0["frame_ms"],
        "size": f0["size"],
        "frames": frames,
        "paint": paint,
        "renderer": renderer,
        "quick": quick,
        "date": time.strftime("%Y-%m-%d"),
        "cpus": os.cpu_count(),
        # the machine is shared: the 1-minute load average before and after the run
        "load_avg": [load_before[0], os.getloadavg()[0]] if load_before else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    res = bench_studio(args.quick, args.repeats)
    if res.get("ms") is None:
        print(res["status"])
        return 0
    print(f"# {res['renderer']}")
    print(
        f"{'size':>6s} {'radius':>6s} {'zoom':>4s} {'paint->frame ms':>16s} {'floor ms':>9s} {'x floor':>8s} "
        f"{'redrawn':>8s}"
    )
    for r in res["paint"]:
        print(
            f"{r['size']:>6d} {r['radius']:>6.2f} {r['zoom']:>4d} {r['paint_ms']:>16.2f} {r['floor_ms']:>9.2f} "
            f"{r['x_floor']:>8.2f} {100 * r['redrawn']:>7.1f}%"
        )
    print(
        f"{'mesh':>14s} {'triangles':>9s} {'size':>6s} {'frame ms':>9s} {'floor ms':>9s} {'x floor':>8s}  passes (ms)"
    )
    for r in res["frames"]:
        passes = " ".join(f"{k} {v:.0f}" for k, v in r["passes_ms"].items() if k != "frame")
        print(
            f"{r['mesh']:>14s} {r['triangles']:>9d} {r['size']:>6d} {r['frame_ms']:>9.1f} {r['floor_ms']:>9.2f} "
            f"{r['x_floor']:>8.2f}  {passes}"
        )
    if not args.quick:
        from torch_arelief.atomic import atomic_write

        out = Path(__file__).with_name("results_studio.json")
        with atomic_write(out) as tmp:
            tmp.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
