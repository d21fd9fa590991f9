"""Multi-scale smoothed normals: object space (per mesh) and image space (per normal image)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_arelief import Mesh
from torch_arelief.errors import DTypeError, ParameterError, ShapeError
from torch_arelief.geometry import smoothing as sm
from torch_arelief.geometry.smoothing import image_space_smoothed_normals, smoothed_normals, smoothing_sigmas


def icosphere(level: int = 3, radius: float = 2.0) -> Mesh:
    import trimesh

    s = trimesh.creation.icosphere(level, radius=radius)
    return Mesh(s.vertices, s.faces, name="icosphere")


def bumpy_plane(n: int = 41, waves: float = 4.0, amp: float = 0.03) -> Mesh:
    """Unit square z = amp sin(2 pi w x) sin(2 pi w y), triangulated, facing +Z."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    z = amp * np.sin(2 * np.pi * waves * x) * np.sin(2 * np.pi * waves * y)
    v = np.stack([x, y, z], -1).reshape(-1, 3)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return Mesh(v, f, name="bumpy")


def interior(mesh: Mesh, margin: float = 0.2) -> np.ndarray:
    v = mesh.vertices
    return (v[:, 0] > margin) & (v[:, 0] < 1 - margin) & (v[:, 1] > margin) & (v[:, 1] < 1 - margin)


def scales(normals: np.ndarray) -> np.ndarray:
    """(V, 3 (b + 1)) -> (b + 1, V, 3)."""
    return normals.reshape(len(normals), -1, 3).transpose(1, 0, 2)


# ------------------------------------------------------------------ object space
class TestObjectSpace:
    @pytest.mark.parametrize("method", ["incremental", "direct"])
    def test_sphere_stays_radial(self, method):
        mesh = icosphere()
        out = smoothed_normals(mesh, num_scales=3, sigma0_rel=1.0, method=method, dtype=np.float64)
        radial = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
        for n in scales(out):
            np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
            assert float((n * radial).sum(1).min()) > 0.999

    def test_bumpy_plane_coarser_is_flatter(self):
        mesh = bumpy_plane()
        out = scales(smoothed_normals(mesh, num_scales=4, sigma0_rel=0.5))
        inner = interior(mesh)
        tilt = [float(1 - n[inner, 2].mean()) for n in out]
        assert all(a > b for a, b in zip(tilt, tilt[1:])), tilt
        assert tilt[-1] < 0.5 * tilt[0]

    def test_incremental_approximates_direct(self):
        mesh = bumpy_plane()
        # sigma0 = one edge: the smallest kernel is sampled well enough for variances to add.
        inc = scales(smoothed_normals(mesh, 3, 1.0, method="incremental", dtype=np.float64))
        ref = scales(smoothed_normals(mesh, 3, 1.0, method="direct", dtype=np.float64))
        inner = interior(mesh)
        for a, b in zip(inc, ref):
            angle = np.degrees(np.arccos(np.clip((a[inner] * b[inner]).sum(1), -1, 1)))
            assert float(angle.mean()) < 0.5 and float(angle.max()) < 2.0

    def test_sigmas_grow_by_sqrt2(self):
        mesh = bumpy_plane(21)
        out, sig = smoothed_normals(mesh, num_scales=4, sigma0_rel=0.75, return_sigmas=True)
        assert out.shape == (mesh.num_vertices, 15) and out.dtype == np.float32
        assert sig[0] == pytest.approx(0.75 * mesh.mean_edge_length)
        np.testing.assert_allclose(sig[1:] / sig[:-1], math.sqrt(2.0))
        np.testing.assert_allclose(smoothing_sigmas(2, 1.0), [1.0, math.sqrt(2), 2.0])

    def test_cached_per_parameters(self, monkeypatch):
        mesh = bumpy_plane(21)
        calls = []
        real = sm._compute
        monkeypatch.setattr(sm, "_compute", lambda *a: calls.append(a) or real(*a))
        a = smoothed_normals(mesh, 2)
        b = smoothed_normals(mesh, 2)
        assert len(calls) == 1 and np.array_equal(a, b)
        a[:] = 0  # callers get copies: the cache cannot be corrupted through them
        assert np.abs(smoothed_normals(mesh, 2)).sum() > 0 and len(calls) == 1
        smoothed_normals(mesh, 3)
        smoothed_normals(mesh, 2, area_weighted=False)
        assert len(calls) == 3
        assert any(k.startswith("smoothed_normals:") for k in mesh.cache)  # string keys: the mesh pickles

    def test_base_scale_zero_is_one_scale(self):
        out = smoothed_normals(bumpy_plane(21), num_scales=0)
        assert out.shape[1] == 3

    @pytest.mark.parametrize(
        "kwargs, err, word",
        [
            ({"num_scales": -1}, ParameterError, "num_scales"),
            ({"num_scales": 1.5}, DTypeError, "num_scales"),
            ({"sigma0_rel": 0.0}, ParameterError, "sigma0_rel"),
            ({"sigma0_rel": -1.0}, ParameterError, "sigma0_rel"),
            ({"method": "heat"}, ParameterError, "method"),
            ({"dtype": np.int32}, ParameterError, "dtype"),
            ({"truncate": 0}, ParameterError, "truncate"),
        ],
    )
    def test_bad_args(self, kwargs, err, word):
        with pytest.raises(err, match=word):
            smoothed_normals(bumpy_plane(11), **kwargs)

    def test_not_a_mesh(self):
        with pytest.raises(DTypeError, match="Mesh"):
            smoothed_normals(np.zeros((3, 3)))

    @pytest.mark.meshes
    def test_real_mesh(self, shared_meshes):
        from torch_arelief import load_mesh

        mesh = load_mesh(shared_meshes / "spot.obj")
        out = scales(smoothed_normals(mesh, 3, dtype=np.float64))
        np.testing.assert_allclose(np.linalg.norm(out, axis=2), 1.0, atol=1e-9)
        # Smoothing moves every scale further from the mesh's own normals.
        dev = [float(np.arccos(np.clip((n * mesh.vertex_normals).sum(1), -1, 1)).mean()) for n in out]
        assert all(a < b for a, b in zip(dev, dev[1:])), dev


