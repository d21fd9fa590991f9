"""The deployment benchmarks' plumbing: the GPU script skips with its reason, the ONNX tables render."""

from __future__ import annotations

import json

import pytest
import torch

from benchmarks import report
from benchmarks.bench_gpu import bench_gpu, gpu_unavailable_reason


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is present: the script measures instead")
def test_gpu_script_skips_with_the_reason(tmp_path) -> None:
    from benchmarks.run import run_gpu

    res = bench_gpu(quick=True)
    assert res["status"] == "not measured" and "CUDA" in res["reason"] and res["rows"] == []
    assert res["reason"] == gpu_unavailable_reason()
    out = tmp_path / "gpu.json"
    run_gpu(quick=True, out=out, verbose=False)
    assert json.loads(out.read_text())["status"] == "not measured"


def test_onnx_tables_render() -> None:
    row = {
        "style": "cel",
        "size": 1024,
        "threads": 2,
        "torch_eager_ms": 4.0,
        "traced_extended_ms": 100.0,
        "runtime_extended_ms": 30.0,
        "runtime_all_ms": 32.0,
        "runtime_vs_torch": 7.5,
        "speedup_vs_traced": 3.33,
    }
    sweep = {
        "style": "cel",
        "size": 512,
        "threads": 1,
        "torch_eager_ms": 2.0,
        "traced_ms": 40.0,
        "runtime_ms": 10.0,
        "runtime_arm_input_ms": 11.0,
        "runtime_vs_torch": 5.0,
        "arm_input_vs_torch": 5.5,
        "speedup_vs_traced": 4.0,
    }
    lines = report.render_onnx({"rows": [row], "sweep": [sweep]})
    text = "\n".join(lines)
    assert "| cel | 1024² | 2 | 4.0 | 100.0 | 30.0 | 32.0 | 7.5× | 3.3× |" in text
    assert "| cel | 512² | 1 | 2.0 | 40.0 | 10.0 | 11.0 | 5.0× | 5.5× | 4.0× |" in text
