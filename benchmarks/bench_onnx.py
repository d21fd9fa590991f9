"""onnxruntime against torch eager, per frame, on the same G-buffer.

    python -m benchmarks.bench_onnx [--quick]

For each size (512^2 and 1024^2) and style (cel, xtoon), one exported graph
(dynamic H and W, exported once at a small size) runs in onnxruntime at each
graph optimisation level, next to torch eager with the default backend (the
fused CPU kernels) and with the reference backend (the same kornia graph that
is exported). Median of ``repeats`` after warm-up; threads = the machine's cores.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import torch

from benchmarks.harness import machine_info, median_ms, set_threads

__all__ = ["bench_onnx"]


def _gbuffer(size: int) -> Any:
    from torch_arelief import GBuffer

    y, x = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    r2 = x**2 + y**2
    m = (r2 < 0.8).float()
    bump = 0.1 * torch.sin(25 * x) * torch.cos(21 * y)
    n = torch.stack([x + bump, -y + bump, torch.sqrt((1 - r2).clamp_min(0.05))])
    n = (n / n.norm(dim=0, keepdim=True) * m)[None]
    d = torch.stack([torch.cos(3 * x), -torch.sin(3 * y).abs()])[None]
    d = torch.nn.functional.normalize(d, dim=1) * m
    return GBuffer.from_tensors(n.contiguous(), convexity=d.contiguous(), mask=m[None, None].contiguous())


@contextlib.contextmanager
def _reference_backend() -> Iterator[None]:
    """Make ``backend="auto"`` pick the reference (kornia) path for a while."""
    from torch_arelief import _fast

    saved = _fast.fast_applicable
    _fast.fast_applicable = lambda *args, **kwargs: False
    try:
        yield
    finally:
        _fast.fast_applicable = saved


def bench_onnx(quick: bool = False, repeats: int = 7) -> dict[str, Any]:
    from torch_arelief.onnx import OnnxShader, export_onnx
    from torch_arelief.pipeline import build_shader

    threads = set_threads()
    sizes = [64, 96] if quick else [512, 1024]
    styles = ["cel"] if quick else ["cel", "xtoon"]
    levels = ["extended"] if quick else ["basic", "extended", "all"]
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for style in styles:
            shader = build_shader(style).eval()
            path = export_onnx(shader, Path(tmp) / f"{style}.onnx")
            sessions = {lv: OnnxShader(path, threads=threads, optimization=lv, output="numpy") for lv in levels}
            for size in sizes:
                g = _gbuffer(size)
                feed = {k: getattr(g, k).numpy() for k in ("normal", "convexity", "mask")}
                with torch.no_grad():
                    t_fast = median_ms(lambda: shader(g), repeats)
                    with _reference_backend():  # the kornia graph, which is what is exported
                        t_ref = median_ms(lambda: shader(g), repeats)
                        out_t = shader(g).numpy()
                row = {"style": style, "size": size, "torch_eager_ms": t_fast, "torch_reference_ms": t_ref}
                for lv, sess in sessions.items():
                    row[f"ort_{lv}_ms"] = median_ms(lambda: sess(**feed), repeats)
                row["ort_max_abs_diff_vs_torch_reference"] = float(abs(sessions[levels[-1]](**feed) - out_t).max())
                best = min(levels, key=lambda lv: row[f"ort_{lv}_ms"])
                row["ort_fastest_level"] = best
                row["ort_best_vs_torch_eager"] = row[f"ort_{best}_ms"] / t_fast
                rows.append(row)
    return {"benchmark": "onnxruntime vs torch eager", "quick": quick, "threads": threads, "rows": rows,
            "ms": rows[0][f"ort_{levels[-1] if quick else 'extended'}_ms"], "machine": machine_info()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=7)
    a = p.parse_args(argv)
    res = bench_onnx(quick=a.quick, repeats=a.repeats)
    for r in res["rows"]:
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
