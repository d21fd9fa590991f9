"""The machinery of the restated mesh-free criterion (issue 29, ``bench_image --restated``) on small cases:
the evened copy, the crease measure, the cut-edge filter and the rows; the run on the 8 shared meshes is in
``benchmarks/image_restated.json`` and docs/guides/renderers.md."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

bench = pytest.importorskip("benchmarks.bench_image", reason="benchmarks/ is importable from the repository root")


def _uneven(passes: int = 2, subdivisions: int = 2):
    """An icosphere one half of which is midpoint-refined ``passes`` times: uneven edge lengths."""
    import trimesh

    from torch_arelief import Mesh
    from torch_arelief.geometry.refine import refine_midpoint

    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    m = Mesh(s.vertices, s.faces)
    for _ in range(passes):
        m = refine_midpoint(m, m.vertices[m.faces].mean(1)[:, 0] > 0)
    return s, m


def test_evened_copy_reaches_the_target_and_keeps_the_surface() -> None:
    s, m = _uneven()
    assert bench._edge_cv(m) > 0.35
    even = bench._evened_to(m, 0.35)
    assert bench._edge_cv(even) <= 0.35
    assert even.num_vertices > m.num_vertices
    # midpoint refinement: every vertex lies on a face of the original polyhedron (in its plane, inside
    # it), and the original vertices stay
    tri = s.vertices[s.faces]  # (F, 3, 3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    nrm = np.cross(b - a, c - a)
    p = even.vertices[:, None, :]  # (V, 1, 3)
    plane = np.abs(((p - a) * nrm).sum(-1)) / np.linalg.norm(nrm, axis=-1)
    area = (nrm * nrm).sum(-1)
    bary = [((np.cross(y - x, p - x)) * nrm).sum(-1) / area for x, y in ((b, c), (c, a), (a, b))]
    on_face = (plane < 1e-9) & (np.min(bary, axis=0) > -1e-9)
    assert on_face.any(axis=1).all()
    assert np.allclose(even.vertices[: m.num_vertices], m.vertices)
    # already even: unchanged
    assert bench._evened_to(even, 0.35) is even


def test_crease_share() -> None:
    import trimesh

    from torch_arelief import Mesh

    box = trimesh.creation.box()
    assert bench.crease_share(Mesh(box.vertices, box.faces)) == pytest.approx(12 / 18)  # 12 creases, 6 diagonals
    ico = trimesh.creation.icosphere(subdivisions=3)
    assert bench.crease_share(Mesh(ico.vertices, ico.faces)) == 0.0


def test_away_from_cuts_on_a_facing_square() -> None:
    """A square facing the camera: its border is a cut edge (the surface stops while facing the
    camera); the kept pixels are those farther than one ball from it."""
    from torch_arelief import GBuffer

    H = W = 64
    n = torch.zeros(1, 3, H, W)
    m = torch.zeros(1, 1, H, W)
    m[..., 16:48, 16:48] = 1
    n[:, 2] = m[:, 0]
    d = 5.0 * m
    gb = GBuffer.from_tensors(n, mask=m, depth=d)
    focal = 0.5 / np.tan(np.radians(20.0)) * H
    radius = 5.5 * 5.0 / focal  # a ball of 5.5 px at depth 5
    keep = bench.away_from_cuts(gb, radius)[0, 0].numpy()
    rows, cols = np.mgrid[0:H, 0:W]
    inside = (rows >= 16) & (rows < 48) & (cols >= 16) & (cols < 48)
    to_border = np.minimum.reduce([rows - 16, 47 - rows, cols - 16, 47 - cols])
    assert np.array_equal(keep, inside & (to_border >= 6))
    assert not keep[~inside].any()


def test_restated_summary_counts_the_rows() -> None:
    rows = [
        {
            "row": "restated a.obj",
            "smooth": True,
            "quadric_passes_b_or_c": True,
            "quadric_k1_against_a": True,
            "derivative_passes_b_or_c": False,
            "derivative_k1_against_a": False,
        },
        {
            "row": "restated b.obj",
            "smooth": False,
            "quadric_passes_b_or_c": False,
            "quadric_k1_against_a": False,
            "derivative_passes_b_or_c": True,
            "derivative_k1_against_a": True,
        },
    ]
    s = bench.restated_summary(rows)
    assert s["quadric_meshes_passing_b_or_c"] == 1 and s["derivative_meshes_passing_b_or_c"] == 1
    assert s["quadric_smooth_meshes"] == ["a.obj"]
    assert s["quadric_k1_against_a_on_every_smooth_mesh"] and not s["derivative_k1_against_a_on_every_smooth_mesh"]


@pytest.mark.gl
def test_restated_rows_on_a_small_mesh(tmp_path: Path) -> None:
    import trimesh

    _, m = _uneven(1, subdivisions=4)  # a ball of 5 mean edges well inside the sphere's disc
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(tmp_path / "uneven.obj")
    (row,) = bench.restated_rows(tmp_path, 64, ("uneven.obj",))
    assert row["smooth"] is False and row["edge_cv"] == pytest.approx(bench._edge_cv(m), rel=1e-6)
    assert 0 < row["away_from_cuts_share"] <= 1
    for method in ("quadric", "derivative"):
        for ref in "abc":
            for k in ("sign_k1", "sign_k2", "cos_gt_0.9"):
                v = row[f"{method}_{ref}_filtered_{k}"]
                assert 0 <= v <= 1
        ok = any(
            all(
                row[f"{method}_{ref}_filtered_{k}"] >= t
                for k, t in zip(("sign_k1", "sign_k2", "cos_gt_0.9"), bench.RESTATED_TARGETS)
            )
            for ref in "bc"
        )
        assert row[f"{method}_passes_b_or_c"] == ok
    # a sphere is a cap everywhere: the quadric's k1 and k2 are positive, as the sphere search's
    assert row["quadric_c_filtered_sign_k1"] > 0.99 and row["quadric_c_filtered_sign_k2"] > 0.99
