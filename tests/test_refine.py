"""Midpoint refinement (torch_arelief.geometry.refine): a new tessellation of the same surface."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from torch_arelief.errors import DTypeError, MeshError
from torch_arelief.geometry.mesh import Mesh
from torch_arelief.geometry.refine import refine_midpoint


def _sphere(sub: int = 2) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=sub)
    return Mesh(s.vertices, s.faces, name="sphere")


def _on_old_surface(old: Mesh, new: Mesh) -> None:
    """Every new vertex is an old vertex or the midpoint of an old edge."""
    e = old.edges
    mids = 0.5 * (old.vertices[e[:, 0]] + old.vertices[e[:, 1]])
    extra = new.vertices[old.num_vertices :]
    tree = trimesh.proximity.cKDTree(mids)
    dist, _ = tree.query(extra)
    assert dist.max() < 1e-12
    assert np.array_equal(new.vertices[: old.num_vertices], old.vertices)


def test_full_refinement_counts_and_surface() -> None:
    m = _sphere()
    r = refine_midpoint(m)
    assert r.num_faces == 4 * m.num_faces and r.num_vertices == m.num_vertices + len(m.edges)
    _on_old_surface(m, r)
    a, b = m.to_trimesh(), r.to_trimesh()
    assert b.is_watertight and b.is_winding_consistent
    assert abs(a.area - b.area) < 1e-12 and abs(a.volume - b.volume) < 1e-12
    # winding kept: every new face's normal is the normal of the old face it lies in
    assert (np.einsum("ij,ij->i", r.face_normals, r.vertex_normals[r.faces].sum(1)) > 0).all()


def test_partial_refinement_is_conforming() -> None:
    m = _sphere()
    sel = m.vertices[m.faces].mean(1)[:, 0] > 0.3
    r = refine_midpoint(m, sel)
    _on_old_surface(m, r)
    b = r.to_trimesh()
    # no T-junctions: a closed mesh stays closed, every edge has two faces
    assert b.is_watertight and b.is_winding_consistent
    assert abs(b.area - m.to_trimesh().area) < 1e-12 and abs(b.volume - m.to_trimesh().volume) < 1e-12
    # the split faces became 4 each, some neighbours 2 or 3, the rest are unchanged
    assert r.num_faces > m.num_faces + 3 * int(sel.sum())
    kept = {tuple(f) for f in m.faces[~sel]}
    assert sum(tuple(f) in kept for f in r.faces) < len(kept)  # some unselected neighbours were split
    # indices select the same faces as the mask
    r2 = refine_midpoint(m, np.flatnonzero(sel))
    assert np.array_equal(r2.faces, r.faces) and np.array_equal(r2.vertices, r.vertices)
    # nothing selected: the same mesh
    r0 = refine_midpoint(m, np.zeros(m.num_faces, bool))
    assert np.array_equal(r0.faces, m.faces) and r0.num_vertices == m.num_vertices


def test_midpoint_normals_keep_the_interpolated_field() -> None:
    m = _sphere(1)
    r = refine_midpoint(m)
    e = m.edges
    n = m.vertex_normals
    want = 0.5 * (n[e[:, 0]] + n[e[:, 1]])
    got = r.vertex_normals[m.num_vertices :]
    tree = trimesh.proximity.cKDTree(0.5 * (m.vertices[e[:, 0]] + m.vertices[e[:, 1]]))
    _, idx = tree.query(r.vertices[m.num_vertices :])
    assert np.allclose(got, want[idx], atol=1e-15)
    assert np.array_equal(r.vertex_normals[: m.num_vertices], n)
    # not renormalised: linear interpolation of the old normals, as the rasterizer interpolates them
    assert (np.linalg.norm(got, axis=1) < 1.0).all()
    # carried by pickling and by rigid or mirroring transforms
    assert np.array_equal(pickle.loads(pickle.dumps(r)).vertex_normals, r.vertex_normals)
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    t = r.transformed(mirror)
    assert np.allclose(t.vertex_normals, r.vertex_normals * [-1, 1, 1])
    # a mesh without given normals still gets area-weighted unit normals after a transform
    assert np.allclose(np.linalg.norm(m.transformed(mirror).vertex_normals, axis=1), 1.0)


def test_bad_input() -> None:
    m = _sphere(1)
    with pytest.raises(DTypeError, match="Mesh"):
        refine_midpoint(trimesh.creation.icosphere(1))  # type: ignore[arg-type]
    with pytest.raises(MeshError, match=r"bool mask of shape \(80,\), got \(3,\)"):
        refine_midpoint(m, np.array([True, False, True]))
    with pytest.raises(MeshError, match="0..79"):
        refine_midpoint(m, np.array([0, 80]))
    with pytest.raises(DTypeError, match="float64"):
        refine_midpoint(m, np.array([0.5]))
    with pytest.raises(MeshError, match=r"vertex_normals of shape \(42, 3\), got \(3,\)"):
        Mesh(m.vertices, m.faces, vertex_normals=np.zeros(3))
    bad = np.ones_like(m.vertices)
    bad[5] = 0.0
    bad[7, 1] = np.nan
    with pytest.raises(MeshError, match="2 vertex normals are zero, NaN or infinite"):
        Mesh(m.vertices, m.faces, vertex_normals=bad)


@pytest.mark.gl
@pytest.mark.meshes
def test_refined_mesh_gives_the_same_images_and_image_d(shared_meshes: Path) -> None:
    """The image estimators see the same G-buffer, so the same D, for both tessellations; the
    mesh path's 5-ring D does not (the README's tessellation table, at 256²)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_image import tessellation_rows

    (row,) = tessellation_rows(shared_meshes, 256, ("bunny.obj",))
    assert row["refined_vertices"] > 2 * row["vertices"] and row["evened_vertices"] > row["vertices"]
    assert row["evened_edge_cv"] < row["edge_cv"]
    for tag in ("refined", "evened"):
        assert row[f"{tag}_mask_pixels_changed"] <= 5
        assert row[f"{tag}_normal_diff_p999"] < 1e-4 and row[f"{tag}_depth_rel_diff_max"] < 1e-4
        assert row[f"derivative_{tag}_image_D_diff_p999"] < 0.05 and row[f"quadric_{tag}_image_D_diff_p999"] < 0.05
    # one estimator, one set of images: the criterion holds against the original's 5-ring D
    # and fails against the refined mesh's; the two meshes' 5-ring Ds disagree as much
    q = "quadric_{}_filtered_{}"
    assert row[q.format("original", "sign_k1")] >= 0.95 and row[q.format("original", "sign_k2")] >= 0.95, row
    assert row[q.format("original", "cos_gt_0.9")] >= 0.90, row
    assert row[q.format("refined", "sign_k2")] < 0.95 and row[q.format("refined", "cos_gt_0.9")] < 0.90, row
    assert row["refined_mesh_D_vs_original_filtered_cos_gt_0.9"] < 0.92, row


@pytest.mark.gl
@pytest.mark.meshes
def test_visibility_diagnostic(shared_meshes: Path) -> None:
    """bench_image's visibility rows: shares are fractions, and on the bunny the quadric's k2 sign
    disagreements gather near cut edges (the README's figures, at 256²)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_image import visibility_rows

    (row,) = visibility_rows(shared_meshes, 256, ("bunny.obj",))
    for key, value in row.items():
        if "share" in key or key.endswith(("_disagree", "_from_cuts")):
            assert 0.0 <= value <= 1.0, (key, value)
    assert row["ball_px"] > 3
    assert row["k2_near_cut_share_of_disagreements"] > row["k2_near_cut_share_of_pixels"], row
