"""Mesh validation, load_mesh round-trips, repairs and errors, real meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from torch_arelief.errors import DTypeError, MeshError, ParameterError
from torch_arelief.geometry.curvature import principal_curvatures
from torch_arelief.geometry.mesh import Mesh, load_mesh


def icosphere(radius: float = 1.0, subdivisions: int = 3) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)


def outward(mesh: Mesh) -> bool:
    radial = mesh.vertices - mesh.center
    return bool(np.all(np.sum(mesh.vertex_normals * radial, axis=1) > 0))


# ------------------------------------------------------------------ Mesh
def test_mesh_basics() -> None:
    s = icosphere(2.0, 2)
    m = Mesh(s.vertices, s.faces, name="s")
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    assert m.num_vertices == len(s.vertices) and m.num_faces == len(s.faces)
    np.testing.assert_allclose(m.bounds, [[-2, -2, -2], [2, 2, 2]], atol=1e-9)
    assert m.diagonal == pytest.approx(4 * np.sqrt(3))
    assert len(m.edges) == 3 * m.num_faces // 2  # closed: each edge in 2 faces
    assert outward(m)
    assert m.repairs == {}


def test_mesh_rejects_bad_arrays() -> None:
    with pytest.raises(MeshError, match=r"expected vertices of shape \(V, 3\), got \(3, 2\)"):
        Mesh(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(MeshError, match="no faces"):
        Mesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))
    with pytest.raises(MeshError, match="NaN or infinite"):
        Mesh([[0, 0, 0], [np.nan, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(MeshError, match=r"expected 0..2, got 0..3"):
        Mesh(np.zeros((3, 3)), [[0, 1, 3]])


def test_transformed_mirror_keeps_outward_winding() -> None:
    s = icosphere(1.0, 2)
    m = Mesh(s.vertices, s.faces).transformed(np.diag([-1.0, 1.0, 1.0, 1.0]))
    assert m.to_trimesh().volume > 0 and outward(m)


# ------------------------------------------------------------ round trips
@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_round_trip(tmp_path: Path, ext: str) -> None:
    s = icosphere(1.5, 3)
    path = tmp_path / f"sphere.{ext}"
    s.export(path)
    m = load_mesh(path)
    assert m.name == str(path)
    assert m.num_vertices == len(s.vertices)  # STL soups and seams merged back
    assert m.num_faces == len(s.faces)
    np.testing.assert_allclose(np.sort(m.vertices, axis=0), np.sort(s.vertices, axis=0), atol=1e-5)
    assert m.repairs["watertight"] and m.repairs["components"] == 1
    assert m.to_trimesh().volume > 0 and outward(m)


def test_glb_scene_concatenated_with_transforms(tmp_path: Path) -> None:
    scene = trimesh.Scene()
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
    scene.add_geometry(a, transform=trimesh.transformations.translation_matrix([5, 0, 0]))
    scene.add_geometry(b, transform=trimesh.transformations.translation_matrix([0, 3, 0]))
    path = tmp_path / "scene.glb"
    scene.export(path)
    m = load_mesh(path)
    assert m.num_vertices == len(a.vertices) + len(b.vertices)
    assert m.num_faces == len(a.faces) + len(b.faces)
    np.testing.assert_allclose(m.bounds, [[-0.5, -0.5, -0.5], [5.5, 3.5, 0.5]], atol=1e-5)
    assert m.repairs["components"] == 2


def test_scene_object_is_accepted() -> None:
    scene = trimesh.Scene()
    scene.add_geometry(icosphere(1.0, 1), transform=trimesh.transformations.translation_matrix([0, 0, 2]))
    m = load_mesh(scene)
    assert m.center == pytest.approx([0, 0, 2], abs=1e-9)


# ----------------------------------------------------------------- repairs
def test_soup_stl_is_merged(tmp_path: Path) -> None:
    s = icosphere(1.0, 4)
    soup = trimesh.Trimesh(
        s.vertices[s.faces].reshape(-1, 3), np.arange(3 * len(s.faces)).reshape(-1, 3), process=False
    )
    path = tmp_path / "soup.stl"
    soup.export(path)
    raw = trimesh.load(path, force="mesh", process=False)
    assert len(raw.vertices) == 3 * len(s.faces)
    m = load_mesh(path)
    assert m.num_vertices == len(np.unique(np.round(raw.vertices, 6), axis=0)) == len(s.vertices)
    assert m.repairs["merged_vertices"] == 3 * len(s.faces) - len(s.vertices)
    # Curvature sees one smooth surface, not isolated triangles.
    pc = principal_curvatures(m)
    assert not pc.bad.any()
    np.testing.assert_allclose(pc.k1, 1.0, rtol=0.05)


def test_near_duplicates_merge_within_tolerance() -> None:
    s = icosphere(1.0, 2)
    v = s.vertices[s.faces].reshape(-1, 3)
    rng = np.random.default_rng(0)
    jitter = rng.normal(scale=1e-8, size=v.shape)  # float32-export-like noise
    soup = trimesh.Trimesh(v + jitter, np.arange(len(v)).reshape(-1, 3), process=False)
    assert load_mesh(soup).num_vertices == len(s.vertices)
    # With merging off for non-identical positions, nothing merges.
    assert load_mesh(soup, merge_tolerance=0.0).num_vertices == len(v)


def test_flipped_closed_mesh_is_fixed(tmp_path: Path) -> None:
    s = icosphere(1.0, 3)
    path = tmp_path / "inside_out.obj"
    trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False).export(path)
    m = load_mesh(path)
    assert m.repairs["flipped_faces"] == len(s.faces)
    assert m.to_trimesh().volume > 0 and outward(m)


def test_partly_flipped_winding_is_made_consistent() -> None:
    s = icosphere(1.0, 3)
    faces = s.faces.copy()
    faces[::3] = faces[::3, ::-1]
    m = load_mesh(trimesh.Trimesh(s.vertices, faces, process=False))
    assert m.repairs["winding_consistent"] and m.repairs["flipped_faces"] == len(faces[::3])
    assert outward(m)


def test_two_bodies_each_outward() -> None:
    a = icosphere(1.0, 2)
    b = icosphere(1.0, 2)
    b = trimesh.Trimesh(b.vertices + [4, 0, 0], b.faces[:, ::-1], process=False)
    m = load_mesh(trimesh.util.concatenate([a, b]))
    assert m.repairs["components"] == 2
    n = len(a.vertices)
    for sl, c in [(slice(0, n), [0, 0, 0]), (slice(n, None), [4, 0, 0])]:
        radial = m.vertices[sl] - c
        assert np.all(np.sum(m.vertex_normals[sl] * radial, axis=1) > 0)


def test_degenerate_duplicate_unreferenced_dropped() -> None:
    v = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [9, 9, 9]]
    f = [
        [0, 1, 2],
        [1, 3, 2],
        [2, 1, 3],  # duplicate of the previous face, other start
        [0, 1, 1],  # repeated index
        [0, 1, 4],  # collinear: zero area
    ]
    m = load_mesh(trimesh.Trimesh(v, f, process=False))
    assert m.num_faces == 2
    assert m.num_vertices == 4
    assert m.repairs["degenerate_faces"] == 2
    assert m.repairs["duplicate_faces"] == 1
    assert m.repairs["unreferenced_vertices"] == 2  # (2,0,0) once its face is gone, and (9,9,9)
    assert not m.repairs["watertight"]
    np.testing.assert_array_equal(m.vertices, np.asarray(v[:4], dtype=float))


def test_dirty_obj_file(tmp_path: Path) -> None:
    path = tmp_path / "dirty.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 2 0 0\nf 1 2 3\nf 2 4 3\nf 3 2 4\nf 1 2 2\nf 1 2 5\n")
    m = load_mesh(path)
    assert (m.num_vertices, m.num_faces) == (4, 2)
    assert m.face_normals[:, 2] == pytest.approx([1, 1])


def test_quads_are_triangulated(tmp_path: Path) -> None:
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    m = load_mesh(path)
    assert m.num_faces == 2 and m.face_normals[:, 2] == pytest.approx([1, 1])


def test_from_trimesh() -> None:
    s = icosphere(1.0, 1)
    flipped = trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False)
    assert Mesh.from_trimesh(flipped, name="ico").to_trimesh().volume > 0
    raw = Mesh.from_trimesh(flipped, repair=False)
    assert raw.to_trimesh().volume < 0 and raw.repairs == {}


# ------------------------------------------------------------------ errors
def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"

BAD_FILES = {
    "point_cloud.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "point cloud of 3 vertices"),
    "point_cloud.ply": (PLY_HEAD + "end_header\n0 0 0\n1 0 0\n0 1 0\n", "point cloud of 3 vertices"),
    "comments.obj": ("# nothing here\n", "the mesh is empty"),
    "nan.obj": ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "1 vertices have NaN or infinite"),
    "inf.off": ("OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n", "NaN or infinite"),
    "range.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "face indices out of range"),
    "range.off": ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n", "face indices out of range"),
    "range.ply": (
        PLY_HEAD + "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n",
        r"face indices out of range: expected 0..2, got 0..9",
    ),
    "corrupt.ply": ("this is not a ply\n\x01\x02", "cannot read the .ply file"),
    "corrupt.glb": ("not a glb", "cannot read the .glb file"),
    "short.off": ("OFF\n3 1 0\n0 0 0\n1 0\n", "cannot read the .off file"),
    "empty.stl": ("", "the file is empty"),
    "flat.obj": ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "no non-degenerate faces"),
    "mesh.xyz3": ("v 0 0 0\n", r"unsupported file extension: expected one of .*obj.*, got '.xyz3'"),
    "noextension": ("v 0 0 0\n", "unsupported file extension.*got no extension"),
}


@pytest.mark.parametrize("fname", sorted(BAD_FILES))
def test_bad_files_raise_mesh_error(tmp_path: Path, fname: str) -> None:
    text, reason = BAD_FILES[fname]
    p = _write(tmp_path, fname, text)
    with pytest.raises(MeshError, match=reason) as info:
        load_mesh(p)
    assert str(p) in str(info.value)
    assert info.value.__cause__ is None or isinstance(info.value.__cause__, MeshError)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(MeshError, match=r"nope\.obj: file not found"):
        load_mesh(tmp_path / "nope.obj")
    with pytest.raises(MeshError, match="is a directory"):
        load_mesh(tmp_path)


def test_bad_arguments() -> None:
    with pytest.raises(DTypeError, match="expected a file path or a trimesh.Trimesh, got int"):
        load_mesh(3)
    s = icosphere(1.0, 1)
    with pytest.raises(ParameterError, match="merge_tolerance: expected a finite number >= 0"):
        load_mesh(s, merge_tolerance=-1.0)
    with pytest.raises(DTypeError, match="merge_tolerance: expected a number"):
        load_mesh(s, merge_tolerance="1e-6")  # type: ignore[arg-type]


# ------------------------------------------------------------ real meshes
REAL = [
    "armadillo.obj",
    "bunny.obj",
    "busted.stl",
    "fandisk.obj",
    "featuretype.stl",
    "lucy.obj",
    "spot.obj",
    "ogre/bs_rest.obj",
    "ogre/bs_smile.obj",
    "ogre/bs_angry.obj",
]


@pytest.mark.parametrize("name", REAL)
def test_shared_mesh_loads_or_says_why(shared_meshes: Path, name: str) -> None:
    path = shared_meshes / name
    if not path.exists():
        pytest.skip(f"{path} is not in the shared folder")
    try:
        m = load_mesh(path)
    except MeshError as exc:
        assert str(path) in str(exc)
        return
    assert m.num_faces > 0 and m.num_vertices > 0
    assert m.repairs["winding_consistent"]
    if m.repairs["watertight"]:
        assert m.to_trimesh().volume > 0


def test_every_file_in_shared_folder_is_handled(shared_meshes: Path) -> None:
    files = [p for p in sorted(shared_meshes.rglob("*")) if p.is_file() and p.suffix != ".md"]
    assert files
    for p in files:
        if p.relative_to(shared_meshes).as_posix() in REAL:
            continue  # covered one by one above
        try:
            load_mesh(p)
        except MeshError as exc:
            assert str(p) in str(exc)


@pytest.mark.parametrize("name", ["featuretype.stl", "spot.obj"])
def test_split_vertices_are_merged(shared_meshes: Path, name: str) -> None:
    path = shared_meshes / name
    raw = trimesh.load(path, force="mesh", process=False)
    raw_components = len(trimesh.graph.connected_components(raw.face_adjacency, nodes=np.arange(len(raw.faces))))
    m = load_mesh(path)
    assert m.num_vertices < len(raw.vertices)
    assert m.repairs["merged_vertices"] == len(raw.vertices) - m.num_vertices
    assert m.repairs["components"] == 1 < raw_components
    assert m.repairs["watertight"] and m.to_trimesh().volume > 0


def test_busted_stl_gives_a_usable_mesh(shared_meshes: Path) -> None:
    m = load_mesh(shared_meshes / "busted.stl")
    assert m.repairs["merged_vertices"] > 0
    pc = principal_curvatures(m)
    assert np.all(np.isfinite(pc.k1)) and np.all(pc.k1 >= pc.k2)
    assert pc.bad.mean() < 0.05


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_truncated_or_garbled_files_never_escape_as_raw_errors(tmp_path: Path, ext: str) -> None:
    good = icosphere(1.0, 1).export(file_type=ext)
    good = good.encode() if isinstance(good, str) else good
    rng = np.random.default_rng(7)
    blobs = [
        rng.bytes(64),
        good[: len(good) // 3],
        good[: len(good) // 2] + rng.bytes(32) + good[len(good) // 2 + 32 :],
    ]
    for k, blob in enumerate(blobs):
        p = tmp_path / f"broken{k}.{ext}"
        p.write_bytes(blob)
        try:
            m = load_mesh(p)
        except MeshError as exc:
            assert str(p) in str(exc)
        else:  # a readable prefix is a smaller valid mesh
            assert m.num_faces > 0 and np.all(np.isfinite(m.vertices))
