"""The work of one mesh, run in a worker process (a local pool's or a Ray worker).

A worker keeps one :class:`~torch_arelief.GLRasterizer` (one EGL context) for
its whole life, made on its first task: contexts are never made in the
parent, whose fork would hang, and never shipped (they do not pickle). A task
loads its mesh once, takes the curvature from the disk cache (or computes and
caches it), rasterises all its views in camera batches, shades every style,
and returns the encoded files (PNG / ``.npz`` bytes) with their records: the
driver alone writes, so outputs and manifest stay consistent, and workers on
a Ray cluster need no shared file system.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import sys
import threading
import time
import traceback
from typing import Any

from .._version import __version__
from ..errors import AReliefError
from ..geometry.cache import cached_principal_curvatures
from ..geometry.denoise import curvature_noise, denoised_mesh
from ..geometry.mesh import load_mesh, renderable
from ..geometry.refine import display_levels, display_mesh
from ..geometry.smoothing import smoothed_normals
from ..imageio import to_uint8
from ..pipeline import build_shader, load_arm
from ..relief import DEFAULT_SIGMA, auto_scale
from ..render.rasterizer import GLRasterizer
from ..styles.registry import STYLES
from .config import BatchConfig
from .inputs import MeshTask

__all__ = ["render_task", "init_worker", "png_bytes", "gbuffer_bytes"]

_STATE: dict[str, Any] = {"threads": None, "rasterizers": {}, "arms": {}}


def _exit_with_parent(parent_pid: int) -> None:
    """Make this worker die with the driver, even when the driver is SIGKILLed.

    On Linux the kernel sends SIGKILL when the parent exits (``PR_SET_PDEATHSIG``);
    everywhere, a daemon thread checks once a second that the parent is still
    ``parent_pid`` and ends the process otherwise (a worker orphaned by a killed run
    would hold its memory and, blocked on its result pipe, never exit).
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watchdog below still holds
            pass
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)

    def watchdog() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="arelief-parent-watchdog", daemon=True).start()


def init_worker(threads: int, parent_pid: int | None = None) -> None:
    """Fix the worker's thread counts (pictures must not depend on how many workers share the cores).

    ``parent_pid``: the driver's pid; the worker then exits when the driver dies.
    """
    if parent_pid is not None and not _STATE.get("watched"):
        _exit_with_parent(parent_pid)
        _STATE["watched"] = True
    if _STATE["threads"] == threads:
        return
    import torch

    torch.set_num_threads(threads)
    try:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    except ImportError:  # the optional 'fast' extra
        pass
    _STATE["threads"] = threads


def _rasterizer(cfg: BatchConfig) -> Any:
    key = (tuple(cfg.size), cfg.samples)
    r = _STATE["rasterizers"].get(key)
    if r is None:
        r = _STATE["rasterizers"][key] = GLRasterizer(cfg.size, samples=cfg.samples)
    return r


def _arm(spec: str | None) -> Any:

    if spec not in _STATE["arms"]:
        _STATE["arms"][spec] = load_arm(spec)
    return _STATE["arms"][spec]


