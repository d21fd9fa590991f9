"""Principal curvatures against analytic shapes: spheres, cylinders, tori, saddles."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from torch_arelief.errors import DTypeError, MeshError, ParameterError, ShapeError
from torch_arelief.geometry.curvature import (
    DEFAULT_PLANAR_REL,
    PrincipalCurvatures,
    convexity_direction,
    planar_threshold,
    principal_curvatures,
)
from torch_arelief.geometry.mesh import Mesh

# libigl's quadric fit over a 5-ring overestimates |k| by a bias that grows with
# the square of the angle the ring spans: ~12% on an icosphere of subdivision 3,
# ~3% at subdivision 4, ~0.7% at 5. The meshes here keep the ring under ~0.3 rad
# (2-4% bias); 5% leaves room for libigl versions.
REL_TOL = 0.05


def grid_faces(nu: int, nv: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Two triangles per quad of an ``nu x nv`` vertex grid (index u * nv + v),
    counter-clockwise in the (u, v) parameter plane."""
    cu = nu if wrap_u else nu - 1
    cv = nv if wrap_v else nv - 1
    i, j = np.meshgrid(np.arange(cu), np.arange(cv), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def torus(big_r: float, small_r: float, nu: int = 160, nv: int = 96) -> tuple[Mesh, np.ndarray]:
    """Torus around z; returns the mesh and each vertex's tube angle (0 = outer equator)."""
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rho = big_r + small_r * np.cos(vv)
    pts = np.stack([rho * np.cos(uu), rho * np.sin(uu), small_r * np.sin(vv)], -1).reshape(-1, 3)
    faces = grid_faces(nu, nv, True, True)
    mesh = Mesh(pts, faces, name="torus")
    if mesh.to_trimesh().volume < 0:
        mesh = Mesh(pts, faces[:, ::-1], name="torus")
    return mesh, vv.ravel()


def open_cylinder(radius: float, height: float, nu: int = 96, nz: int = 40) -> Mesh:
    """Open cylinder around z, outward-wound."""
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    z = np.linspace(-height / 2, height / 2, nz)
    uu, zz = np.meshgrid(u, z, indexing="ij")
    pts = np.stack([radius * np.cos(uu), radius * np.sin(uu), zz], -1).reshape(-1, 3)
    faces = grid_faces(nu, nz, True, False)
    mesh = Mesh(pts, faces, name="cylinder")
    radial = pts[:, :2] / radius
    if (np.sum(mesh.vertex_normals[:, :2] * radial, axis=1) < 0).mean() > 0.5:
        mesh = Mesh(pts, faces[:, ::-1], name="cylinder")
    return mesh


def height_field(fn, half: float = 1.0, n: int = 81) -> Mesh:
    """Grid patch z = fn(x, y) with normals towards +z."""
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.stack([x, y, fn(x, y)], -1).reshape(-1, 3)
    mesh = Mesh(pts, grid_faces(n, n, False, False), name="height field")
    if mesh.vertex_normals[:, 2].mean() < 0:
        mesh = Mesh(pts, mesh.faces[:, ::-1], name="height field")
    return mesh


def sphere(radius: float, subdivisions: int = 4) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(s.vertices, s.faces, name=f"sphere r={radius}")


# ------------------------------------------------------------------ spheres
@pytest.mark.parametrize("radius", [0.5, 3.0])
def test_sphere_is_umbilic_convex(radius: float) -> None:
    pc = principal_curvatures(sphere(radius))
    assert isinstance(pc, PrincipalCurvatures)
    assert pc.k1.dtype == np.float64 and pc.k2.dtype == np.float64 and pc.bad.dtype == bool
    assert not pc.bad.any()
    np.testing.assert_allclose(pc.k1, 1 / radius, rtol=REL_TOL)
    np.testing.assert_allclose(pc.k2, 1 / radius, rtol=REL_TOL)


def test_shrunk_sphere_is_more_curved() -> None:
    big = principal_curvatures(sphere(2.0))
    small = principal_curvatures(sphere(2.0).transformed(np.diag([0.25, 0.25, 0.25, 1.0])))
    # Curvature scales exactly as 1/size: the fit is scale-equivariant.
    np.testing.assert_allclose(small.k1, 4 * big.k1, rtol=1e-6)
    np.testing.assert_allclose(small.k2, 4 * big.k2, rtol=1e-6)


def test_reversed_winding_flips_the_sign() -> None:
    s = sphere(1.0, 3)
    inside_out = Mesh(s.vertices, s.faces[:, ::-1])
    pc = principal_curvatures(inside_out)
    assert (pc.k1 < 0).all() and (pc.k2 < 0).all()
    assert (pc.k1 >= pc.k2).all()


def test_flipped_closed_mesh_fixed_by_load_mesh() -> None:
    from torch_arelief.geometry.mesh import load_mesh

    s = trimesh.creation.icosphere(subdivisions=4, radius=1.5)
    flipped = trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False)
    assert flipped.volume < 0
    mesh = load_mesh(flipped)
    pc = principal_curvatures(mesh)
    np.testing.assert_allclose(pc.k1, 1 / 1.5, rtol=REL_TOL)
    np.testing.assert_allclose(pc.k2, 1 / 1.5, rtol=REL_TOL)


