"""Display refinement of low-poly meshes (torch_arelief.geometry.refine.display_mesh, issue #25 item 4):
a low-poly mesh drawn as its Loop limit surface, its curvature carried by Loop's rules, so that the
curvedness L and the convexity D are not drawn as facets and fans."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from torch_arelief import pipeline
from torch_arelief.errors import DTypeError, MeshError, ParameterError, ShapeError
from torch_arelief.geometry.curvature import PrincipalCurvatures
from torch_arelief.geometry.mesh import Mesh
from torch_arelief.geometry.refine import display_frames, display_levels, display_mesh, loop_operators

ROOT = Path(__file__).resolve().parents[1]


def _mesh(t: trimesh.Trimesh, name: str = "m") -> Mesh:
    return Mesh(t.vertices, t.faces, name=name)


def _grid(n: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A regular planar triangulated grid (every interior vertex of valence 6)."""
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


@pytest.mark.parametrize("levels", [1, 2, 3])
def test_the_rules_are_convex_weights_and_the_faces_nest(levels: int) -> None:
    s = trimesh.creation.icosphere(subdivisions=1)
    loop, flat, limit, faces, parent = loop_operators(s.faces, len(s.vertices), levels, s.vertices)
    assert faces.shape == (80 * 4**levels, 3) and parent.shape == (len(faces),)
    for op in (loop, flat, limit):
        assert op.data.min() >= 0 and np.allclose(np.asarray(op.sum(1)).ravel(), 1.0)
    # the refined flat positions lie in their parent triangle's plane
    fv = flat @ s.vertices
    n = s.face_normals[parent]
    d = np.einsum("ij,ij->i", fv[faces].mean(1) - s.vertices[s.faces[parent, 0]], n)
    assert np.abs(d).max() < 1e-12
    ref = trimesh.Trimesh(limit @ loop @ s.vertices, faces, process=False)
    assert ref.is_watertight and ref.is_winding_consistent


def test_loop_reproduces_linear_data_on_a_regular_grid() -> None:
    """On a regular grid (straight boundaries, valence 6 inside) Loop's rules reproduce an affine
    field exactly: the carried field is the linear one, at every level and at the limit, away from
    the grid's four corners (boundary vertices of two crease edges, which the boundary rule rounds)."""
    v, f = _grid()
    field = v @ np.array([0.3, -1.2, 0.0]) + 0.7
    loop, flat, limit, _, _ = loop_operators(f, len(v), 2)
    p = flat @ v
    corners = np.array([[0, 0], [0, 6], [6, 0], [6, 6]], float)
    away = np.min(np.linalg.norm(p[:, None, :2] - corners[None], axis=2), 1) > 1.5
    assert away.sum() > 0.7 * len(p)
    assert np.allclose((loop @ field)[away], (flat @ field)[away], atol=1e-12)
    assert np.allclose((limit @ loop @ field)[away], (flat @ field)[away], atol=1e-12)
    assert not np.allclose(loop @ field, flat @ field, atol=1e-6)  # the corners are rounded


def test_a_box_stays_a_box_and_a_sphere_gets_round() -> None:
    box = _mesh(trimesh.creation.box((1.0, 1.5, 0.7)), "box")
    out, _, _, _ = display_mesh(box, None, 2)
    ext = np.array([0.5, 0.75, 0.35])
    # every refined vertex is on the box's surface: its edges are creases, its faces planes
    assert np.abs(np.abs(out.vertices) / ext).max(1).min() > 1 - 1e-9
    assert np.abs(out.vertices).max(0) == pytest.approx(ext)
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    out = display_mesh(ico, None, 3)[0]

    def max_dihedral(v: np.ndarray, f: np.ndarray) -> float:
        return float(np.degrees(trimesh.Trimesh(v, f, process=False).face_adjacency_angles.max()))

    # a smooth surface: no fold between neighbouring faces near the 22 degrees between the 80 flat
    # faces (1,280 faces per original 20 would leave 22/8 ~ 3 degrees on a smooth surface)
    assert max_dihedral(ico.vertices, ico.faces) > 20.0
    assert max_dihedral(out.vertices, out.faces) < 5.0
    r = np.linalg.norm(out.vertices, axis=1)
    assert r.max() <= 1 + 1e-9  # approximating: inside the sphere the vertices sample


