"""The built-in scene: a valid closed mesh whose features read as their classes."""

from __future__ import annotations

import numpy as np
import pytest

from torch_arelief.errors import DTypeError, ParameterError
from torch_arelief.geometry.curvature import convexity_direction, planar_threshold, principal_curvatures
from torch_arelief.geometry.mesh import Mesh
from torch_arelief.geometry.scene import THICKNESS, builtin_scene, builtin_scene_features

NAMES = ["cap", "cup", "saddle", "ridge", "valley", "plane"]


@pytest.fixture(scope="module")
def scene() -> tuple[Mesh, object, float]:
    mesh = builtin_scene()
    return mesh, principal_curvatures(mesh), planar_threshold(mesh)


def test_is_a_closed_outward_mesh(scene) -> None:
    mesh, pc, _ = scene
    assert isinstance(mesh, Mesh)
    assert 20_000 <= mesh.num_vertices <= 60_000
    tm = mesh.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0
    # Every vertex used once, no degenerate faces: curvature can fit everywhere.
    assert len(np.unique(mesh.faces)) == mesh.num_vertices
    assert not pc.bad.any()
    # The top faces +Z (towards a camera looking down -Z).
    top = mesh.vertices[:, 2] > -THICKNESS / 2
    inner = top & (np.abs(mesh.vertices[:, 0]) < 1.4) & (np.abs(mesh.vertices[:, 1]) < 0.9)
    assert np.all(mesh.vertex_normals[inner, 2] > 0.3)


def test_features_table() -> None:
    f = builtin_scene_features()
    assert sorted(f) == sorted(NAMES)
    for name, info in f.items():
        assert info["class"] == name
        assert len(info["center"]) == 3
        d = np.asarray(info["direction"])
        assert np.linalg.norm(d) == pytest.approx(0.0 if name == "plane" else 1.0)
        assert info["k1"] >= info["k2"]
        assert tuple(np.sign([info["k1"], info["k2"]]).astype(int)) == info["signs"]
    # Features are apart by more than their supports.
    c = np.array([f[n]["center"][:2] for n in NAMES])
    dist = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(len(c)) * 9
    assert dist.min() >= 0.8


def _sign(k: np.ndarray, threshold: float) -> np.ndarray:
    return np.where(np.abs(k) < threshold, 0, np.sign(k)).astype(int)


@pytest.mark.parametrize("name", NAMES)
def test_centre_has_expected_sign_pattern(scene, name: str) -> None:
    mesh, pc, thr = scene
    info = builtin_scene_features()[name]
    i = int(np.argmin(np.linalg.norm(mesh.vertices - np.asarray(info["center"]), axis=1)))
    assert np.linalg.norm(mesh.vertices[i] - info["center"]) < 1e-9  # centres are vertices
    k1, k2 = pc.k1[i], pc.k2[i]
    assert (int(_sign(np.array([k1]), thr)[0]), int(_sign(np.array([k2]), thr)[0])) == info["signs"]
    # Magnitudes follow the analytic shape within the fit's bias on this grid.
    assert k1 == pytest.approx(info["k1"], rel=0.2, abs=thr)
    assert k2 == pytest.approx(info["k2"], rel=0.2, abs=thr)
    d = convexity_direction(pc.k1[i : i + 1], pc.k2[i : i + 1], thr)[0]
    np.testing.assert_allclose(d, info["direction"], atol=0.1)


@pytest.mark.parametrize("name", NAMES)
def test_sign_pattern_holds_over_the_feature_disc(scene, name: str) -> None:
    mesh, pc, thr = scene
    info = builtin_scene_features()[name]
    cx, cy, _ = info["center"]
    r = np.hypot(mesh.vertices[:, 0] - cx, mesh.vertices[:, 1] - cy)
    disc = (r <= info["radius"]) & (mesh.vertices[:, 2] > -THICKNESS / 2)
    assert disc.sum() >= 20
    s1, s2 = _sign(pc.k1[disc], thr), _sign(pc.k2[disc], thr)
    e1, e2 = info["signs"]
    assert np.mean((s1 == e1) & (s2 == e2)) > 0.95


def test_flat_top_between_features_is_planar(scene) -> None:
    mesh, pc, thr = scene
    f = builtin_scene_features()
    v = mesh.vertices
    far = np.ones(len(v), bool)
    for name in NAMES:
        cx, cy, _ = f[name]["center"]
        far &= np.hypot(v[:, 0] - cx, v[:, 1] - cy) > 0.55
    # Away from features and from the rim (beyond the fit's 5-ring).
    far &= (np.abs(v[:, 0]) < 1.35) & (np.abs(v[:, 1]) < 0.85) & (v[:, 2] > -THICKNESS / 2)
    assert far.sum() > 500
    assert np.abs(pc.k1[far]).max() < thr and np.abs(pc.k2[far]).max() < thr


def test_resolution() -> None:
    coarse = builtin_scene(48)
    assert coarse.num_vertices < builtin_scene().num_vertices
    assert coarse.to_trimesh().is_watertight
    with pytest.raises(ParameterError, match="resolution: expected an int >= 48, got 10"):
        builtin_scene(10)
    with pytest.raises(DTypeError, match="resolution: expected an int, got float"):
        builtin_scene(100.0)  # type: ignore[arg-type]
