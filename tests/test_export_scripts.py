"""The export/ scripts: export a style, then shade a saved .npz G-buffer with onnxruntime only."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_arelief import GBuffer
from torch_arelief.imageio import load_image
from torch_arelief.pipeline import build_shader

pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra: pip install 'torch_arelief[onnx]'")
ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"export_{name}", ROOT / "export" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _sphere_on_plane(h: int = 40, w: int = 56) -> GBuffer:
    y, x = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1.4, 1.4, w), indexing="ij")
    r2 = (x**2 + y**2) / 0.5**2
    cap = r2 < 1
    n = torch.stack(
        [
            torch.where(cap, x / 0.5, 0.0),
            torch.where(cap, -y / 0.5, 0.0),
            torch.where(cap, torch.sqrt((1 - r2).clamp_min(0)), 1.0),
        ]
    )
    d = torch.where(cap, torch.full_like(x, 1 / math.sqrt(2)), 0.0).expand(2, -1, -1)
    return GBuffer.from_tensors(n[None], convexity=d[None].contiguous(), mask=torch.ones(1, 1, h, w))


def test_export_all_then_run_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gb = _sphere_on_plane()
    npz = GBuffer.save(gb, tmp_path / "g.npz")
    assert _script("export_all").main(["-o", str(tmp_path / "models"), "--styles", "cel"]) == 0
    model = tmp_path / "models" / "cel.onnx"
    assert model.is_file()
    out = tmp_path / "cel.png"
    assert _script("run_npz").main([str(model), str(npz), "-o", str(out)]) == 0
    assert str(out.resolve()) in capsys.readouterr().out
    got = load_image(out)
    with torch.no_grad():
        ref = build_shader("cel")(gb)[0]
    assert got.shape == ref.shape
    assert (got - ref).abs().max().item() <= 1.0 / 255 + 1e-6  # 8-bit PNG quantisation only
    assert ref.std() > 0.05


def test_run_npz_with_runtime_arm_and_light(tmp_path: Path) -> None:
    gb = _sphere_on_plane()
    npz = GBuffer.save(gb, tmp_path / "g.npz")
    assert (
        _script("export_all").main(["-o", str(tmp_path / "m"), "--styles", "xtoon", "--arm-input", "--light-input"])
        == 0
    )
    from torch_arelief.arm import ARM

    arm_png = ARM.preset("relief", size=32).save(tmp_path / "arm.png")
    out = tmp_path / "x.png"
    assert (
        _script("run_npz").main(
            [str(tmp_path / "m" / "xtoon.onnx"), str(npz), "-o", str(out), "--arm", str(arm_png), "--light", "10,60"]
        )
        == 0
    )
    img = np.asarray(load_image(out))
    assert img.std() > 0.02
    with pytest.raises(SystemExit):  # an ARM-input model without --arm is a usage error
        _script("run_npz").main([str(tmp_path / "m" / "xtoon.onnx"), str(npz), "-o", str(out)])
