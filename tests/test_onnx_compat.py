"""The exported graphs run on the oldest onnxruntime the registry offers for this Python.

``make ort-min`` (run by ``make test``) creates ``.venv-ort-min`` holding only that
onnxruntime and numpy; export/check_models.py runs the models there against torch
outputs stored next to them. Without that venv (an offline machine) the test skips
and says so; the same check also runs on the current onnxruntime.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_onnx import _bumpy_gbuffer, _feed, _torch_out

from torch_arelief.onnx import export_onnx
from torch_arelief.pipeline import build_shader

pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra: pip install 'torch_arelief[onnx]'")

ROOT = Path(__file__).resolve().parents[1]
ORT_MIN_PYTHON = Path(os.environ.get("ARELIEF_ORT_MIN_PYTHON", ROOT / ".venv-ort-min" / "bin" / "python"))
CHECK = ROOT / "export" / "check_models.py"
#: The compatibility floor stated in export/README.md.
FLOOR = "1.15.0"

MODELS = {
    "cel": lambda: build_shader("cel"),
    "descriptor": lambda: build_shader("descriptor"),
    "lambert": lambda: build_shader("lambert"),
    "xtoon": lambda: build_shader("xtoon"),
    "counter": lambda: build_shader("counter", temperature=0.05),
    "exaggerated": lambda: build_shader("exaggerated", num_scales=2),
}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every style at opset 16 and 18 (the lowest export_onnx writes and the default), plus ARM and light inputs."""
    out = tmp_path_factory.mktemp("compat")
    for key, make in MODELS.items():
        module = make().eval()
        for opset, kw in ((16, {}), (18, {}), (18, {"arm_input": True, "light_input": True})):
            if kw and key in ("cel", "descriptor"):
                kw = {"arm_input": True}  # cel reads no light
            elif kw and key == "lambert":
                kw = {"light_input": True}  # lambert holds no ARM
            name = f"{key}-op{opset}{'-inputs' if kw else ''}"
            path = export_onnx(module, out / f"{name}.onnx", opset=opset, example_size=(32, 40), **kw)
            from torch_arelief.onnx import OnnxShader

            shader = OnnxShader(path)
            gb = _bumpy_gbuffer(2, 27, 35, scales=2 if key == "exaggerated" else 0, seed=opset)
            feed = _feed(shader, gb, module)
            with torch.no_grad():
                ref = _torch_out(module, gb).numpy()
            tol = 1e-5 * (module.contrast if key == "exaggerated" else 1.0)
            np.savez(out / f"{name}.npz", expected=ref, atol=np.float64(tol), **feed)
    return out


def _run(python: Path | str, directory: Path) -> list[dict]:
    res = subprocess.run(
        [str(python), str(CHECK), str(directory)], capture_output=True, text=True, timeout=300, check=False
    )
    rows = [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]
    assert rows, res.stderr[-3000:]
    return rows


def test_models_run_on_the_current_onnxruntime(models: Path) -> None:
    rows = _run(sys.executable, models)
    assert all(r["ok"] for r in rows), [r for r in rows if not r["ok"]]


def test_models_run_on_the_oldest_onnxruntime(models: Path) -> None:
    if not ORT_MIN_PYTHON.is_file():
        pytest.skip(
            f"no {ORT_MIN_PYTHON}: run `make ort-min` (needs the package registry once) to test onnxruntime {FLOOR}"
        )
    rows = _run(ORT_MIN_PYTHON, models)
    assert {r["onnxruntime"] for r in rows} == {FLOOR}
    assert all(r["ok"] for r in rows), [r for r in rows if not r["ok"]]
