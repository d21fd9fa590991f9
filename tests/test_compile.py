"""Every style compiles with ``torch.compile(fullgraph=True)`` on the CPU, through the reference backend.

``backend="aot_eager"`` traces the whole graph with dynamo and AOTAutograd (a graph
break or a data-dependent branch fails ``fullgraph=True``) without inductor's C++
compile, which keeps the test fast; inductor against eager is timed in
benchmarks/bench_onnx.py.
"""

from __future__ import annotations

import pytest
import torch
from test_onnx import _bumpy_gbuffer

from torch_arelief import ApparentRelief, Curvedness
from torch_arelief.pipeline import build_shader

CASES = {
    "curvedness": lambda: Curvedness(sigma=1.5),
    "relief": lambda: ApparentRelief(sigma=2.0),
    "cel": lambda: build_shader("cel"),
    "descriptor": lambda: build_shader("descriptor"),
    "lambert": lambda: build_shader("lambert"),
    "xtoon": lambda: build_shader("xtoon"),
    "counter": lambda: build_shader("counter"),
    "exaggerated-image": lambda: build_shader("exaggerated", source="image", num_scales=2),
    "exaggerated-gbuffer": lambda: build_shader("exaggerated", num_scales=2),
}


def _call(module: torch.nn.Module, gb) -> torch.Tensor:
    if isinstance(module, Curvedness):
        return module(gb.normal, gb.mask)
    if isinstance(module, ApparentRelief):
        return module(gb.normal, gb.convexity, gb.mask)
    return module(gb)


@pytest.mark.parametrize("key", sorted(CASES))
def test_compiles_fullgraph(key: str) -> None:
    import torch._dynamo

    module = CASES[key]().eval()
    gb = _bumpy_gbuffer(2, 24, 28, scales=2 if key.endswith("gbuffer") else 0, seed=3)
    torch._dynamo.reset()
    compiled = torch.compile(module, fullgraph=True, backend="aot_eager")
    with torch.no_grad():
        out = _call(compiled, gb)
        from torch_arelief import _fast

        saved = _fast.fast_applicable
        _fast.fast_applicable = lambda *a, **k: False  # eager through the same reference backend
        try:
            ref = _call(module, gb)
        finally:
            _fast.fast_applicable = saved
    assert out.shape == ref.shape
    assert ref.std() > 1e-3
    assert (out - ref).abs().max().item() <= 1e-5, key
