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
- **view change**: the server's time for a new view of a 100k-triangle mesh
  (G-buffer, S, float16 packing) measured in the server, and the whole round
  trip seen by a client over HTTP (plus transfer) and by the page (plus
  float16 decoding and texture upload); the yaw changes each time, the mesh
  and its curvature are loaded once (not timed).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import urllib.request
from pathlib import Path
from typing import Any

__all__ = ["bench_studio"]

_MESHES = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
MESH = _MESHES / "armadillo.obj"


def _post(url: str, body: dict[str, Any], token: str) -> bytes:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", "X-Arelief-Token": token})
    with urllib.request.urlopen(req, timeout=120) as r:
        return r.read()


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
            rows.append({"size": size, "radius": r, "zoom": 1, "paint_ms": p, "floor_ms": f, "x_floor": p / f,
                         "redrawn": statistics.median(redrawn[r]), "samples": len(paint[r])})
        p, f = statistics.median(full), statistics.median(full_floor)
        rows.append({"size": size, "radius": 0.6, "zoom": 4, "paint_ms": p, "floor_ms": f, "x_floor": p / f,
                     "redrawn": statistics.median(full_redrawn), "samples": len(full)})
    return rows


def _view_rows(server: Any, page: Any, mesh: str, size: int, repeats: int) -> dict[str, Any]:
    state = server.state
    m = state.library.load(mesh)
    sid = json.loads(_post(server.url + "api/session", {}, server.token))["id"]
    body = {"session": sid, "mesh": mesh, "width": size, "height": size}
    _post(server.url + "api/view", {**body, "yaw": -5.0}, server.token)  # curvature, GL buffers, numba: once per mesh
    http, compute = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        _post(server.url + "api/view", {**body, "yaw": 7.0 * i}, server.token)
        http.append(1e3 * (time.perf_counter() - t0))
        t = state.sessions[sid].view.timings
        compute.append(t["raster_ms"] + t["relief_ms"])
    page.evaluate(f"studio.setView({{mesh: {json.dumps(mesh)}, width: {size}, height: {size}, yaw: -5}})")
    in_page = []
    for i in range(repeats):
        page.evaluate(f"studio.setView({{yaw: {7.0 * i + 3}}})")
        in_page.append(page.evaluate("studio.stats().viewMs"))
    return {"mesh": mesh, "triangles": int(m.num_faces), "size": size, "server_ms": statistics.median(compute),
            "http_ms": statistics.median(http), "page_ms": statistics.median(in_page)}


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
    view_size = 128 if quick else 512
    mesh_dir = MESH.parent if MESH.is_file() else None
    state = StudioState(meshes=mesh_dir, size=(sizes[0], sizes[0]))
    with StudioServer(state) as server, sync_playwright() as pw:
        browser = launch_chromium(pw)
        try:
            page = browser.new_page(viewport={"width": 1800, "height": 1200})
            page.goto(server.page_url)
            page.evaluate("studio.ready()")
            renderer = page.evaluate("studio.stats().renderer")
            paint = _paint_rows(page, sizes, rounds=max(2, repeats), per_round=5 if quick else 10)
            view = _view_rows(server, page, MESH.name if mesh_dir else "builtin", view_size, max(3, repeats))
        finally:
            browser.close()
    p0 = paint[0]
    return {"ms": p0["paint_ms"], "size": p0["size"], "paint": paint, "view": view, "renderer": renderer,
            "quick": quick}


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
    print(f"{'size':>6s} {'radius':>6s} {'zoom':>4s} {'paint->frame ms':>16s} {'floor ms':>9s} {'x floor':>8s} "
          f"{'redrawn':>8s}")
    for r in res["paint"]:
        print(f"{r['size']:>6d} {r['radius']:>6.2f} {r['zoom']:>4d} {r['paint_ms']:>16.2f} {r['floor_ms']:>9.2f} "
              f"{r['x_floor']:>8.2f} {100 * r['redrawn']:>7.1f}%")
    v = res["view"]
    print(f"view change, {v['mesh']} ({v['triangles']} triangles) at {v['size']}^2: server {v['server_ms']:.0f} ms, "
          f"HTTP round trip {v['http_ms']:.0f} ms, in the page {v['page_ms']:.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