# ------------------------------------------------------------------- image space
def image_bumps(h: int = 40, w: int = 40, period: float = 12.0, slope: float = 0.6):
    f = 2 * math.pi / period
    y, x = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    hx = slope * torch.cos(f * x) * torch.sin(f * y)
    hy = slope * torch.sin(f * x) * torch.cos(f * y)
    n = torch.stack([-hx, -hy, torch.ones_like(hx)])
    return (n / n.norm(dim=0, keepdim=True))[None]


class TestImageSpace:
    def test_plane_is_unchanged_up_to_the_silhouette(self):
        n = torch.zeros(1, 3, 20, 20)
        n[:, 1] = 0.6
        n[:, 2] = 0.8
        m = torch.zeros(1, 1, 20, 20)
        m[..., 4:16, 3:17] = 1
        out = image_space_smoothed_normals(n * m, m, 3, 1.5)
        assert out.shape == (1, 12, 20, 20)
        torch.testing.assert_close(out, (n * m).repeat(1, 4, 1, 1), atol=1e-6, rtol=0)

    def test_coarser_is_flatter(self):
        n = image_bumps()
        m = torch.ones(1, 1, 40, 40, dtype=torch.float64)
        out = image_space_smoothed_normals(n, m, 3, 1.0).view(1, 4, 3, 40, 40)
        inner = out[..., 10:30, 10:30]
        tilt = (1 - inner[:, :, 2]).mean(dim=(0, 2, 3))
        assert bool((tilt[1:] < tilt[:-1]).all()), tilt
        torch.testing.assert_close(out.norm(dim=2), torch.ones(1, 4, 40, 40, dtype=torch.float64))

    def test_background_is_zero_and_grad(self):
        n = image_bumps(8, 8)
        m = torch.zeros(1, 1, 8, 8, dtype=torch.float64)
        m[..., 2:7, 1:6] = 1
        out = image_space_smoothed_normals(n * m, m, 1, 1.0)
        assert float(out[(m == 0).expand_as(out)].abs().max()) == 0.0
        nn_ = (n * m).requires_grad_()
        assert torch.autograd.gradcheck(lambda a: image_space_smoothed_normals(a, m, 1, 0.8), (nn_,))

    def test_bad_args(self):
        n, m = torch.zeros(1, 3, 8, 8), torch.ones(1, 1, 8, 8)
        with pytest.raises(ParameterError, match="num_scales"):
            image_space_smoothed_normals(n, m, -1)
        with pytest.raises(ParameterError, match="sigma0"):
            image_space_smoothed_normals(n, m, 2, 0.0)
        with pytest.raises(ShapeError, match="normal"):
            image_space_smoothed_normals(n[:, :2], m, 2)
        with pytest.raises(ShapeError, match="mask"):
            image_space_smoothed_normals(n, m[..., :4], 2)