# ---------------------------------------------------------------- cylinder
def test_open_cylinder_away_from_rims() -> None:
    radius, height = 0.8, 4.0
    mesh = open_cylinder(radius, height)
    pc = principal_curvatures(mesh)
    z = mesh.vertices[:, 2]
    inner = np.abs(z) < height / 2 - 0.6  # well beyond the 5-ring of the rim
    assert inner.sum() > 100
    np.testing.assert_allclose(pc.k1[inner], 1 / radius, rtol=REL_TOL)
    assert np.abs(pc.k2[inner]).max() < REL_TOL / radius
    assert not pc.bad[inner].any()


# ------------------------------------------------------------------- torus
def test_torus_equators_sign_and_magnitude() -> None:
    big_r, small_r = 2.0, 0.5
    mesh, tube_angle = torus(big_r, small_r)
    pc = principal_curvatures(mesh)
    ang = np.angle(np.exp(1j * tube_angle))
    outer = np.abs(ang) < 1e-9
    inner = np.abs(np.abs(ang) - np.pi) < 1e-9
    assert outer.sum() > 50 and inner.sum() > 50
    # Outer equator: elliptic, both convex.
    np.testing.assert_allclose(pc.k1[outer], 1 / small_r, rtol=REL_TOL)
    np.testing.assert_allclose(pc.k2[outer], 1 / (big_r + small_r), rtol=REL_TOL)
    # Inner equator: hyperbolic, the tube convex, the hole concave.
    np.testing.assert_allclose(pc.k1[inner], 1 / small_r, rtol=REL_TOL)
    np.testing.assert_allclose(pc.k2[inner], -1 / (big_r - small_r), rtol=REL_TOL)
    # Gauss-map sign over the whole torus: K = k1 k2 has the sign of cos(v).
    cosv = np.cos(tube_angle)
    clear = np.abs(cosv) > 0.3
    assert np.all(np.sign(pc.k1[clear] * pc.k2[clear]) == np.sign(cosv[clear]))


# ------------------------------------------------------------------ saddle
@pytest.mark.parametrize("radius", [1.5, 4.0])
def test_saddle_centre(radius: float) -> None:
    mesh = height_field(lambda x, y: (x**2 - y**2) / (2 * radius))
    pc = principal_curvatures(mesh)
    c = int(np.argmin(np.linalg.norm(mesh.vertices[:, :2], axis=1)))
    assert pc.k1[c] == pytest.approx(1 / radius, rel=REL_TOL)
    assert pc.k2[c] == pytest.approx(-1 / radius, rel=REL_TOL)


def test_cap_patch_sign_follows_normal_side() -> None:
    # z = -r^2/2R seen from +z bulges towards the viewer: convex.
    mesh = height_field(lambda x, y: -(x**2 + y**2) / 4.0)
    pc = principal_curvatures(mesh)
    c = int(np.argmin(np.linalg.norm(mesh.vertices[:, :2], axis=1)))
    assert pc.k1[c] == pytest.approx(0.5, rel=REL_TOL)
    assert pc.k2[c] == pytest.approx(0.5, rel=REL_TOL)


def test_plane_is_flat_and_below_threshold() -> None:
    mesh = height_field(lambda x, y: 0.0 * x)
    pc = principal_curvatures(mesh)
    t = planar_threshold(mesh)
    assert np.abs(pc.k1).max() < t and np.abs(pc.k2).max() < t
    d = convexity_direction(pc.k1, pc.k2, t)
    assert np.all(d == 0)


# ------------------------------------------------------------------- order
@pytest.mark.parametrize(
    "make", [lambda: sphere(1.0, 3), lambda: torus(2.0, 0.7, 80, 32)[0], lambda: open_cylinder(1.0, 3.0, 48, 20)]
)
def test_order_k1_ge_k2_everywhere(make) -> None:
    pc = principal_curvatures(make())
    assert np.all(pc.k1 >= pc.k2)