def test_curvature_is_carried_over_good_vertices() -> None:
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    rng = np.random.default_rng(0)
    k1 = 1.0 + 0.1 * rng.random(ico.num_vertices)
    k2 = k1 - 0.2 * rng.random(ico.num_vertices)
    bad = np.zeros(ico.num_vertices, bool)
    bad[0] = True
    k1[0], k2[0] = 1e6, -1e6  # a failed fit's garbage takes no part
    _, k, _, _ = display_mesh(ico, PrincipalCurvatures(k1, k2, bad), 2)
    assert not k.bad.any()
    assert (k.k1 >= k.k2).all()
    assert k.k1.max() <= k1[~bad].max() + 1e-12 and k.k2.min() >= k2[~bad].min() - 1e-12
    allbad = PrincipalCurvatures(k1, k2, np.ones(ico.num_vertices, bool))
    assert display_mesh(ico, allbad, 1)[1].bad.all()


def test_levels_follow_the_triangles_on_screen() -> None:
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    fine = _mesh(trimesh.creation.icosphere(subdivisions=5), "fine")
    lv = {}
    for size in (16, 32, 64, 128, 256):
        cam = pipeline.view_camera(ico, (size, size))
        lv[size] = display_levels(ico, cam, (size, size))
        assert display_levels(fine, pipeline.view_camera(fine, (size, size)), (size, size)) == 0
    # the pixels per edge double with the size and each level halves them: one more level per
    # doubling once any is needed, up to MAX_DISPLAY_LEVELS
    assert lv[16] == 0 and lv[32] >= 1
    for size in (32, 64, 128):
        assert lv[2 * size] == min(3, lv[size] + 1), lv


def test_display_frames_puts_each_frame_on_its_own_surface() -> None:
    """Each frame of a sequence lands where display_mesh puts that frame's mesh (no crease moves
    under this stretch), its curvature carried alike, its normals of unit length."""
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    frames = np.stack([ico.vertices, ico.vertices * [1.4, 1.0, 0.8]])
    rng = np.random.default_rng(1)
    k = rng.random((2, ico.num_vertices, 2))
    k[..., 1] = -k[..., 1]
    n = np.stack([ico.vertex_normals, ico.vertex_normals])
    shown, p, kk, nn = display_frames(ico, 2, frames, k, n)
    for t in range(2):
        alone, kt, _, _ = display_mesh(
            Mesh(frames[t], ico.faces), PrincipalCurvatures(k[t, :, 0], k[t, :, 1], np.zeros(42, bool)), 2
        )
        np.testing.assert_array_equal(shown.faces, alone.faces)
        np.testing.assert_allclose(p[t], alone.vertices, atol=1e-6)
        np.testing.assert_allclose(kk[t, :, 0], kt.k1, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(nn, axis=2), 1.0, atol=1e-6)
    assert display_frames(ico, 1, frames, k)[3] is None
    with pytest.raises(ShapeError, match=r"k: expected shape \(T, 42, C\)"):
        display_frames(ico, 1, frames, k[:, :40])


def test_level_zero_is_the_mesh_itself() -> None:
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    out, k, attrs, parent = display_mesh(ico, None, 0, {"a": np.ones(ico.num_vertices)})
    assert out is ico and k is None and np.array_equal(parent, np.arange(80)) and "a" in attrs


