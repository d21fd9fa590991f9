"""Every GPU measurement in one script: ``make bench-gpu`` / ``python -m benchmarks.run --device cuda``.

Without CUDA (the CPU machines this project is developed on) it measures nothing
and returns ``{"status": "not measured", "reason": ...}``; the README's GPU table
says so. With a CUDA device it times, at 1024^2 (median of ``repeats`` after
warm-up, ``torch.cuda.synchronize`` around each run):

* the shading stack alone (``CelShading``, reference backend) on CUDA, eager
  and ``torch.compile`` (inductor);
* the exported runtime graph in onnxruntime's CUDA execution provider (when
  ``onnxruntime-gpu`` is installed), inputs bound on the device (I/O binding);
* the G-buffer pass (moderngl on the EGL device; ~0.4 Mtri: the armadillo
  subdivided once, as benchmarks/bench_gbuffer.py) read back into CUDA tensors;
* the frame end to end: rasterise, shade, result on the GPU, against the
  paper's 244 fps (4.1 ms).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["bench_gpu", "gpu_unavailable_reason", "PAPER_FPS"]

#: Sec. 4 of the paper: 0.4 Mtri at 244 fps (GeForce 8800).
PAPER_FPS = 244.0


def gpu_unavailable_reason() -> str | None:
    """None when torch sees a CUDA device, else why not."""
    import torch

    if not torch.cuda.is_available():
        return f"no CUDA device (torch {torch.__version__}, torch.cuda.is_available() is False)"
    return None


def _cuda_ms(fn: Callable[[], Any], repeats: int, warmup: int = 3) -> float:
    import torch

    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        torch.cuda.synchronize()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(statistics.median(times))


def bench_gpu(quick: bool = False, repeats: int = 20) -> dict[str, Any]:
    reason = gpu_unavailable_reason()
    if reason is not None:
        return {"status": "not measured", "reason": reason, "rows": []}
    import torch

    from benchmarks.bench_onnx import _gbuffer, _reference_backend
    from torch_arelief.pipeline import build_shader

    size = 256 if quick else 1024
    repeats = 3 if quick else repeats
    dev = torch.device("cuda")
    rows: list[dict[str, Any]] = []
    res: dict[str, Any] = {"status": "ok", "device": torch.cuda.get_device_name(0), "size": size, "rows": rows}
    shader = build_shader("cel").eval()
    g = _gbuffer(size)
    gd = g.to(dev) if hasattr(g, "to") else g
    shader_d = build_shader("cel").eval().to(dev)
    with torch.no_grad(), _reference_backend():
        rows.append(
            {"row": "shading stack, CUDA eager (reference backend)", "ms": _cuda_ms(lambda: shader_d(gd), repeats)}
        )
        try:
            comp = torch.compile(shader_d, fullgraph=True)
            rows.append(
                {"row": "shading stack, CUDA torch.compile (inductor)", "ms": _cuda_ms(lambda: comp(gd), repeats)}
            )
        except Exception as exc:  # noqa: BLE001 - reported, the rest still runs
            rows.append({"row": "shading stack, CUDA torch.compile (inductor)", "ms": None, "status": f"error: {exc}"})
    try:
        import onnxruntime as ort

        if "CUDAExecutionProvider" not in ort.get_available_providers():
            raise RuntimeError(f"onnxruntime {ort.__version__} has no CUDAExecutionProvider (install onnxruntime-gpu)")
        from torch_arelief.onnx import OnnxShader, export_onnx

        with tempfile.TemporaryDirectory() as tmp:
            sess = OnnxShader(export_onnx(shader, Path(tmp) / "cel.onnx"), providers=["CUDAExecutionProvider"]).session
            binding = sess.io_binding()
            for name in ("normal", "convexity", "mask"):
                t = getattr(gd, name).contiguous()
                binding.bind_input(name, "cuda", 0, __import__("numpy").float32, list(t.shape), t.data_ptr())
            binding.bind_output(sess.get_outputs()[0].name, "cuda")
            rows.append(
                {
                    "row": "shading stack, onnxruntime CUDA EP (I/O binding)",
                    "ms": _cuda_ms(lambda: sess.run_with_iobinding(binding), repeats),
                }
            )
    except Exception as exc:  # noqa: BLE001
        rows.append(
            {"row": "shading stack, onnxruntime CUDA EP (I/O binding)", "ms": None, "status": f"not measured: {exc}"}
        )
    try:
        from benchmarks.bench_gbuffer import ARMADILLO, _mesh
        from torch_arelief import Camera, GLRasterizer, principal_curvatures

        mesh = _mesh(quick, Path(ARMADILLO))
        pc = principal_curvatures(mesh)
        cam = Camera.fit(mesh, 30, 15)
        with GLRasterizer((size, size), device=dev) as rast:
            res["renderer"] = rast.gl_renderer
            res["faces"] = int(mesh.num_faces)
            rast(mesh, cam, curvature=pc)
            rows.append(
                {
                    "row": f"G-buffer pass ({mesh.num_faces:,} tri) into CUDA tensors",
                    "ms": _cuda_ms(lambda: rast(mesh, cam, curvature=pc), repeats),
                }
            )
            with torch.no_grad(), _reference_backend():
                frame = _cuda_ms(lambda: shader_d(rast(mesh, cam)), repeats)
            rows.append(
                {
                    "row": "frame end to end (rasterise + shade, result on the GPU)",
                    "ms": frame,
                    "fps": 1e3 / frame,
                    "paper_fps": PAPER_FPS,
                    "meets_paper": 1e3 / frame >= PAPER_FPS,
                }
            )
    except Exception as exc:  # noqa: BLE001
        rows.append({"row": "G-buffer pass / frame end to end", "ms": None, "status": f"not measured: {exc}"})
    return res


def main() -> int:
    import json

    print(json.dumps(bench_gpu(), indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