# ------------------------------------------------------------------- cache
def test_cache_returns_the_same_object_per_radius() -> None:
    mesh = sphere(1.0, 2)
    a = principal_curvatures(mesh)
    assert principal_curvatures(mesh) is a
    b = principal_curvatures(mesh, radius=3)
    assert b is not a
    assert principal_curvatures(mesh, radius=3) is b


# ------------------------------------------------------------ tiny / broken
def test_tiny_mesh_gives_flagged_zeros() -> None:
    tet = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], name="tet")
    pc = principal_curvatures(tet)
    assert pc.bad.all()
    assert np.all(pc.k1 == 0) and np.all(pc.k2 == 0)


def test_single_triangle() -> None:
    pc = principal_curvatures(Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]))
    assert pc.bad.all() and np.all(pc.k1 == 0)


def test_unreferenced_vertex_is_flagged() -> None:
    s = trimesh.creation.icosphere(subdivisions=2)
    mesh = Mesh(np.vstack([s.vertices, [[5.0, 5.0, 5.0]]]), s.faces)
    pc = principal_curvatures(mesh)
    assert pc.bad[-1] and pc.k1[-1] == 0
    assert not pc.bad[:-1].any()


def test_backend_failure_is_a_mesh_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import igl

    def boom(*args, **kwargs):
        raise RuntimeError("Eigen decomposition failed")

    monkeypatch.setattr(igl, "principal_curvature", boom)
    with pytest.raises(MeshError, match="my mesh.*libigl"):
        principal_curvatures(Mesh(*_tri(), name="my mesh"))


def test_non_finite_backend_values_are_flagged(monkeypatch: pytest.MonkeyPatch) -> None:
    import igl

    def nans(V, F, radius, use_kring):
        n = len(V)
        pv = np.ones(n)
        pv[0] = np.nan
        pv2 = np.full(n, 2.0)  # deliberately out of order
        pv2[1] = np.inf
        return np.zeros((n, 3)), np.zeros((n, 3)), pv, pv2, []

    monkeypatch.setattr(igl, "principal_curvature", nans)
    pc = principal_curvatures(Mesh(*_tri()))
    assert pc.bad.tolist() == [True, True, False]
    assert pc.k1.tolist() == [0.0, 0.0, 2.0] and pc.k2.tolist() == [0.0, 0.0, 1.0]


def _tri() -> tuple[list, list]:
    return [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]


# ------------------------------------------------------------------ errors
def test_bad_inputs() -> None:
    mesh = Mesh(*_tri())
    with pytest.raises(DTypeError, match="expected a torch_arelief.Mesh or vertex arrays .*, got Trimesh"):
        principal_curvatures(trimesh.creation.icosphere(1))
    with pytest.raises(ParameterError, match=r"radius: expected an int >= 2, got 1"):
        principal_curvatures(mesh, radius=1)
    with pytest.raises(DTypeError, match="radius: expected an int, got float"):
        principal_curvatures(mesh, radius=2.5)
    with pytest.raises(ParameterError, match="rel: expected a number > 0"):
        planar_threshold(mesh, rel=0.0)
    with pytest.raises(ShapeError, match=r"expected k1 and k2 of shape \(V,\), got \(3,\) and \(2,\)"):
        convexity_direction(np.ones(3), np.ones(2), 0.1)
    with pytest.raises(ParameterError, match="threshold: expected a finite number >= 0"):
        convexity_direction(np.ones(3), np.ones(3), -1.0)
    with pytest.raises(DTypeError, match="threshold: expected a number"):
        convexity_direction(np.ones(3), np.ones(3), "0.1")  # type: ignore[arg-type]


def test_zero_extent_mesh_has_no_planar_threshold() -> None:
    mesh = Mesh([[1, 1, 1]] * 3, [[0, 1, 2]], name="point")
    with pytest.raises(ParameterError, match="point: the mesh has zero extent"):
        planar_threshold(mesh)


# ----------------------------------------------------- threshold and D
def test_planar_threshold_is_scale_aware() -> None:
    s = sphere(1.0, 2)
    big = s.transformed(np.diag([10.0, 10.0, 10.0, 1.0]))
    assert planar_threshold(s) == pytest.approx(DEFAULT_PLANAR_REL / s.diagonal)
    assert planar_threshold(big) == pytest.approx(planar_threshold(s) / 10)
    # A sphere is curved at every scale: never planar.
    pc = principal_curvatures(big)
    assert np.all(np.hypot(pc.k1, pc.k2) > planar_threshold(big))


