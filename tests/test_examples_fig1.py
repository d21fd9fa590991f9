"""examples/fig1.py runs at a small size and its pictures show what Fig. 1 shows."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SIZE = 128


def _load_example():
    spec = importlib.util.spec_from_file_location("fig1_example", ROOT / "examples" / "fig1.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def _read(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0


def _non_trivial(path: Path, background=(1.0, 1.0, 1.0)) -> None:
    a = _read(path)
    assert a.shape == (SIZE, SIZE, 3), a.shape
    assert a.std() > 0.02, f"{path.name} is (nearly) constant"
    fg = np.abs(a - np.asarray(background)).max(-1) > 0.02
    assert 0.05 < fg.mean() < 0.98, f"{path.name}: foreground fraction {fg.mean():.3f}"


@pytest.fixture(scope="module")
def builtin_run(tmp_path_factory):
    fig1 = _load_example()
    out = tmp_path_factory.mktemp("fig1")
    written = fig1.run(None, out, SIZE, samples=1, builtin=True)
    return fig1, out, written


@pytest.mark.gl
def test_builtin_scene_pngs(builtin_run) -> None:
    _, out, written = builtin_run
    names = {
        "fig1a_colorcode_arm",
        "builtin_scene_fig1b_colorcode",
        "builtin_scene_fig1c_features",
        "builtin_scene_fig1d_convexity",
    }
    assert names <= set(written)
    for n in names:
        assert (out / f"{n}.png").is_file()
    arm = _read(out / "fig1a_colorcode_arm.png")
    assert arm.shape == (256, 256, 3)
    assert np.allclose(arm[128, 128], 1.0, atol=0.02)  # white at the centre
    assert arm[0, -1, 2] < 0.1 and arm[0, -1, :2].min() > 0.9  # top right (k1 = k2 = +1): yellow cap
    for n in names - {"fig1a_colorcode_arm"}:
        _non_trivial(out / f"{n}.png")


@pytest.mark.gl
def test_builtin_scene_fig1d_grey_levels(builtin_run) -> None:
    from torch_arelief import Camera
    from torch_arelief.geometry.scene import builtin_scene, builtin_scene_features

    _, out, _ = builtin_run
    img = _read(out / "builtin_scene_fig1d_convexity.png")[..., 0]
    camera = Camera.fit(builtin_scene())  # the example's view of the scene
    feats = builtin_scene_features()
    expected = {"cap": "black", "ridge": "black", "cup": "white", "valley": "white", "saddle": "grey", "plane": "grey"}
    got = {}
    for name, level in expected.items():
        col, row = camera.project(np.asarray(feats[name]["center"])[None], (SIZE, SIZE))[0]
        r, c = int(row), int(col)
        got[name] = v = float(np.median(img[r - 1 : r + 2, c - 1 : c + 2]))
        if level == "black":
            assert v < 0.25, (name, v)
        elif level == "white":
            assert v > 0.75, (name, v)
        else:
            assert abs(v - 0.5) < 0.1, (name, v)
    # all three levels present
    assert min(got.values()) < 0.25 and max(got.values()) > 0.75


@pytest.mark.gl
def test_real_mesh_pngs(shared_meshes, tmp_path) -> None:
    fig1 = _load_example()
    mesh = shared_meshes / "armadillo.obj"
    if not mesh.is_file():
        pytest.skip(f"{mesh} not found")
    written = fig1.run(mesh, tmp_path, SIZE, samples=1, builtin=False)
    for stem in ("fig1b_colorcode", "fig1c_features", "fig1d_convexity"):
        p = tmp_path / f"armadillo_{stem}.png"
        assert p.is_file() and written[f"armadillo_{stem}"] == p
        _non_trivial(p)
    # Fig. 1d on a detailed scan has both convex (dark) and concave (light) regions
    d = _read(tmp_path / "armadillo_fig1d_convexity.png")[..., 0]
    fg = np.abs(d - 1.0) > 0.02
    assert (d[fg] < 0.2).mean() > 0.05 and (d[fg] > 0.7).mean() > 0.01


def test_main_parses_arguments(tmp_path, monkeypatch) -> None:
    fig1 = _load_example()
    seen = {}
    monkeypatch.setattr(fig1, "run", lambda *a, **k: seen.update(args=a, kwargs=k) or {})
    assert fig1.main(["--no-mesh", "--out", str(tmp_path), "--size", "64", "--samples", "1"]) == 0
    assert seen["args"] == (None, tmp_path, 64) and seen["kwargs"]["samples"] == 1