def test_bad_input() -> None:
    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    with pytest.raises(DTypeError, match="Mesh"):
        display_mesh("ico.obj", None, 1)
    with pytest.raises(ParameterError, match="levels"):
        display_mesh(ico, None, 4)
    with pytest.raises(DTypeError, match="levels"):
        display_mesh(ico, None, 1.5)
    with pytest.raises(ShapeError, match=r"attributes\['a'\].*42 rows"):
        display_mesh(ico, None, 1, {"a": np.ones(41)})
    with pytest.raises(ShapeError, match="curvature"):
        display_mesh(ico, PrincipalCurvatures(np.ones(3), np.ones(3), np.zeros(3, bool)), 1)
    with pytest.raises(ShapeError, match="faces"):
        loop_operators(np.ones((4, 4), int), 4, 1)
    with pytest.raises(MeshError, match="indices"):
        loop_operators(np.array([[0, 1, 5]]), 3, 1)
    # a curvature given to a refined rasterisation is checked as the renderer checks it
    for bad, err in (("x", DTypeError), (np.full((42, 2), np.nan), ParameterError), (np.ones((42, 3)), ShapeError)):
        with pytest.raises(err, match="curvature"):
            pipeline.rasterize(ico, 32, curvature=bad, refine=1)
    # pipeline.rasterize checks refine before it reads any mesh
    with pytest.raises(ParameterError, match="refine"):
        pipeline.rasterize("no/such/mesh.obj", 32, refine=9)
    with pytest.raises(DTypeError, match="refine"):
        pipeline.rasterize("no/such/mesh.obj", 32, refine="2")


# ------------------------------------------------------------------ rendered (needs OpenGL)
def _facets():
    sys.path.insert(0, str(ROOT))
    try:
        from benchmarks.bench_speckle import face_ids, facet_ratio
    finally:
        sys.path.pop(0)
    return face_ids, facet_ratio


@pytest.mark.gl
@pytest.mark.parametrize(
    "name,make",
    [
        ("torus", lambda: trimesh.creation.torus(1.0, 0.4, major_sections=16, minor_sections=8)),
        ("icosphere", lambda: trimesh.creation.icosphere(subdivisions=1)),
    ],
)
def test_low_poly_meshes_lose_their_facets(name: str, make) -> None:
    """The facet ratio (differences across the original triangles' edges over those within them) of
    the curvedness L and of cel shading falls towards 1 with the display refinement; the mesh's
    footprint moves by a few per cent at most (an approximating surface)."""
    from torch_arelief.relief import auto_scale, curvedness

    face_ids, facet_ratio = _facets()
    mesh = _mesh(make(), name)
    fid = face_ids(mesh, 256)
    got = {}
    for refine in (False, True):
        gb = pipeline.rasterize(mesh, 256, refine=refine)
        with torch.no_grad():
            cel = pipeline.build_shader("cel", outline=0, scale=auto_scale(gb.normal, gb.mask))(gb)
        got[refine] = (
            facet_ratio(curvedness(gb.normal, gb.mask, 2.0), fid, gb.mask),
            facet_ratio(cel, fid, gb.mask),
            float(gb.mask.sum()),
        )
    (l0, c0, a0), (l1, c1, a1) = got[False], got[True]
    assert l1 < 0.8 * l0 and abs(c1 - 1.0) < abs(c0 - 1.0), got
    assert 0.85 < a1 / a0 <= 1.0, got


@pytest.mark.gl
def test_a_fine_mesh_renders_unchanged() -> None:
    mesh = _mesh(trimesh.creation.icosphere(subdivisions=5), "fine")
    a = pipeline.rasterize(mesh, 128, refine=True)
    b = pipeline.rasterize(mesh, 128, refine=False)
    assert torch.equal(a.normal, b.normal) and torch.equal(a.convexity, b.convexity)


def test_the_studio_draws_the_refined_mesh() -> None:
    """The page gets the same display mesh as the server's views and arelief render (views.displayed_mesh)."""
    from torch_arelief.studio.views import displayed_mesh, pack_mesh, unframe

    ico = _mesh(trimesh.creation.icosphere(subdivisions=1), "ico")
    header, payload = unframe(pack_mesh(ico, "ico"))
    shown, k, _, sn = displayed_mesh(ico, "ico", 2)
    assert header["faces"] == shown.num_faces > 80 and header["vertices"] == shown.num_vertices
    # the page's footer shows the mesh's own counts beside the drawn ones
    assert (header["source_vertices"], header["source_faces"]) == (42, 80)
    assert len(payload) >= 4 * shown.num_vertices * (3 + 3 + 2 + sn.shape[1]) + 4 * 3 * shown.num_faces
