"""G-buffer pass cost: GLRasterizer against a bare moderngl depth + normal pass.

The full pass renders every G-buffer channel (normal, coverage, position,
depth, curvature, D) into three RGBA32F targets, reads them back and builds
the torch :class:`~torch_arelief.GBuffer`. The baseline renders only
camera-space normals and depth into one RGBA32F target with the smallest
possible shaders and reads that back into numpy, in the same context, from
the same GL vertex/index buffers and with the same culling. Both are warmed
up, then the median of ``repeats`` runs is reported. Target: full <= 1.5x bare.

Run: ``python benchmarks/bench_gbuffer.py`` (1024^2, armadillo subdivided to
~400k faces) or ``python benchmarks/bench_gbuffer.py --quick`` (a couple of
seconds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARMADILLO = ROOT.parent / "shared" / "meshes" / "armadillo.obj"


def _median_ms(fn: Callable[[], Any], repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _mesh(quick: bool, path: Path) -> Any:
    import trimesh

    from torch_arelief.geometry.mesh import Mesh, load_mesh

    if quick:
        s = trimesh.creation.icosphere(subdivisions=5)
        return Mesh(s.vertices, s.faces, name="icosphere5")
    base = load_mesh(path)
    v, f = trimesh.remesh.subdivide(base.vertices, base.faces)
    return Mesh(v, f, name=f"{path.name} subdivided")


def bench_gbuffer(
    size: int = 1024,
    repeats: int = 7,
    *,
    quick: bool = False,
    mesh_path: Path | str = ARMADILLO,
) -> dict[str, Any]:
    """Time the full G-buffer pass and the bare depth + normal pass.

    Args:
        size: square image side (``quick`` forces 256).
        repeats: timed runs per pass (median reported), after 2 warm-ups.
        quick: a 20k-face icosphere at 256^2 instead of the ~400k-face armadillo.
        mesh_path: the mesh subdivided once for the full benchmark.

    Returns:
        ``{"renderer", "size", "faces", "vertices", "full_ms", "bare_ms",
        "ratio", "draw_readback_ms", "assemble_ms", "target_ratio", "meets_target"}``;
        ``ratio`` is the median of per-repeat ``full / bare`` ratios, the two
        passes alternating so that both see the same machine load;
        ``draw_readback_ms`` and ``assemble_ms`` split ``full_ms`` into the GL part
        and the conversion into torch tensors.
    """
    from torch_arelief import Camera, GLRasterizer
    from torch_arelief.geometry.curvature import planar_threshold, principal_curvatures
    from torch_arelief.render.context import build_program, make_current

    if quick:
        size = 256
    mesh = _mesh(quick, Path(mesh_path))
    pc = principal_curvatures(mesh)  # per-mesh precomputation, cached, not part of a frame
    thr = planar_threshold(mesh)
    cam = Camera.fit(mesh, 30, 15)

    with GLRasterizer((size, size)) as rast:
        ctx = rast.ctx

        def full() -> Any:
            return rast(mesh, cam, curvature=pc)

        # The same pass split in its GL half and its torch half.
        k = np.stack([pc.k1, pc.k2], 1).astype(np.float32)
        staged: dict[str, Any] = {}

        def draw() -> None:
            make_current(ctx)
            staged["out"] = rast._draw(mesh, [cam], k, "principal_curvatures", thr, None, set())

        draw_ms = _median_ms(draw, repeats)
        core, extra = staged["out"]
        assemble_ms = _median_ms(lambda: rast._assemble(core, extra, [], set(), [cam], thr), repeats)

        # Bare pass: same context, same GL buffers of the mesh, same culling.
        make_current(ctx)
        bufs = mesh.cache[rast._cache_key]
        prog = build_program(ctx, "bare.vert", "bare.frag")
        vao = ctx.vertex_array(prog, [(bufs.vbo, "3f 3f", "a_position", "a_normal")], bufs.ibo, index_element_size=4)
        fbo = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer((size, size), 4, dtype="f4")],
            depth_attachment=ctx.depth_renderbuffer((size, size)),
        )
        out = np.empty((size, size, 4), np.float32)
        view = np.ascontiguousarray(cam.view_matrix().T, np.float32).tobytes()
        proj = np.ascontiguousarray(cam.projection_matrix(1.0).T, np.float32).tobytes()

        def bare() -> None:
            make_current(ctx)
            ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
            prog["u_view"].write(view)
            prog["u_proj"].write(proj)
            fbo.use()
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            vao.render(ctx.TRIANGLES)
            fbo.read_into(out, components=4, attachment=0, dtype="f4")

        # Interleave the two passes so that both see the same machine load (the
        # CPU machines are shared; back-to-back blocks drifted by +-30%).
        for _ in range(2):
            full()
            bare()
        fulls, bares = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            full()
            t1 = time.perf_counter()
            bare()
            t2 = time.perf_counter()
            fulls.append((t1 - t0) * 1e3)
            bares.append((t2 - t1) * 1e3)
        full_ms = statistics.median(fulls)
        bare_ms = statistics.median(bares)
        pair_ratio = statistics.median(f / b for f, b in zip(fulls, bares))
        # Sanity: both passes see the same silhouette.
        g = full()
        same = float((g.mask[0, 0].numpy()[::-1] > 0).mean()), float((out[..., 3] > 0).mean())
        for obj in (vao, fbo, prog):
            obj.release()
        renderer = rast.gl_renderer

    ratio = pair_ratio
    return {
        "renderer": renderer,
        "size": size,
        "faces": mesh.num_faces,
        "vertices": mesh.num_vertices,
        "full_ms": round(full_ms, 2),
        "bare_ms": round(bare_ms, 2),
        "ratio": round(ratio, 3),
        "draw_readback_ms": round(draw_ms, 2),
        "assemble_ms": round(assemble_ms, 2),
        "coverage_full_vs_bare": [round(c, 4) for c in same],
        "target_ratio": 1.5,
        "meets_target": bool(ratio <= 1.5),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small mesh at 256^2")
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--mesh", type=Path, default=ARMADILLO)
    a = ap.parse_args()
    print(json.dumps(bench_gbuffer(a.size, a.repeats, quick=a.quick, mesh_path=a.mesh), indent=2))


if __name__ == "__main__":
    main()
