"""The torch curvature backend against analytic surfaces, libigl, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from torch_arelief.errors import DTypeError, MeshError, ParameterError, ShapeError
from torch_arelief.geometry._fast_curvature import NUMBA_AVAILABLE
from torch_arelief.geometry.curvature import planar_threshold, principal_curvatures
from torch_arelief.geometry.dynamic_curvature import CurvatureOperator
from torch_arelief.geometry.mesh import Mesh, load_mesh


def torus(nu: int, nv: int, R: float = 1.0, r: float = 0.35, jitter: float = 0.0, seed: int = 0):
    """A torus with vertices exactly on the surface; ``jitter`` moves them in parameter space
    (a fraction of the grid step), so the mesh is irregular but still inscribed."""
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    th = (i + jitter * rng.uniform(-0.5, 0.5, i.shape)) * 2 * np.pi / nu
    ph = (j + jitter * rng.uniform(-0.5, 0.5, j.shape)) * 2 * np.pi / nv
    v = np.stack([(R + r * np.cos(ph)) * np.cos(th), (R + r * np.cos(ph)) * np.sin(th), r * np.sin(ph)], -1)
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v.reshape(-1, 3), f, ph.reshape(-1)


def torus_truth(ph: np.ndarray, R: float = 1.0, r: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    ka = np.full_like(ph, 1.0 / r)
    kb = np.cos(ph) / (R + r * np.cos(ph))
    return np.maximum(ka, kb), np.minimum(ka, kb)


def angle_error_deg(k1, k2, t1, t2) -> np.ndarray:
    return np.degrees(np.abs(np.arctan2(np.asarray(k2), np.asarray(k1)) - np.arctan2(t2, t1)))


def test_sphere_is_a_cap_everywhere() -> None:
    # The default 5-ring spans 0.15 rad of this sphere; its quadric bias is below 1 %.
    s = trimesh.creation.icosphere(subdivisions=5, radius=2.0)
    pc = principal_curvatures(torch.tensor(s.vertices, dtype=torch.float32), s.faces)
    assert pc.k1.shape == (len(s.vertices),) and not pc.bad.any()
    torch.testing.assert_close(pc.k1, torch.full_like(pc.k1, 0.5), atol=0.01 * 0.5, rtol=0)
    torch.testing.assert_close(pc.k2, torch.full_like(pc.k2, 0.5), atol=0.01 * 0.5, rtol=0)
    # reversed winding: the sign flips (inward normals), as for libigl
    pr = principal_curvatures(torch.tensor(s.vertices, dtype=torch.float32), s.faces[:, ::-1].copy())
    torch.testing.assert_close(pr.k1, -pc.k2, atol=1e-4, rtol=0)


def test_cylinder_is_convex_one_way_flat_the_other() -> None:
    r, n, rows = 0.5, 256, 120
    th = np.arange(n) * 2 * np.pi / n
    z = np.linspace(-1.0, 1.0, rows)
    v = np.stack(
        [r * np.cos(th)[None].repeat(rows, 0), r * np.sin(th)[None].repeat(rows, 0), z[:, None].repeat(n, 1)], -1
    ).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(n), indexing="ij")
    a, b = i * n + j, i * n + (j + 1) % n
    c, d = (i + 1) * n + (j + 1) % n, (i + 1) * n + j
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    pc = principal_curvatures(v, f)
    inner = np.abs(v[:, 2]) < 0.8  # away from the open rims
    k1, k2 = pc.k1.numpy()[inner], pc.k2.numpy()[inner]
    assert np.abs(k1 - 1 / r).max() <= 0.01 * (1 / r)
    assert np.abs(k2).max() <= 0.01 * (1 / r)
    assert angle_error_deg(k1, k2, np.full_like(k1, 1.0), np.zeros_like(k2)).max() < 0.6


# The default fit (libigl's 5-ring) on a 80k-vertex torus, and the one-ring option on a coarse one:
# a quadric fit over a ring of radius rho is biased by O((rho k)^2), so the one-ring is the choice
# for coarse meshes (see the module docstring).
@pytest.mark.parametrize("jitter", [0.0, 0.4])
@pytest.mark.parametrize(
    "size,options", [((400, 200), {}), ((200, 100), {"rings": 1, "smoothing": 1})], ids=["5-ring", "1-ring"]
)
def test_torus_accuracy(jitter: float, size: tuple[int, int], options: dict) -> None:
    v, f, ph = torus(*size, jitter=jitter)
    t1, t2 = torus_truth(ph)
    pc = CurvatureOperator(f, **options)(torch.tensor(v, dtype=torch.float32))
    k1, k2 = pc.k1.numpy(), pc.k2.numpy()
    assert (k1 >= k2).all() and not pc.bad.any()
    e = angle_error_deg(k1, k2, t1, t2)
    kmax = max(np.abs(t1).max(), np.abs(t2).max())
    assert e.mean() <= 0.5, e.mean()
    assert np.percentile(e, 95) <= 1.5, np.percentile(e, 95)
    assert np.abs(k1 - t1).max() <= 0.01 * kmax, np.abs(k1 - t1).max() / kmax
    # the saddle side (inner equator) is negative in k2, the outer side a cap
    assert (k2[np.cos(ph) < -0.5] < 0).all() and (k2[np.cos(ph) > 0.5] > 0).all()


def test_blend_of_two_tori_is_a_torus_at_every_frame() -> None:
    # positions are linear in (R, r): a linear blend is the torus of blended radii
    va, f, ph = torus(400, 200, R=1.0, r=0.35, jitter=0.4)
    vb, _, _ = torus(400, 200, R=1.4, r=0.5, jitter=0.4)
    w = np.linspace(0, 1, 4)
    frames = torch.tensor(va[None] + w[:, None, None] * (vb - va)[None], dtype=torch.float32)
    op = CurvatureOperator(f)
    pc = op(frames)
    assert pc.k1.shape == (4, len(va))
    for t, wt in enumerate(w):
        R, r = 1.0 + 0.4 * wt, 0.35 + 0.15 * wt
        t1, t2 = torus_truth(ph, R, r)
        e = angle_error_deg(pc.k1[t].numpy(), pc.k2[t].numpy(), t1, t2)
        assert e.mean() <= 0.5 and np.percentile(e, 95) <= 1.5, (t, e.mean(), np.percentile(e, 95))
        assert np.abs(pc.k1[t].numpy() - t1).max() <= 0.01 * max(abs(t1).max(), abs(t2).max())
    # one frame at a time gives the same as the batch
    one = op(frames[2])
    torch.testing.assert_close(one.k1, pc.k1[2], atol=1e-5, rtol=1e-5)


def test_float64_and_mesh_input_agree() -> None:
    s = trimesh.creation.icosphere(subdivisions=3, radius=1.5)
    m = Mesh(s.vertices, s.faces)
    pc = principal_curvatures(m, method="quadric")
    assert pc.k1.dtype == np.float64 and pc is principal_curvatures(m, method="quadric")  # cached
    q = CurvatureOperator(s.faces, dtype=torch.float64)(torch.tensor(s.vertices))
    np.testing.assert_allclose(pc.k1, q.k1.numpy(), atol=1e-12)


def test_boundary_and_tiny_meshes_are_honest() -> None:
    # one triangle: every vertex has 2 neighbours, too few for a fit -> bad, k = 0
    pc = CurvatureOperator(np.array([[0, 1, 2]]))(torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]))
    assert pc.bad.all() and (pc.k1 == 0).all()
    # an unreferenced vertex is bad
    s = trimesh.creation.icosphere(subdivisions=2)
    v = np.vstack([s.vertices, [[5.0, 5.0, 5.0]]])
    pc = CurvatureOperator(s.faces, num_vertices=len(v))(v)
    assert pc.bad[-1] and not pc.bad[:-1].any()


def test_bad_input() -> None:
    s = trimesh.creation.icosphere(subdivisions=1)
    op = CurvatureOperator(s.faces)
    frames = np.stack([s.vertices, s.vertices])
    frames[1, 7, 2] = np.nan
    with pytest.raises(ParameterError, match="frame 1, vertex 7"):
        op(frames)
    with pytest.raises(ShapeError, match=r"expected shape \(42, 3\) or \(T, 42, 3\).*got \(2, 40, 3\)"):
        op(frames[:, :40])
    with pytest.raises(ShapeError, match=r"faces: expected a non-empty \(F, 3\)"):
        CurvatureOperator(np.zeros((4, 2), int))
    with pytest.raises(DTypeError, match="faces: expected integer indices"):
        CurvatureOperator(s.faces.astype(float))
    with pytest.raises(MeshError, match="indices must lie in"):
        CurvatureOperator(s.faces, num_vertices=10)
    with pytest.raises(DTypeError, match="compile: expected a bool"):
        CurvatureOperator(s.faces, compile=1)  # type: ignore[arg-type]
    with pytest.raises(DTypeError, match="smoothing: expected an int"):
        CurvatureOperator(s.faces, smoothing=1.5)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="method: expected one of libigl, quadric"):
        principal_curvatures(s.vertices, s.faces, method="meyer")
    with pytest.raises(ParameterError, match="faces: vertex arrays need faces"):
        principal_curvatures(s.vertices)
    with pytest.raises(ParameterError, match="faces: a Mesh carries its own faces"):
        principal_curvatures(Mesh(s.vertices, s.faces), s.faces)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu() -> None:
    v, f, _ = torus(80, 40, jitter=0.3)
    x = torch.tensor(v, dtype=torch.float32)
    a = CurvatureOperator(f)(x)
    b = CurvatureOperator(f, device="cuda")(x.cuda())
    torch.testing.assert_close(b.k1.cpu(), a.k1, atol=1e-4, rtol=1e-4)


def _agreement(mesh: Mesh, radius: int = 5, **options) -> float:
    ref = principal_curvatures(mesh, radius=radius)
    sel = (np.hypot(ref.k1, ref.k2) > planar_threshold(mesh)) & ~ref.bad
    pc = CurvatureOperator(mesh.faces, mesh.num_vertices, **options)(torch.tensor(mesh.vertices, dtype=torch.float32))
    e = angle_error_deg(pc.k1.numpy(), pc.k2.numpy(), ref.k1, ref.k2)[sel]
    return float((e <= 5.0).mean())


@pytest.mark.meshes
@pytest.mark.parametrize("name", ["ogre/bs_smile.obj", "spot.obj", "fandisk.obj", "lucy.obj"])
def test_default_is_libigls_fit_on_real_meshes(shared_meshes, name: str) -> None:
    # The default (5-ring, neighbours facing away left out) is libigl's default fit:
    # D within 5 deg of libigl's on >= 95 % of the non-planar vertices.
    assert _agreement(load_mesh(shared_meshes / name)) >= 0.95


@pytest.mark.meshes
def test_libigls_side_check_is_what_makes_the_agreement(shared_meshes) -> None:
    # Without the projection-plane check a 5-ring that wraps a fold or a crease fits the far side too.
    mesh = load_mesh(shared_meshes / "fandisk.obj")
    assert _agreement(mesh, same_side=False) < 0.9 <= _agreement(mesh)


@pytest.mark.meshes
@pytest.mark.parametrize("name,rings", [("ogre/bs_smile.obj", 2), ("spot.obj", 2)])
def test_same_fit_as_libigl_at_other_radii(shared_meshes, name: str, rings: int) -> None:
    mesh = load_mesh(shared_meshes / name)
    assert _agreement(mesh, radius=rings, rings=rings) >= 0.95


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba (the fast extra) is not installed")
@pytest.mark.parametrize("options", [{}, {"rings": 1}, {"rings": 2, "same_side": False}])
def test_numba_kernel_equals_the_torch_path(options: dict) -> None:
    v, f, _ = torus(120, 60, jitter=0.4)
    frames = torch.tensor(np.stack([v, 1.3 * v + 0.1]), dtype=torch.float32)
    fast = CurvatureOperator(f, backend="fast", **options)
    ref = CurvatureOperator(f, backend="reference", **options)
    assert fast.resolved_backend == "fast" and ref.resolved_backend == "reference"
    a, b = fast(frames), ref(frames)
    scale = float(b.k1.abs().max())
    torch.testing.assert_close(a.k1, b.k1, atol=1e-4 * scale, rtol=0)
    torch.testing.assert_close(a.k2, b.k2, atol=1e-4 * scale, rtol=0)
    assert torch.equal(a.bad, b.bad)
    torch.testing.assert_close(a.normals, b.normals, atol=1e-5, rtol=0)


def test_backend_choice_and_errors() -> None:
    f = trimesh.creation.icosphere(subdivisions=2).faces
    assert CurvatureOperator(f, smoothing=1).resolved_backend == "reference"  # smoothing runs in torch
    with pytest.raises(ParameterError, match="backend: expected one of auto, fast, reference"):
        CurvatureOperator(f, backend="cuda")
    for old, new in (("numba", "fast"), ("torch", "reference")):  # the old names say what they became
        with pytest.raises(ParameterError, match=f"got '{old}' \\('{old}' is now '{new}'\\)"):
            CurvatureOperator(f, backend=old)
    if NUMBA_AVAILABLE:
        with pytest.raises(ParameterError, match="fast' runs on the CPU without tensor smoothing"):
            CurvatureOperator(f, backend="fast", smoothing=1)
    with pytest.raises(DTypeError, match="same_side: expected a bool"):
        CurvatureOperator(f, same_side=1)  # type: ignore[arg-type]


def test_operator_normals_match_the_mesh_normals() -> None:
    v, f = torus(40, 20, jitter=0.3)[:2]
    pc = CurvatureOperator(f)(torch.tensor(np.stack([v, 2 * v]), dtype=torch.float32))
    ref = Mesh(v, f).vertex_normals
    for t in range(2):
        np.testing.assert_allclose(pc.normals[t].numpy(), ref, atol=1e-5)