def test_convexity_direction_classes() -> None:
    k1 = np.array([2.0, 3.0, 1.0, 0.0, -1.0, 1e-6, 0.0])
    k2 = np.array([2.0, 0.0, -1.0, -5.0, -1.0, -1e-6, 0.0])
    d = convexity_direction(k1, k2, 1e-3)
    s = 1 / np.sqrt(2)
    expected = [[s, s], [1, 0], [s, -s], [0, -1], [-s, -s], [0, 0], [0, 0]]
    np.testing.assert_allclose(d, expected, atol=1e-12)
    assert d.shape == (7, 2) and d.dtype == np.float64


def test_sphere_direction_is_cap() -> None:
    mesh = sphere(2.0, 3)
    pc = principal_curvatures(mesh)
    d = convexity_direction(pc.k1, pc.k2, planar_threshold(mesh))
    np.testing.assert_allclose(d, 1 / np.sqrt(2), atol=0.02)


def test_convexity_direction_fades_through_the_planar_ramp() -> None:
    # D = smoothstep(0.5 t, 1.5 t, |K|) K / |K|: 0 below t / 2, half length at t, unit above 1.5 t,
    # and continuous in between (a deforming surface passing through flatness fades, it does not pop).
    t = 0.2
    mags = np.array([0.05, 0.1, 0.2, 0.3, 0.6])
    k1, k2 = mags * 0.6, -mags * 0.8  # |K| = mags, one direction
    d = convexity_direction(k1, k2, t)
    lengths = np.hypot(d[:, 0], d[:, 1])
    np.testing.assert_allclose(lengths, [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(d[2:] / lengths[2:, None], np.tile([0.6, -0.8], (3, 1)), atol=1e-12)
    fine = np.linspace(0.0, 0.5, 2001)
    dl = np.hypot(*convexity_direction(fine, np.zeros_like(fine), t).T)
    assert np.abs(np.diff(dl)).max() < 2e-3  # no jump anywhere


# ------------------------------------------- principal_curvatures(V, F): topology tables reused
def _counting_operator(monkeypatch):
    """Count the CurvatureOperator builds of the functional API (the cache starts empty)."""
    from torch_arelief.geometry import curvature as curv

    real = curv.CurvatureOperator
    built = []

    def counting(*args, **kwargs):
        built.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(curv, "CurvatureOperator", counting)
    monkeypatch.setattr(curv, "_OPERATORS", type(curv._OPERATORS)())
    return curv, built


def test_repeated_calls_with_equal_faces_build_the_tables_once(monkeypatch):
    import torch

    from torch_arelief.geometry.dynamic_curvature import CurvatureOperator

    curv, built = _counting_operator(monkeypatch)
    s = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    a = curv.principal_curvatures(v, f)
    b = curv.principal_curvatures(1.5 * v, f.copy())  # equal content, another array
    c = curv.principal_curvatures(torch.tensor(v), torch.tensor(f))  # the same int64 content as a tensor
    assert len(built) == 1
    curv.principal_curvatures(v, f.astype(np.int32))  # another dtype: another key
    assert len(built) == 2
    ref = CurvatureOperator(f, num_vertices=len(v))(v)  # the uncached path
    for got, want in ((a, ref), (c, ref)):
        assert torch.equal(got.k1, want.k1) and torch.equal(got.k2, want.k2) and torch.equal(got.bad, want.bad)
    torch.testing.assert_close(b.k1, ref.k1 / 1.5)


def test_other_faces_or_options_rebuild(monkeypatch):
    curv, built = _counting_operator(monkeypatch)
    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.array(s.faces)
    curv.principal_curvatures(v, f)
    curv.principal_curvatures(v, f[:, [0, 2, 1]])  # flipped winding: other faces
    curv.principal_curvatures(v, f, rings=2)
    assert len(built) == 3
    f[0] = f[0, [1, 2, 0]]  # mutated in place: same id(), other content
    curv.principal_curvatures(v, f)
    assert len(built) == 4


def test_the_operator_cache_is_bounded(monkeypatch):
    curv, built = _counting_operator(monkeypatch)
    s = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    rolls = [np.roll(f, k, axis=0) for k in range(curv.OPERATOR_CACHE_SIZE + 2)]
    for fk in rolls:
        curv.principal_curvatures(v, fk)
    assert len(curv._OPERATORS) == curv.OPERATOR_CACHE_SIZE
    n = len(built)
    curv.principal_curvatures(v, rolls[-1])  # most recent: kept
    assert len(built) == n
    curv.principal_curvatures(v, rolls[0])  # oldest: evicted
    assert len(built) == n + 1