def png_bytes(image: Any) -> bytes:
    """A ``(1, C, H, W)`` image in [0, 1] as PNG bytes, quantised exactly as ``save_image``."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(to_uint8(image)).save(buf, format="PNG")
    return buf.getvalue()


def gbuffer_bytes(gb: Any) -> bytes:
    """A one-view G-buffer as ``.npz`` bytes: exactly what :meth:`GBuffer.save` writes (``GBuffer.load`` reads it)."""
    buf = io.BytesIO()
    gb.save(buf)
    return buf.getvalue()


def _failure(task: MeshTask, exc: BaseException, stage: str, t0: float) -> dict[str, Any]:

    msg = str(exc).strip() or type(exc).__name__
    rec: dict[str, Any] = {
        "status": "failed",
        "id": task.id,
        "mesh": {"path": task.path},
        "error": {"type": type(exc).__name__, "message": msg, "stage": stage},
        "timings": {"total_s": round(time.perf_counter() - t0, 6)},
        "worker": _worker_name(),
    }
    if not isinstance(exc, AReliefError):  # not a user-input error: keep where it came from
        rec["error"]["traceback"] = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-4000:]
    return rec


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def render_task(cfg: BatchConfig, task: MeshTask) -> dict[str, Any]:
    """Render every view and style of one mesh; never raises (failures come back as a record).

    Returns:
        ``{"status": "ok", "id", "mesh", "items": [...], "files": {relpath: bytes}, "timings"}``
        or ``{"status": "failed", "id", "mesh", "error": {"type", "message", "stage"}}``.
    """
    import torch

    init_worker(cfg.threads)
    t0 = time.perf_counter()
    stage = "load"
    try:
        # pictures of a tiny or huge mesh are drawn rescaled; its G-buffers (in mesh units) are refused
        mesh = renderable(load_mesh(task.path), rescale=not cfg.gbuffers)
        t_load = time.perf_counter()
        stage = "curvature"
        curvature, cache_hit = cached_principal_curvatures(mesh, cfg.cache_dir)
        threshold = None
        passes = curvature_noise(mesh, curvature).passes
        if passes:  # a noisy scan is denoised at its own measured noise, as arelief render does
            mesh, curvature, threshold = denoised_mesh(mesh, passes)
        t_curv = time.perf_counter()
        stage = "views"
        specs = cfg.view_specs(mesh.content_hash)
        cameras = [s.camera(mesh, cfg.size, cfg.projection) for s in specs]
        stage = "rasterize"
        raster = _rasterizer(cfg)
        attributes = None
        scales = cfg.exaggerated_scales
        if scales is not None:
            attributes = {"smoothed_normals": smoothed_normals(mesh, scales)}
        # a low-poly mesh refined for display as arelief render does, at one level for all its views
        levels = max((display_levels(mesh, c, cfg.size) for c in cameras), default=0)
        mesh, curvature, attributes, _ = display_mesh(mesh, curvature, levels, attributes)
        attributes = attributes or None
        gbs = []
        for c0 in range(0, len(cameras), cfg.chunk):
            gbs.append(
                raster(
                    mesh,
                    cameras[c0 : c0 + cfg.chunk],
                    curvature=curvature,
                    attributes=attributes,
                    normal_attributes=("smoothed_normals",) if attributes else (),
                    planar_threshold=threshold,
                )
            )
        t_raster = time.perf_counter()
        stage = "shade"
        sigma = cfg.sigma if cfg.sigma is not None else DEFAULT_SIGMA
        files: dict[str, bytes] = {}
        items = []
        shade_s = {s: 0.0 for s in cfg.styles}
        encode_s = 0.0
        for v, (spec, cam) in enumerate(zip(specs, cameras)):
            gb = gbs[v // cfg.chunk][v % cfg.chunk]
            scale = cfg.scale if cfg.scale is not None else auto_scale(gb.normal, gb.mask, sigma)
            light = spec.light_object()
            outputs: dict[str, str] = {}
            params: dict[str, Any] = {}
            for style in cfg.styles:
                ts = time.perf_counter()
                arm_spec = cfg.arm_for(style)
                entry = STYLES[style]
                smoothed = "smoothed_normals" in entry.reads
                shader = build_shader(
                    style,
                    arm=_arm(arm_spec) if entry.arm is not None else None,
                    sigma=cfg.sigma,
                    scale=scale,
                    light=light,
                    background=cfg.background,
                    num_scales=scales if smoothed else None,
                    source="gbuffer",
                    outline=cfg.outline,
                )
                with torch.no_grad():
                    image = shader(gb)
                te = time.perf_counter()
                rel = f"images/{task.id}/v{v:03d}_{style}.png"
                files[rel] = png_bytes(image)
                encode_s += time.perf_counter() - te
                shade_s[style] += te - ts
                outputs[style] = rel
                p: dict[str, Any] = {"sigma": sigma, "scale": scale, "scale_fitted": cfg.scale is None}
                if entry.arm is not None:
                    p["arm"] = arm_spec
                if entry.light:
                    p["light"] = list(spec.light)
                if smoothed:
                    p["num_scales"] = scales
                params[style] = p
            gpath = None
            if cfg.gbuffers:
                te = time.perf_counter()
                gpath = f"gbuffers/{task.id}/v{v:03d}.npz"
                files[gpath] = gbuffer_bytes(gb)
                encode_s += time.perf_counter() - te
            items.append(
                {
                    "view": v,
                    "camera": spec.record(cam),
                    "light": spec.light_record(),
                    "styles": params,
                    "images": outputs,
                    "gbuffer": gpath,
                }
            )
        t_end = time.perf_counter()
    except Exception as exc:  # noqa: BLE001 - one bad mesh must not stop the run: it is recorded
        return _failure(task, exc, stage, t0)
    n = len(specs)
    timings = {
        "load_s": t_load - t0,
        "curvature_s": t_curv - t_load,
        "curvature_cached": cache_hit,
        "raster_s": t_raster - t_curv,
        "shade_s": shade_s,
        "encode_s": encode_s,
        "total_s": t_end - t0,
        "views": n,
    }

    return {
        "status": "ok",
        "id": task.id,
        "worker": _worker_name(),
        "version": __version__,
        "mesh": {
            "path": task.path,
            "name": os.path.basename(task.path),
            "content_hash": mesh.content_hash,
            "vertices": mesh.num_vertices,
            "faces": mesh.num_faces,
        },
        "items": items,
        "files": files,
        "timings": {
            k: (
                round(v, 6)
                if isinstance(v, float)
                else {s: round(x, 6) for s, x in v.items()}
                if isinstance(v, dict)
                else v
            )
            for k, v in timings.items()
        },
        "gl_renderer": raster.gl_renderer,
    }
