"""examples/fig2.py runs at a small size and its pictures show what Fig. 2 shows."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SIZE = 96


def _load_example():
    spec = importlib.util.spec_from_file_location("fig2_example", ROOT / "examples" / "fig2.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def _read(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0


def _non_trivial(path: Path) -> None:
    a = _read(path)
    assert a.shape == (SIZE, SIZE, 3), a.shape
    assert a.std() > 0.02, f"{path.name} is (nearly) constant"


@pytest.fixture(scope="module")
def builtin_run(tmp_path_factory):
    fig2 = _load_example()
    out = tmp_path_factory.mktemp("fig2")
    written = fig2.run(None, out, SIZE, samples=1, builtin=True, return_panels=True)
    return fig2, out, written


@pytest.mark.gl
def test_builtin_scene_pngs(builtin_run) -> None:
    fig2, out, written = builtin_run
    for stem in fig2.PANELS:
        path = out / f"builtin_scene_{stem}.png"
        assert written[f"builtin_scene_{stem}"] == path and path.is_file()
        _non_trivial(path)


@pytest.mark.gl
def test_counter_shading_is_black_and_white(builtin_run) -> None:
    _, _, written = builtin_run
    p = written["panels"]["builtin_scene"]
    img = p["fig2b_counter"]
    assert set(torch.unique(img).tolist()) <= {0.0, 1.0}  # no supersampling: a hard mask and threshold
    assert 0.02 < float((img == 0).float().mean()) < 0.98


@pytest.mark.gl
def test_fig2c_exaggerates_only_where_the_arm_says(builtin_run) -> None:
    """Fig. 2c: where r = 0 (non-convex) the image is the base coat; convex features change."""
    _, _, written = builtin_run
    p = written["panels"]["builtin_scene"]
    r, c, everywhere, base = p["r"], p["fig2c_exaggerated"], p["fig2c_exaggerated_everywhere"], p["base_coat"]
    off, on = r < 1e-7, r > 0.5
    assert off.any() and on.any()
    torch.testing.assert_close(c[off], base[off], atol=1e-6, rtol=0)  # nothing moves where r = 0
    assert float((c - base).abs()[on].max()) > 0.05  # convex features are exaggerated
    assert float((everywhere - base).abs()[off].max()) > 0.05  # r = 1 would move the others too


@pytest.mark.gl
def test_real_mesh_pngs(shared_meshes, tmp_path) -> None:
    fig2 = _load_example()
    mesh = shared_meshes / "spot.obj"
    if not mesh.is_file():
        pytest.skip(f"{mesh} not found")
    written = fig2.run(mesh, tmp_path, SIZE, samples=1, builtin=False, yaw=0.0)
    for stem in fig2.PANELS:
        _non_trivial(written[f"spot_{stem}"])


def test_main_parses_arguments(tmp_path, monkeypatch) -> None:
    fig2 = _load_example()
    seen = {}
    monkeypatch.setattr(fig2, "run", lambda *a, **k: seen.update(args=a, kwargs=k) or {})
    assert fig2.main(["--no-mesh", "--out", str(tmp_path), "--size", "64", "--samples", "1", "--contrast", "4"]) == 0
    assert seen["args"] == (None, tmp_path, 64) and seen["kwargs"]["contrast"] == 4.0
